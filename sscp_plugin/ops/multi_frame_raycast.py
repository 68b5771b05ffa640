"""Free space from past scans: one numba pass, merged under the current scan.

Each past scan ``j`` (already moved into frame t, its own sensor origin) is
ray cast by the paper's rule (:func:`~sscp_plugin.ops.raycast_visibility`:
markers every δ, its own returns and its own safety volume) and its EMPTY
voxels are united; :func:`merge_past_free` adds them to the current grid
only where it is UNKNOWN, outside the current safety volume and outside a
``suppress`` mask. :func:`past_free_space_reference` is the per-scan
equivalent (K calls of ``raycast_visibility``), used by the tests.
"""
from typing import Optional, Sequence

import numba
import numpy as np
from numba import njit, prange

from ..core.grid import VoxelGrid
from ..core.prior_states import VISIBILITY_EMPTY, VISIBILITY_UNKNOWN
from .raycast import (_BLOCK, _MAX_KERNEL_VOXELS, _PARALLEL_LOCK,
                      _RAYS_PER_UNIT, _check_points, _grid_arrays, _mark_rays,
                      _voxelize_valid, check_raycast_args, raycast_visibility)

__all__ = [
    'velo_past_to_current', 'past_free_space', 'past_free_space_reference',
    'merge_past_free', 'dilate_mask'
]

#: Most past scans one call takes (one bit-free uint8 plane each).
MAX_PAST_SCANS = 64


def velo_past_to_current(pose_t: np.ndarray, pose_j: np.ndarray,
                         tr: np.ndarray) -> np.ndarray:
    """``T_velo_t<-velo_j = Tr^-1 · P_t^-1 · P_j · Tr`` (float64, 4x4).

    Args:
        pose_t: Camera-0 pose of frame t (``poses.txt``), 3x4 or 4x4.
        pose_j: Camera-0 pose of the past frame j.
        tr: Velodyne -> camera-0 (``calib.txt`` ``Tr``), 3x4 or 4x4.

    Returns:
        np.ndarray: 4x4; its ``[:3, 3]`` is scan j's sensor origin in frame t.

    Examples:
        >>> velo_past_to_current(np.eye(4), np.eye(4), np.eye(4))[0].tolist()
        [1.0, 0.0, 0.0, 0.0]
    """

    def h(m):
        m = np.asarray(m, dtype=np.float64)
        if m.shape == (3, 4):
            m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
        return m

    tr = h(tr)
    return np.linalg.inv(tr) @ np.linalg.inv(h(pose_t)) @ h(pose_j) @ tr


# --------------------------------------------------------------------------- #
# kernels
@njit(cache=True, parallel=True)
def _mark_multi_parallel(points, unit_scan, unit_lo, unit_hi, origins, box, mn,
                         vs, dims, zlim, z_offset, delta, out, nv, n_threads):
    steps = np.arange(_BLOCK).astype(np.float64)
    n_units = unit_scan.shape[0]
    for c in prange(n_threads):
        buf = np.empty(_BLOCK, dtype=np.int32)
        for u in range(c, n_units, n_threads):
            j = unit_scan[u]
            _mark_rays(points, unit_lo[u], unit_hi[u], origins[j], box, mn, vs,
                       dims, zlim, z_offset, delta, out[j * nv:(j + 1) * nv],
                       buf, steps)


@njit(cache=True)
def _mark_multi_serial(points, unit_scan, unit_lo, unit_hi, origins, box, mn,
                       vs, dims, zlim, z_offset, delta, out, nv):
    steps = np.arange(_BLOCK).astype(np.float64)
    buf = np.empty(_BLOCK, dtype=np.int32)
    for u in range(unit_scan.shape[0]):
        j = unit_scan[u]
        _mark_rays(points, unit_lo[u], unit_hi[u], origins[j], box, mn, vs,
                   dims, zlim, z_offset, delta, out[j * nv:(j + 1) * nv], buf,
                   steps)


@njit(cache=True)
def _col_masks(grid3, value):
    """uint64 ``(nx, ny)``: bit z set iff ``grid3[x, y, z] == value``."""
    nx, ny, nz = grid3.shape
    out = np.zeros((nx, ny), dtype=np.uint64)
    for x in range(nx):
        for y in range(ny):
            m = np.uint64(0)
            for z in range(nz):
                if grid3[x, y, z] == value:
                    m |= np.uint64(1) << np.uint64(z)
            out[x, y] = m
    return out


@njit(cache=True)
def _dilate_cols(m, hx, hy, hz, nz):
    """Box dilation (half-widths ``hx, hy, hz``) of column bit masks."""
    nx, ny = m.shape
    full = np.uint64(0xFFFFFFFFFFFFFFFF)
    if nz < 64:
        full = (np.uint64(1) << np.uint64(nz)) - np.uint64(1)
    a = np.empty_like(m)
    for x in range(nx):
        for y in range(ny):
            v = m[x, y]
            d = v
            for s in range(1, hz + 1):
                d |= (v << np.uint64(s)) | (v >> np.uint64(s))
            a[x, y] = d & full
    b = np.zeros_like(m)
    for x in range(nx):
        for xx in range(max(0, x - hx), min(nx, x + hx + 1)):
            for y in range(ny):
                b[x, y] |= a[xx, y]
    c = np.zeros_like(m)
    for x in range(nx):
        for y in range(ny):
            d = np.uint64(0)
            for yy in range(max(0, y - hy), min(ny, y + hy + 1)):
                d |= b[x, yy]
            c[x, y] = d
    return c


@njit(cache=True)
def _cols_to_grid(m, nz):
    nx, ny = m.shape
    out = np.zeros((nx, ny, nz), dtype=np.bool_)
    for x in range(nx):
        for y in range(ny):
            v = m[x, y]
            if v:
                for z in range(nz):
                    if (v >> np.uint64(z)) & np.uint64(1):
                        out[x, y, z] = True
    return out


@njit(cache=True)
def _past_empty_cols(free, occ, has_ret, half):
    """Union over scans of ``marker & ~return & ~safety`` as column masks."""
    k, nx, ny, nz = free.shape
    res = np.zeros((nx, ny), dtype=np.uint64)
    for j in range(k):
        fm = _col_masks(free[j], 1)
        om = _col_masks(occ[j], 1)
        dm = om
        if half > 0 and has_ret[j]:
            dm = _dilate_cols(om, half, half, half, nz)
        for x in range(nx):
            for y in range(ny):
                res[x, y] |= fm[x, y] & ~(dm[x, y] | om[x, y])
    return res


# --------------------------------------------------------------------------- #
def _check_grid(grid: VoxelGrid) -> None:
    if grid.dims[2] > 64:
        raise ValueError(f'multi-frame visibility: {grid.dims[2]} layers; '
                         'the column bit masks hold at most 64')
    if grid.num_voxels > _MAX_KERNEL_VOXELS:
        raise ValueError(f'multi-frame visibility: a grid of '
                         f'{grid.num_voxels:,} voxels exceeds int32 ids')


def past_free_space(past_points: Sequence[np.ndarray],
                    origins: Sequence[Sequence[float]],
                    grid: VoxelGrid,
                    delta: float = 0.2,
                    safety_margin: int = 5,
                    parallel: bool = True) -> np.ndarray:
    """Union of the EMPTY voxels of each past scan's own ray cast.

    All rays of all scans are marked in one numba pass (one uint8 plane per
    scan, work units of 256 rays dealt to the threads); then, per scan, its
    own returns and safety volume (``safety_margin``³ cube) are removed from
    its markers, exactly as :func:`raycast_visibility` with ``origin`` = the
    scan's sensor would (equal to :func:`past_free_space_reference`).

    Args:
        past_points: Per scan an (N_j, >=3) array in frame t.
        origins: Per scan its sensor position in frame t (may lie outside
            the grid).
        grid: Grid geometry (``z_offset`` honoured), at most 64 layers.
        delta: Marker spacing in metres.
        safety_margin: Safety-cube edge in voxels (0/1 none, odd otherwise).
        parallel: Multi-threaded marker pass.

    Returns:
        np.ndarray: bool ``[x, y, z]``.

    Examples:
        >>> g = VoxelGrid((0., -1., -1.), 0.5, (8, 4, 4))
        >>> p = np.array([[2.25, 0.25, 0.25]])
        >>> past_free_space([p], [(0., 0., 0.)], g, 0.5, 0)[:, 2, 2].tolist()
        [True, True, True, True, False, False, False, False]
    """
    if len(past_points) != len(origins):
        raise ValueError(f'{len(past_points)} past scans but {len(origins)} '
                         'origins')
    if len(past_points) > MAX_PAST_SCANS:
        raise ValueError(f'at most {MAX_PAST_SCANS} past scans, got '
                         f'{len(past_points)}')
    _check_grid(grid)
    delta, safety_margin, _ = check_raycast_args(delta, safety_margin,
                                                 (0, 0, 0))
    k = len(past_points)
    if k == 0:
        return np.zeros(grid.dims, dtype=bool)
    pts = [_check_points(p)[:, :3].astype(np.float64) for p in past_points]
    orig = np.ascontiguousarray(
        [check_raycast_args(delta, 0, o)[2] for o in origins],
        dtype=np.float64)
    counts = np.array([len(p) for p in pts], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    allp = np.ascontiguousarray(np.concatenate(pts, axis=0))
    scan_ids, los, his = [], [], []
    for j in range(k):
        lo = np.arange(offsets[j], offsets[j + 1], _RAYS_PER_UNIT)
        scan_ids.append(np.full(len(lo), j, np.int64))
        los.append(lo)
        his.append(np.minimum(lo + _RAYS_PER_UNIT, offsets[j + 1]))
    unit_scan = np.concatenate(scan_ids)
    unit_lo = np.concatenate(los).astype(np.int64)
    unit_hi = np.concatenate(his).astype(np.int64)
    mn, dims, box, zlim = _grid_arrays(grid)
    vs = float(grid.voxel_size)
    zoff = float(grid.z_offset)
    nv = grid.num_voxels
    free = np.zeros(k * nv, dtype=np.uint8)
    if len(unit_scan):
        if parallel and _PARALLEL_LOCK.acquire(blocking=False):
            try:
                _mark_multi_parallel(allp, unit_scan, unit_lo, unit_hi, orig,
                                     box, mn, vs, dims, zlim, zoff, delta,
                                     free, nv, numba.get_num_threads())
            finally:
                _PARALLEL_LOCK.release()
        else:
            _mark_multi_serial(allp, unit_scan, unit_lo, unit_hi, orig, box,
                               mn, vs, dims, zlim, zoff, delta, free, nv)
    occ = np.zeros(k * nv, dtype=np.uint8)
    has_ret = np.zeros(k, dtype=np.bool_)
    for j in range(k):
        has_ret[j] = _voxelize_valid(pts[j], orig[j], mn, vs, dims, zlim, zoff,
                                     occ[j * nv:(j + 1) * nv], np.uint8(1)) > 0
    shape = (k, ) + tuple(grid.dims)
    cols = _past_empty_cols(
        free.reshape(shape), occ.reshape(shape), has_ret,
        safety_margin // 2 if safety_margin > 1 else 0)
    return _cols_to_grid(cols, grid.dims[2])


def past_free_space_reference(past_points: Sequence[np.ndarray],
                              origins: Sequence[Sequence[float]],
                              grid: VoxelGrid,
                              delta: float = 0.2,
                              safety_margin: int = 5) -> np.ndarray:
    """:func:`past_free_space` by one :func:`raycast_visibility` per scan."""
    out = np.zeros(grid.dims, dtype=bool)
    for p, o in zip(past_points, origins):
        out |= raycast_visibility(
            p, grid, delta, safety_margin, origin=o) == VISIBILITY_EMPTY
    return out


def dilate_mask(mask: np.ndarray, half_xy: int, half_z: int) -> np.ndarray:
    """Box dilation of a bool ``[x, y, z]`` mask (at most 64 layers).

    Examples:
        >>> m = np.zeros((5, 1, 3), bool); m[2, 0, 1] = True
        >>> dilate_mask(m, 1, 0)[:, 0, 1].tolist()
        [False, True, True, True, False]
    """
    mask = np.ascontiguousarray(mask, dtype=np.uint8)
    nz = mask.shape[2]
    if nz > 64:
        raise ValueError(f'dilate_mask: {nz} layers, at most 64')
    cols = _col_masks(mask, 1)
    if half_xy > 0 or half_z > 0:
        cols = _dilate_cols(cols, int(half_xy), int(half_xy), int(half_z), nz)
    return _cols_to_grid(cols, nz)


def merge_past_free(current: np.ndarray,
                    past_free: np.ndarray,
                    safety_margin: int = 5,
                    suppress: Optional[np.ndarray] = None) -> np.ndarray:
    """Add past free space to the current scan's visibility grid.

    A voxel becomes EMPTY iff it is UNKNOWN in ``current``, lies outside the
    current safety volume (OCCUPIED voxels of ``current`` dilated by a
    ``safety_margin``³ cube), is not in ``suppress`` and ``past_free`` holds
    it. OCCUPIED and EMPTY voxels of ``current`` never change.

    Args:
        current: uint8 ``[x, y, z]`` visibility of frame t (0/1/2).
        past_free: bool ``[x, y, z]`` (:func:`past_free_space`).
        safety_margin: The current scan's safety-cube edge.
        suppress: Optional bool ``[x, y, z]``: voxels past rays may not mark.

    Returns:
        np.ndarray: a new uint8 grid.
    """
    cur = np.ascontiguousarray(current, dtype=np.uint8)
    if cur.shape[2] > 64:
        raise ValueError(f'merge_past_free: {cur.shape[2]} layers, at most 64')
    add = np.asarray(past_free, dtype=bool) & (cur == VISIBILITY_UNKNOWN)
    half = safety_margin // 2 if safety_margin > 1 else 0
    occ = cur == 2
    if half and occ.any():
        add &= ~dilate_mask(occ, half, half)
    if suppress is not None:
        add &= ~np.asarray(suppress, dtype=bool)
    out = cur.copy()
    out[add] = VISIBILITY_EMPTY
    return out
