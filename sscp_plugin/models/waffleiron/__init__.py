"""WaffleIron (Puy et al., ICCV 2023): the point segmentor of the prior.

Our implementation of the official valeoai/WaffleIron model (Apache-2.0),
checkpoint-compatible with its released weights: :mod:`.embedding` (k-NN
point embedding), :mod:`.backbone` (mixing layers over 2D projections),
:mod:`.model` (:class:`WaffleIronSegmentor`), :mod:`.data_preprocessor`
(batch padding; the official input path is shared with the point-label
transform: :mod:`sscp_plugin.ops.waffleiron_inputs`), :mod:`.tta`
(test-time augmentation); pseudo-labels of a tree are an offline job,
:mod:`sscp_plugin.apis.pseudo_label_job` (``tools/make_pseudo_labels.py``). See
docs/pseudo_labels.md#waffleiron-pseudo-labels-inside-the-plugin.
"""
from .backbone import (ChannelLayerNorm, ChannelMix, DropPath, SpatialMix,
                       WaffleIronBackbone, plane_projections)
from .data_preprocessor import WaffleIronDataPreprocessor
from .embedding import PointEmbedding
from .model import (WaffleIronSegmentor, load_official_checkpoint,
                    load_segmentor_checkpoint)
from .tta import Augmentation, VoteResult, augment_points, tta_predict

__all__ = [
    'WaffleIronSegmentor', 'WaffleIronDataPreprocessor',
    'load_official_checkpoint', 'PointEmbedding', 'WaffleIronBackbone',
    'ChannelMix', 'SpatialMix', 'DropPath', 'ChannelLayerNorm',
    'plane_projections', 'Augmentation', 'VoteResult', 'augment_points',
    'tta_predict', 'load_segmentor_checkpoint'
]
