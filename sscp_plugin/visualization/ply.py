"""``.ply`` export of SSC panels (binary, atomic, no extra dependency).

:func:`write_ply` is a small writer of our own (binary little-endian PLY
1.0 that open3d, MeshLab, CloudCompare and Blender read), writing through
:func:`sscp_plugin.fileio.atomic_write_bytes`; :func:`export_panels_ply`
writes a picture's panels as voxel centres (``'points'``) or visible cube
faces (``'cubes'``). The modes:
docs/visualization.md#one-frame-toolsvisualizepy.
"""
import os.path as osp
from typing import List, Optional, Sequence

import numpy as np

from ..fileio import atomic_write_bytes
from .geometry import voxel_surface_mesh
from .scene import Panel

__all__ = ['write_ply', 'panel_geometry', 'export_panels_ply', 'PLY_MODES']

PLY_MODES = ('points', 'cubes')


def write_ply(path: str,
              vertices: np.ndarray,
              colors: Optional[np.ndarray] = None,
              triangles: Optional[np.ndarray] = None) -> None:
    """Write a binary little-endian PLY atomically.

    Per vertex ``float x, y, z; uchar red, green, blue``, per face (with
    ``triangles``) ``list uchar int vertex_indices``.

    Args:
        path: Output file (parents are created).
        vertices: ``(N, 3)`` coordinates (stored as float32).
        colors: ``(N, 3)`` uint8 RGB per vertex, or None.
        triangles: ``(F, 3)`` vertex indices, or None for a point set.

    Raises:
        ValueError: inconsistent shapes or indices out of range.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), 'p.ply')
        >>> write_ply(path, np.zeros((2, 3)), np.full((2, 3), 255, np.uint8))
        >>> open(path, 'rb').read(16)
        b'ply\\nformat binar'
    """
    vertices = np.asarray(vertices)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f'{path}: vertices must be (N, 3), got '
                         f'{vertices.shape}')
    n = len(vertices)
    fields = [('x', '<f4'), ('y', '<f4'), ('z', '<f4')]
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != (n, 3):
            raise ValueError(f'{path}: colors must be ({n}, 3), got '
                             f'{colors.shape}')
        if colors.dtype != np.uint8:
            raise ValueError(f'{path}: colors must be uint8, got '
                             f'{colors.dtype}')
        fields += [('red', 'u1'), ('green', 'u1'), ('blue', 'u1')]
    vert = np.empty(n, dtype=fields)
    for a, name in enumerate('xyz'):
        vert[name] = vertices[:, a]
    if colors is not None:
        for a, name in enumerate(('red', 'green', 'blue')):
            vert[name] = colors[:, a]
    header = [
        'ply', 'format binary_little_endian 1.0',
        'comment written by sscp_plugin.visualization', f'element vertex {n}',
        'property float x', 'property float y', 'property float z'
    ]
    if colors is not None:
        header += [
            'property uchar red', 'property uchar green', 'property uchar blue'
        ]
    body = [vert.tobytes()]
    if triangles is not None:
        triangles = np.asarray(triangles)
        if triangles.ndim != 2 or triangles.shape[1] != 3:
            raise ValueError(f'{path}: triangles must be (F, 3), got '
                             f'{triangles.shape}')
        if triangles.size and (triangles.min() < 0 or triangles.max() >= n):
            raise ValueError(f'{path}: triangle indices must lie in '
                             f'0..{n - 1}')
        face = np.empty(
            len(triangles), dtype=[('n', 'u1'), ('v', '<i4', (3, ))])
        face['n'] = 3
        face['v'] = triangles
        header += [
            f'element face {len(triangles)}',
            'property list uchar int vertex_indices'
        ]
        body.append(face.tobytes())
    header.append('end_header')
    atomic_write_bytes(path, ('\n'.join(header) + '\n').encode('ascii') +
                       b''.join(body))


def panel_geometry(panel: Panel, mode: str = 'points'):
    """``(vertices, colors, triangles_or_None)`` of a panel's export."""
    if mode not in PLY_MODES:
        raise ValueError(f'ply mode must be one of {PLY_MODES}, got {mode!r}')
    if panel.kind == 'points':
        xyz, _ = panel.points_in_grid()
        return xyz, panel.point_colors(xyz), None
    solid = panel.solid_mask()
    if mode == 'cubes':
        v, t, c = voxel_surface_mesh(
            solid,
            panel.grid_colors(),
            panel.grid,
            cull_bottom=False,
            shading=False)
        return v, c, t
    dots = panel.dot_mask()
    drawn = solid if dots is None else (solid | dots)
    idx = np.argwhere(drawn)
    return panel.grid.voxel_centers(idx), panel.voxel_colors(idx), None


def export_panels_ply(panels: Sequence[Panel],
                      out_dir: str,
                      stem: str,
                      mode: str = 'points') -> List[str]:
    """Write ``out_dir/<stem>_<panel.name>.ply`` for every panel.

    Args:
        panels: The picture's panels.
        out_dir: Output directory (created).
        stem: File name prefix, e.g. ``'08_000000'``.
        mode: ``'points'``: one vertex per drawn voxel at its metric centre
            (the panel's solid voxels and the prior's EMPTY dots; UNKNOWN
            voxels are left out); ``'cubes'``: the visible faces of the
            solid voxels (:func:`~sscp_plugin.visualization.geometry.
            voxel_surface_mesh`, no baked shading, bottom faces kept), a
            closed surface for mesh viewers. A scan panel is always its
            points inside the grid, coloured by height.

    Returns:
        list: The paths written.
    """
    paths = []
    for panel in panels:
        v, c, t = panel_geometry(panel, mode)
        path = osp.join(out_dir, f'{stem}_{panel.name}.ply')
        write_ply(path, v, c, t)
        paths.append(path)
    return paths
