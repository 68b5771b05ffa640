"""WaffleIron's input preprocessing, as pure functions.

The official evaluation data path (``datasets/pc_dataset.py`` and
``utils/transforms.py`` of valeoai/WaffleIron, phase ``'val'``/``'test'``),
in its order: :func:`point_features`, then any test-time augmentation,
:func:`voxel_downsample`, :func:`fov_mask`, :func:`projection_cell_indices`,
:func:`neighbor_indices` and :func:`upsample_indices` (back to every point
of the full scan). :func:`preprocess_points` chains the steps after the
augmentation, :func:`preprocess_scan` adds the features, :func:`collate`
pads and stacks scans as the official ``Collate``; :func:`rotate_columns` is
the augmentations' rotation. Shared by the model and the point-label
transform (neither imports the other's internals).
"""
from typing import Dict, Optional, Sequence

import numpy as np
import torch

__all__ = [
    'KITTI_INPUT_FEAT', 'KITTI_FOV_XYZ', 'KITTI_DIM_PROJ', 'KITTI_GRIDS_SIZE',
    'point_features', 'voxel_downsample', 'fov_mask',
    'projection_cell_indices', 'neighbor_indices', 'upsample_indices',
    'rotate_columns', 'preprocess_points', 'preprocess_scan', 'collate'
]

#: Point features of the official SemanticKITTI config (5 channels).
KITTI_INPUT_FEAT = ('intensity', 'xyz', 'radius')
#: Field of view ``(min xyz, max xyz)`` in metres of that config.
KITTI_FOV_XYZ = ((-50, -50, -3), (50, 50, 2))
#: Axis projected out on each plane: z, then y, then x.
KITTI_DIM_PROJ = (2, 1, 0)
#: Grid of each plane: x-y 250 x 250 (0.4 m), x-z and y-z 250 x 12.
KITTI_GRIDS_SIZE = ((250, 250), (250, 12), (250, 12))

#: The two axes kept when projecting out one axis, in increasing order.
_PLANE_AXES = {0: (1, 2), 1: (0, 2), 2: (0, 1)}


def _kdtree(points: np.ndarray):
    # imported here: scipy's import costs ~0.3 s and only this step needs it
    from scipy.spatial import cKDTree
    return cKDTree(points)


def point_features(scan: np.ndarray,
                   input_feat: Sequence[str] = KITTI_INPUT_FEAT) -> np.ndarray:
    """Coordinates followed by the network's input features.

    Args:
        scan: ``[N, 4]`` points ``x, y, z, remission`` (float32 as read
            from a SemanticKITTI ``.bin``).
        input_feat: Feature names, concatenated in this order:
            ``'intensity'`` (column 3 onwards), ``'xyz'``, ``'height'``
            (z) and ``'radius'`` (Euclidean norm of xyz).

    Returns:
        ``[N, 3 + F]`` array in the scan's dtype: columns 0-2 are the
        coordinates used for the geometry (voxels, cells, neighbours),
        columns 3 onwards the network input (``F = 5`` for the KITTI
        features). The two copies of xyz are separate on purpose: the
        official test-time augmentation rotates them independently.

    Raises:
        ValueError: an unknown feature name.
    """
    scan = np.asarray(scan)
    cols = [scan[:, :3]]
    for name in input_feat:
        if name == 'intensity':
            cols.append(scan[:, 3:])
        elif name == 'xyz':
            cols.append(scan[:, :3])
        elif name == 'height':
            cols.append(scan[:, 2:3])
        elif name == 'radius':
            cols.append(np.linalg.norm(scan[:, :3], axis=1, keepdims=True))
        else:
            raise ValueError(f'point_features: unknown feature {name!r} '
                             "(use 'intensity', 'xyz', 'height', 'radius')")
    return np.concatenate(cols, axis=1)


def voxel_downsample(coords: np.ndarray,
                     voxel_size: float = 0.1,
                     order: Optional[np.ndarray] = None) -> np.ndarray:
    """Indices of the points kept by voxel downsampling, one per voxel.

    Voxels are counted from the per-axis minimum of the points:
    ``v = int((p - min) / voxel_size)`` computed in the dtype of
    ``coords`` (float32 for a scan, as the official). In each voxel the
    point that comes **first** in the scan (or in ``order``) is kept, and
    the kept points are returned sorted by their voxel coordinates
    (lexicographically, x first) -- the order ``np.unique(..., axis=0,
    return_index=True)`` gives, which is what the official code uses.

    Args:
        coords: ``[N, >=3]`` points; columns 0-2 are used.
        voxel_size: Voxel edge in metres; ``<= 0`` keeps every point in
            its original order.
        order: Optional permutation of ``range(N)`` applied first (the
            official training data path shuffles the points, so that the
            kept point is random); None at evaluation.

    Returns:
        ``[M]`` int64 indices into ``coords``.
    """
    coords = np.asarray(coords)
    n = coords.shape[0]
    if voxel_size <= 0:
        return np.arange(n)
    perm = np.arange(n) if order is None else np.asarray(order)
    xyz = coords[perm, :3]
    shifted = xyz - xyz.min(0, keepdims=True)
    # a Python float keeps the division in the points' dtype (float32)
    voxels = (shifted / float(voxel_size)).astype(np.int64)
    _, first = np.unique(voxels, axis=0, return_index=True)
    return perm[first].astype(np.int64)


def fov_mask(coords: np.ndarray,
             fov_xyz: Sequence[Sequence[float]],
             eps: float = 1e-4) -> np.ndarray:
    """Points strictly inside the field of view, shrunk by ``eps``.

    Args:
        coords: ``[N, >=3]`` points.
        fov_xyz: ``(min xyz, max xyz)``.
        eps: Margin in metres: ``min + eps < p < max - eps`` on each axis,
            so that no point lands on the last cell of a grid.

    Returns:
        ``[N]`` bool mask.
    """
    keep = np.ones(coords.shape[0], dtype=bool)
    for axis in range(3):
        # Python floats, as the official yaml values: numpy then compares
        # in the dtype of the points (float32 for a scan), which decides
        # the points that lie within float32 rounding of a bound
        lo = float(fov_xyz[0][axis]) + eps
        hi = float(fov_xyz[1][axis]) - eps
        keep &= (coords[:, axis] > lo) & (coords[:, axis] < hi)
    return keep


def projection_cell_indices(coords: np.ndarray,
                            fov_xyz: Sequence[Sequence[float]],
                            dim_proj: Sequence[int],
                            grids_size: Sequence[Sequence[int]]) -> np.ndarray:
    """Cell index of each point on each 2D projection plane.

    Projecting out axis ``d`` leaves the two other axes ``(a, b)`` in
    increasing order. With the plane's grid ``(H, W)`` spanning the field
    of view, the cell resolution is ``(max - min) / (H, W)`` and
    ``q = int((p - min) / res)`` per axis (float64, truncation); the index
    is row-major, ``q_a * W + q_b``.

    Args:
        coords: ``[N, >=3]`` points inside the field of view.
        fov_xyz: ``(min xyz, max xyz)``.
        dim_proj: Axis projected out on each plane.
        grids_size: ``(H, W)`` of each plane.

    Returns:
        ``[P, N]`` int64.

    Raises:
        ValueError: the lists differ in length, or a point falls outside
            a grid (crop with :func:`fov_mask` first).
    """
    if len(dim_proj) != len(grids_size):
        raise ValueError(f'dim_proj has {len(dim_proj)} planes but '
                         f'grids_size has {len(grids_size)}')
    fov = np.asarray(fov_xyz, dtype=np.float64)
    out = []
    for dim, grid in zip(dim_proj, grids_size):
        axes = list(_PLANE_AXES[int(dim)])
        grid = np.asarray(grid, dtype=np.int64)
        res = (fov[1, axes] - fov[0, axes]) / grid
        q = ((coords[:, axes] - fov[0, axes]) / res).astype(np.int64)
        if q.size and (q.min() < 0 or (q >= grid).any()):
            raise ValueError(
                f'projection_cell_indices: points outside the field of view '
                f'{fov.tolist()} on plane {axes} (coords min '
                f'{coords[:, :3].min(0).tolist()}, max '
                f'{coords[:, :3].max(0).tolist()}); crop with fov_mask first')
        out.append(q[:, 0] * grid[1] + q[:, 1])
    return np.stack(out).astype(np.int64) if out else np.zeros(
        (0, coords.shape[0]), np.int64)


def neighbor_indices(coords: np.ndarray,
                     num_neighbors: int = 16) -> np.ndarray:
    """The ``num_neighbors + 1`` nearest points of each point, itself first.

    Args:
        coords: ``[N, >=3]`` points (after downsampling, so no duplicates).
        num_neighbors: ``K``; the embedding uses the ``K`` after the point.

    Returns:
        ``[K + 1, N]`` int64, column ``i`` sorted by distance to point
        ``i`` (exact k-d tree search on xyz with ``scipy.spatial.cKDTree``,
        as the official code, so ties between equidistant neighbours
        resolve the same way; :func:`upsample_indices` too).

    Raises:
        ValueError: fewer than ``K + 1`` points.
    """
    n = coords.shape[0]
    if n <= num_neighbors:
        raise ValueError(f'neighbor_indices: {n} points, need more than '
                         f'num_neighbors={num_neighbors}')
    _, idx = _kdtree(coords[:, :3]).query(coords[:, :3], k=num_neighbors + 1)
    return np.ascontiguousarray(idx.T).astype(np.int64)


def upsample_indices(kept: np.ndarray, full: np.ndarray) -> np.ndarray:
    """For every point of the full scan, its nearest kept point.

    Args:
        kept: ``[M, >=3]`` the downsampled, cropped points (the network's).
        full: ``[N, >=3]`` all points of the scan, those outside the field
            of view included.

    Returns:
        ``[N]`` int64 indices into ``kept``.
    """
    _, idx = _kdtree(kept[:, :3]).query(full[:, :3], k=1)
    return np.asarray(idx, dtype=np.int64)


def preprocess_points(
        points: np.ndarray,
        fov_xyz: Sequence[Sequence[float]] = KITTI_FOV_XYZ,
        dim_proj: Sequence[int] = KITTI_DIM_PROJ,
        grids_size: Sequence[Sequence[int]] = KITTI_GRIDS_SIZE,
        voxel_size: float = 0.1,
        num_neighbors: int = 16,
        order: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
    """Network inputs of one scan from its :func:`point_features` array.

    Args:
        points: ``[N, 3 + F]`` from :func:`point_features` (possibly
            augmented).
        fov_xyz: Field of view.
        dim_proj: Axis projected out on each plane.
        grids_size: Grid of each plane.
        voxel_size: Downsampling voxel (m).
        num_neighbors: ``K`` of the embedding.
        order: Optional point order for the voxel pick (see
            :func:`voxel_downsample`).

    Returns:
        dict with ``feat`` ``[F, M]`` (the points' features, dtype of
        ``points``), ``cell_ind`` ``[P, M]``, ``neighbors_emb``
        ``[K + 1, M]``, ``upsample`` ``[N]`` (into the ``M`` kept points)
        and ``kept`` ``[M]`` (the kept points' indices into ``points``).
    """
    picked = voxel_downsample(points, voxel_size, order)
    kept = picked[fov_mask(points[picked], fov_xyz)]
    pc = points[kept]
    return dict(
        feat=np.ascontiguousarray(pc[:, 3:].T),
        cell_ind=projection_cell_indices(pc, fov_xyz, dim_proj, grids_size),
        neighbors_emb=neighbor_indices(pc, num_neighbors),
        upsample=upsample_indices(pc, points),
        kept=kept)


def preprocess_scan(scan: np.ndarray,
                    input_feat: Sequence[str] = KITTI_INPUT_FEAT,
                    **kwargs) -> Dict[str, np.ndarray]:
    """:func:`point_features` then :func:`preprocess_points`.

    Args:
        scan: ``[N, 4]`` ``x, y, z, remission``.
        input_feat: Feature names.
        **kwargs: Passed to :func:`preprocess_points`.

    Returns:
        See :func:`preprocess_points`.
    """
    return preprocess_points(point_features(scan, input_feat), **kwargs)


def collate(samples: Sequence[Dict[str, np.ndarray]],
            num_points: Optional[int] = None) -> Dict[str, object]:
    """Zero-pad and stack preprocessed scans into network inputs.

    As the official ``Collate``: scans are padded to the largest (or to
    ``num_points``) with zero features, cell 0 of every plane, the last
    padding point as every neighbour, and ``occupied_cells = 0``; padded
    points take no part in the cell averages, and the real points' outputs
    do not depend on them.

    Args:
        samples: Outputs of :func:`preprocess_points`.
        num_points: Pad to this many points (None: the largest scan).

    Returns:
        dict with ``feat`` ``[B, F, N]`` float32, ``cell_ind`` ``[B, P, N]``
        long, ``neighbors_emb`` ``[B, K + 1, N]`` long, ``occupied_cells``
        ``[B, N]`` float32, ``upsample`` (list of ``[N_b]`` long; None
        unless every scan has one: training batches have none) and
        ``num_points`` (list of the real point counts).

    Raises:
        ValueError: a scan has more points than ``num_points``.
    """
    sizes = [s['feat'].shape[1] for s in samples]
    n = max(sizes) if num_points is None else int(num_points)
    if max(sizes) > n:
        raise ValueError(f'collate: a scan has {max(sizes)} points, more '
                         f'than num_points={n}')
    b = len(samples)
    f = samples[0]['feat'].shape[0]
    p = samples[0]['cell_ind'].shape[0]
    k = samples[0]['neighbors_emb'].shape[0]
    feat = torch.zeros((b, f, n), dtype=torch.float32)
    cell_ind = torch.zeros((b, p, n), dtype=torch.long)
    neighbors = torch.full((b, k, n), n - 1, dtype=torch.long)
    occupied = torch.zeros((b, n), dtype=torch.float32)
    for i, (s, m) in enumerate(zip(samples, sizes)):
        feat[i, :, :m] = torch.from_numpy(np.asarray(s['feat'], np.float32))
        cell_ind[i, :, :m] = torch.from_numpy(s['cell_ind'])
        neighbors[i, :, :m] = torch.from_numpy(s['neighbors_emb'])
        occupied[i, :m] = 1.0
    return dict(
        feat=feat,
        cell_ind=cell_ind,
        neighbors_emb=neighbors,
        occupied_cells=occupied,
        upsample=[torch.from_numpy(s['upsample']).long()
                  for s in samples] if all('upsample' in s
                                           for s in samples) else None,
        num_points=sizes)


def rotate_columns(points: np.ndarray, columns: Sequence[int],
                   theta: float) -> None:
    """Rotate two columns of ``points`` in place, counter-clockwise.

    ``[a, b] <- [a, b] @ [[cos t, sin t], [-sin t, cos t]]``, i.e.
    ``a' = a cos t - b sin t``, ``b' = a sin t + b cos t``; the matrix is
    built in the dtype of ``points`` (float32 for a scan), as the official.

    Args:
        points: ``[N, C]`` array, modified in place.
        columns: The two columns ``(a, b)``.
        theta: Angle in radians.
    """
    t = np.asarray(theta, dtype=points.dtype)
    c, s = np.cos(t), np.sin(t)
    rot = np.array([[c, s], [-s, c]], dtype=points.dtype)
    cols = list(columns)
    points[:, cols] = points[:, cols] @ rot
