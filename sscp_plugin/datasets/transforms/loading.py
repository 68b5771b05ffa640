"""Loading transforms: lidar scan, SSC target, input occupancy."""
from typing import Optional

import numpy as np
from mmcv.transforms import BaseTransform

from ...core.grid import SEMANTIC_KITTI_GRID
from ...core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from ...fileio import (SSCDataError, read_scan, read_voxel_labels,
                       read_voxel_mask)
from ...registry import TRANSFORMS

__all__ = ['LoadLidarScan', 'LoadSSCTarget', 'LoadVoxelOccupancy']


def _require(results: dict, key: str, owner: str) -> str:
    path = results.get(key)
    if path is None:
        where = results.get('token', results.get('sample_idx', '?'))
        raise SSCDataError(
            f'{owner}: frame {where} has no {key!r} (the file does not exist '
            'in the dataset tree); check the data or remove the transform')
    return path


@TRANSFORMS.register_module()
class LoadLidarScan(BaseTransform):
    """Load a ``velodyne/*.bin`` scan.

    Required Keys:
        - lidar_path

    Added Keys:
        - points: (N, use_dim) float32, velodyne frame, sensor at the origin.

    Args:
        use_dim: Number of leading columns to keep (4 = x, y, z, remission).
        backend_args: mmengine file backend arguments.
    """

    def __init__(self, use_dim: int = 4,
                 backend_args: Optional[dict] = None) -> None:
        if not 3 <= use_dim <= 4:
            raise ValueError(f'use_dim must be 3 or 4, got {use_dim}')
        self.use_dim = use_dim
        self.backend_args = backend_args

    def transform(self, results: dict) -> dict:
        path = _require(results, 'lidar_path', type(self).__name__)
        results['points'] = np.ascontiguousarray(
            read_scan(path, self.backend_args)[:, :self.use_dim])
        return results

    def __repr__(self) -> str:
        return f'{type(self).__name__}(use_dim={self.use_dim})'


@TRANSFORMS.register_module()
class LoadSSCTarget(BaseTransform):
    """Load the SSC ground truth of a frame.

    The official evaluator's rule: raw labels go through ``learning_map``;
    every raw class that maps to 0 except raw 0 itself (outlier,
    other-structure, other-object) becomes 255, and so do invalid voxels.

    Required Keys:
        - voxel_label_path
        - voxel_invalid_path (when ``with_invalid``)
        - label_map (optional; SemanticKITTI's maps otherwise)

    Added Keys:
        - gt_ssc: uint8 ``[x, y, z]``; 0 empty, 1..19 classes, 255 ignore.

    Args:
        with_invalid: Mark ``.invalid`` voxels as 255.
        allow_missing: If the frame has no voxel label (the test split), add
            nothing instead of raising.
        backend_args: mmengine file backend arguments.
    """

    def __init__(self, with_invalid: bool = True, allow_missing: bool = False,
                 backend_args: Optional[dict] = None) -> None:
        self.with_invalid = with_invalid
        self.allow_missing = allow_missing
        self.backend_args = backend_args

    def transform(self, results: dict) -> dict:
        if results.get('voxel_label_path') is None and self.allow_missing:
            return results
        path = _require(results, 'voxel_label_path', type(self).__name__)
        label_map = results.get('label_map', SEMANTIC_KITTI)
        dims = SEMANTIC_KITTI_GRID.dims
        raw = read_voxel_labels(path, dims, self.backend_args)
        target = label_map.raw_to_ssc(raw, source=path)
        if self.with_invalid:
            inv_path = _require(results, 'voxel_invalid_path',
                                type(self).__name__)
            target[read_voxel_mask(inv_path, dims, self.backend_args)] = \
                IGNORE_INDEX
        results['gt_ssc'] = target
        return results

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(with_invalid={self.with_invalid}, '
                f'allow_missing={self.allow_missing})')


@TRANSFORMS.register_module()
class LoadVoxelOccupancy(BaseTransform):
    """Load the official input occupancy ``voxels/NNNNNN.bin``.

    Required Keys:
        - voxel_bin_path

    Added Keys:
        - voxel_occupancy: bool ``[x, y, z]``.
    """

    def __init__(self, backend_args: Optional[dict] = None) -> None:
        self.backend_args = backend_args

    def transform(self, results: dict) -> dict:
        path = _require(results, 'voxel_bin_path', type(self).__name__)
        results['voxel_occupancy'] = read_voxel_mask(
            path, SEMANTIC_KITTI_GRID.dims, self.backend_args)
        return results
