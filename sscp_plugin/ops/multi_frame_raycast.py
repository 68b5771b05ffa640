"""Free space from past scans, merged under the current scan's visibility.

Each past scan (moved into frame t, its own sensor origin) is ray cast by the
paper's rule (:func:`~sscp_plugin.ops.raycast_visibility`: markers every δ,
its own returns and safety volume); its EMPTY voxels are added where the
current grid is UNKNOWN, outside the current safety volume and a ``suppress``
mask. Fast path: :func:`prepare_past_scan` (per scan, GIL-free) then
:func:`merge_prepared`; :func:`merge_past_scans` is both; the references
(:func:`past_free_space_reference`, :func:`merge_past_free`) back the tests.
"""
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple, Optional, Sequence

import numba
import numpy as np
from numba import njit, prange

from ..core.grid import VoxelGrid
from ..core.prior_states import VISIBILITY_EMPTY, VISIBILITY_UNKNOWN
from .raycast import (_BLOCK, _MAX_KERNEL_VOXELS, _PARALLEL_LOCK,
                      _RAYS_PER_UNIT, _check_points, _grid_arrays,
                      _mark_free_parallel, _mark_free_serial, _mark_rays,
                      _voxelize_valid, check_raycast_args, raycast_visibility)

__all__ = [
    'velo_past_to_current', 'past_free_space', 'past_free_space_reference',
    'merge_past_free', 'merge_past_scans', 'dilate_mask', 'rigid_transform',
    'first_per_cell', 'points_cols', 'mask_cols', 'PastScan',
    'prepare_past_scan', 'merge_prepared'
]

#: Most past scans one call takes (one bit-free uint8 plane each).
MAX_PAST_SCANS = 64

_POOLS = {}


def _thread_pool(n: int) -> ThreadPoolExecutor:
    """A process-local pool of ``n`` threads for the per-scan kernels (numba
    ``nogil``); fresh ones after a fork (DataLoader workers)."""
    if _POOLS.get('pid') != os.getpid():
        _POOLS.clear()  # pools of a parent process are not ours to use
        _POOLS['pid'] = os.getpid()
    pool = _POOLS.get(n)
    if pool is None:
        pool = _POOLS[n] = ThreadPoolExecutor(
            n, thread_name_prefix='sscp-past-scans')
    return pool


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
@njit(cache=True, nogil=True, inline='always')
def _moved(points, i, rot, shift, move):
    """Point ``i`` as float64, moved by ``rot``/``shift`` if ``move``."""
    x = np.float64(points[i, 0])
    y = np.float64(points[i, 1])
    z = np.float64(points[i, 2])
    if not move:
        return x, y, z
    return (rot[0, 0] * x + rot[0, 1] * y + rot[0, 2] * z + shift[0],
            rot[1, 0] * x + rot[1, 1] * y + rot[1, 2] * z + shift[1],
            rot[2, 0] * x + rot[2, 1] * y + rot[2, 2] * z + shift[2])


@njit(cache=True, nogil=True)
def _moved_points(xyz, rot, shift, move):
    n = xyz.shape[0]
    out = np.empty((n, 3), np.float64)
    for i in range(n):
        out[i, 0], out[i, 1], out[i, 2] = _moved(xyz, i, rot, shift, move)
    return out


def rigid_transform(xyz: np.ndarray, rot: np.ndarray,
                    shift: np.ndarray) -> np.ndarray:
    """``xyz @ rot.T + shift`` in float64, one point at a time: no BLAS call
    (multi-threaded OpenBLAS took ~29 ms per scan here, this ~1 ms); the
    arithmetic :func:`merge_past_scans` applies with ``transforms``."""
    return _moved_points(
        np.ascontiguousarray(xyz), np.ascontiguousarray(rot, np.float64),
        np.ascontiguousarray(shift, np.float64), True)


#: Cell coordinates beyond this many cells from the sensor are not pooled
#: (every such point keeps its ray): 21 bits per axis in the hash key.
_CELL_LIMIT = 2**20

#: Cells within +-256 (x, y) and +-32 (z) of the sensor are pooled in a
#: dense bit map (2 MiB; scans are stored ring by ring, so it is read almost
#: in order), the rest in a hash set.
_DENSE_XY = 256
_DENSE_Z = 32


@njit(cache=True, nogil=True, error_model='numpy')
def _cell_codes(xyz, cell, codes):
    """Per point its dense-map cube as ``(x * 512 + y) * 64 + z``, -1 when
    outside the map, -2 when not finite: branch-free, so LLVM vectorizes
    the divisions."""
    hxy = np.float64(_DENSE_XY)
    hz = np.float64(_DENSE_Z)
    for i in range(xyz.shape[0]):
        x = np.float64(xyz[i, 0]) / cell
        y = np.float64(xyz[i, 1]) / cell
        z = np.float64(xyz[i, 2]) / cell
        dense = ((x >= -hxy) & (x < hxy) & (y >= -hxy) & (y < hxy) & (z >= -hz)
                 & (z < hz))
        finite = (abs(x) < np.inf) & (abs(y) < np.inf) & (abs(z) < np.inf)
        c = ((math.floor(x) + hxy) * (2.0 * hxy) +
             (math.floor(y) + hxy)) * (2.0 * hz) + (
                 math.floor(z) + hz)
        codes[i] = np.int32(c) if dense else (
            np.int32(-1) if finite else np.int32(-2))


@njit(cache=True, nogil=True)
def _first_per_cell(xyz, cell):
    n = xyz.shape[0]
    codes = np.empty(n, np.int32)
    _cell_codes(xyz, cell, codes)
    dense = np.zeros(4 * _DENSE_XY * _DENSE_XY, np.uint64)  # a word a column
    keep = np.zeros(n, np.bool_)
    far = np.empty(n, np.int64)  # points outside the dense map, in order
    n_far = 0
    last = np.int32(-3)  # the previous point's cube
    for i in range(n):
        c = codes[i]
        if c >= 0:
            if c == last:
                continue  # consecutive returns share cubes (cheap test)
            last = c
            b = np.uint64(1) << np.uint64(c & 63)
            v = dense[c >> 6]
            if not v & b:
                dense[c >> 6] = v | b
                keep[i] = True
        elif c == -1:
            far[n_far] = i
            n_far += 1
        # a non-finite point casts no ray anyway
    if n_far:
        bits = 4
        while (1 << bits) < 2 * n_far:
            bits += 1
        cap = 1 << bits
        table = np.full(cap, -1, np.int64)
        shift = np.uint64(64 - bits)
        mult = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing: top bits
        off = np.int64(_CELL_LIMIT)
        lim = np.float64(_CELL_LIMIT)
        for q in range(n_far):
            i = far[q]
            x = math.floor(np.float64(xyz[i, 0]) / cell)
            y = math.floor(np.float64(xyz[i, 1]) / cell)
            z = math.floor(np.float64(xyz[i, 2]) / cell)
            if abs(x) >= lim or abs(y) >= lim or abs(z) >= lim:
                keep[i] = True
                continue
            key = ((x + off) << 42) | ((y + off) << 21) | (z + off)
            h = np.int64((np.uint64(key) * mult) >> shift)
            while True:
                v = table[h]
                if v == -1:
                    table[h] = key
                    keep[i] = True
                    break
                if v == key:
                    break
                h = (h + 1) & (cap - 1)
    return np.nonzero(keep)[0]


def first_per_cell(xyz: np.ndarray, cell: float) -> np.ndarray:
    """Indices (ascending) of the first point of every ``cell``-sized cube.

    The cubes are ``floor(xyz / cell)`` of the coordinates as given (a past
    scan's own sensor frame); points with a non-finite coordinate are
    dropped (they cast no ray), points more than ``2**20`` cells out are
    all kept.

    Examples:
        >>> p = np.array([[0.05, 0, 0], [0.15, 0, 0], [0.25, 0, 0]])
        >>> first_per_cell(p, 0.2).tolist()
        [0, 2]
    """
    if not cell > 0:
        raise ValueError(f'first_per_cell: cell must be > 0, got {cell!r}')
    return _first_per_cell(_check_points(xyz), float(cell))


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


@njit(cache=True, nogil=True)
def _dilate_cols(m, hx, hy, hz, nz):
    """Box dilation (half-widths ``hx, hy, hz``) of column bit masks (z by
    shifts, then x and y as separable ORs of whole rows: loops LLVM
    vectorizes)."""
    nx, ny = m.shape
    full = np.uint64(0xFFFFFFFFFFFFFFFF)
    if nz < 64:
        full = (np.uint64(1) << np.uint64(nz)) - np.uint64(1)
    a = m.copy()
    for s in range(1, hz + 1):
        sh = np.uint64(s)
        for x in range(nx):
            ax = a[x]
            mx = m[x]
            for y in range(ny):
                ax[y] |= (mx[y] << sh) | (mx[y] >> sh)
    for x in range(nx):
        ax = a[x]
        for y in range(ny):
            ax[y] &= full
    b = a.copy()
    for s in range(1, hx + 1):
        for x in range(nx):
            bx = b[x]
            if x - s >= 0:
                src = a[x - s]
                for y in range(ny):
                    bx[y] |= src[y]
            if x + s < nx:
                src = a[x + s]
                for y in range(ny):
                    bx[y] |= src[y]
    c = b.copy()
    for x in range(nx):
        bx = b[x]
        cx = c[x]
        for s in range(1, hy + 1):
            for y in range(ny - s):
                cx[y] |= bx[y + s]
            for y in range(s, ny):
                cx[y] |= bx[y - s]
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
# fused path: per scan one marker plane, kept where its allowed mask has bits
#: SWAR constants: eight 0/1 bytes of a little-endian uint64 <-> 8 bits.
_BYTES_LSB = np.uint64(0x0101010101010101)
_PACK8 = np.uint64(0x0102040810204080)  # (w * _PACK8) >> 56: byte i -> bit i
_SPREAD8 = np.uint64(0x8040201008040201)
_SEVEN = np.uint64(0x7F7F7F7F7F7F7F7F)


@njit(cache=True, nogil=True, inline='always')
def _pack8(w):
    """Bit i = byte i of ``w`` (each byte 0 or 1)."""
    return (w * _PACK8) >> np.uint64(56)


@njit(cache=True, nogil=True, inline='always')
def _spread8(m):
    """Byte i = bit i of the low 8 bits of ``m`` (inverse of _pack8)."""
    t = ((m & np.uint64(0xFF)) * _BYTES_LSB) & _SPREAD8
    return ((t + _SEVEN) >> np.uint64(7)) & _BYTES_LSB


@njit(cache=True, nogil=True)
def _target_cols(cur_words, half, nz):
    """Column bits of the voxels a past marker may change: UNKNOWN (0) in
    the visibility grid (states 0/1/2, its bytes read 8 at a time as
    ``(nx, ny, nz / 8)`` uint64) outside the ``half``-Chebyshev dilation of
    its OCCUPIED (2) voxels. Returns ``(target, any_occupied)``."""
    nx, ny, nw = cur_words.shape
    unk = np.zeros((nx, ny), dtype=np.uint64)
    occ = np.zeros((nx, ny), dtype=np.uint64)
    full = np.uint64(0xFFFFFFFFFFFFFFFF)
    if nz < 64:
        full = (np.uint64(1) << np.uint64(nz)) - np.uint64(1)
    any_occ = False
    for x in range(nx):
        for y in range(ny):
            u = np.uint64(0)
            o = np.uint64(0)
            for k in range(nw):
                w = cur_words[x, y, k]
                sh = np.uint64(8 * k)
                u |= _pack8(~(w | (w >> np.uint64(1))) & _BYTES_LSB) << sh
                o |= _pack8((w >> np.uint64(1)) & _BYTES_LSB) << sh
            unk[x, y] = u & full  # padding layers are no voxels
            occ[x, y] = o
            any_occ |= o != 0
    if half > 0 and any_occ:
        d = _dilate_cols(occ, half, half, half, nz)
        for x in range(nx):
            for y in range(ny):
                unk[x, y] &= ~d[x, y]
    return unk, any_occ


@njit(cache=True, nogil=True)
def _prepare_scan(points, ray_idx, all_rays, rot, shift, move, origin, mn, vs,
                  dims, zlim, z_offset, half):
    """One past scan, one pass over its points: moved into frame t, its own
    returns (``_voxelize_valid``'s rule) as column bits; returns ``(rays,
    blocked)``: the moved ray-casting points (``ray_idx``, or all) and the
    own returns with their ``half``-Chebyshev safety volume."""
    nz = dims[2]
    own = np.zeros((dims[0], dims[1]), dtype=np.uint64)
    n = points.shape[0]
    n_ret = _returns_cols(points, rot, shift, move, origin, mn, vs, dims, zlim,
                          z_offset, own)
    blocked = own
    if half > 0 and n_ret > 0:
        blocked = _dilate_cols(own, half, half, half, nz)  # holds own
    m = n if all_rays else ray_idx.shape[0]
    rays = np.empty((m, 3), dtype=np.float64)
    for q in range(m):
        i = q if all_rays else ray_idx[q]
        rays[q, 0], rays[q, 1], rays[q, 2] = _moved(points, i, rot, shift,
                                                    move)
    return rays, blocked


@njit(cache=True, nogil=True)
def _acc_marked(acc, target, blocked, marked):
    """``acc |= marked & target & ~blocked`` (column bits)."""
    nx, ny = target.shape
    for x in range(nx):
        for y in range(ny):
            acc[x, y] |= marked[x, y] & target[x, y] & ~blocked[x, y]


@njit(cache=True, nogil=True)
def _returns_cols(points, rot, shift, move, origin, mn, vs, dims, zlim,
                  z_offset, cols):
    """Set the bit of every valid in-grid return (``_voxelize_valid``'s rule;
    the points moved first if ``move``) in the ``(nx, ny)`` column masks;
    returns the count."""
    nx, ny = dims[0], dims[1]
    n = 0
    for i in range(points.shape[0]):
        px, py, pz = _moved(points, i, rot, shift, move)
        if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            continue
        dx = px - origin[0]
        dy = py - origin[1]
        dz = pz - origin[2]
        if not (dx * dx + dy * dy + dz * dz) > 0.0:
            continue
        fx = math.floor((px - mn[0]) / vs)
        fy = math.floor((py - mn[1]) / vs)
        fz = math.floor((pz - mn[2]) / vs)
        if (fx < 0.0 or fx >= nx or fy < 0.0 or fy >= ny or fz < zlim[0]
                or fz >= zlim[1]):
            continue
        fz += z_offset
        cols[int(fx), int(fy)] |= np.uint64(1) << np.uint64(int(fz))
        n += 1
    return n


def points_cols(points: np.ndarray,
                grid: VoxelGrid,
                half_xy: int = 0,
                half_z: int = 0) -> np.ndarray:
    """Column bits (``(nx, ny)`` uint64) of the voxels of ``points`` (the
    ray cast's return rule, sensor at the origin), box-dilated.

    Examples:
        >>> g = VoxelGrid((0., 0., 0.), 1.0, (3, 1, 4))
        >>> points_cols(np.array([[1.5, 0.5, 1.5]]), g, 1, 1)[:, 0].tolist()
        [7, 7, 7]
    """
    mn, dims, _, zlim = _grid_arrays(grid)
    cols = np.zeros((int(dims[0]), int(dims[1])), dtype=np.uint64)
    _returns_cols(
        _check_points(points), np.eye(3), np.zeros(3), False, np.zeros(3), mn,
        float(grid.voxel_size), dims, zlim, float(grid.z_offset), cols)
    if half_xy > 0 or half_z > 0:
        cols = _dilate_cols(cols, int(half_xy), int(half_xy), int(half_z),
                            int(dims[2]))
    return cols


def mask_cols(mask: np.ndarray,
              half_xy: int = 0,
              half_z: int = 0) -> np.ndarray:
    """:func:`dilate_mask` as ``(nx, ny)`` uint64 column bit masks."""
    nz = mask.shape[2]
    if nz > 64:
        raise ValueError(f'mask_cols: {nz} layers, at most 64')
    cols = _col_masks(np.ascontiguousarray(mask, dtype=np.uint8), 1)
    if half_xy > 0 or half_z > 0:
        cols = _dilate_cols(cols, int(half_xy), int(half_xy), int(half_z), nz)
    return cols


@njit(cache=True, nogil=True)
def _take_plane_cols(plane_words, cols):
    """``cols |=`` the column bits of a marker plane (0/1 bytes, as ``(nx,
    ny, nz / 8)`` uint64), which is cleared."""
    nx, ny, nw = plane_words.shape
    zero = np.uint64(0)
    for x in range(nx):
        for y in range(ny):
            m = zero
            for k in range(nw):
                m |= _pack8(plane_words[x, y, k]) << np.uint64(8 * k)
                plane_words[x, y, k] = zero
            cols[x, y] |= m


@njit(cache=True, nogil=True)
def _apply_cols(cur_words, acc):
    """The visibility grid (as ``(nx, ny, nz / 8)`` uint64) with EMPTY at
    every bit of ``acc`` (all UNKNOWN there, so an OR sets them)."""
    nx, ny, nw = cur_words.shape
    out = np.empty_like(cur_words)
    for x in range(nx):
        for y in range(ny):
            m = acc[x, y]
            for k in range(nw):
                out[x, y,
                    k] = cur_words[x, y, k] | _spread8(m >> np.uint64(8 * k))
    return out


_SCRATCH = threading.local()


def _zero_plane(n: int) -> np.ndarray:
    """This thread's all-zero uint8 marker plane of ``n`` voxels, reused
    (users leave it zero): a fresh 2 MB buffer costs its page faults, under
    two marker threads more than the marker pass saves elsewhere."""
    plane = getattr(_SCRATCH, 'plane', None)
    if plane is None or plane.size != n:
        plane = _SCRATCH.plane = np.zeros(n, dtype=np.uint8)
    return plane


def _byte_words(grid3: np.ndarray) -> np.ndarray:
    """A uint8 ``(nx, ny, nz)`` grid as ``(nx, ny, ceil(nz / 8))`` uint64
    words: 8 layers a word (a view when ``nz % 8 == 0``, else a copy padded
    with zero layers)."""
    nx, ny, nz = grid3.shape
    if nz % 8:
        padded = np.zeros((nx, ny, nz + (-nz % 8)), dtype=np.uint8)
        padded[:, :, :nz] = grid3
        grid3 = padded
    return np.ascontiguousarray(grid3).view(np.uint64)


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


class PastScan(NamedTuple):
    """A past scan ready to merge (:func:`prepare_past_scan`)."""
    #: (nx, ny) uint64 column bits: the voxels its rays' markers fall in.
    marked: np.ndarray
    #: (nx, ny) uint64 column bits: its own returns and safety volume.
    blocked: np.ndarray


def _marked_cols(rays: np.ndarray, origin: np.ndarray, grid: VoxelGrid,
                 delta: float, parallel: bool) -> np.ndarray:
    """Column bits of the voxels the markers of ``rays`` (frame t, cast
    from ``origin``) fall in: :func:`~sscp_plugin.ops.raycast_visibility`'s
    own marker kernel on this thread's reused uint8 plane."""
    nx, ny, nz = (int(v) for v in grid.dims)
    marked = np.zeros((nx, ny), dtype=np.uint64)
    if not len(rays):
        return marked
    mn, dims, box, zlim = _grid_arrays(grid)
    args = (rays, origin, box, mn, float(grid.voxel_size), dims, zlim,
            float(grid.z_offset), delta)
    plane = _zero_plane(grid.num_voxels)  # left all zero after use
    try:
        n_threads = numba.get_num_threads()
        if (parallel and n_threads > 1
                and _PARALLEL_LOCK.acquire(blocking=False)):
            try:
                _mark_free_parallel(*args, plane, n_threads)
            finally:
                _PARALLEL_LOCK.release()
        else:
            _mark_free_serial(*args, plane)
        if nz % 8 == 0:
            _take_plane_cols(plane.reshape(nx, ny, nz).view(np.uint64), marked)
        else:  # flat [x, y, z] ids need the unpadded layout: pad a copy
            _take_plane_cols(_byte_words(plane.reshape(nx, ny, nz)), marked)
            plane[:] = 0
    except BaseException:
        plane[:] = 0  # the scratch plane stays all zero
        raise
    return marked


def prepare_past_scan(points: np.ndarray,
                      origin: Sequence[float],
                      grid: VoxelGrid,
                      safety_margin: int = 5,
                      ray_points: Optional[np.ndarray] = None,
                      transform: Optional[np.ndarray] = None,
                      delta: float = 0.2,
                      parallel: bool = False) -> PastScan:
    """One past scan's part of :func:`merge_past_scans`; it needs nothing of
    the current scan, so it may run while that is cast.

    In one pass over its points: moved into frame t (``transform``,
    :func:`rigid_transform`'s arithmetic), its own returns and their
    ``safety_margin``³ cube as column bits, its rays (``ray_points``:
    points, or an int index array into ``points``; None: all); then its
    rays' markers every ``delta`` as column bits. Releases the GIL (run
    scans on threads); ``parallel``: the marker pass on numba's threads
    (one caller at a time; others mark serially)."""
    _check_grid(grid)
    delta, safety_margin, o = check_raycast_args(delta, safety_margin, origin)
    p = _check_points(points)
    o = np.asarray(o, dtype=np.float64)
    if transform is None:
        rot, shift, move = np.eye(3), np.zeros(3), False
    else:
        tj = np.asarray(transform, dtype=np.float64)
        if tj.shape not in ((4, 4), (3, 4)):
            raise ValueError(f'past scan transform of shape {tj.shape}, '
                             'expected (4, 4) or (3, 4)')
        rot = np.ascontiguousarray(tj[:3, :3])
        shift = np.ascontiguousarray(tj[:3, 3])
        move = True
    idx, all_rays, rp = np.zeros(0, np.int64), ray_points is None, None
    if ray_points is not None:
        rp = np.asarray(ray_points)
        if rp.ndim == 1 and (rp.dtype.kind in 'iu' or rp.size == 0):
            idx = rp.astype(np.int64)
            if len(idx) and (idx.min() < 0 or idx.max() >= len(p)):
                raise ValueError(f'ray index out of range 0..{len(p) - 1}')
            rp = None
        else:  # points: rays cast from them, own returns from p
            rp = _check_points(rp)
    mn, dims, _, zlim = _grid_arrays(grid)
    half = safety_margin // 2 if safety_margin > 1 else 0
    rays, blocked = _prepare_scan(p, idx, all_rays, rot, shift, move, o, mn,
                                  float(grid.voxel_size), dims, zlim,
                                  float(grid.z_offset), half)
    if rp is not None:
        rays = _moved_points(rp, rot, shift, move)
    return PastScan(_marked_cols(rays, o, grid, delta, parallel), blocked)


def merge_prepared(current: np.ndarray,
                   scans: Sequence[PastScan],
                   grid: VoxelGrid,
                   *,
                   safety_margin: int = 5,
                   suppress: Optional[np.ndarray] = None) -> np.ndarray:
    """The merge of :func:`merge_past_scans` on prepared scans: the voxels
    a past marker may change (UNKNOWN in ``current``, outside its safety
    volume and ``suppress``) as column bits; per scan, its ``marked`` bits
    there, less its ``blocked`` bits, become EMPTY."""
    if len(scans) > MAX_PAST_SCANS:
        raise ValueError(f'at most {MAX_PAST_SCANS} past scans, got '
                         f'{len(scans)}')
    _check_grid(grid)
    _, safety_margin, _ = check_raycast_args(0.2, safety_margin, (0, 0, 0))
    cur = np.ascontiguousarray(current, dtype=np.uint8)
    if cur.shape != tuple(grid.dims):
        raise ValueError(f'merge_past_scans: current grid {cur.shape}, '
                         f'expected {tuple(grid.dims)}')
    nx, ny, nz = (int(v) for v in grid.dims)
    sup = None
    if suppress is not None:
        sup = np.asarray(suppress)
        if sup.shape == (nx, ny, nz):
            sup = _col_masks(np.ascontiguousarray(sup, np.uint8), 1)
        elif not (sup.shape == (nx, ny) and sup.dtype == np.uint64):
            raise ValueError(f'merge_past_scans: suppress of shape '
                             f'{sup.shape}, expected {(nx, ny, nz)} (bool) '
                             f'or {(nx, ny)} (uint64 columns)')
    if not len(scans):
        return cur.copy()
    if cur.size and cur.max() > 2:
        raise ValueError(f'merge_past_scans: current visibility holds state '
                         f'{int(cur.max())}; the states are 0 unknown, 1 '
                         'empty, 2 occupied')
    cur_words = _byte_words(cur)
    target, _ = _target_cols(cur_words,
                             safety_margin // 2 if safety_margin > 1 else 0,
                             nz)
    if sup is not None:
        target &= ~sup
    acc = np.zeros((nx, ny), dtype=np.uint64)
    for sc in scans:
        _acc_marked(acc, target, sc.blocked, sc.marked)
    out = _apply_cols(cur_words, acc).view(np.uint8).reshape(nx, ny, -1)
    return out if nz % 8 == 0 else np.ascontiguousarray(out[:, :, :nz])


def merge_past_scans(
        current: np.ndarray,
        past_points: Sequence[np.ndarray],
        origins: Sequence[Sequence[float]],
        grid: VoxelGrid,
        delta: float = 0.2,
        safety_margin: int = 5,
        suppress: Optional[np.ndarray] = None,
        parallel: bool = True,
        ray_points: Optional[Sequence[np.ndarray]] = None,
        transforms: Optional[Sequence[np.ndarray]] = None) -> np.ndarray:
    """:func:`merge_past_free` of :func:`past_free_space`, fused and fast.

    Equal, voxel for voxel, to ``merge_past_free(current,
    past_free_space(past_points, origins, grid, delta, safety_margin),
    safety_margin, suppress)`` (tested against
    :func:`past_free_space_reference` on every frame of the real sample):
    :func:`prepare_past_scan` per scan (threads over scans), then
    :func:`merge_prepared`. No voxel plane per scan, no re-voxelizing.

    Args:
        current: uint8 ``[x, y, z]`` visibility of frame t (0/1/2).
        past_points: Per scan an (N_j, >=3) array in frame t (or in its
            own frame, with ``transforms``).
        origins: Per scan its sensor position in frame t.
        grid: Grid geometry of ``current`` (``z_offset`` honoured), at most
            64 layers.
        delta: Marker spacing in metres.
        safety_margin: Safety-cube edge (current and past scans).
        suppress: Optional voxels past rays may not mark: a bool ``[x, y,
            z]`` grid, or its ``(nx, ny)`` uint64 column bit masks.
        parallel: Multi-threaded marker pass (and threads over scans).
        ray_points: Optional per scan the returns that cast rays: a subset
            of its ``past_points`` (points, or an int index array into
            them, e.g. :func:`first_per_cell`); its own returns and safety
            volume still come from all ``past_points``. ``None``: every
            return casts its ray.
        transforms: Optional per scan a 4x4 (or 3x4) rigid transform into
            frame t, applied as :func:`rigid_transform` does (to
            ``past_points`` and point-valued ``ray_points``).

    Returns:
        np.ndarray: a new uint8 grid.
    """
    k = len(past_points)
    if k != len(origins):
        raise ValueError(f'{k} past scans but {len(origins)} origins')
    for name, seq in (('ray point sets', ray_points), ('transforms',
                                                       transforms)):
        if seq is not None and len(seq) != k:
            raise ValueError(f'{k} past scans but {len(seq)} {name}')
    if k > MAX_PAST_SCANS:
        raise ValueError(f'at most {MAX_PAST_SCANS} past scans, got {k}')
    delta, safety_margin, _ = check_raycast_args(delta, safety_margin,
                                                 (0, 0, 0))

    n_threads = numba.get_num_threads() if parallel else 1
    on_pool = n_threads > 1 and k > 1  # threads over scans, each serial

    def prepare(j):
        try:
            return prepare_past_scan(
                past_points[j], origins[j], grid, safety_margin,
                None if ray_points is None else ray_points[j],
                None if transforms is None else transforms[j], delta, parallel
                and not on_pool)
        except ValueError as e:
            raise ValueError(f'merge_past_scans: past scan {j}: {e}') from e

    if on_pool:
        scans = list(_thread_pool(min(k, n_threads)).map(prepare, range(k)))
    else:
        scans = [prepare(j) for j in range(k)]
    return merge_prepared(
        current, scans, grid, safety_margin=safety_margin, suppress=suppress)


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
