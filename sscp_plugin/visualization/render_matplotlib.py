"""Renderer-free panel images: bird's-eye view + a vertical slice (numpy).

Works everywhere (no GPU, no Vulkan/EGL): every pixel is computed with
vectorised numpy and matplotlib only composes the picture afterwards.
:func:`bev_image` shows each column's top-most solid voxel shaded by height
(forward = up, the sensor at the bottom centre), :func:`side_slice_image`
the vertical x-z plane through the sensor's row, where the prior's EMPTY
fan and UNKNOWN shadows are visible; :func:`render_panel_matplotlib` stacks
them on a panel canvas.
"""
from typing import Optional, Sequence, Tuple

import numpy as np

from .colors import EMPTY_COLOR, shade
from .scene import Panel

__all__ = [
    'bev_image', 'side_slice_image', 'render_panel_matplotlib',
    'resize_nearest', 'top_index'
]


def top_index(mask: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """``(has, k)`` per ``[x, y]`` column: any voxel set, index of the
    highest one (0 where none)."""
    mask = np.asarray(mask, dtype=bool)
    nz = mask.shape[2]
    has = mask.any(axis=2)
    k = nz - 1 - np.argmax(mask[:, :, ::-1], axis=2)
    return has, np.where(has, k, 0)


def _to_image(xy: np.ndarray) -> np.ndarray:
    """``[x, y, ...]`` → image rows = far x first, columns = +y first."""
    return np.ascontiguousarray(xy[::-1, ::-1])


def bev_image(panel: Panel) -> np.ndarray:
    """uint8 RGB ``(X, Y, 3)`` bird's-eye view of a panel.

    Forward = up, left = left, the sensor at the bottom centre. Each column
    shows its top-most *solid* voxel, shaded by height (``0.6 + 0.4 (k + 1)
    / Z``: low voxels darker); a column without one shows the prior's EMPTY
    colour when it holds an EMPTY voxel, else the panel canvas (white;
    UNKNOWN dark grey for a prior). A scan column shows its highest point
    in the height colour map.

    Examples:
        >>> from sscp_plugin.core.grid import VoxelGrid
        >>> from sscp_plugin.visualization.scene import labels_panel
        >>> lab = np.zeros((4, 6, 2), np.uint8); lab[0, 0, 1] = 9  # near right
        >>> img = bev_image(labels_panel(lab, VoxelGrid(dims=(4, 6, 2)), 'gt'))
        >>> img.shape, img[3, 5].tolist()           # bottom row, right column
        ((4, 6, 3), [255, 0, 255])
    """
    nx, ny, nz = panel.grid.dims
    img = np.empty((nx, ny, 3), dtype=np.uint8)
    img[:] = panel.canvas_color
    if panel.kind == 'points':
        xyz, idx = panel.points_in_grid()
        if len(xyz):
            flat = idx[:, 0] * ny + idx[:, 1]
            order = np.lexsort((xyz[:, 2], flat))  # by column, then height
            flat, xyz = flat[order], xyz[order]
            last = np.r_[flat[1:] != flat[:-1], True]  # highest per column
            colors = panel.point_colors(xyz[last])
            img.reshape(-1, 3)[flat[last]] = colors
        return _to_image(img)
    solid = panel.solid_mask()
    has, k = top_index(solid)
    dots = panel.dot_mask()
    if dots is not None:
        img[dots.any(axis=2) & ~has] = EMPTY_COLOR
    ii, jj = np.nonzero(has)
    if len(ii):
        kk = k[ii, jj]
        rgb = panel.voxel_colors(np.stack([ii, jj, kk], axis=1))
        img[ii, jj] = shade(rgb, 0.6 + 0.4 * (kk + 1) / nz)
    return _to_image(img)


def side_slice_image(panel: Panel, row: Optional[int] = None) -> np.ndarray:
    """uint8 RGB ``(Z, X, 3)`` slice ``y = row`` (default: the sensor's
    row, clipped to the grid): forward = right, up = up, every voxel in its
    own colour."""
    nx, ny, nz = panel.grid.dims
    if row is None:
        row = int(np.floor(panel.grid.sensor_voxel()[1]))
    row = int(np.clip(row, 0, ny - 1))
    if panel.kind == 'points':
        img = np.empty((nx, nz, 3), dtype=np.uint8)
        img[:] = panel.canvas_color
        xyz, idx = panel.points_in_grid()
        sel = idx[:, 1] == row
        if sel.any():
            img[idx[sel, 0], idx[sel, 2]] = panel.point_colors(xyz[sel])
    else:
        img = panel.grid_colors()[:, row]  # (X, Z, 3)
    return np.ascontiguousarray(img.transpose(1, 0, 2)[::-1])


def resize_nearest(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-neighbour resize of an ``(H, W, C)`` image."""
    h, w = img.shape[:2]
    rows = np.minimum((np.arange(height) + 0.5) * h / height, h - 1)
    cols = np.minimum((np.arange(width) + 0.5) * w / width, w - 1)
    return img[rows.astype(np.int64)][:, cols.astype(np.int64)]


def render_panel_matplotlib(
    panel: Panel,
    size: Sequence[int] = (480, 400),
    side_view: bool = True,
    gap: int = 6,
    background=(255, 255, 255)) -> np.ndarray:
    """The panel's BEV (and slice below it) centred on a ``size`` canvas.

    Args:
        panel: What to draw.
        size: ``(width, height)`` of the result in pixels.
        side_view: Add the vertical slice under the BEV.
        gap: Pixels between BEV and slice.
        background: Canvas colour around the views.

    Returns:
        np.ndarray: uint8 RGB ``(height, width, 3)``.
    """
    width, height = (int(s) for s in size)
    canvas = np.empty((height, width, 3), dtype=np.uint8)
    canvas[:] = background
    bev = bev_image(panel)
    nx, ny, nz = panel.grid.dims
    # BEV: nx rows x ny cols; slice: nz rows x nx cols; square voxels of
    # s pixels in both.
    slice_img = side_slice_image(panel) if side_view else None
    if slice_img is not None:
        s = min(width / max(ny, nx), (height - gap) / (nx + nz))
    else:
        s = min(width / ny, height / nx)
    s = max(s, 1e-3)
    bh, bw = max(1, int(round(nx * s))), max(1, int(round(ny * s)))
    total = bh + (gap + max(1, int(round(nz * s))) if side_view else 0)
    top = max(0, (height - total) // 2)
    left = max(0, (width - bw) // 2)
    canvas[top:top + bh,
           left:left + bw] = resize_nearest(bev, bh,
                                            bw)[:height - top, :width - left]
    if slice_img is not None:
        sh, sw = max(1, int(round(nz * s))), max(1, int(round(nx * s)))
        y0 = top + bh + gap
        x0 = max(0, (width - sw) // 2)
        if y0 < height:
            part = resize_nearest(slice_img, sh, sw)[:height - y0, :width - x0]
            canvas[y0:y0 + part.shape[0], x0:x0 + part.shape[1]] = part
    return canvas
