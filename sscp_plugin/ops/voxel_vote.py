"""Per-voxel majority vote and assembly of the prior state grid ``V``.

:func:`majority_vote` votes the labelled points of every occupied voxel
(ties go to the smallest class id; unlabelled points do not vote) and
:func:`build_prior` assembles the state ids of
:mod:`sscp_plugin.core.prior_states` (re-exported here): a class for voted
voxels, EMPTY where the visibility grid is 1, UNKNOWN elsewhere (class-less
occupied voxels included). The rules: docs/priors.md#the-transforms.
"""
import math
from typing import Optional, Sequence

import numpy as np
from numba import njit

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.prior_states import (BASELINE_OCCUPIED, BASELINE_UNKNOWN,
                                 GEOMETRY_EMPTY, GEOMETRY_OCCUPIED,
                                 GEOMETRY_UNKNOWN, SEMANTIC_EMPTY,
                                 SEMANTIC_UNKNOWN, VISIBILITY_EMPTY,
                                 VISIBILITY_OCCUPIED, VISIBILITY_UNKNOWN,
                                 PriorStates, num_prior_states, prior_states)
from .raycast import _check_points, _grid_arrays, occupancy_from_points

__all__ = [
    'build_prior', 'majority_vote', 'prior_to_onehot', 'PriorStates',
    'prior_states', 'num_prior_states', 'SEMANTIC_EMPTY', 'SEMANTIC_UNKNOWN',
    'GEOMETRY_OCCUPIED', 'GEOMETRY_EMPTY', 'GEOMETRY_UNKNOWN',
    'BASELINE_OCCUPIED', 'BASELINE_UNKNOWN'
]


@njit(cache=True)
def _lut_apply(src_flat, lut, out_flat):
    for v in range(src_flat.shape[0]):
        out_flat[v] = lut[src_flat[v]]


@njit(cache=True)
def _vote_kernel(points, labels, origin, mn, vs, dims, zlim, z_offset,
                 num_classes, vis_flat, use_vis, slot, out_flat,
                 unknown_state):
    """Majority vote of the labelled points of every occupied voxel.

    ``slot`` is a zeroed int32 array of the grid size (scratch; slot + 1 of
    each touched voxel). Writes the state of every voxel holding a valid
    return (and, with ``use_vis``, lying in an occupied visibility voxel).
    """
    nx, ny, nz = dims[0], dims[1], dims[2]
    n = points.shape[0]
    pslot = np.full(n, -1, dtype=np.int64)
    vox = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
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
        v = (int(fx) * ny + int(fy)) * nz + int(fz)
        if use_vis and vis_flat[v] != 2:
            continue
        s = slot[v]
        if s == 0:
            vox[m] = v
            m += 1
            s = m
            slot[v] = s
        pslot[i] = s - 1
    counts = np.zeros((m, num_classes + 1), dtype=np.int32)
    for i in range(n):
        s = pslot[i]
        if s >= 0:
            counts[s, labels[i]] += 1
    for s in range(m):
        best = 0
        bc = 0
        for c in range(1, num_classes + 1):
            if counts[s, c] > bc:  # strict: ties keep the smaller id
                bc = counts[s, c]
                best = c
        out_flat[vox[s]] = unknown_state if best == 0 else best - 1
    return m


def _check_labels(labels: np.ndarray, n: int, num_classes: int) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 1 or labels.shape[0] != n:
        raise ValueError(f"'pts_semantic_mask' has shape {labels.shape}; "
                         f'expected ({n},), one label per point')
    if labels.dtype.kind not in 'iub':
        raise ValueError(f"'pts_semantic_mask' must hold integer train ids, "
                         f'got dtype {labels.dtype}')
    if labels.size and (labels.min() < 0 or labels.max() > num_classes):
        raise ValueError(f"'pts_semantic_mask' values must be train ids in "
                         f'0..{num_classes} (0 = unlabelled), got range '
                         f'[{labels.min()}, {labels.max()}]')
    return np.ascontiguousarray(labels, dtype=np.int64)


def majority_vote(points: np.ndarray,
                  labels: np.ndarray,
                  grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                  num_classes: int = 19,
                  origin: Sequence[float] = (0.0, 0.0, 0.0),
                  visibility: Optional[np.ndarray] = None) -> np.ndarray:
    """Per-voxel majority class of labelled points.

    Args:
        points: (N, >=3) array, velodyne frame.
        labels: (N,) train ids 0..C (0 = unlabelled, does not vote).
        grid: Grid geometry (``z_offset`` honoured).
        num_classes: C.
        origin: Sensor position (zero-range points are dropped).
        visibility: Optional visibility grid; only its occupied voxels vote.

    Returns:
        np.ndarray: uint8 ``[x, y, z]`` train id of the winner (ties →
        smallest id) for occupied voxels, 0 for voxels with no labelled
        point or no point at all.

    Examples:
        >>> g = VoxelGrid((0., 0., 0.), 1.0, (1, 1, 1))
        >>> majority_vote(np.array([[.5, .5, .5], [.6, .5, .5]]),
        ...               np.array([7, 4]), g).item()
        4
    """
    pri = build_prior(
        grid,
        points,
        labels,
        visibility=visibility,
        semantic=True,
        num_classes=num_classes,
        origin=origin)
    out = np.where(pri < num_classes, pri + 1, 0)
    return out.astype(np.uint8)


def build_prior(grid: VoxelGrid,
                points: Optional[np.ndarray] = None,
                labels: Optional[np.ndarray] = None,
                visibility: Optional[np.ndarray] = None,
                semantic: bool = True,
                num_classes: int = 19,
                origin: Sequence[float] = (0.0, 0.0, 0.0),
                use_empty: Optional[bool] = None) -> np.ndarray:
    """Assemble the uint8 prior state grid (index encoding).

    A voxel is occupied iff it holds a valid return (finite, non-zero range,
    in-grid); with a visibility grid, iff ``visibility == 2`` (the same
    set). With semantics an occupied voxel takes the majority vote of its
    labelled points (train ids 1..C; 0 does not vote; ties go to the
    smallest class id), and one whose points are all unlabelled gets
    UNKNOWN. EMPTY where ``visibility == 1`` (never without visibility);
    UNKNOWN everywhere else.

    Args:
        grid: Grid geometry (``z_offset`` honoured).
        points: (N, >=3) array; needed with semantics or without
            ``visibility``.
        labels: (N,) train ids 0..C; needed with semantics.
        visibility: uint8 visibility grid (0 unknown, 1 empty, 2 occupied);
            ``None`` = no visibility prior. When given, its occupied voxels
            are the occupancy (no re-voxelization).
        semantic: Semantic prior on.
        num_classes: C.
        origin: Sensor position (zero-range points are not returns).
        use_empty: Whether the layout has the visibility prior (EMPTY from
            ``visibility == 1``). Defaults to ``visibility is not None``;
            ``False`` with a ``visibility`` grid uses that grid only for its
            occupied voxels (the no-visibility layouts).

    Returns:
        np.ndarray: uint8 ``[x, y, z]`` state ids (see
        :mod:`sscp_plugin.core.prior_states`).

    Raises:
        ValueError: missing or misshapen inputs, labels outside 0..C.

    Examples:
        >>> g = VoxelGrid((0., 0., 0.), 1.0, (3, 1, 1))
        >>> vis = np.array([1, 2, 0], np.uint8).reshape(3, 1, 1)
        >>> build_prior(g, visibility=vis, semantic=False).ravel().tolist()
        [1, 0, 2]
        >>> g = VoxelGrid((0., 0., 0.), 1.0, (2, 1, 1))
        >>> pts = np.array([[0.5, 0.5, 0.5], [0.6, 0.5, 0.5], [0.7, 0.5, 0.5]])
        >>> build_prior(g, pts, labels=np.array([3, 2, 3])).ravel().tolist()
        [2, 20]
    """
    if use_empty is None:
        use_empty = visibility is not None
    if use_empty and visibility is None:
        raise ValueError('the visibility prior needs a visibility grid '
                         '(add RaycastVisibility before BuildPriorTensor)')
    states = prior_states(semantic, use_empty, num_classes)
    nv = grid.num_voxels
    out = np.empty(nv, dtype=np.uint8)
    if visibility is not None:
        vis = np.ascontiguousarray(visibility, dtype=np.uint8)
        if vis.shape != tuple(grid.dims):
            raise ValueError(f"'visibility' has shape {vis.shape}, expected "
                             f'the grid shape {tuple(grid.dims)}')
        if vis.size and vis.max() > VISIBILITY_OCCUPIED:
            raise ValueError("'visibility' values must be 0 (unknown), 1 "
                             f'(empty) or 2 (occupied), got max {vis.max()}')
        lut = np.empty(3, dtype=np.uint8)
        lut[VISIBILITY_UNKNOWN] = states.unknown
        lut[VISIBILITY_EMPTY] = states.empty if use_empty else states.unknown
        lut[VISIBILITY_OCCUPIED] = (
            states.unknown if semantic else states.occupied)
        _lut_apply(vis.reshape(-1), lut, out)
        if not semantic:
            return out.reshape(grid.dims)
    else:
        vis = None
        out[:] = states.unknown
    if points is None:
        raise ValueError("the prior needs 'points' (semantics or occupancy "
                         'without a visibility grid)')
    points = _check_points(points)
    if not semantic:
        occ = occupancy_from_points(points, grid, origin).reshape(-1)
        out[occ] = states.occupied
        return out.reshape(grid.dims)
    if labels is None:
        raise ValueError("the semantic prior needs 'pts_semantic_mask' "
                         '(add LoadPseudoLabels before BuildPriorTensor)')
    labels = _check_labels(labels, points.shape[0], num_classes)
    mn, dims, _, zlim = _grid_arrays(grid)
    slot = np.zeros(nv, dtype=np.int32)  # calloc: only touched pages cost
    _vote_kernel(points, labels, np.asarray(origin, dtype=np.float64), mn,
                 float(grid.voxel_size), dims, zlim, float(grid.z_offset),
                 int(num_classes),
                 vis.reshape(-1) if vis is not None else np.zeros(1, np.uint8),
                 vis is not None, slot, out, np.uint8(states.unknown))
    return out.reshape(grid.dims)


def prior_to_onehot(prior: np.ndarray, num_states: int) -> np.ndarray:
    """One-hot float32 expansion ``(S, X, Y, Z)`` of an index prior.

    Args:
        prior: uint8 ``[x, y, z]`` state ids.
        num_states: S (channel order = state order).

    Returns:
        np.ndarray: float32 ``(S, X, Y, Z)``.

    Raises:
        ValueError: a state id ``>= num_states``.

    Examples:
        >>> oh = prior_to_onehot(np.array([[[1]]], np.uint8), 2)
        >>> oh[:, 0, 0, 0].tolist()
        [0.0, 1.0]
    """
    prior = np.asarray(prior)
    if prior.size and int(prior.max()) >= num_states:
        raise ValueError(f'prior holds state {int(prior.max())} but '
                         f'num_states is {num_states}')
    flat = prior.reshape(-1).astype(np.int64)
    out = np.zeros((num_states, flat.size), dtype=np.float32)
    out[flat, np.arange(flat.size)] = 1.0
    return out.reshape((num_states, ) + prior.shape)
