"""Transforms of the point segmentor's data path (WaffleIron training).

The official WaffleIron data path as registered transforms:
``LoadLidarScan -> LoadPointSegLabels -> PointSegFeatures ->
PointVoxelDownsample -> LimitNumPoints -> RandomRotatePoints x 2 ->
RandomFlipPoints -> RandomScalePoints -> PackPointSegInputs``; validation
and test skip the augmentations and pack the indices that carry the outputs
back to every point. The numerical steps are those of
:mod:`sscp_plugin.ops.waffleiron_inputs`. The recipe and what it
leaves out: docs/pseudo_labels.md#training-a-waffleiron-under-the-runner.
"""
import logging
from typing import Optional, Sequence

import numpy as np
from mmcv.transforms import BaseTransform
from mmengine.logging import print_log
from mmengine.structures import BaseDataElement

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from ...fileio import SSCDataError, read_point_labels
from ...ops import waffleiron_inputs as wi
from ...ops.waffleiron_inputs import rotate_columns
from ...registry import TRANSFORMS

__all__ = [
    'LoadPointSegLabels', 'PointSegFeatures', 'PointVoxelDownsample',
    'LimitNumPoints', 'RandomRotatePoints', 'RandomFlipPoints',
    'RandomScalePoints', 'PackPointSegInputs'
]

#: Train id of points the loss and the metric ignore.
IGNORE_INDEX = 255


def _take(results: dict, index: np.ndarray) -> None:
    """Keep rows ``index`` of ``points`` and of the mask (when present)."""
    results['points'] = results['points'][index]
    mask = results.get('pts_semantic_mask')
    if mask is not None:
        results['pts_semantic_mask'] = mask[index]


def _with_columns(points: np.ndarray, columns, owner) -> np.ndarray:
    """``points``, checked to have every column in ``columns``."""
    if points.shape[1] <= max(columns):
        raise ValueError(f'{type(owner).__name__}: points have '
                         f'{points.shape[1]} columns, no column '
                         f'{max(columns)}')
    return points


@TRANSFORMS.register_module()
class LoadPointSegLabels(BaseTransform):
    """Load a scan's ground-truth point labels as segmentor targets.

    Raw SemanticKITTI ids go through ``learning_map`` to train ids
    ``0..19``; class ``c >= 1`` becomes target ``c - 1`` (``0..18``) and
    the ignored class 0 (unlabeled, outlier, ...) becomes
    ``ignore_index`` -- the official WaffleIron targets (its output ``c``
    is learning id ``c + 1``).

    Required Keys:
        - points
        - pts_semantic_mask_path (None: the frame has no labels; then
          nothing is added, for the test split)

    Added Keys:
        - pts_semantic_mask: ``(N,)`` int64 targets, ``ignore_index`` on
          ignored points.

    Args:
        label_config: Optional ``semantic-kitti.yaml``-format file (other
            label maps); SemanticKITTI's by default.
        ignore_index: Target of ignored points.
        backend_args: mmengine file backend arguments.

    Raises:
        SSCDataError: a missing or truncated file, a count that differs
            from the scan's, or raw ids outside the label map (the message
            names the file).
    """

    def __init__(self,
                 label_config: Optional[str] = None,
                 ignore_index: int = IGNORE_INDEX,
                 backend_args: Optional[dict] = None) -> None:
        self.label_map: LabelMap = (
            LabelMap.from_yaml(label_config)
            if label_config else SEMANTIC_KITTI)
        self.ignore_index = int(ignore_index)
        self.backend_args = backend_args

    def transform(self, results: dict) -> dict:
        path = results.get('pts_semantic_mask_path')
        if path is None:
            return results
        raw = read_point_labels(
            path,
            num_points=len(results['points']),
            backend_args=self.backend_args)
        try:
            train = self.label_map.raw_to_train(raw, source=path)
        except ValueError as e:
            raise SSCDataError(str(e)) from e
        target = train.astype(np.int64) - 1
        target[train == 0] = self.ignore_index
        results['pts_semantic_mask'] = target
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(ignore_index={self.ignore_index}, '
                f'label_map={self.label_map!r})')


@TRANSFORMS.register_module()
class PointSegFeatures(BaseTransform):
    """Coordinates followed by the segmentor's input features.

    ``points`` ``(N, 4)`` (x, y, z, remission) becomes ``(N, 3 + F)``: the
    coordinates, then the features named in ``input_feat`` (official
    SemanticKITTI: intensity, xyz, radius -> 8 columns). Points with a
    NaN/inf value are dropped (with their labels; a warning names the
    frame): the voxel pick and the k-d tree cannot place them.

    Required Keys:
        - points
        - pts_semantic_mask (optional)

    Modified Keys:
        - points
        - pts_semantic_mask (optional)

    Args:
        input_feat: Feature names (see
            :func:`~sscp_plugin.ops.waffleiron_inputs.point_features`).
    """

    def __init__(self,
                 input_feat: Sequence[str] = wi.KITTI_INPUT_FEAT) -> None:
        self.input_feat = tuple(input_feat)
        wi.point_features(np.zeros((1, 4), np.float32), self.input_feat)

    def transform(self, results: dict) -> dict:
        points = np.asarray(results['points'])
        finite = np.isfinite(points).all(axis=1)
        if not finite.all():
            print_log(
                f'{type(self).__name__}: {results.get("lidar_path", "?")}: '
                f'{int((~finite).sum())} points with a NaN/inf value are '
                'left out of the segmentor input',
                logger='current',
                level=logging.WARNING)
            _take(results, np.flatnonzero(finite))
            points = results['points']
        results['points'] = wi.point_features(points, self.input_feat)
        return results

    def __repr__(self) -> str:
        return f'{type(self).__name__}(input_feat={self.input_feat})'


@TRANSFORMS.register_module()
class PointVoxelDownsample(BaseTransform):
    """Keep one point per ``voxel_size`` voxel (the official 0.1 m pick).

    At evaluation the first point of each voxel in scan order is kept; with
    ``shuffle=True`` (the official training path) the points are shuffled
    first, so the kept point is random. Before downsampling, the full
    scan's coordinates (and labels) are saved for the upsampling of the
    outputs at evaluation.

    Required Keys:
        - points: ``(N, 3 + F)``
        - pts_semantic_mask (optional)

    Modified Keys:
        - points, pts_semantic_mask

    Added Keys:
        - full_coords: ``(N, 3)`` (with ``keep_full``)
        - full_pts_semantic_mask: ``(N,)`` (with ``keep_full`` and a mask)

    Args:
        voxel_size: Voxel edge in metres (``<= 0``: keep every point).
        shuffle: Random pick (training).
        keep_full: Save the full scan for evaluation.
    """

    def __init__(self,
                 voxel_size: float = 0.1,
                 shuffle: bool = False,
                 keep_full: bool = True) -> None:
        self.voxel_size = float(voxel_size)
        self.shuffle = bool(shuffle)
        self.keep_full = bool(keep_full)

    def transform(self, results: dict) -> dict:
        points = results['points']
        if self.keep_full:
            results['full_coords'] = np.array(points[:, :3], copy=True)
            mask = results.get('pts_semantic_mask')
            if mask is not None:
                results['full_pts_semantic_mask'] = np.array(mask, copy=True)
        order = np.random.permutation(len(points)) if self.shuffle else None
        _take(results, wi.voxel_downsample(points, self.voxel_size, order))
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(voxel_size={self.voxel_size}, '
                f'shuffle={self.shuffle}, keep_full={self.keep_full})')


@TRANSFORMS.register_module()
class LimitNumPoints(BaseTransform):
    """Keep the ``max_points`` points nearest to a centre (official crop).

    The centre is a random point of the scan (``random_centre=True``, the
    official training setting) or the sensor origin; the kept points are
    ordered by their distance to it. Scans with at most ``max_points``
    points are left alone.

    Required Keys:
        - points, pts_semantic_mask (optional)

    Modified Keys:
        - points, pts_semantic_mask

    Args:
        max_points: Points kept (official SemanticKITTI: 20,000).
        random_centre: Centre on a random point (else the origin).
    """

    def __init__(self,
                 max_points: int = 20000,
                 random_centre: bool = True) -> None:
        if max_points <= 0:
            raise ValueError(f'max_points must be > 0, got {max_points}')
        self.max_points = int(max_points)
        self.random_centre = bool(random_centre)

    def transform(self, results: dict) -> dict:
        points = results['points']
        if len(points) <= self.max_points:
            return results
        if self.random_centre:
            centre = points[np.random.randint(len(points)), :3][None]
        else:
            centre = np.zeros((1, 3), dtype=points.dtype)
        dist = np.square(points[:, :3] - centre).sum(axis=1)
        _take(results, np.argsort(dist)[:self.max_points])
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(max_points={self.max_points}, '
                f'random_centre={self.random_centre})')


@TRANSFORMS.register_module()
class RandomRotatePoints(BaseTransform):
    """Rotate two columns by a uniform random angle in ``[-range, range]``.

    The official training rotates the coordinates (columns 0, 1) and the
    feature copy of x, y (columns 4, 5) **by two independent angles**
    (``rotation: [[2, 6]]`` in ``WaffleIron-48-256__kitti.yaml``): two of
    these transforms, ``columns=(0, 1)`` and ``columns=(4, 5)``.

    Required Keys:
        - points

    Modified Keys:
        - points

    Args:
        columns: The two columns rotated (counter-clockwise).
        range: Maximum angle in radians (official: pi).
    """

    def __init__(self,
                 columns: Sequence[int] = (0, 1),
                 range: float = np.pi) -> None:  # noqa: A002 (official name)
        if len(columns) != 2:
            raise ValueError(f'columns must name two columns, got {columns}')
        self.columns = tuple(int(c) for c in columns)
        self.range = float(range)

    def transform(self, results: dict) -> dict:
        points = _with_columns(results['points'], self.columns, self)
        theta = (2 * np.random.rand() - 1) * self.range
        points = np.array(points, copy=True)
        rotate_columns(points, self.columns, theta)
        results['points'] = points
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(columns={self.columns}, '
                f'range={self.range})')


@TRANSFORMS.register_module()
class RandomFlipPoints(BaseTransform):
    """With probability ``prob``, negate coordinate x or y (equal odds).

    The official ``RandomApply(FlipXY, prob=2/3)``: only the coordinates
    (column 0 or 1) flip, not the feature copy of xyz.

    Required Keys:
        - points

    Modified Keys:
        - points

    Args:
        prob: Probability of a flip (official: 2/3).
    """

    def __init__(self, prob: float = 2.0 / 3.0) -> None:
        if not 0.0 <= prob <= 1.0:
            raise ValueError(f'prob must lie in [0, 1], got {prob}')
        self.prob = float(prob)

    def transform(self, results: dict) -> dict:
        if np.random.rand() < self.prob:
            axis = int(np.random.randint(2))
            points = np.array(results['points'], copy=True)
            points[:, axis] *= -1.0
            results['points'] = points
        return results

    def __repr__(self) -> str:
        return f'{type(self).__name__}(prob={self.prob:.4f})'


@TRANSFORMS.register_module()
class RandomScalePoints(BaseTransform):
    """Multiply columns by one factor uniform in ``[1 - range, 1 + range]``.

    Official SemanticKITTI: ``scale: [[4, 5, 6, 7], 0.1]`` -- the feature
    copy of xyz and the radius, not the coordinates.

    Required Keys:
        - points

    Modified Keys:
        - points

    Args:
        columns: Columns scaled.
        range: Half-width of the factor's interval.
    """

    def __init__(self,
                 columns: Sequence[int] = (4, 5, 6, 7),
                 range: float = 0.1) -> None:  # noqa: A002 (official name)
        self.columns = tuple(int(c) for c in columns)
        self.range = float(range)

    def transform(self, results: dict) -> dict:
        points = _with_columns(results['points'], self.columns, self)
        scale = 1 + (2 * np.random.rand() - 1) * self.range
        points = np.array(points, copy=True)
        points[:, list(self.columns)] *= points.dtype.type(scale)
        results['points'] = points
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(columns={self.columns}, '
                f'range={self.range})')


@TRANSFORMS.register_module()
class PackPointSegInputs(BaseTransform):
    """Crop to the field of view and pack the segmentor's inputs.

    The points strictly inside ``fov_xyz`` (shrunk by 1e-4 m) are the
    network's; per point its cell on each projection plane and its
    ``num_neighbors + 1`` nearest neighbours (itself first). With
    ``upsample=True`` (evaluation) the nearest network point of every
    point of the full scan (``full_coords``) is packed too, and the data
    sample carries the full scan's targets; otherwise the targets are the
    network points' own (the official training loss).

    Required Keys:
        - points: ``(M, 3 + F)``
        - pts_semantic_mask (optional)
        - full_coords, full_pts_semantic_mask (with ``upsample``)

    Returns only (as ``PackSSCInputs``):
        - inputs: dict of numpy arrays ``feat`` ``(F, M')``, ``cell_ind``
          ``(P, M')``, ``neighbors_emb`` ``(K + 1, M')``, ``labels``
          ``(M',)`` (training, when labelled), ``upsample`` ``(N,)``
          (with ``upsample``). The segmentor's data preprocessor pads and
          stacks them.
        - data_samples: :class:`~mmengine.structures.BaseDataElement` with
          the ``meta_keys`` as metainfo and ``gt_labels`` (the full scan's
          targets, with ``upsample`` and labels).

    Args:
        fov_xyz: Field of view ``(min xyz, max xyz)`` in metres.
        dim_proj: Axis projected out on each plane.
        grids_size: Grid of each plane.
        num_neighbors: ``K`` of the embedding.
        upsample: Pack the full-scan upsampling (evaluation).
        meta_keys: Keys copied to the sample's metainfo when present.

    Raises:
        SSCDataError: fewer than ``num_neighbors + 1`` points left in the
            field of view (the frame is named).
    """

    def __init__(
        self,
        fov_xyz: Sequence[Sequence[float]] = wi.KITTI_FOV_XYZ,
        dim_proj: Sequence[int] = wi.KITTI_DIM_PROJ,
        grids_size: Sequence[Sequence[int]] = wi.KITTI_GRIDS_SIZE,
        num_neighbors: int = 16,
        upsample: bool = False,
        meta_keys: Sequence[str] = ('token', 'sequence', 'frame_id',
                                    'sample_idx', 'lidar_path')
    ) -> None:
        if len(dim_proj) != len(grids_size):
            raise ValueError(f'{len(dim_proj)} dim_proj entries but '
                             f'{len(grids_size)} grids')
        self.fov_xyz = [[float(v) for v in fov_xyz[0]],
                        [float(v) for v in fov_xyz[1]]]
        self.dim_proj = [int(d) for d in dim_proj]
        self.grids_size = [[int(v) for v in g] for g in grids_size]
        self.num_neighbors = int(num_neighbors)
        self.upsample = bool(upsample)
        self.meta_keys = tuple(meta_keys)

    def transform(self, results: dict) -> dict:
        points = results['points']
        keep = np.flatnonzero(wi.fov_mask(points, self.fov_xyz))
        if len(keep) <= self.num_neighbors:
            raise SSCDataError(
                f'{type(self).__name__}: {results.get("lidar_path", "?")}: '
                f'{len(keep)} points inside the field of view '
                f'{self.fov_xyz}, need more than num_neighbors='
                f'{self.num_neighbors}; is the scan empty, or in another '
                'frame than the sensor\'s?')
        _take(results, keep)
        pc = results['points']
        inputs = dict(
            feat=np.ascontiguousarray(pc[:, 3:].T, dtype=np.float32),
            cell_ind=wi.projection_cell_indices(pc, self.fov_xyz,
                                                self.dim_proj,
                                                self.grids_size),
            neighbors_emb=wi.neighbor_indices(pc, self.num_neighbors))
        sample = BaseDataElement(
            metainfo={k: results[k]
                      for k in self.meta_keys if k in results})
        mask = results.get('pts_semantic_mask')
        if self.upsample:
            if 'full_coords' not in results:
                raise KeyError(f'{type(self).__name__}(upsample=True) needs '
                               "'full_coords': PointVoxelDownsample("
                               'keep_full=True) earlier in the pipeline')
            inputs['upsample'] = wi.upsample_indices(pc,
                                                     results['full_coords'])
            full = results.get('full_pts_semantic_mask')
            if full is not None:
                sample.gt_labels = full.astype(np.int64)
        elif mask is not None:
            inputs['labels'] = mask.astype(np.int64)
        return dict(inputs=inputs, data_samples=sample)

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(fov_xyz={self.fov_xyz}, dim_proj='
                f'{self.dim_proj}, grids_size={self.grids_size}, '
                f'num_neighbors={self.num_neighbors}, '
                f'upsample={self.upsample})')
