"""Compiled kernels of the SSC ground-truth generator.

The rules of SemanticKITTI's official generator (the MIT-licensed
``jbehley/voxelizer``, read for its rules; this is our own code):
:func:`vote_labels` (majority raw label, smallest id on a tie),
:func:`occlusion_grid` (a voxel-by-voxel walk from each voxel centre toward
the sensor, with the official float32 arithmetic, visit order and memo) and
:func:`invalid_grid` (occluded from every sensor position of the window and
not occupied). Why each detail is kept:
docs/ssc_labels.md#the-rules-the-official-tools-checked-against-the-release.
"""
import math

import numpy as np
from numba import njit

__all__ = ['vote_labels', 'occlusion_grid', 'invalid_grid']

#: Step axis from the three comparisons of the next crossings (branch-free
#: selection of the smallest of tx, ty, tz; ties resolve as the official).
_CMP_TO_AXIS = np.array([2, 1, 2, 1, 2, 2, 0, 0], dtype=np.int64)

_NOT_COMPUTED = -2  # memo sentinel: no ray has answered for this voxel yet
_VISIBLE = -1


@njit(cache=True)
def _count_slots(vidx, n_voxels):
    slot = np.full(n_voxels, -1, dtype=np.int32)
    n = 0
    for v in vidx:
        if slot[v] < 0:
            slot[v] = n
            n += 1
    return slot, n


@njit(cache=True)
def _vote_counts(vidx, lab, slot, n_slots, n_labels):
    counts = np.zeros((n_slots, n_labels), dtype=np.int32)
    for p in range(vidx.size):
        counts[slot[vidx[p]], lab[p]] += 1
    return counts


@njit(cache=True)
def _argmax_first(counts, slot, lut, out):
    # strict ``>`` from label 0 upwards: the smallest id wins a tie
    for v in range(slot.size):
        s = slot[v]
        if s < 0:
            continue
        best, best_count = 0, 0
        for c in range(counts.shape[1]):
            if counts[s, c] > best_count:
                best_count = counts[s, c]
                best = c
        out[v] = lut[best]


def vote_labels(vidx: np.ndarray, labels: np.ndarray, n_voxels: int) -> tuple:
    """Majority raw label per voxel, smallest id on a tie.

    Args:
        vidx: (N,) int64 flat voxel index of every point.
        labels: (N,) uint16 raw semantic id of every point.
        n_voxels: Voxels of the grid.

    Returns:
        tuple: ``(voted, occupied)`` -- (n_voxels,) uint16 majority id (0
        where no point fell) and (n_voxels,) bool "any point fell here".
    """
    vidx = np.ascontiguousarray(vidx, dtype=np.int64)
    lut, compact = np.unique(
        np.asarray(labels, dtype=np.uint16), return_inverse=True)
    voted = np.zeros(n_voxels, dtype=np.uint16)
    if vidx.size == 0:
        return voted, np.zeros(n_voxels, dtype=bool)
    slot, n_slots = _count_slots(vidx, n_voxels)
    counts = _vote_counts(vidx,
                          compact.astype(np.int64).reshape(-1), slot, n_slots,
                          lut.size)
    _argmax_first(counts, slot, lut.astype(np.uint16), voted)
    return voted, slot >= 0


@njit(cache=True)
def _f32(x):
    return np.float32(x)


@njit(cache=True, error_model='numpy')
def _axis_setup(p, e, o, res, half, size):
    """Next crossing, its increment, step and exit index along one axis
    for a walk from voxel ``p`` toward coordinate ``e``."""
    # voxel centre: float (offset + index * res), then + 0.5 * res in
    # double, stored as float
    start = _f32(np.float64(_f32(o + _f32(_f32(p) * res))) + half)
    d = _f32(e - start)
    if d < 0:
        return _f32(-half / np.float64(d)), _f32(-res / d), -1, 0
    return _f32(half / np.float64(d)), _f32(res / d), 1, size


@njit(cache=True, error_model='numpy')
def _occluded_by(i, j, k, end, occupied, memo, traversed, nx, ny, nz, off,
                 res):
    """The official ``occludedBy``: occluder index of voxel (i, j, k) seen
    from ``end``, or -1; writes the answer into ``memo`` for every voxel the
    ray passed through (float32 as the official, double where it is).
    Scalars only: this runs millions of times per frame."""
    half = 0.5 * np.float64(res)
    n0, d0, s0, o0 = _axis_setup(i, end[0], off[0], res, half, nx)
    n1, d1, s1, o1 = _axis_setup(j, end[1], off[1], res, half, ny)
    n2, d2, s2, o2 = _axis_setup(k, end[2], off[2], res, half, nz)
    # the sensor's voxel: truncation toward zero (an int conversion)
    e0 = np.int64(_f32(_f32(end[0] - off[0]) / res))
    e1 = np.int64(_f32(_f32(end[1] - off[1]) / res))
    e2 = np.int64(_f32(_f32(end[2] - off[2]) / res))
    p0, p1, p2 = np.int64(i), np.int64(j), np.int64(k)
    n_trav = 0
    result = _VISIBLE
    while True:
        if p0 < 0 or p1 < 0 or p2 < 0 or p0 >= nx or p1 >= ny or p2 >= nz:
            break
        idx = (p0 * ny + p1) * nz + p2
        if occupied[idx]:
            result = idx
            break
        traversed[n_trav] = idx
        n_trav += 1
        # the official branch-free choice (_CMP_TO_AXIS), spelled out
        bits = 0
        if n0 < n1:
            bits += 4
        if n0 < n2:
            bits += 2
        if n1 < n2:
            bits += 1
        a = _CMP_TO_AXIS[bits]
        if a == 0:
            p0 += s0
            n0 = _f32(n0 + d0)
            if p0 == o0:
                break
        elif a == 1:
            p1 += s1
            n1 = _f32(n1 + d1)
            if p1 == o1:
                break
        else:
            p2 += s2
            n2 = _f32(n2 + d2)
            if p2 == o2:
                break
        if p0 == e0 and p1 == e1 and p2 == e2:
            break
    for t in range(n_trav):
        memo[traversed[t]] = result
    return result


@njit(cache=True)
def _sweep(occupied, state, memo, end, nx, ny, nz, off, res, skip_visible):
    """Visit every voxel in the official order (shells from the far x face
    and the two y faces inwards) and fold its answer into ``state``:
    assignment for the occlusion pass, ``min`` for an invalid pass (which
    skips voxels some position already sees)."""
    traversed = np.empty(nx + ny + nz + 3, np.int64)
    n_shells = min(nx, int(math.ceil(0.5 * ny)))
    for o in range(n_shells):
        for part in range(3):
            if part == 0:
                i_lo, i_hi, j_lo, j_hi = nx - o - 1, nx - o, 0, ny
            elif part == 1:
                i_lo, i_hi, j_lo, j_hi = 0, nx - o - 1, o, o + 1
            else:
                i_lo, i_hi, j_lo, j_hi = 0, nx - o - 1, ny - o - 1, ny - o
            for i in range(i_lo, i_hi):
                for j in range(j_lo, j_hi):
                    for k in range(nz):
                        idx = (i * ny + j) * nz + k
                        if skip_visible and state[idx] == _VISIBLE:
                            continue
                        if memo[idx] == _NOT_COMPUTED:
                            memo[idx] = _occluded_by(i, j, k, end, occupied,
                                                     memo, traversed, nx, ny,
                                                     nz, off, res)
                        if skip_visible:
                            state[idx] = min(state[idx], memo[idx])
                        else:
                            state[idx] = memo[idx]


def _geometry(dims, min_bound, voxel_size):
    nx, ny, nz = (int(d) for d in dims)
    off = np.asarray(min_bound, dtype=np.float32).reshape(3)
    return nx, ny, nz, off, np.float32(voxel_size)


def occlusion_grid(occupied: np.ndarray,
                   dims,
                   min_bound,
                   voxel_size,
                   sensor=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Occluder of every voxel seen from ``sensor`` (the official
    ``updateOcclusions``).

    Args:
        occupied: (n_voxels,) bool, C order of ``dims``.
        dims: ``(nx, ny, nz)``.
        min_bound: Grid origin in metres (the official ``offset``).
        voxel_size: Voxel edge in metres.
        sensor: Sensor position in the grid's frame (the origin for the
            frame's own sensor).

    Returns:
        np.ndarray: (n_voxels,) int64: -1 where the voxel is seen, else the
        flat index of its occluder (its own index if it is occupied).
        ``.occluded`` is ``result > -1``. Indices are the C order
        ``(x * ny + y) * nz + z`` of the ``[x, y, z]`` grid, while the
        official tool stores x fastest: only equality with a voxel's own
        index and the -1 sentinel are ever used, so the order is free.
    """
    nx, ny, nz, off, res = _geometry(dims, min_bound, voxel_size)
    occupied = np.ascontiguousarray(occupied, dtype=np.bool_).reshape(-1)
    state = np.full(occupied.size, _VISIBLE, dtype=np.int64)
    memo = np.full(occupied.size, _NOT_COMPUTED, dtype=np.int64)
    _sweep(occupied, state, memo,
           np.asarray(sensor, np.float32).reshape(3), nx, ny, nz, off, res,
           False)
    return state


def invalid_grid(occupied: np.ndarray, occlusion: np.ndarray, sensors, dims,
                 min_bound, voxel_size) -> np.ndarray:
    """Voxels occluded from every sensor position (the official
    ``updateInvalid`` over ``sensors``, then ``isInvalid``).

    Args:
        occupied: (n_voxels,) bool.
        occlusion: The :func:`occlusion_grid` of the frame's own sensor
            (the starting state, as in the official tool).
        sensors: (M, 3) sensor positions of the window's other scans in the
            grid's frame.
        dims, min_bound, voxel_size: Grid geometry.

    Returns:
        np.ndarray: (n_voxels,) bool ``.invalid`` (never an occupied voxel).
    """
    nx, ny, nz, off, res = _geometry(dims, min_bound, voxel_size)
    occupied = np.ascontiguousarray(occupied, dtype=np.bool_).reshape(-1)
    state = np.array(occlusion, dtype=np.int64).reshape(-1)
    memo = np.empty(occupied.size, dtype=np.int64)
    for pos in np.asarray(sensors, dtype=np.float32).reshape(-1, 3):
        memo.fill(_NOT_COMPUTED)
        _sweep(occupied, state, memo, np.ascontiguousarray(pos), nx, ny, nz,
               off, res, True)
    own = np.arange(state.size, dtype=np.int64)
    return (state > _VISIBLE) & (state != own)
