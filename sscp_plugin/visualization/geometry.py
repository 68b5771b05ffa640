"""Voxel grids as triangle meshes and point sets (numpy, batched).

:func:`voxel_surface_mesh` turns a voxel mask into the *visible* faces of
its cubes only (a face where the neighbouring voxel is not in the mask): a
solid block costs its surface, not 12 triangles per voxel. Each face has
its own four vertices, so it carries a flat, direction-dependent shade
baked into the vertex colours (top faces bright, sides darker): depth cues
with an unlit shader, the same on every (software) renderer. Coordinates
are metric (velodyne frame): voxel ``[i, j, k]`` spans ``min_bound + ([i,
j, k - z_offset] + [0..1]) * voxel_size``.
"""
from typing import Dict, Tuple

import numpy as np

from ..core.grid import VoxelGrid

__all__ = ['voxel_surface_mesh', 'voxel_centers', 'FACE_SHADE']

# Corner offsets of the face of each outward direction, counter-clockwise
# seen from outside (so the triangles (0, 1, 2), (0, 2, 3) face outwards).
_FACES: Dict[Tuple[int, int, int], Tuple[Tuple[int, int, int], ...]] = {
    (1, 0, 0): ((1, 0, 0), (1, 1, 0), (1, 1, 1), (1, 0, 1)),
    (-1, 0, 0): ((0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 1, 0)),
    (0, 1, 0): ((0, 1, 0), (0, 1, 1), (1, 1, 1), (1, 1, 0)),
    (0, -1, 0): ((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1)),
    (0, 0, 1): ((0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)),
    (0, 0, -1): ((0, 0, 0), (0, 1, 0), (1, 1, 0), (1, 0, 0)),
}
#: Brightness factor of each face direction (baked into vertex colours).
FACE_SHADE: Dict[Tuple[int, int, int], float] = {
    (0, 0, 1): 1.0,
    (-1, 0, 0): 0.82,
    (1, 0, 0): 0.62,
    (0, 1, 0): 0.72,
    (0, -1, 0): 0.72,
    (0, 0, -1): 0.5,
}


def _corner_to_metric(corners: np.ndarray, grid: VoxelGrid) -> np.ndarray:
    c = corners.astype(np.float64)
    c[..., 2] -= grid.z_offset
    return np.asarray(grid.min_bound) + c * grid.voxel_size


def voxel_centers(mask: np.ndarray,
                  grid: VoxelGrid) -> Tuple[np.ndarray, np.ndarray]:
    """``(idx, xyz)``: indices and metric centres of the voxels in ``mask``."""
    idx = np.argwhere(np.asarray(mask, dtype=bool))
    return idx, grid.voxel_centers(idx)


def voxel_surface_mesh(
        mask: np.ndarray,
        colors: np.ndarray,
        grid: VoxelGrid,
        cull_bottom: bool = True,
        shading: bool = True) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Visible cube faces of the voxels in ``mask``.

    Args:
        mask: Bool ``[x, y, z]`` grid of the voxels to draw.
        colors: uint8 RGB ``[x, y, z, 3]`` (or ``(N, 3)`` in
            ``np.argwhere(mask)`` order) colour of each voxel.
        grid: Geometry (``voxel_size``, ``min_bound``, ``z_offset``).
        cull_bottom: Drop downward faces (never seen from a camera above).
        shading: Bake :data:`FACE_SHADE` into the vertex colours.

    Returns:
        tuple: ``(vertices (4F, 3) float64, triangles (2F, 3) int32,
        vertex_colors (4F, 3) uint8)``.

    Examples:
        >>> m = np.zeros((3, 3, 3), bool); m[1, 1, 1] = True
        >>> rgb = np.full((3, 3, 3, 3), 200, np.uint8)
        >>> v, t, c = voxel_surface_mesh(m, rgb, VoxelGrid(dims=(3, 3, 3)),
        ...                              cull_bottom=False)
        >>> v.shape, t.shape, c.shape  # 6 faces x 4 corners, 2 triangles each
        ((24, 3), (12, 3), (24, 3))
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 3:
        raise ValueError(f'mask must be a 3-D [x, y, z] grid, got shape '
                         f'{mask.shape}')
    colors = np.asarray(colors)
    if colors.shape == mask.shape + (3, ):

        def voxel_rgb(idx):
            return colors[idx[:, 0], idx[:, 1], idx[:, 2]]
    else:
        n = int(mask.sum())
        if colors.shape != (n, 3):
            raise ValueError(f'colors must be {mask.shape + (3,)} or '
                             f'({n}, 3), got {colors.shape}')
        lookup = np.full(mask.shape, -1, dtype=np.int64)
        lookup[mask] = np.arange(n)

        def voxel_rgb(idx):
            return colors[lookup[idx[:, 0], idx[:, 1], idx[:, 2]]]

    padded = np.pad(mask, 1, constant_values=False)
    verts, tris, cols = [], [], []
    offset = 0
    for direction, corners in _FACES.items():
        if cull_bottom and direction == (0, 0, -1):
            continue
        neighbour = padded[tuple(
            slice(1 + d, padded.shape[a] - 1 + d)
            for a, d in enumerate(direction))]
        idx = np.argwhere(mask & ~neighbour)
        if not len(idx):
            continue
        f = len(idx)
        quad = idx[:, None, :] + np.asarray(corners)[None]  # (F, 4, 3)
        verts.append(_corner_to_metric(quad, grid).reshape(-1, 3))
        base = offset + 4 * np.arange(f, dtype=np.int64)[:, None]
        tris.append(
            np.concatenate([base + [0, 1, 2], base + [0, 2, 3]],
                           axis=1).reshape(-1, 3))
        rgb = voxel_rgb(idx).astype(np.float32)
        if shading:
            rgb = rgb * FACE_SHADE[direction]
        cols.append(
            np.repeat(
                np.clip(np.round(rgb), 0, 255).astype(np.uint8), 4, axis=0))
        offset += 4 * f
    if not verts:
        return (np.zeros((0, 3)), np.zeros(
            (0, 3), np.int32), np.zeros((0, 3), np.uint8))
    return (np.concatenate(verts), np.concatenate(tris).astype(np.int32),
            np.concatenate(cols))
