"""WaffleIron (Puy et al., ICCV 2023): the point segmentor of the prior.

Our implementation of the official valeoai/WaffleIron model (Apache-2.0),
checkpoint-compatible with its released weights:

* :mod:`.embedding` -- the k-NN point embedding;
* :mod:`.backbone` -- channel-mixing / spatial-mixing layers over 2D
  projections;
* :mod:`.model` -- :class:`WaffleIronSegmentor` (registered mmengine
  model: embedding, backbone, classification conv) and
  :func:`load_official_checkpoint`;
* :mod:`.preprocess` -- the official input features, voxel downsampling,
  field-of-view crop, projection cells, neighbours, upsampling, collation.
"""
from .backbone import (ChannelLayerNorm, ChannelMix, DropPath, SpatialMix,
                       WaffleIronBackbone, plane_projections)
from .embedding import PointEmbedding
from .model import WaffleIronSegmentor, load_official_checkpoint
from .preprocess import (KITTI_DIM_PROJ, KITTI_FOV_XYZ, KITTI_GRIDS_SIZE,
                         KITTI_INPUT_FEAT, collate, fov_mask, neighbor_indices,
                         point_features, preprocess_points, preprocess_scan,
                         projection_cell_indices, upsample_indices,
                         voxel_downsample)

__all__ = [
    'WaffleIronSegmentor', 'load_official_checkpoint', 'PointEmbedding',
    'WaffleIronBackbone', 'ChannelMix', 'SpatialMix', 'DropPath',
    'ChannelLayerNorm', 'plane_projections', 'KITTI_INPUT_FEAT',
    'KITTI_FOV_XYZ', 'KITTI_DIM_PROJ', 'KITTI_GRIDS_SIZE', 'point_features',
    'voxel_downsample', 'fov_mask', 'projection_cell_indices',
    'neighbor_indices', 'upsample_indices', 'preprocess_points',
    'preprocess_scan', 'collate'
]
