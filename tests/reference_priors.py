"""Straightforward vectorized numpy implementation of the paper's priors.

The correctness oracle of ``sscp_plugin.ops`` (tests and
``benchmarks/bench_priors.py``). It follows the paper's recipe literally and
uses nothing from ``sscp_plugin.ops``; only the grid module's own
voxelization rule (:meth:`VoxelGrid.points_to_voxels`):

1. drop points with a non-finite coordinate or zero range;
2. returns: voxelize the points, in-grid ones mark OCCUPIED;
3. markers: broadcast ``t_k = k·δ`` for ``k = 1..ceil(max range / δ)`` over
   all rays (in chunks of steps), keep ``t_k < range``, place the marker at
   ``o + t_k·u``, voxelize, keep in-grid ones;
4. EMPTY = marked and not occupied and outside the occupied voxels dilated
   by the ``safety_margin``³ cube (a literal OR of all cube offsets);
5. denoised oracle (``gt_ssc`` given): EMPTY voxels with GT != 0 (GT 255
   too unless ``'keep'``) → UNKNOWN;
6. semantics: per occupied voxel, count the labels 1..C of its points and
   take the first maximum (``np.argmax`` → smallest id on ties); no labelled
   point → UNKNOWN.

Slow by design (seconds per real scan).
"""
from typing import Optional, Sequence

import numpy as np

from sscp_plugin.core.grid import VoxelGrid

UNKNOWN, EMPTY, OCCUPIED = 0, 1, 2


def _valid(points: np.ndarray, origin: Sequence[float]):
    xyz = np.asarray(points)[:, :3].astype(np.float64)
    o = np.asarray(origin, dtype=np.float64)
    d = xyz - o
    with np.errstate(invalid='ignore', over='ignore'):
        r = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        keep = np.isfinite(xyz).all(axis=1) & (r > 0)
    return xyz, d, r, keep


def reference_occupancy(
    points: np.ndarray, grid: VoxelGrid,
    origin: Sequence[float] = (0, 0, 0)) -> np.ndarray:
    """Boolean occupancy of the valid returns."""
    xyz, _, _, keep = _valid(points, origin)
    return grid.voxelize(xyz[keep])


def reference_visibility(points: np.ndarray,
                         grid: VoxelGrid,
                         delta: float = 0.2,
                         safety_margin: int = 5,
                         origin: Sequence[float] = (0, 0, 0),
                         gt_ssc: Optional[np.ndarray] = None,
                         oracle_ignore: str = 'unknown',
                         steps_per_chunk: int = 8) -> np.ndarray:
    """uint8 ``[x, y, z]`` visibility (0 unknown, 1 empty, 2 occupied)."""
    xyz, d, r, keep = _valid(points, origin)
    xyz, d, r = xyz[keep], d[keep], r[keep]
    o = np.asarray(origin, dtype=np.float64)
    occ = grid.voxelize(xyz).reshape(-1)
    marked = np.zeros(grid.num_voxels, dtype=bool)
    if r.size:
        u = d / r[:, None]
        k_max = int(np.ceil(r.max() / delta))
        for k_start in range(1, k_max + 1, steps_per_chunk):
            k = np.arange(k_start, min(k_start + steps_per_chunk, k_max + 1))
            t = k * delta  # (K,)
            q = o + t[None, :, None] * u[:, None, :]  # (N, K, 3)
            q = q[t[None, :] < r[:, None]]  # drop past return
            idx, inb = grid.points_to_voxels(q)
            marked[grid.flat_index(idx[inb])] = True
    marked = marked.reshape(grid.dims)
    occ = occ.reshape(grid.dims)
    safety = occ.copy()
    h = safety_margin // 2 if safety_margin > 1 else 0
    if h:
        nx, ny, nz = grid.dims
        padded = np.pad(occ, h)
        for a in range(2 * h + 1):
            for b in range(2 * h + 1):
                for c in range(2 * h + 1):
                    safety |= padded[a:a + nx, b:b + ny, c:c + nz]
    vis = np.zeros(grid.dims, dtype=np.uint8)
    vis[marked & ~safety] = EMPTY
    vis[occ] = OCCUPIED
    if gt_ssc is not None:
        gt = np.asarray(gt_ssc)
        demote = gt != 0
        if oracle_ignore == 'keep':
            demote &= gt != 255
        vis[(vis == EMPTY) & demote] = UNKNOWN
    return vis


def reference_prior(
    points: np.ndarray,
    labels: Optional[np.ndarray],
    grid: VoxelGrid,
    visibility: Optional[np.ndarray],
    semantic: bool = True,
    num_classes: int = 19,
    origin: Sequence[float] = (0, 0, 0)) -> np.ndarray:
    """uint8 prior state grid, state ids as in the package contract.

    semantic: class c -> c-1, EMPTY = C, UNKNOWN = C+1; geometry only:
    OCCUPIED 0, EMPTY 1, UNKNOWN 2; neither: OCCUPIED 0, UNKNOWN 1.
    """
    xyz, _, _, keep = _valid(points, origin)
    occ = (visibility == OCCUPIED) if visibility is not None else \
        grid.voxelize(xyz[keep])
    if not semantic:
        if visibility is None:
            return np.where(occ, 0, 1).astype(np.uint8)
        out = np.full(grid.dims, 2, dtype=np.uint8)
        out[visibility == EMPTY] = 1
        out[occ] = 0
        return out
    unknown, empty = num_classes + 1, num_classes
    out = np.full(grid.dims, unknown, dtype=np.uint8)
    if visibility is not None:
        out[visibility == EMPTY] = empty
    idx, inb = grid.points_to_voxels(xyz[keep])
    lab = np.asarray(labels)[keep][inb].astype(np.int64)
    flat = grid.flat_index(idx[inb])
    voted = lab > 0
    flat, lab = flat[voted], lab[voted]
    if flat.size:
        uniq, inv = np.unique(flat, return_inverse=True)
        counts = np.zeros((uniq.size, num_classes + 1), dtype=np.int64)
        np.add.at(counts, (inv, lab), 1)
        winner = np.argmax(counts[:, 1:], axis=1)  # first max
        out.reshape(-1)[uniq] = winner.astype(np.uint8)  # class c -> c-1
    return out
