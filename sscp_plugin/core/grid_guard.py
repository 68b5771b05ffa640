"""The out-of-grid guard's geometry: does a valid return lie in the grid?

A scan whose valid returns (finite, non-zero range from the sensor origin)
all fall outside the grid gets all-UNKNOWN priors; the prior transforms
(:mod:`sscp_plugin.datasets.transforms.priors`) raise or warn on it.
:func:`in_grid_counts` (numpy) and :func:`in_grid_counts_torch` (a tensor,
on its device) apply :meth:`VoxelGrid.points_to_voxels`' rule and stop at
the first point inside; :func:`grid_z_range` is the height they accept.
"""
import math
from typing import Sequence, Tuple

import numpy as np
from numba import njit

from .grid import VoxelGrid

__all__ = ['in_grid_counts', 'in_grid_counts_torch', 'grid_z_range']


@njit(cache=True)
def _scan_in_grid(xyz, lo, voxel_size, dims, z_offset, origin):
    """``(found, n_valid)``: stops at the first valid point inside the grid
    (``n_valid`` is then partial); scans all points otherwise."""
    n_valid = 0
    for i in range(xyz.shape[0]):
        px, py, pz = float(xyz[i, 0]), float(xyz[i, 1]), float(xyz[i, 2])
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            continue
        dx, dy, dz = px - origin[0], py - origin[1], pz - origin[2]
        if not dx * dx + dy * dy + dz * dz > 0:
            continue
        n_valid += 1
        i0 = math.floor((px - lo[0]) / voxel_size)
        i1 = math.floor((py - lo[1]) / voxel_size)
        i2 = math.floor((pz - lo[2]) / voxel_size)
        if (0 <= i0 < dims[0] and 0 <= i1 < dims[1] and 0 <= i2 < dims[2]
                and 0 <= i2 + z_offset < dims[2]):
            return True, n_valid
    return False, n_valid


def in_grid_counts(xyz: np.ndarray, grid: VoxelGrid,
                   origin: Sequence[float]) -> Tuple[bool, int]:
    """``(found, n_valid)``: whether a valid return (finite, non-zero range
    from ``origin``) lies inside ``grid``, by the rule of
    :meth:`VoxelGrid.points_to_voxels`, and the number of valid returns
    (complete only when none is inside). Stops at the first point inside:
    microseconds for a normal scan.

    Args:
        xyz: (N, >=3) array; only the first three columns are used.
        grid: The grid (its ``z_offset`` applied).
        origin: The sensor position (x, y, z).

    Examples:
        >>> in_grid_counts(np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]]),
        ...                VoxelGrid(), (0, 0, 0))
        (True, 1)
    """
    xyz = np.ascontiguousarray(xyz)  # (N, >=3), no copy
    return _scan_in_grid(xyz, np.asarray(grid.min_bound, np.float64),
                         float(grid.voxel_size),
                         np.asarray(grid.dims, np.int64), int(grid.z_offset),
                         np.asarray(origin, np.float64))


def in_grid_counts_torch(xyz, grid: VoxelGrid,
                         origin: Sequence[float]) -> Tuple[bool, int]:
    """:func:`in_grid_counts` of an (N, >=3) ``torch.Tensor``, computed on
    its device (for CUDA tensors); counts every valid return."""
    import torch
    xyz = xyz[:, :3].to(torch.float64)
    org = torch.as_tensor(origin, dtype=torch.float64, device=xyz.device)
    finite = torch.isfinite(xyz).all(dim=1)
    valid = finite & (((xyz - org)**2).sum(dim=1) > 0)
    lo = torch.as_tensor(
        grid.min_bound, dtype=torch.float64, device=xyz.device)
    rel = torch.floor((xyz - lo) / grid.voxel_size)
    dims = torch.as_tensor(grid.dims, dtype=torch.float64, device=xyz.device)
    inside = valid & (rel >= 0).all(dim=1) & (rel < dims).all(dim=1)
    kz = rel[:, 2] + grid.z_offset
    inside &= (kz >= 0) & (kz < grid.dims[2])
    return bool(inside.any()), int(valid.sum())


def grid_z_range(grid: VoxelGrid) -> Tuple[float, float]:
    """``(z_lo, z_hi)`` in metres: the heights whose layer, ``z_offset``
    added, stays inside the grid.

    Examples:
        >>> grid_z_range(VoxelGrid(z_offset=1))
        (-2.0, 4.2)
    """
    nz = grid.dims[2]
    k_lo, k_hi = max(0, -grid.z_offset), min(nz, nz - grid.z_offset)
    z_lo = grid.min_bound[2] + k_lo * grid.voxel_size
    z_hi = grid.min_bound[2] + k_hi * grid.voxel_size
    return z_lo, z_hi
