"""Loading transforms: lidar scan, SSC target, input occupancy."""
import logging
from typing import Optional

import numpy as np
from mmcv.transforms import BaseTransform
from mmengine.logging import print_log

from ...core.grid import SEMANTIC_KITTI_GRID
from ...core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from ...fileio import (SSCDataError, read_scan, read_voxel_labels,
                       read_voxel_mask)
from ...registry import TRANSFORMS

__all__ = [
    'LoadLidarScan', 'LoadPointCloud', 'LoadSSCTarget', 'LoadVoxelOccupancy'
]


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
    """Load a ``velodyne/*.bin`` scan and check its points.

    Bad scans (troubleshooting: docs/reliability.md):

    * a size that is not a multiple of 16 bytes (truncated file) raises
      :class:`SSCDataError` naming the file (:func:`read_scan`);
    * points with a NaN/inf value (in the ``use_dim`` columns kept) are
      **kept**, so that per-point label files stay aligned with the scan;
      every consumer (ray casting, prior voxelization, the point branches
      of SSA-SC / JS3C-Net) skips non-finite points. ``nonfinite='warn'``
      (default) logs a warning naming the file and the count,
      ``'raise'`` raises, ``'keep'`` accepts them silently (data sets that
      mark missing returns with NaN);
    * a scan without any finite point (a 0-byte file, or all NaN/inf)
      raises by default (``empty='raise'``): it is almost always a failed
      copy, and its priors would be all UNKNOWN. ``empty='warn'`` logs a
      warning and goes on (the frame's priors are then all UNKNOWN).

    Required Keys:
        - lidar_path

    Added Keys:
        - points: (N, use_dim) float32, velodyne frame, sensor at the origin.

    Args:
        use_dim: Number of leading columns to keep (4 = x, y, z, remission).
        nonfinite: ``'warn'``, ``'raise'`` or ``'keep'`` (see above).
        empty: ``'raise'`` or ``'warn'`` (see above).
        backend_args: mmengine file backend arguments.

    Raises:
        SSCDataError: missing or truncated file, NaN/inf points with
            ``nonfinite='raise'``, no finite point with ``empty='raise'``.

    Examples:
        >>> LoadLidarScan(nonfinite='raise')
        LoadLidarScan(use_dim=4, nonfinite='raise', empty='raise')
    """

    NONFINITE = ('warn', 'raise', 'keep')
    EMPTY = ('raise', 'warn')

    def __init__(self,
                 use_dim: int = 4,
                 nonfinite: str = 'warn',
                 empty: str = 'raise',
                 backend_args: Optional[dict] = None) -> None:
        if not 3 <= use_dim <= 4:
            raise ValueError(f'use_dim must be 3 or 4, got {use_dim}')
        if nonfinite not in self.NONFINITE:
            raise ValueError(f'nonfinite must be one of {self.NONFINITE}, '
                             f'got {nonfinite!r}')
        if empty not in self.EMPTY:
            raise ValueError(f'empty must be one of {self.EMPTY}, got '
                             f'{empty!r}')
        self.use_dim = use_dim
        self.nonfinite = nonfinite
        self.empty = empty
        self.backend_args = backend_args

    def transform(self, results: dict) -> dict:
        path = _require(results, 'lidar_path', type(self).__name__)
        points = read_scan(path, self.backend_args)[:, :self.use_dim]
        results['points'] = self._checked(points, path, results)
        return results

    def _checked(self, points: np.ndarray, path: str,
                 results: dict) -> np.ndarray:
        """``points`` (contiguous) after the NaN/inf and empty-scan rules."""
        name = type(self).__name__
        points = np.ascontiguousarray(points)
        n = points.shape[0]
        bad = ~np.isfinite(points).all(axis=1)
        num_bad = int(bad.sum())
        if num_bad and self.nonfinite != 'keep':
            rows = np.flatnonzero(bad)[:5].tolist()
            what = (f'{path}: {num_bad} of {n} points have a NaN/inf value '
                    f'(rows {rows}{"..." if num_bad > 5 else ""})')
            if self.nonfinite == 'raise':
                raise SSCDataError(
                    f'{what}; the scan is corrupt, or the data marks missing '
                    f"returns with NaN: then use {name}(nonfinite='warn' or "
                    "'keep') -- such points are skipped by the priors and "
                    'models')
            if num_bad < n:  # all bad: the empty-scan rule below decides
                print_log(
                    f'{name}: {what}; they are kept (point labels stay '
                    'aligned) and skipped by the priors and models',
                    logger='current',
                    level=logging.WARNING)
        if n == num_bad:
            what = (f'{path}: the scan holds no points (0 bytes)' if n == 0
                    else f'{path}: the scan holds no finite point (all {n} '
                    'have a NaN/inf value)')
            if self.empty == 'raise':
                raise SSCDataError(
                    f'{what}: an interrupted download or copy? Re-create the '
                    "file, or set LoadLidarScan(empty='warn') to accept "
                    'empty scans (their priors are all UNKNOWN)')
            print_log(
                f'{name}: {what}; frame '
                f'{results.get("token", results.get("sample_idx", "?"))}'
                ' gets all-UNKNOWN priors',
                logger='current',
                level=logging.WARNING)
        return points

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(use_dim={self.use_dim}, '
                f'nonfinite={self.nonfinite!r}, empty={self.empty!r})')


@TRANSFORMS.register_module()
class LoadPointCloud(LoadLidarScan):
    """Load a scan of any lidar and move it into the grid's frame.

    :class:`LoadLidarScan` for scans that are not SemanticKITTI ``.bin``
    files (the inferencer's loader, :mod:`sscp_plugin.apis`): ``.bin``,
    ``.npy`` / ``.npz``, ``.pcd``, ``.ply``
    (:func:`~sscp_plugin.fileio.point_clouds.read_point_cloud`), or points
    already in ``results['points']`` (an array input). A scan without
    intensity is refused when the model reads it (``use_dim=4``) unless
    ``intensity='zero'``. ``sensor_to_grid`` (4x4) maps the sensor frame to
    the grid's velodyne frame; the ray origin is then its translation, which
    the inferencer gives ``RaycastVisibility``. Points outside the grid are
    counted (``num_points_outside_grid``); the NaN/inf and empty rules are
    :class:`LoadLidarScan`'s.

    Required Keys:
        - lidar_path, or points (``(N, 3|4)``)
        - z_offset (optional)

    Added Keys:
        - points: (N, use_dim) float32 in the grid's velodyne frame.
        - num_points_outside_grid: finite points that miss the grid.

    Modified Keys:
        - points (when given)

    Args:
        use_dim: 3 or 4 columns kept (4 = x, y, z, intensity).
        intensity: ``'require'`` (refuse 3-column scans when ``use_dim`` is
            4) or ``'zero'`` (feed 0 as intensity).
        sensor_to_grid: Optional 4x4 rigid transform sensor -> grid frame.
        nonfinite: See :class:`LoadLidarScan`.
        empty: See :class:`LoadLidarScan`.
        backend_args: mmengine file backend arguments (``.bin``).
    """

    INTENSITY = ('require', 'zero')

    def __init__(self,
                 use_dim: int = 4,
                 intensity: str = 'require',
                 sensor_to_grid=None,
                 nonfinite: str = 'warn',
                 empty: str = 'raise',
                 backend_args: Optional[dict] = None) -> None:
        super().__init__(use_dim, nonfinite, empty, backend_args)
        if intensity not in self.INTENSITY:
            raise ValueError(f'intensity must be one of {self.INTENSITY}, '
                             f'got {intensity!r}')
        self.intensity = intensity
        self.sensor_to_grid = None
        if sensor_to_grid is not None:
            mat = np.asarray(sensor_to_grid, dtype=np.float64)
            if mat.shape != (4, 4) or not np.isfinite(mat).all() or \
                    not np.allclose(mat[3], (0, 0, 0, 1)):
                raise ValueError('sensor_to_grid must be a finite 4x4 matrix '
                                 'with last row (0, 0, 0, 1), got '
                                 f'{mat.tolist()}')
            self.sensor_to_grid = mat

    def transform(self, results: dict) -> dict:
        from ...fileio.point_clouds import read_point_cloud
        if results.get('points') is not None:
            path = results.get('lidar_path') or '<array input>'
            points = np.asarray(results['points'])
            if points.ndim != 2 or points.shape[1] < 3 or \
                    points.dtype.kind not in 'fiu':
                raise SSCDataError(
                    f'{path}: points must be an (N, 3) or (N, 4) numeric '
                    f'array, got {points.dtype} {points.shape}')
            points = points[:, :4].astype(np.float32)
        else:
            path = _require(results, 'lidar_path', type(self).__name__)
            points, _ = read_point_cloud(path, self.backend_args)
        if points.shape[1] < self.use_dim:
            if self.intensity == 'require':
                raise SSCDataError(
                    f'{path}: the scan has no intensity column (x, y, z '
                    'only) but the model reads intensity (use_dim=4); feed '
                    "zeros with --intensity zero (LoadPointCloud(intensity="
                    "'zero'))")
            points = np.concatenate(
                [points, np.zeros((len(points), 1), np.float32)], axis=1)
        points = np.array(points[:, :self.use_dim], dtype=np.float32)
        if self.sensor_to_grid is not None:
            rot, shift = self.sensor_to_grid[:3, :3], self.sensor_to_grid[:3,
                                                                          3]
            points[:, :3] = (points[:, :3].astype(np.float64) @ rot.T +
                             shift).astype(np.float32)
        points = self._checked(points, path, results)
        _, inside = SEMANTIC_KITTI_GRID.for_results(results).points_to_voxels(
            points)
        finite = np.isfinite(points[:, :3]).all(axis=1)
        results['points'] = points
        results['num_points_outside_grid'] = int(
            np.count_nonzero(finite) - np.count_nonzero(inside))
        return results

    def __repr__(self) -> str:
        mat = None if self.sensor_to_grid is None else \
            self.sensor_to_grid.tolist()
        return (f'{type(self).__name__}(use_dim={self.use_dim}, '
                f'intensity={self.intensity!r}, sensor_to_grid={mat}, '
                f'nonfinite={self.nonfinite!r}, empty={self.empty!r})')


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

    Raises:
        SSCDataError: a missing file, a voxel file of the wrong size, or raw
            ids unknown to the label map -- naming the file.

    Args:
        with_invalid: Mark ``.invalid`` voxels as 255.
        allow_missing: If the frame has no voxel label (the test split), add
            nothing instead of raising.
        backend_args: mmengine file backend arguments.
    """

    def __init__(self,
                 with_invalid: bool = True,
                 allow_missing: bool = False,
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
        try:
            target = label_map.raw_to_ssc(raw, source=path)
        except ValueError as e:  # unknown raw ids: name the file
            raise SSCDataError(str(e)) from e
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
        results['voxel_occupancy'] = read_voxel_mask(path,
                                                     SEMANTIC_KITTI_GRID.dims,
                                                     self.backend_args)
        return results
