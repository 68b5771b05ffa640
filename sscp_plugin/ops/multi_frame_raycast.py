"""Free space from past scans: one numba pass, merged under the current scan.

Each past scan ``j`` (already moved into frame t, its own sensor origin) is
ray cast by the paper's rule (:func:`~sscp_plugin.ops.raycast_visibility`:
markers every δ, its own returns and its own safety volume) and its EMPTY
voxels are united; :func:`merge_past_free` adds them to the current grid
only where it is UNKNOWN, outside the current safety volume and outside a
``suppress`` mask. :func:`past_free_space_reference` is the per-scan
equivalent (K calls of ``raycast_visibility``), used by the tests.
"""
import math
from typing import Optional, Sequence

import numba
import numpy as np
from numba import njit, prange

from ..core.grid import VoxelGrid
from ..core.prior_states import VISIBILITY_EMPTY, VISIBILITY_UNKNOWN
from .raycast import (_BLOCK, _MAX_KERNEL_VOXELS, _PARALLEL_LOCK,
                      _RAYS_PER_UNIT, _check_points, _grid_arrays, _mark_rays,
                      _ray_setup, _voxelize_valid, check_raycast_args,
                      raycast_visibility)

__all__ = [
    'velo_past_to_current', 'past_free_space', 'past_free_space_reference',
    'merge_past_free', 'merge_past_scans', 'dilate_mask', 'rigid_transform',
    'first_per_cell'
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
@njit(cache=True)
def rigid_transform(xyz: np.ndarray, rot: np.ndarray,
                    shift: np.ndarray) -> np.ndarray:
    """``xyz @ rot.T + shift`` in float64, one point at a time: no BLAS call
    (multi-threaded OpenBLAS took ~29 ms per scan here, this ~1 ms)."""
    n = xyz.shape[0]
    out = np.empty((n, 3), np.float64)
    for i in range(n):
        x, y, z = float(xyz[i, 0]), float(xyz[i, 1]), float(xyz[i, 2])
        for a in range(3):
            out[i, a] = rot[a, 0] * x + rot[a, 1] * y + rot[a, 2] * z + \
                shift[a]
    return out


#: Cell coordinates beyond this many cells from the sensor are not pooled
#: (every such point keeps its ray): 21 bits per axis in the hash key.
_CELL_LIMIT = 2**20

#: Cells within +-256 (x, y) and +-32 (z) of the sensor are pooled in a
#: dense bit map (2 MiB; scans are stored ring by ring, so it is read almost
#: in order), the rest in a hash set.
_DENSE_XY = 256
_DENSE_Z = 32


@njit(cache=True)
def _first_per_cell(xyz, cell):
    n = xyz.shape[0]
    hxy = _DENSE_XY
    hz = _DENSE_Z
    dense = np.zeros((2 * hxy, 2 * hxy), np.uint64)
    keep = np.zeros(n, np.bool_)
    far = np.empty(n, np.int64)  # points outside the dense map, in order
    n_far = 0
    for i in range(n):
        x = np.float64(xyz[i, 0]) / cell
        y = np.float64(xyz[i, 1]) / cell
        z = np.float64(xyz[i, 2]) / cell
        if (-hxy <= x < hxy) and (-hxy <= y < hxy) and (-hz <= z < hz):
            fx = int(math.floor(x)) + hxy
            fy = int(math.floor(y)) + hxy
            b = np.uint64(1) << np.uint64(int(math.floor(z)) + hz)
            if not dense[fx, fy] & b:
                dense[fx, fy] |= b
                keep[i] = True
        elif math.isfinite(x) and math.isfinite(y) and math.isfinite(z):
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
    return _first_per_cell(np.ascontiguousarray(xyz[:, :3]), float(cell))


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
# fused path: past markers straight into column bits, gated by what can change
#: Layers per column code (``col * 64 + layer`` in the marker buffers).
_ZSLOTS = 64


@njit(cache=True)
def _vis_cols(vis3):
    """Column bits of the UNKNOWN (0) and OCCUPIED (2) voxels of ``vis3``."""
    nx, ny, nz = vis3.shape
    unk = np.zeros((nx, ny), dtype=np.uint64)
    occ = np.zeros((nx, ny), dtype=np.uint64)
    for x in range(nx):
        for y in range(ny):
            u = np.uint64(0)
            o = np.uint64(0)
            for z in range(nz):
                v = vis3[x, y, z]
                u |= np.uint64(v == 0) << np.uint64(z)
                o |= np.uint64(v == 2) << np.uint64(z)
            unk[x, y] = u
            occ[x, y] = o
    return unk, occ


@njit(cache=True)
def _returns_cols(points, origin, mn, vs, dims, zlim, z_offset, cols):
    """Set the bit of every valid in-grid return (``_voxelize_valid``'s rule)
    in the ``(nx, ny)`` column masks; returns the count."""
    nx, ny = dims[0], dims[1]
    n = 0
    for i in range(points.shape[0]):
        px = np.float64(points[i, 0])
        py = np.float64(points[i, 1])
        pz = np.float64(points[i, 2])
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


@njit(cache=True, inline='always')
def _ray_block_cols(buf, n, k0, r, ux, uy, uz, origin, mn, vs, fnx, fny, zlo,
                    zhi, z_offset, delta, steps):
    """``_ray_block`` (the same float64 arithmetic, hence the same voxels)
    writing column codes ``(x * ny + y) * 64 + layer`` (or -1)."""
    ox, oy, oz = origin[0], origin[1], origin[2]
    mx, my, mz = mn[0], mn[1], mn[2]
    fk0 = np.float64(k0)
    for j in range(n):
        t = (fk0 + steps[j]) * delta
        fx = np.floor((ox + t * ux - mx) / vs)
        fy = np.floor((oy + t * uy - my) / vs)
        fz = np.floor((oz + t * uz - mz) / vs)
        ok = ((t < r) & (fx >= 0.0) & (fx < fnx) & (fy >= 0.0) & (fy < fny)
              & (fz >= zlo) & (fz < zhi))
        code = (fx * fny + fy) * 64.0 + (fz + z_offset)
        buf[j] = np.int32(code if ok else -1.0)


@njit(cache=True, inline='always')
def _mark_rays_gated(points, lo, hi, origin, box, mn, vs, dims, zlim, z_offset,
                     delta, allow, hit, buf, steps):
    """Markers of rays ``lo..hi``: set ``hit`` bits where ``allow`` has one."""
    fnx = np.float64(dims[0])
    fny = np.float64(dims[1])
    nb = buf.shape[0]
    one = np.uint64(1)
    for i in range(lo, hi):
        ok, r, ux, uy, uz, k0, k1 = _ray_setup(points, i, origin, box, delta)
        if not ok:
            continue
        k = k0
        last = -1
        while k <= k1:
            n = min(k1 - k + 1, nb)
            _ray_block_cols(buf, n, k, r, ux, uy, uz, origin, mn, vs, fnx, fny,
                            zlim[0], zlim[1], z_offset, delta, steps)
            for j in range(n):
                v = buf[j]
                if v >= 0 and v != last:
                    last = v
                    c = v >> 6
                    b = one << np.uint64(v & 63)
                    if allow[c] & b:
                        hit[c] |= b
            k += n


@njit(cache=True, parallel=True)
def _mark_gated_parallel(points, origin, box, mn, vs, dims, zlim, z_offset,
                         delta, allow, hits, n_threads):
    n = points.shape[0]
    n_units = (n + _RAYS_PER_UNIT - 1) // _RAYS_PER_UNIT
    steps = np.arange(_BLOCK).astype(np.float64)
    for c in prange(n_threads):
        buf = np.empty(_BLOCK, dtype=np.int32)
        hit = hits[c]
        for u in range(c, n_units, n_threads):
            _mark_rays_gated(points, u * _RAYS_PER_UNIT,
                             min(n, (u + 1) * _RAYS_PER_UNIT), origin, box, mn,
                             vs, dims, zlim, z_offset, delta, allow, hit, buf,
                             steps)


@njit(cache=True)
def _mark_gated_serial(points, origin, box, mn, vs, dims, zlim, z_offset,
                       delta, allow, hit):
    buf = np.empty(_BLOCK, dtype=np.int32)
    steps = np.arange(_BLOCK).astype(np.float64)
    _mark_rays_gated(points, 0, points.shape[0], origin, box, mn, vs, dims,
                     zlim, z_offset, delta, allow, hit, buf, steps)


@njit(cache=True)
def _allow_cols(target, own, half, nz, has_ret, out):
    """``out = target & ~(own returns dilated by half)``; returns any bit."""
    dm = own
    if half > 0 and has_ret:
        dm = _dilate_cols(own, half, half, half, nz)
    nx, ny = target.shape
    anyb = False
    for x in range(nx):
        for y in range(ny):
            v = target[x, y] & ~(dm[x, y] | own[x, y])
            out[x * ny + y] = v
            if v:
                anyb = True
    return anyb


@njit(cache=True)
def _apply_hits(cur, hits):
    """Copy of ``cur`` with EMPTY at every bit set in any of ``hits``."""
    nx, ny, nz = cur.shape
    out = cur.copy()
    nt = hits.shape[0]
    for x in range(nx):
        for y in range(ny):
            c = x * ny + y
            m = np.uint64(0)
            for i in range(nt):
                m |= hits[i, c]
            if m:
                for z in range(nz):
                    if (m >> np.uint64(z)) & np.uint64(1):
                        out[x, y, z] = 1
    return out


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


def merge_past_scans(
        current: np.ndarray,
        past_points: Sequence[np.ndarray],
        origins: Sequence[Sequence[float]],
        grid: VoxelGrid,
        delta: float = 0.2,
        safety_margin: int = 5,
        suppress: Optional[np.ndarray] = None,
        parallel: bool = True,
        ray_points: Optional[Sequence[np.ndarray]] = None) -> np.ndarray:
    """:func:`merge_past_free` of :func:`past_free_space`, fused and fast.

    Equal, voxel for voxel, to ``merge_past_free(current,
    past_free_space(past_points, origins, grid, delta, safety_margin),
    safety_margin, suppress)`` (tested against
    :func:`past_free_space_reference` on every frame of the real sample),
    but computed on per-column bit masks (one ``uint64`` per ``(x, y)``
    column) without a voxel plane per scan:

    1. the voxels a past marker may still change (UNKNOWN in ``current``,
       outside the current safety volume and ``suppress``) form one column
       mask; per scan its own returns and their safety cube are removed
       from it (a scan with nothing left casts no ray);
    2. each scan's rays (clipped to the grid box by the slab test of
       :func:`~sscp_plugin.ops.raycast_visibility`, with its marker
       arithmetic) set bits in per-thread column masks only where that
       scan's mask has them; repeated voxels of a ray are tested once.

    Args:
        current: uint8 ``[x, y, z]`` visibility of frame t (0/1/2).
        past_points: Per scan an (N_j, >=3) array in frame t.
        origins: Per scan its sensor position in frame t.
        grid: Grid geometry of ``current`` (``z_offset`` honoured), at most
            64 layers.
        delta: Marker spacing in metres.
        safety_margin: Safety-cube edge (current and past scans).
        suppress: Optional voxels past rays may not mark: a bool ``[x, y,
            z]`` grid, or its ``(nx, ny)`` uint64 column bit masks.
        parallel: Multi-threaded marker pass.
        ray_points: Optional per scan the returns that cast rays (a subset
            of its ``past_points``, e.g. :func:`first_per_cell`); its own
            returns and safety volume still come from all ``past_points``.
            ``None``: every return casts its ray.

    Returns:
        np.ndarray: a new uint8 grid.
    """
    if len(past_points) != len(origins):
        raise ValueError(f'{len(past_points)} past scans but {len(origins)} '
                         'origins')
    if ray_points is not None and len(ray_points) != len(past_points):
        raise ValueError(f'{len(past_points)} past scans but '
                         f'{len(ray_points)} ray point sets')
    if len(past_points) > MAX_PAST_SCANS:
        raise ValueError(f'at most {MAX_PAST_SCANS} past scans, got '
                         f'{len(past_points)}')
    _check_grid(grid)
    delta, safety_margin, _ = check_raycast_args(delta, safety_margin,
                                                 (0, 0, 0))
    cur = np.ascontiguousarray(current, dtype=np.uint8)
    if cur.shape != tuple(grid.dims):
        raise ValueError(f'merge_past_scans: current grid {cur.shape}, '
                         f'expected {tuple(grid.dims)}')
    nx, ny, nz = (int(v) for v in grid.dims)
    if nx * ny * _ZSLOTS >= 2**31 and ray_points is None:  # int32 codes
        free = past_free_space(past_points, origins, grid, delta,
                               safety_margin, parallel)
        return merge_past_free(cur, free, safety_margin, suppress)
    if len(past_points) == 0:
        return cur.copy()
    half = safety_margin // 2 if safety_margin > 1 else 0
    target, occ = _vis_cols(cur)
    if half and occ.any():
        target &= ~_dilate_cols(occ, half, half, half, nz)
    if suppress is not None:
        sup = np.asarray(suppress)
        if sup.shape == (nx, ny) and sup.dtype == np.uint64:
            target &= ~sup
        elif sup.shape == (nx, ny, nz):
            target &= ~_col_masks(np.ascontiguousarray(sup, np.uint8), 1)
        else:
            raise ValueError(f'merge_past_scans: suppress of shape '
                             f'{sup.shape}, expected {(nx, ny, nz)} (bool) '
                             f'or {(nx, ny)} (uint64 columns)')
    if not target.any():
        return cur.copy()
    mn, dims, box, zlim = _grid_arrays(grid)
    vs = float(grid.voxel_size)
    zoff = float(grid.z_offset)
    n_threads = numba.get_num_threads() if parallel else 1
    hits = np.zeros((n_threads, nx * ny), dtype=np.uint64)
    allow = np.empty(nx * ny, dtype=np.uint64)
    own = np.empty((nx, ny), dtype=np.uint64)
    if nx * ny * _ZSLOTS >= 2**31:
        raise ValueError(f'merge_past_scans: a grid of {nx} x {ny} columns '
                         'overflows the int32 column codes of ray_points')
    for j, (p, o) in enumerate(zip(past_points, origins)):
        p = _check_points(p)
        o = np.asarray(check_raycast_args(delta, 0, o)[2], dtype=np.float64)
        rays = p if ray_points is None else _check_points(ray_points[j])
        if rays.shape[0] == 0:
            continue
        own[:] = 0
        n_ret = _returns_cols(p, o, mn, vs, dims, zlim, zoff, own)
        if not _allow_cols(target, own, half, nz, n_ret > 0, allow):
            continue  # nothing this scan could still mark
        p = rays
        if n_threads > 1 and _PARALLEL_LOCK.acquire(blocking=False):
            try:
                _mark_gated_parallel(p, o, box, mn, vs, dims, zlim, zoff,
                                     delta, allow, hits, n_threads)
            finally:
                _PARALLEL_LOCK.release()
        else:
            _mark_gated_serial(p, o, box, mn, vs, dims, zlim, zoff, delta,
                               allow, hits[0])
    return _apply_hits(cur, hits)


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
