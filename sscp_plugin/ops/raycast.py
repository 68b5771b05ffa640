"""Visibility ray casting: the paper's dense free-space markers, fast.

One ray per lidar point from the sensor (paper §3 "Visibility prior";
journal App. B) with free-space markers every ``delta`` along it, each
voxelized by the grid's own rule and clipped to the grid: a voxel is
occupied (2) iff it holds a return, empty (1) iff it holds a marker, no
return and lies outside the safety volume, unknown (0) otherwise.
:func:`raycast_visibility` (numba, CPU) and :func:`raycast_visibility_torch`
(any device) agree voxel for voxel; :func:`oracle_visibility` is the ICIP
oracle. Every rule and option: docs/priors.md#the-transforms.
"""
import math
import threading
from typing import Optional, Sequence, Tuple, Union

import numba
import numpy as np
import torch
from numba import njit, prange

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.prior_states import (VISIBILITY_EMPTY, VISIBILITY_OCCUPIED,
                                 VISIBILITY_UNKNOWN)

__all__ = [
    'raycast_visibility', 'raycast_visibility_torch', 'valid_point_mask',
    'check_raycast_args', 'occupancy_from_points', 'oracle_visibility',
    'ORACLE_IGNORE_MODES', 'set_threads'
]

#: What the *denoised* oracle (``gt_ssc`` given to the ray cast) does with
#: GT-ignored (255) voxels that the rays mark empty: ``'unknown'`` demotes
#: them (an EMPTY voxel is confirmed by a GT empty voxel), ``'keep'`` leaves
#: them EMPTY.
ORACLE_IGNORE_MODES = ('unknown', 'keep')

# Marker steps are clipped to the grid box grown by this many voxels, and the
# first / last candidate step is widened by one; each marker is then
# bounds-checked exactly, so the margins only have to exceed rounding errors.
_SLAB_PAD_VOXELS = 1.0


# --------------------------------------------------------------------------- #
# argument checks shared by both paths and the transforms
def check_raycast_args(
        delta: float, safety_margin: int,
        origin: Sequence[float]) -> Tuple[float, int, Tuple[float, ...]]:
    """Validate and normalise the ray-casting parameters.

    Args:
        delta: Marker spacing in metres (> 0).
        safety_margin: Edge of the safety cube in voxels: 0 or 1 (none) or an
            odd number (5 = the paper's 5×5×5 neighbourhood).
        origin: Sensor position (x, y, z) in metres.

    Returns:
        tuple: ``(delta, safety_margin, origin)`` as float, int, 3 floats.

    Raises:
        ValueError: for a non-positive or non-finite ``delta``, a negative or
            even (> 0) ``safety_margin`` or an origin that is not 3 finite
            numbers.

    Examples:
        >>> check_raycast_args(0.2, 5, [0, 0, 0])
        (0.2, 5, (0.0, 0.0, 0.0))
    """
    delta = float(delta)
    if not (math.isfinite(delta) and delta > 0):
        raise ValueError(f'delta (marker spacing) must be a finite number > 0 '
                         f'metres, got {delta}')
    if int(safety_margin) != safety_margin or safety_margin < 0:
        raise ValueError('safety_margin must be a non-negative int (cube edge '
                         f'in voxels), got {safety_margin!r}')
    safety_margin = int(safety_margin)
    if safety_margin > 1 and safety_margin % 2 == 0:
        raise ValueError('safety_margin must be odd (a cube centred on the '
                         'occupied voxel) or 0/1 for no dilation, got '
                         f'{safety_margin}')
    origin = tuple(float(v) for v in origin)
    if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
        raise ValueError(f'origin must be 3 finite numbers (x, y, z), got '
                         f'{origin}')
    return delta, safety_margin, origin


def _check_points(points: np.ndarray) -> np.ndarray:
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"'points' must be an (N, >=3) array, got shape "
                         f'{points.shape}')
    if points.dtype not in (np.float32, np.float64):
        points = points.astype(np.float64)
    return np.ascontiguousarray(points)


def _grid_arrays(
        grid: VoxelGrid
) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """min bound, dims, the padded metric marker box and the raw z limits.

    A point is in the grid iff its raw indices ``floor((p - min) / s)`` lie
    in ``[0, nx) x [0, ny) x [zlim[0], zlim[1])``; its layer is then the raw
    z index plus ``z_offset`` (``zlim`` = ``[max(0, -off), min(nz, nz - off))``
    combines the metric extent with the shifted-layer check).
    """
    mn = np.asarray(grid.min_bound, dtype=np.float64)
    dims = np.asarray(grid.dims, dtype=np.int64)
    off = int(grid.z_offset)
    zlim = np.array(
        [max(0, -off), min(grid.dims[2], grid.dims[2] - off)],
        dtype=np.float64)
    vs = grid.voxel_size
    lo_idx = np.array([0.0, 0.0, zlim[0]])
    hi_idx = np.array([dims[0], dims[1], max(zlim[1], zlim[0])], np.float64)
    box = np.empty((2, 3), dtype=np.float64)
    box[0] = mn + (lo_idx - _SLAB_PAD_VOXELS) * vs
    box[1] = mn + (hi_idx + _SLAB_PAD_VOXELS) * vs
    return mn, dims, box, zlim


def _check_gt(gt_ssc, grid: VoxelGrid) -> np.ndarray:
    if isinstance(gt_ssc, torch.Tensor):
        gt_ssc = gt_ssc.detach().cpu().numpy()
    gt = np.asarray(gt_ssc)
    if gt.shape != tuple(grid.dims):
        raise ValueError(f"oracle visibility: 'gt_ssc' has shape {gt.shape}, "
                         f'expected the grid shape {tuple(grid.dims)}')
    return np.ascontiguousarray(gt, dtype=np.uint8)


# --------------------------------------------------------------------------- #
# numba kernels
@njit(cache=True, inline='always')
def _ray_setup(points, i, origin, box, delta):
    """Per-ray validity, range, direction and candidate step range."""
    px = np.float64(points[i, 0])
    py = np.float64(points[i, 1])
    pz = np.float64(points[i, 2])
    bad = (False, 0.0, 0.0, 0.0, 0.0, 1, 0)
    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
        return bad
    dx = px - origin[0]
    dy = py - origin[1]
    dz = pz - origin[2]
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    if not r > 0.0:
        return bad
    ux = dx / r
    uy = dy / r
    uz = dz / r
    tmin = 0.0
    tmax = r
    for a in range(3):
        ua = ux if a == 0 else (uy if a == 1 else uz)
        oa = origin[a]
        lo = box[0, a]
        hi = box[1, a]
        if ua == 0.0:
            if oa < lo or oa > hi:
                return (True, r, ux, uy, uz, 1, 0)
        else:
            t1 = (lo - oa) / ua
            t2 = (hi - oa) / ua
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > tmin:
                tmin = t1
            if t2 < tmax:
                tmax = t2
    if tmin > tmax:
        return (True, r, ux, uy, uz, 1, 0)
    k0 = max(1, int(math.floor(tmin / delta)) - 1)
    k1 = int(math.ceil(tmax / delta)) + 1
    return (True, r, ux, uy, uz, k0, k1)


#: Markers evaluated per vectorized block (scratch buffer length).
_BLOCK = 512
#: Rays per work unit of the parallel kernel; units are dealt to the threads
#: in turn (a scan is stored ring by ring, and the lower rings' long in-grid
#: paths would otherwise all land on one thread).
_RAYS_PER_UNIT = 256
#: The kernels index voxels with int32.
_MAX_KERNEL_VOXELS = 2**31 - 1


@njit(cache=True, inline='always')
def _ray_block(buf, n, k0, r, ux, uy, uz, origin, mn, vs, fnx, fny, fnz, zlo,
               zhi, z_offset, delta, steps):
    """Flat voxel index (or -1) of markers ``k0 .. k0 + n - 1`` of one ray.

    The arithmetic is exactly the straightforward one
    (``floor((o + k·δ·u - min) / voxel_size)`` in float64), written so that
    LLVM vectorizes it with AVX2 alone: the step count comes from a float
    table and the voxel indices stay float64 (``np.floor``, not
    ``math.floor``, which returns int64) until one float -> int32
    conversion of the flat index. int64 <-> float64 conversions have vector
    forms only in AVX-512; with them the loop ran 2x slower on AVX2.
    Integers below 2**53 are exact in float64, so nothing rounds.
    """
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
        flat = (fx * fny + fy) * fnz + (fz + z_offset)
        buf[j] = np.int32(flat if ok else -1.0)


@njit(cache=True, inline='always')
def _mark_rays(points, lo, hi, origin, box, mn, vs, dims, zlim, z_offset,
               delta, out, buf, steps):
    fnx = np.float64(dims[0])
    fny = np.float64(dims[1])
    fnz = np.float64(dims[2])
    nb = buf.shape[0]
    for i in range(lo, hi):
        ok, r, ux, uy, uz, k0, k1 = _ray_setup(points, i, origin, box, delta)
        if not ok:
            continue
        k = k0
        while k <= k1:
            n = min(k1 - k + 1, nb)
            _ray_block(buf, n, k, r, ux, uy, uz, origin, mn, vs, fnx, fny, fnz,
                       zlim[0], zlim[1], z_offset, delta, steps)
            for j in range(n):
                v = buf[j]
                if v >= 0:
                    out[v] = 1
            k += n


@njit(cache=True, parallel=True)
def _mark_free_parallel(points, origin, box, mn, vs, dims, zlim, z_offset,
                        delta, out, n_threads):
    n = points.shape[0]
    n_units = (n + _RAYS_PER_UNIT - 1) // _RAYS_PER_UNIT
    steps = np.arange(_BLOCK).astype(np.float64)
    for c in prange(n_threads):
        buf = np.empty(_BLOCK, dtype=np.int32)
        for u in range(c, n_units, n_threads):
            _mark_rays(points, u * _RAYS_PER_UNIT,
                       min(n, (u + 1) * _RAYS_PER_UNIT), origin, box, mn, vs,
                       dims, zlim, z_offset, delta, out, buf, steps)


@njit(cache=True, nogil=True)
def _mark_free_serial(points, origin, box, mn, vs, dims, zlim, z_offset, delta,
                      out):
    buf = np.empty(_BLOCK, dtype=np.int32)
    steps = np.arange(_BLOCK).astype(np.float64)
    _mark_rays(points, 0, points.shape[0], origin, box, mn, vs, dims, zlim,
               z_offset, delta, out, buf, steps)


@njit(cache=True)
def _voxelize_valid(points, origin, mn, vs, dims, zlim, z_offset, out_flat,
                    value):
    """Write ``value`` at the voxel of every valid in-grid return.

    Returns the number of returns written.
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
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
        out_flat[(int(fx) * ny + int(fy)) * nz + int(fz)] = value
        n += 1
    return n


@njit(cache=True)
def _dilate_demote_bits(vis, half):
    """Demote EMPTY (1) to UNKNOWN (0) within ``half`` voxels (Chebyshev) of
    an OCCUPIED (2) voxel; ``vis`` is [X, Y, Z] with Z <= 64.

    Per (x, y) column the occupied layers form one uint64; the cube
    dilation is then three separable 1-D OR-dilations.
    """
    nx, ny, nz = vis.shape
    cols = np.zeros((nx, ny), dtype=np.uint64)
    any_occ = False
    for i in range(nx):
        for j in range(ny):
            m = np.uint64(0)
            for k in range(nz):
                if vis[i, j, k] == 2:
                    m |= np.uint64(1) << np.uint64(k)
            cols[i, j] = m
            if m != 0:
                any_occ = True
    if not any_occ:
        return
    # z: shifts within the column (bits shifted to nz and above are never
    # read back, so no mask is needed)
    for i in range(nx):
        for j in range(ny):
            m = cols[i, j]
            if m == 0:
                continue
            d = m
            for s in range(1, half + 1):
                d |= (m << np.uint64(s)) | (m >> np.uint64(s))
            cols[i, j] = d
    # y
    tmp = np.zeros_like(cols)
    for i in range(nx):
        for j in range(ny):
            m = cols[i, j]
            if m == 0:
                continue
            for jj in range(max(0, j - half), min(ny, j + half + 1)):
                tmp[i, jj] |= m
    # x
    cols[:, :] = 0
    for i in range(nx):
        for j in range(ny):
            m = tmp[i, j]
            if m == 0:
                continue
            for ii in range(max(0, i - half), min(nx, i + half + 1)):
                cols[ii, j] |= m
    for i in range(nx):
        for j in range(ny):
            m = cols[i, j]
            if m == 0:
                continue
            for k in range(nz):
                if (m >> np.uint64(k)) & np.uint64(1):
                    if vis[i, j, k] == 1:
                        vis[i, j, k] = 0


@njit(cache=True)
def _dilate_demote_generic(vis, half):
    """:func:`_dilate_demote_bits` for any Z (separable byte passes)."""
    nx, ny, nz = vis.shape
    a = np.zeros((nx, ny, nz), dtype=np.uint8)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if vis[i, j, k] == 2:
                    for kk in range(max(0, k - half), min(nz, k + half + 1)):
                        a[i, j, kk] = 1
    b = np.zeros_like(a)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if a[i, j, k]:
                    for jj in range(max(0, j - half), min(ny, j + half + 1)):
                        b[i, jj, k] = 1
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if b[i, j, k]:
                    for ii in range(max(0, i - half), min(nx, i + half + 1)):
                        if vis[ii, j, k] == 1:
                            vis[ii, j, k] = 0


@njit(cache=True)
def _oracle_demote(vis_flat, gt_flat, demote_ignored):
    for v in range(vis_flat.shape[0]):
        if vis_flat[v] == 1:
            g = gt_flat[v]
            if g != 0 and (g != 255 or demote_ignored):
                vis_flat[v] = 0


_PARALLEL_LOCK = threading.Lock()


def _prefer_forksafe_layer() -> None:
    """Pick a fork-safe numba threading layer unless one is chosen already.

    numba's default layer on Linux is GNU OpenMP when present, and a process
    that forks after using it (a data loader starting its workers after the
    main process ran this transform) kills every child ("fork() called from
    a process already using GNU OpenMP"). ``NUMBA_THREADING_LAYER`` set by
    the user, or a layer that is already running, is left alone.
    """
    try:
        from numba.np.ufunc import parallel as _npar
        started = bool(getattr(_npar, '_is_initialized', True))
    except ImportError:  # pragma: no cover - numba internals moved
        return
    if not started and numba.config.THREADING_LAYER == 'default':
        numba.config.THREADING_LAYER = 'forksafe'


# At import, before anything (``numba.set_num_threads`` included) starts the
# thread pool with GNU OpenMP.
_prefer_forksafe_layer()


# --------------------------------------------------------------------------- #
def valid_point_mask(
    points: np.ndarray,
    origin: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Points that cast a ray and count as returns.

    Args:
        points: (N, >=3) array.
        origin: Sensor position.

    Returns:
        np.ndarray: (N,) bool — all three coordinates finite and the range
        from ``origin`` strictly positive.

    Examples:
        >>> valid_point_mask(np.array([[1., 0, 0], [0, 0, 0], [np.nan, 0, 0]]))
        array([ True, False, False])
    """
    xyz = np.asarray(points)[:, :3].astype(np.float64)
    d = xyz - np.asarray(origin, dtype=np.float64)
    with np.errstate(invalid='ignore', over='ignore'):
        r2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
        return np.isfinite(xyz).all(axis=1) & (r2 > 0)


def occupancy_from_points(
    points: np.ndarray,
    grid: VoxelGrid = SEMANTIC_KITTI_GRID,
    origin: Sequence[float] = (0.0, 0.0, 0.0)
) -> np.ndarray:
    """Occupancy of the valid returns, exactly as :func:`raycast_visibility`.

    Args:
        points: (N, >=3) array, velodyne frame.
        grid: Grid geometry (its ``z_offset`` is honoured).
        origin: Sensor position (zero-range points are dropped).

    Returns:
        np.ndarray: bool ``[x, y, z]`` grid.

    Examples:
        >>> p = np.array([[0.1, 0.0, 0.0]], np.float32)
        >>> occupancy_from_points(p).sum()
        np.int64(1)
    """
    points = _check_points(points)
    origin = np.asarray(check_raycast_args(1.0, 0, origin)[2])
    mn, dims, _, zlim = _grid_arrays(grid)
    out = np.zeros(grid.num_voxels, dtype=np.uint8)
    _voxelize_valid(points, origin, mn, grid.voxel_size, dims, zlim,
                    float(grid.z_offset), out, np.uint8(1))
    return out.view(bool).reshape(grid.dims)


def oracle_visibility(
    points: Union[np.ndarray, torch.Tensor],
    gt_ssc: Union[np.ndarray, torch.Tensor],
    grid: VoxelGrid = SEMANTIC_KITTI_GRID,
    origin: Sequence[float] = (0.0, 0.0, 0.0)
) -> Union[np.ndarray, torch.Tensor]:
    """The ICIP paper's visibility oracle: perfect knowledge of empty space.

    No rays: a voxel holding a valid return is OCCUPIED (2); every other
    voxel whose GT is empty (``gt_ssc == 0``) is EMPTY (1), whether a ray
    crossed it or not; the rest (GT-occupied voxels without a return,
    GT-ignored 255 voxels) is UNKNOWN (0). A return in a GT-empty voxel (a
    moving object, a mislabelled point) stays OCCUPIED: the occupied state
    always means "holds a return", in every prior variant. No safety margin
    applies, so no GT-empty voxel is ever UNKNOWN.

    Contrast: :func:`raycast_visibility` with ``gt_ssc`` is the journal
    extension's *denoised* oracle, which only purges the ray-cast EMPTY
    voxels that GT marks occupied.

    Args:
        points: (N, >=3) velodyne-frame points (array or tensor); returns
            are voxelized exactly as in :func:`raycast_visibility`.
        gt_ssc: uint8 ``[x, y, z]`` SSC ground truth (0 empty, 1..19
            classes, 255 ignored / invalid).
        grid: Grid geometry (``z_offset`` honoured for the returns).
        origin: Sensor position (zero-range points are not returns).

    Returns:
        uint8 ``[x, y, z]`` grid, a tensor on ``points.device`` when
        ``points`` is a tensor, else an array.

    Raises:
        ValueError: malformed points or a ``gt_ssc`` of the wrong shape.

    Examples:
        >>> grid = VoxelGrid((0., 0., 0.), 1.0, (3, 1, 1))
        >>> gt = np.array([0, 3, 255], np.uint8).reshape(3, 1, 1)
        >>> oracle_visibility(np.zeros((0, 3)), gt, grid).ravel().tolist()
        [1, 0, 0]
        >>> pts = np.array([[0.5, 0.5, 0.5]])
        >>> oracle_visibility(pts, gt, grid).ravel().tolist()
        [2, 0, 0]
    """
    device = points.device if isinstance(points, torch.Tensor) else None
    occ = occupancy_from_points(
        points.detach().cpu().numpy() if device is not None else points, grid,
        origin)
    gt = _check_gt(gt_ssc, grid)
    vis = np.where(gt == 0, np.uint8(VISIBILITY_EMPTY),
                   np.uint8(VISIBILITY_UNKNOWN))
    vis[occ] = VISIBILITY_OCCUPIED
    if device is not None:
        return torch.from_numpy(vis).to(device)
    return vis


def raycast_visibility(points: np.ndarray,
                       grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                       delta: float = 0.2,
                       safety_margin: int = 5,
                       origin: Sequence[float] = (0.0, 0.0, 0.0),
                       gt_ssc: Optional[np.ndarray] = None,
                       oracle_ignore: str = 'unknown',
                       parallel: bool = True) -> np.ndarray:
    """Visibility grid of one scan (numba, CPU).

    Markers ``o + k·delta·(p - o)/|p - o|`` for ``k >= 1`` while ``k·delta <
    |p - o|``. Each ray's step range is first clipped to the grid box by a
    slab test, so the rays that start away from the grid (about half: ``x <
    0``) cost nothing and the others sample only their in-grid part; every
    sampled marker is then voxelized and bounds-checked as the plain
    implementation would, so the clipping never changes a voxel. Threads
    take work units of 256 rays in turn (a scan stored ring by ring has its
    long in-grid rays in one half); the safety dilation runs on per-column
    bit masks, separably.

    Args:
        points: (N, >=3) float array, velodyne frame (extra columns unused).
        grid: Grid geometry; its ``z_offset`` applies to returns and markers.
        delta: Marker spacing in metres.
        safety_margin: Safety-cube edge in voxels (0/1 = none, odd otherwise).
        origin: Sensor position in metres.
        gt_ssc: If given (the journal's *denoised* oracle), uint8
            ``[x, y, z]`` SSC ground truth; EMPTY voxels whose GT is a class
            (1..254) become UNKNOWN, and so do GT-ignored (255) voxels unless
            ``oracle_ignore='keep'``. The ICIP paper's oracle is
            :func:`oracle_visibility`.
        oracle_ignore: ``'unknown'`` or ``'keep'`` (see ``gt_ssc``).
        parallel: Use the multi-threaded marker kernel (numba threads; a
            fork-safe threading layer is selected unless the user chose one
            with ``NUMBA_THREADING_LAYER``). A second Python thread calling
            while a parallel call is running uses the serial kernel.

    Returns:
        np.ndarray: uint8 ``[x, y, z]``; 0 unknown, 1 empty, 2 occupied.

    Raises:
        ValueError: for bad parameters, a ``points`` array that is not
            (N, >=3) or a ``gt_ssc`` of the wrong shape.

    Examples:
        >>> raycast_visibility(np.zeros((0, 4), np.float32)).max()
        np.uint8(0)
        >>> grid = VoxelGrid((0., -1., -1.), 0.5, (8, 4, 4))
        >>> pts = np.array([[2.25, 0.25, 0.25, 0.]], np.float32)
        >>> vis = raycast_visibility(pts, grid, delta=0.5, safety_margin=0)
        >>> vis[:, 2, 2].tolist()
        [1, 1, 1, 1, 2, 0, 0, 0]
    """
    delta, safety_margin, origin = check_raycast_args(delta, safety_margin,
                                                      origin)
    if oracle_ignore not in ORACLE_IGNORE_MODES:
        raise ValueError(f'oracle_ignore must be one of {ORACLE_IGNORE_MODES}'
                         f', got {oracle_ignore!r}')
    if grid.num_voxels > _MAX_KERNEL_VOXELS:
        raise ValueError(f'raycast_visibility: a grid of {grid.num_voxels:,} '
                         f'voxels {tuple(grid.dims)} exceeds the kernel\'s '
                         f'int32 voxel ids ({_MAX_KERNEL_VOXELS:,})')
    points = _check_points(points)
    gt = None if gt_ssc is None else _check_gt(gt_ssc, grid)
    mn, dims, box, zlim = _grid_arrays(grid)
    o = np.asarray(origin, dtype=np.float64)
    vs = float(grid.voxel_size)
    zoff = float(grid.z_offset)
    vis = np.zeros(grid.num_voxels, dtype=np.uint8)
    if points.shape[0] == 0:
        return vis.reshape(grid.dims)
    if parallel and _PARALLEL_LOCK.acquire(blocking=False):
        try:
            _mark_free_parallel(points, o, box, mn, vs, dims, zlim, zoff,
                                delta, vis, numba.get_num_threads())
        finally:
            _PARALLEL_LOCK.release()
    else:
        _mark_free_serial(points, o, box, mn, vs, dims, zlim, zoff, delta, vis)
    n_ret = _voxelize_valid(points, o, mn, vs, dims, zlim, zoff, vis,
                            np.uint8(VISIBILITY_OCCUPIED))
    vis = vis.reshape(grid.dims)
    if safety_margin > 1 and n_ret > 0:
        if grid.dims[2] <= 64:
            _dilate_demote_bits(vis, safety_margin // 2)
        else:
            _dilate_demote_generic(vis, safety_margin // 2)
    if gt is not None:
        _oracle_demote(
            vis.reshape(-1), gt.reshape(-1), oracle_ignore == 'unknown')
    return vis


# --------------------------------------------------------------------------- #
# torch path (any device)
def raycast_visibility_torch(
        points: torch.Tensor,
        grid: VoxelGrid = SEMANTIC_KITTI_GRID,
        delta: float = 0.2,
        safety_margin: int = 5,
        origin: Sequence[float] = (0.0, 0.0, 0.0),
        gt_ssc: Optional[Union[torch.Tensor, np.ndarray]] = None,
        oracle_ignore: str = 'unknown',
        max_markers: Optional[int] = None) -> torch.Tensor:
    """Visibility grid of one scan in torch ops, on ``points.device``.

    Same semantics and the same float64 arithmetic, in the same operation
    order, as :func:`raycast_visibility` (voxel-for-voxel equal results); it
    divides by a tensor, not a Python scalar, because CUDA turns a scalar
    division into a reciprocal multiplication. Markers are
    generated only for each ray's in-grid step range (slab test), in chunks
    of at most ``max_markers``.

    Args:
        points: (N, >=3) float tensor (CPU or CUDA).
        grid: Grid geometry (``z_offset`` honoured).
        delta: Marker spacing in metres.
        safety_margin: Safety-cube edge in voxels (0/1 = none, odd otherwise).
        origin: Sensor position in metres.
        gt_ssc: Ground truth of the denoised oracle (tensor or array,
            ``[x, y, z]``; see :func:`raycast_visibility`).
        oracle_ignore: ``'unknown'`` or ``'keep'``.
        max_markers: Marker budget per chunk (memory bound, about 100 bytes
            per marker); default 4M on CPU, 32M on CUDA.

    Returns:
        torch.Tensor: uint8 ``[x, y, z]`` on ``points.device``.

    Examples:
        >>> import torch
        >>> raycast_visibility_torch(torch.zeros(0, 4)).shape
        torch.Size([256, 256, 32])
    """
    delta, safety_margin, origin = check_raycast_args(delta, safety_margin,
                                                      origin)
    if oracle_ignore not in ORACLE_IGNORE_MODES:
        raise ValueError(f'oracle_ignore must be one of {ORACLE_IGNORE_MODES}'
                         f', got {oracle_ignore!r}')
    if not isinstance(points, torch.Tensor):
        points = torch.as_tensor(np.asarray(points))
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"'points' must be an (N, >=3) tensor, got shape "
                         f'{tuple(points.shape)}')
    dev = points.device
    if max_markers is None:
        max_markers = (1 << 25) if dev.type == 'cuda' else (1 << 22)
    max_markers = max(1, int(max_markers))
    f64 = torch.float64
    nx, ny, nz = grid.dims
    gt = None
    if gt_ssc is not None:
        gt = torch.as_tensor(gt_ssc, device=dev)
        if tuple(gt.shape) != tuple(grid.dims):
            raise ValueError(f"oracle visibility: 'gt_ssc' has shape "
                             f'{tuple(gt.shape)}, expected the grid shape '
                             f'{tuple(grid.dims)}')
    mn_np, dims_np, box_np, zlim_np = _grid_arrays(grid)
    mn = torch.as_tensor(mn_np, device=dev)
    # A (3,) divisor tensor: never the reciprocal-multiplication shortcut
    # that torch takes for a CPU-scalar divisor on CUDA.
    vs3 = torch.full((3, ), float(grid.voxel_size), dtype=f64, device=dev)
    o = torch.as_tensor(origin, dtype=f64, device=dev)
    zoff = torch.tensor([0.0, 0.0, float(grid.z_offset)],
                        dtype=f64,
                        device=dev)
    lo_raw = torch.tensor([0.0, 0.0, zlim_np[0]], dtype=f64, device=dev)
    hi_raw = torch.tensor([float(nx), float(ny), zlim_np[1]],
                          dtype=f64,
                          device=dev)
    strides = torch.tensor([ny * nz, nz, 1], dtype=torch.int64, device=dev)

    nv = grid.num_voxels
    # one spare cell at index nv takes every out-of-grid write (no syncs)
    vis = torch.zeros(nv + 1, dtype=torch.uint8, device=dev)

    def to_flat(q: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        f = torch.floor((q - mn) / vs3)
        ok = ok & ((f >= lo_raw) & (f < hi_raw)).all(dim=1)
        flat = ((f + zoff).to(torch.int64) * strides).sum(dim=1)
        return torch.where(ok, flat, torch.full_like(flat, nv))

    if points.shape[0]:
        xyz = points[:, :3].to(f64)
        d = xyz - o
        r = torch.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] +
                       d[:, 2] * d[:, 2])
        valid = torch.isfinite(xyz).all(dim=1) & (r > 0)
        u = d / r[:, None]
        # slab test (conservative; every marker is bounds-checked below)
        box = torch.as_tensor(box_np, device=dev)
        tmin = torch.zeros_like(r)
        tmax = r.clone()
        hit = valid.clone()
        for a in range(3):
            ua, oa = u[:, a], o[a]
            zero = ua == 0
            hit &= ~(zero & ((oa < box[0, a]) | (oa > box[1, a])))
            safe = torch.where(zero, torch.ones_like(ua), ua)
            t1 = (box[0, a] - oa) / safe
            t2 = (box[1, a] - oa) / safe
            lo = torch.where(zero, torch.full_like(ua, -math.inf),
                             torch.minimum(t1, t2))
            hi = torch.where(zero, torch.full_like(ua, math.inf),
                             torch.maximum(t1, t2))
            tmin = torch.maximum(tmin, lo)
            tmax = torch.minimum(tmax, hi)
        hit &= tmin <= tmax
        k0 = torch.clamp(torch.floor(tmin / delta) - 1, min=1)
        k1 = torch.ceil(tmax / delta) + 1
        counts = torch.where(hit, torch.clamp(k1 - k0 + 1, min=0),
                             torch.zeros_like(k0)).to(torch.int64)
        k0 = torch.where(hit, k0, torch.ones_like(k0)).to(torch.int64)
        csum = torch.cumsum(counts, 0)
        total = int(csum[-1])  # the one host sync
        if total <= max_markers:
            chunks = [(0, counts.numel(), total)]
        else:  # bound the memory
            cs = csum.cpu().numpy()
            chunks, a = [], 0
            while a < len(cs):
                done = cs[a - 1] if a else 0
                b = int(np.searchsorted(cs, done + max_markers, 'right'))
                b = max(b, a + 1)
                chunks.append((a, b, int(cs[b - 1] - done)))
                a = b
        for a, b, n_chunk in chunks:
            if n_chunk == 0:
                continue
            cnt = counts[a:b]
            start = csum[a:b] - cnt  # first marker of a ray
            ray = torch.repeat_interleave(
                torch.arange(a, b, device=dev), cnt, output_size=n_chunk)
            step = torch.arange(
                n_chunk, device=dev) - (start - start[0])[ray - a]
            t = (k0[ray] + step).to(f64) * delta
            q = o + t[:, None] * u[ray]
            vis[to_flat(q, t < r[ray])] = VISIBILITY_EMPTY
        vis[to_flat(xyz, valid)] = VISIBILITY_OCCUPIED
    vis = vis[:nv].view(nx, ny, nz)
    if safety_margin > 1:
        h = safety_margin // 2
        occ = (vis == VISIBILITY_OCCUPIED).to(torch.float32)[None, None]
        dil = torch.nn.functional.max_pool3d(occ, (safety_margin, 1, 1), 1,
                                             (h, 0, 0))
        dil = torch.nn.functional.max_pool3d(dil, (1, safety_margin, 1), 1,
                                             (0, h, 0))
        dil = torch.nn.functional.max_pool3d(dil, (1, 1, safety_margin), 1,
                                             (0, 0, h))
        vis = torch.where((dil[0, 0] > 0) & (vis == VISIBILITY_EMPTY),
                          VISIBILITY_UNKNOWN, vis)
    if gt is not None:
        gt = gt.to(torch.int64)
        demote = gt != 0
        if oracle_ignore == 'keep':
            demote &= gt != 255
        vis = torch.where(demote & (vis == VISIBILITY_EMPTY),
                          VISIBILITY_UNKNOWN, vis)
    return vis.contiguous()


def set_threads(num_threads: Optional[int]) -> None:
    """Set numba's thread count for this thread (``None`` = leave as is)."""
    _prefer_forksafe_layer()
    if num_threads is not None:
        numba.set_num_threads(
            max(1, min(int(num_threads), numba.config.NUMBA_NUM_THREADS)))
