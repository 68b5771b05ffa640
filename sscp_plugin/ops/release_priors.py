"""The SSC-Priors release's input grid (astra-vision/SSC-Priors @a6690b3).

Our own implementation of the rules of its ``priors.build_input``, equal to
it voxel for voxel: float32 voxel indices of points kept when
``min <= p <= max`` (points on the max faces dropped), free-space samples
every 0.2 m from the sensor itself (``t = 0``) while ``t < |p| - 0.2``, no
safety volume, and the vote / state rules of
:data:`~sscp_plugin.core.prior_states.RELEASE_EMPTY`. Rules and the
comparison with the paper's text: docs/priors.md, docs/fidelity.md.
"""
from typing import Optional, Tuple

import numpy as np
import torch
from numba import njit, prange

from ..core.grid import VoxelGrid
from ..core.prior_states import RELEASE_EMPTY, RELEASE_UNKNOWN
from .raycast import set_threads

__all__ = [
    'RELEASE_RAY_STEP', 'release_point_voxels', 'release_free_space',
    'release_prior', 'release_values'
]

#: Spacing of the release's free-space samples (m).
RELEASE_RAY_STEP = 0.2


def _bounds32(grid: VoxelGrid) -> Tuple[np.ndarray, np.ndarray, np.float32]:
    """The grid's min / max bounds and voxel size as float32, the precision
    the release computes its indices in."""
    lo = np.asarray(grid.min_bound, np.float64)
    hi = lo + np.asarray(grid.dims, np.float64) * grid.voxel_size
    return (lo.astype(np.float32), hi.astype(np.float32),
            np.float32(grid.voxel_size))


@njit(cache=True)
def _point_kernel(xyz, lo, hi, vs, nx, ny, nz, z_offset, flat, keep):
    # float32 throughout, as the release: kept when lo <= p <= hi, index
    # floor((p - lo) / vs), an index on the max face (= n) dropped
    m = 0
    for r in range(xyz.shape[0]):
        x = xyz[r, 0]
        y = xyz[r, 1]
        z = xyz[r, 2]
        if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1]
                and lo[2] <= z <= hi[2]):
            continue
        i = int(np.floor((x - lo[0]) / vs))
        j = int(np.floor((y - lo[1]) / vs))
        k = int(np.floor((z - lo[2]) / vs)) + z_offset
        if i < nx and j < ny and 0 <= k < nz:
            flat[m] = (i * ny + j) * nz + k
            keep[r] = True
            m += 1
    return m


def release_point_voxels(points: np.ndarray,
                         grid: VoxelGrid) -> Tuple[np.ndarray, np.ndarray]:
    """Flat voxel index of every point the release keeps.

    Args:
        points: ``(N, >=3)`` points (float32 is what the release reads).
        grid: Grid geometry; its ``z_offset`` shifts the layer afterwards.

    Returns:
        ``(flat int64 [M], keep bool [N])``: the kept points' flat indices
        (x-major, z fastest) and the mask of kept points.
    """
    xyz = np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32)
    lo, hi, vs = _bounds32(grid)
    nx, ny, nz = (int(d) for d in grid.dims)
    flat = np.empty(xyz.shape[0], np.int64)
    keep = np.zeros(xyz.shape[0], np.bool_)
    m = _point_kernel(xyz, lo, hi, vs, nx, ny, nz, int(grid.z_offset), flat,
                      keep)
    return flat[:m], keep


@njit(cache=True, parallel=True)
def _free_kernel(dirs, dist, max_steps, step, lo, hi, vs, nx, ny, nz, z_offset,
                 out):
    # every operation in float32, in the release's order: t = k * step,
    # sample = direction * t, index = floor((sample - lo) / vs)
    # rays in interleaved units: a scan stored ring by ring has its long
    # in-grid rays together, a contiguous split would load one thread
    n = dirs.shape[0]
    units = 1024
    for u in prange(units):
        for r in range(u, n, units):
            d = dist[r]
            ux = dirs[r, 0]
            uy = dirs[r, 1]
            uz = dirs[r, 2]
            for k in range(max_steps):
                t = np.float32(k) * step
                if not t < d:
                    break  # t grows with k (rounding is monotonic)
                sx = ux * t
                sy = uy * t
                sz = uz * t
                if not (lo[0] <= sx <= hi[0] and lo[1] <= sy <= hi[1]
                        and lo[2] <= sz <= hi[2]):
                    # each coordinate is monotonic in t and the box is
                    # convex: a ray that left it does not come back
                    break
                i = int(np.floor((sx - lo[0]) / vs))
                j = int(np.floor((sy - lo[1]) / vs))
                kz = int(np.floor((sz - lo[2]) / vs)) + z_offset
                if i < nx and j < ny and 0 <= kz < nz:
                    out[(i * ny + j) * nz + kz] = 1


def release_free_space(points: np.ndarray,
                       grid: VoxelGrid,
                       step: float = RELEASE_RAY_STEP,
                       num_threads: Optional[int] = None) -> np.ndarray:
    """Voxels holding one of the release's free-space samples.

    Rays from the sensor at the origin of the points' frame: samples at
    ``t = k·step`` for ``k = 0, 1, …`` while ``t < |p| - step`` (the sensor's
    own voxel included), kept and indexed like points
    (:func:`release_point_voxels`). The per-point norm and direction come
    from torch, as in the release (its norm is fused multiply-adds), so the
    samples are the release's to the bit on any CPU.

    Args:
        points: ``(N, >=3)`` points.
        grid: Grid geometry.
        step: Sample spacing in metres.
        num_threads: numba threads (``None`` = leave as is).

    Returns:
        uint8 ``[X, Y, Z]``: 1 where a sample fell (occupied voxels too).
    """
    nx, ny, nz = (int(d) for d in grid.dims)
    out = np.zeros(nx * ny * nz, np.uint8)
    xyz = torch.from_numpy(
        np.ascontiguousarray(np.asarray(points)[:, :3], dtype=np.float32))
    if xyz.shape[0]:
        norm = xyz.norm(dim=1)
        dist = norm - step
        dirs = xyz / norm.unsqueeze(1)
        # the release sizes its sample table by the longest ray; a ray
        # whose k-th sample would still pass t < dist beyond it stops there
        dmax = float(torch.nan_to_num(dist, nan=-1.0).max())
        max_steps = 0
        if dmax > 0:
            max_steps = int(
                torch.ceil(torch.tensor(dmax, dtype=torch.float32) /
                           step).item())
        lo, hi, vs = _bounds32(grid)
        set_threads(num_threads)
        _free_kernel(dirs.numpy(), dist.numpy(), max_steps, np.float32(step),
                     lo, hi, vs, nx, ny, nz, int(grid.z_offset), out)
    return out.reshape(nx, ny, nz)


def _majority(flat: np.ndarray, labels: np.ndarray,
              num_classes: int) -> Tuple[np.ndarray, np.ndarray]:
    """Majority class (1..C, ties → smallest) of the voxels with labelled
    points; label 0 (unlabelled) does not vote."""
    voted = labels > 0
    flat, labels = flat[voted], labels[voted]
    voxels, inverse = np.unique(flat, return_inverse=True)
    counts = np.bincount(
        inverse * num_classes + (labels - 1),
        minlength=voxels.size * num_classes).reshape(-1, num_classes)
    return voxels, (counts.argmax(axis=1) + 1).astype(np.uint8)


def release_prior(grid: VoxelGrid,
                  points: np.ndarray,
                  labels: Optional[np.ndarray] = None,
                  free_space: Optional[np.ndarray] = None,
                  num_classes: int = 19) -> np.ndarray:
    """The release's input grid as state ids (0 empty, c class, 20 unknown).

    * ``free_space=None`` (visibility ``'none'``): EMPTY everywhere, voxels
      with a labelled point their majority class, voxels whose points are
      all unlabelled UNKNOWN;
    * with ``free_space`` (visibility ``'dense'``): UNKNOWN everywhere,
      voxels holding a sample EMPTY, then voxels with a labelled point their
      majority class — a class beats free space, a class-less point does not.

    Args:
        grid: Grid geometry.
        points: ``(N, >=3)`` points.
        labels: ``(N,)`` train ids (0 unlabelled, 1..C), or None for the
            release's semantics ``'none'`` (every point class 1).
        free_space: uint8 ``[X, Y, Z]`` from :func:`release_free_space`.
        num_classes: C.

    Returns:
        uint8 ``[X, Y, Z]`` state ids; :func:`release_values` gives the
        release's own values (20 → 255).
    """
    flat, keep = release_point_voxels(points, grid)
    if labels is None:
        voxels = np.unique(flat)
        classes = np.ones(voxels.size, np.uint8)
    else:
        labels = np.asarray(labels)
        if labels.shape != (len(keep), ):
            raise ValueError(f'{labels.shape[0]} labels for '
                             f'{len(keep)} points')
        lab = labels[keep].astype(np.int64)
        if lab.size and (lab.min() < 0 or lab.max() > num_classes):
            raise ValueError(f'labels must lie in 0..{num_classes}, got '
                             f'{lab.min()}..{lab.max()}')
        voxels, classes = _majority(flat, lab, num_classes)
    if free_space is None:
        prior = np.full(grid.num_voxels, RELEASE_EMPTY, np.uint8)
        prior[flat] = RELEASE_UNKNOWN
    else:
        prior = np.where(
            np.asarray(free_space).reshape(-1) > 0, RELEASE_EMPTY,
            RELEASE_UNKNOWN).astype(np.uint8)
    prior[voxels] = classes
    return prior.reshape(grid.dims)


def release_values(prior: np.ndarray) -> np.ndarray:
    """State ids → the values of the release's grids (UNKNOWN 20 → 255)."""
    out = np.asarray(prior).astype(np.uint8, copy=True)
    out[out == RELEASE_UNKNOWN] = 255
    return out
