"""Tile panel images with titles and a legend into one picture (matplotlib).

:func:`compose_panels` draws on matplotlib's Agg canvas (no pyplot, no
display) at an exact pixel size, ``ncols * panel_width`` wide and ``nrows *
(title + panel_height) + header + legend`` high (:func:`composite_size`);
:func:`save_png` writes the picture atomically.
"""
import io
import math
from typing import Optional, Sequence, Tuple

import numpy as np

from ..fileio import atomic_write_bytes

__all__ = ['compose_panels', 'save_png', 'composite_size']

TITLE_PX = 26
HEADER_PX = 30
LEGEND_ROW_PX = 22
LEGEND_PAD_PX = 10


def _legend_layout(n_entries: int,
                   width: int,
                   entry_px: int = 150) -> Tuple[int, int]:
    """``(ncol, nrows)`` of a legend with ``n_entries`` in ``width`` px."""
    if n_entries == 0:
        return 0, 0
    ncol = max(1, min(n_entries, width // entry_px))
    return ncol, int(math.ceil(n_entries / ncol))


def composite_size(n_panels: int,
                   panel_size: Sequence[int],
                   n_legend: int = 0,
                   ncols: Optional[int] = None,
                   header: bool = False) -> Tuple[int, int]:
    """``(width, height)`` in pixels of :func:`compose_panels`' result."""
    pw, ph = (int(s) for s in panel_size)
    ncols = int(ncols or max(1, n_panels))
    nrows = int(math.ceil(max(1, n_panels) / ncols))
    width = ncols * pw
    _, lrows = _legend_layout(n_legend, width)
    height = (
        nrows * (ph + TITLE_PX) + (HEADER_PX if header else 0) +
        (lrows * LEGEND_ROW_PX + 2 * LEGEND_PAD_PX if lrows else 0))
    return width, height


def compose_panels(images: Sequence[np.ndarray],
                   titles: Sequence[str],
                   legend: Sequence[Tuple[str, Tuple[int, int, int]]] = (),
                   ncols: Optional[int] = None,
                   header: Optional[str] = None,
                   dpi: int = 100) -> np.ndarray:
    """One RGB picture: panels in a grid, a title over each, a legend below.

    Args:
        images: uint8 RGB ``(H, W, 3)`` panels, all the same size.
        titles: One title per panel.
        legend: ``(name, rgb)`` swatches.
        ncols: Panels per row (default: all in one row).
        header: Optional line of text above everything.
        dpi: Figure dpi (only affects font size in pixels).

    Returns:
        np.ndarray: uint8 RGB ``(height, width, 3)`` of
        :func:`composite_size`.

    Raises:
        ValueError: no panels, unequal panel sizes or title count mismatch.

    Examples:
        >>> img = compose_panels([np.zeros((40, 60, 3), np.uint8)] * 2,
        ...                      ['a', 'b'], [('car', (100, 150, 245))])
        >>> img.shape[1], img.dtype.name
        (120, 'uint8')
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    if not len(images):
        raise ValueError('compose_panels needs at least one panel image')
    if len(titles) != len(images):
        raise ValueError(f'{len(images)} panels but {len(titles)} titles')
    ph, pw = images[0].shape[:2]
    for im in images:
        if im.shape[:2] != (ph, pw) or im.ndim != 3 or im.shape[2] != 3:
            raise ValueError(f'panel images must all be ({ph}, {pw}, 3), '
                             f'got {im.shape}')
    n = len(images)
    ncols = int(ncols or n)
    width, height = composite_size(n, (pw, ph), len(legend), ncols, header
                                   is not None)
    fig = Figure(
        figsize=(width / dpi, height / dpi), dpi=dpi, facecolor='white')
    canvas = FigureCanvasAgg(fig)
    top = height
    if header is not None:
        fig.text(
            0.5, (top - HEADER_PX / 2) / height,
            header,
            ha='center',
            va='center',
            fontsize=12,
            weight='bold')
        top -= HEADER_PX
    for i, (im, title) in enumerate(zip(images, titles)):
        r, c = divmod(i, ncols)
        y_title = top - r * (ph + TITLE_PX)
        fig.text(
            (c + 0.5) * pw / width, (y_title - TITLE_PX / 2) / height,
            title,
            ha='center',
            va='center',
            fontsize=11)
        ax = fig.add_axes([
            c * pw / width, (y_title - TITLE_PX - ph) / height, pw / width,
            ph / height
        ])
        ax.imshow(im, interpolation='nearest', aspect='auto')
        ax.set_axis_off()
    if legend:
        ncol, lrows = _legend_layout(len(legend), width)
        lh = lrows * LEGEND_ROW_PX + 2 * LEGEND_PAD_PX
        ax = fig.add_axes([0, 0, 1, lh / height])
        ax.set_axis_off()
        handles = [
            Patch(
                facecolor=np.asarray(rgb) / 255.0,
                edgecolor='black',
                linewidth=0.5,
                label=name) for name, rgb in legend
        ]
        ax.legend(
            handles=handles,
            loc='center',
            ncol=ncol,
            frameon=False,
            fontsize=9,
            handlelength=1.4,
            columnspacing=1.2,
            labelspacing=0.35,
            borderaxespad=0.0)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3])


def save_png(path: str, image: np.ndarray) -> None:
    """Write a uint8 RGB image as PNG, atomically (parents created).

    Raises:
        ValueError: not an ``(H, W, 3)`` uint8 image.
    """
    from PIL import Image
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f'{path}: expected a uint8 (H, W, 3) image, got '
                         f'{image.dtype} {image.shape}')
    buf = io.BytesIO()
    Image.fromarray(image, 'RGB').save(buf, format='PNG', optimize=True)
    atomic_write_bytes(path, buf.getvalue())
