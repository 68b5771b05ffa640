"""The one module that owns the SSC voxel-grid geometry.

:class:`VoxelGrid` is the volume, its voxel rule and ``z_offset`` (0 for the
re-generated v1.1 voxels, 1 for the old v1.0 ones, shifted one layer up:
PRBonn/semantic-kitti-api issue 49); :data:`SEMANTIC_KITTI_GRID` covers
``[0, 51.2) x [-25.6, 25.6) x [-2, 4.4)`` m of the velodyne frame in 0.2 m
voxels, 256 x 256 x 32. Every array of the package is ``[x, y, z]`` (z
fastest, as the official files); backbones permute inside their wrappers.
See docs/semantickitti.md#data-layout-and-splits.
"""
from dataclasses import dataclass, replace
from typing import Dict, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    'VoxelGrid', 'SEMANTIC_KITTI_GRID', 'occupancy_iou', 'detect_z_offset'
]


@dataclass(frozen=True)
class VoxelGrid:
    """Axis-aligned voxel grid in the sensor (velodyne) frame.

    Args:
        min_bound: Lower corner of the volume in metres (x, y, z).
        voxel_size: Edge length of a voxel in metres.
        dims: Number of voxels along x, y, z.
        z_offset: Integer layer shift added to every z index (0 for v1.1 data,
            1 for the old v1.0 SemanticKITTI voxels).
    """

    min_bound: Tuple[float, float, float] = (0.0, -25.6, -2.0)
    voxel_size: float = 0.2
    dims: Tuple[int, int, int] = (256, 256, 32)
    z_offset: int = 0

    def __post_init__(self) -> None:
        if self.voxel_size <= 0:
            raise ValueError(f'voxel_size must be > 0, got {self.voxel_size}')
        if len(self.dims) != 3 or min(self.dims) <= 0:
            raise ValueError(f'dims must be 3 positive ints, got {self.dims}')
        if int(self.z_offset) != self.z_offset:
            raise ValueError(
                f'z_offset must be an integer, got {self.z_offset}')
        object.__setattr__(self, 'min_bound',
                           tuple(float(v) for v in self.min_bound))
        object.__setattr__(self, 'dims', tuple(int(v) for v in self.dims))
        object.__setattr__(self, 'z_offset', int(self.z_offset))

    # ------------------------------------------------------------------ #
    @classmethod
    def coerce(cls,
               grid: Union[None, 'VoxelGrid', Dict],
               owner: str = 'grid') -> 'VoxelGrid':
        """A :class:`VoxelGrid` from a grid, a dict of its fields (a config)
        or ``None`` (the SemanticKITTI grid).

        Raises:
            TypeError: for anything else, naming ``owner``.
        """
        if grid is None:
            return SEMANTIC_KITTI_GRID
        if isinstance(grid, cls):
            return grid
        if isinstance(grid, dict):
            return cls(**grid)
        raise TypeError(f'{owner}: grid must be a VoxelGrid, a dict of its '
                        f'fields or None, got {type(grid).__name__}')

    def same_geometry(self, other: 'VoxelGrid') -> bool:
        """True if ``other`` differs from this grid at most in ``z_offset``
        (the v1.0 / v1.1 layer shift of the data)."""
        return self.with_z_offset(0) == other.with_z_offset(0)

    def batch_grid(self, grid: Union[None, 'VoxelGrid', Dict],
                   owner: str) -> 'VoxelGrid':
        """The grid of a batch: this grid when ``grid`` is None, else
        ``grid`` if it has this geometry (any ``z_offset``).

        Raises:
            ValueError: for another geometry (layers are sized for this one).
        """
        if grid is None:
            return self
        grid = VoxelGrid.coerce(grid, owner)
        if not self.same_geometry(grid):
            raise ValueError(f'{owner}: built for {self}, got a batch on '
                             f'{grid}; only z_offset may differ')
        return grid

    def for_results(self,
                    results: dict,
                    z_offset: Optional[int] = 0) -> 'VoxelGrid':
        """This grid with the ``z_offset`` a transform's ``results`` carry,
        or ``z_offset`` when they carry none."""
        z = results.get('z_offset')
        return self.with_z_offset(z_offset if z is None else z)

    def inside(self, idx: np.ndarray) -> np.ndarray:
        """Mask of the ``[i, j, k]`` rows of ``idx`` that lie in the grid."""
        idx = np.asarray(idx)
        return ((idx >= 0) & (idx < np.asarray(self.dims))).all(axis=-1)

    @property
    def num_voxels(self) -> int:
        """Total voxel count (2,097,152 for SemanticKITTI)."""
        return int(np.prod(self.dims))

    @property
    def max_bound(self) -> Tuple[float, float, float]:
        """Upper corner of the volume in metres (exclusive)."""
        return tuple(m + d * self.voxel_size
                     for m, d in zip(self.min_bound, self.dims))

    def with_z_offset(self, z_offset: int) -> 'VoxelGrid':
        """Return the same grid with another ``z_offset``."""
        return replace(self, z_offset=int(z_offset))

    def key(self) -> Tuple:
        """Hashable description, e.g. for cache keys."""
        return (self.min_bound, self.voxel_size, self.dims, self.z_offset)

    # ------------------------------------------------------------------ #
    def points_to_voxels(self,
                         points: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Voxel index of every point.

        ``floor((p - min_bound) / voxel_size)`` inside the metric extent, then
        ``z_offset`` added to the layer and the layer checked again: on the
        SemanticKITTI grid a point at height ``z`` in ``[-2, 4.4)`` falls into
        layer ``floor((z + 2) / 0.2) + z_offset``, dropped if that is >= 32.

        Args:
            points: (N, >=3) array; only the first three columns are used.

        Returns:
            tuple: ``(idx, keep)`` — ``idx`` is an (N, 3) int64 array of
            ``[i, j, k]`` indices (``z_offset`` applied), ``keep`` an (N,)
            bool mask of points that fall inside the grid (non-finite points
            are never kept).

        Examples:
            >>> grid = VoxelGrid()
            >>> grid.dims
            (256, 256, 32)
            >>> idx, keep = grid.points_to_voxels(np.array([[0.1, 0.0, 0.0]]))
            >>> idx.tolist(), keep.tolist()
            ([[0, 128, 10]], [True])
        """
        xyz = np.asarray(points)[:, :3].astype(np.float64, copy=False)
        with np.errstate(invalid='ignore'):
            rel = np.floor(
                (xyz - np.asarray(self.min_bound)) / self.voxel_size)
        finite = np.isfinite(rel).all(axis=1)
        rel[~finite] = -1
        idx = rel.astype(np.int64)
        dims = np.asarray(self.dims)
        # The metric extent is filtered first, then the layer shift applied:
        # with z_offset=1 (v1.0 data) layer 0 stays empty and points of the
        # top 0.2 m fall out, exactly like the official v1.0 voxels.
        keep = finite & (idx >= 0).all(axis=1) & (idx < dims).all(axis=1)
        idx[:, 2] += self.z_offset
        keep &= (idx[:, 2] >= 0) & (idx[:, 2] < dims[2])
        return idx, keep

    def flat_index(self, idx: np.ndarray) -> np.ndarray:
        """Row-major flat index of ``[i, j, k]`` triplets (z fastest)."""
        idx = np.asarray(idx, dtype=np.int64)
        _, ny, nz = self.dims
        return (idx[..., 0] * ny + idx[..., 1]) * nz + idx[..., 2]

    def voxel_centers(self, idx: np.ndarray) -> np.ndarray:
        """Metric centres of the voxels ``idx`` (undoing ``z_offset``)."""
        idx = np.asarray(idx, dtype=np.float64).copy()
        idx[..., 2] -= self.z_offset
        return np.asarray(self.min_bound) + (idx + 0.5) * self.voxel_size

    def voxelize(self, points: np.ndarray) -> np.ndarray:
        """Boolean occupancy grid ``[x, y, z]`` of the points inside it."""
        idx, keep = self.points_to_voxels(points)
        occ = np.zeros(self.num_voxels, dtype=bool)
        occ[self.flat_index(idx[keep])] = True
        return occ.reshape(self.dims)

    def sensor_voxel(
        self, origin: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
        """Continuous voxel coordinates of a sensor origin.

        For SemanticKITTI the lidar at (0, 0, 0) sits at (0, 128, 10) for v1.1
        grids and (0, 128, 11) for v1.0 grids.
        """
        rel = (np.asarray(origin, dtype=np.float64) -
               np.asarray(self.min_bound)) / self.voxel_size
        rel[2] += self.z_offset
        return rel


SEMANTIC_KITTI_GRID = VoxelGrid()


def occupancy_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean grids (1.0 when both empty)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(a, b).sum() / union)


def detect_z_offset(
    points: np.ndarray,
    occupancy: np.ndarray,
    grid: VoxelGrid = SEMANTIC_KITTI_GRID,
    candidates: Sequence[int] = (0, 1)
) -> Dict[int, float]:
    """IoU between a scan's voxelization and a voxel occupancy per z offset.

    The official ``voxels/*.bin`` holds the frame's own scan voxelized, so the
    right offset gives an IoU close to 1 (0.997 on real v1.0 data) and the
    wrong one a much lower value.

    Args:
        points: (N, >=3) scan of the frame.
        occupancy: Boolean ``[x, y, z]`` grid read from ``voxels/NNNNNN.bin``.
        grid: Grid geometry (its own ``z_offset`` is ignored).
        candidates: Offsets to try.

    Returns:
        dict: ``{offset: iou}`` for every candidate.
    """
    return {
        int(c):
        occupancy_iou(grid.with_z_offset(c).voxelize(points), occupancy)
        for c in candidates
    }
