"""Headless SSC pictures: scan | prior | prediction | GT in one PNG.

:mod:`.colors` (palette, prior-state and height colours), :mod:`.scene`
(backend-independent panels), :mod:`.geometry` (visible cube faces),
:mod:`.render_open3d` (3-D voxel cubes, offscreen) and
:mod:`.render_matplotlib` (renderer-free bird's-eye view + slice),
:mod:`.compose` (tiles, titles, legend), :mod:`.ply` (``.ply`` export),
:mod:`.visualizer` (:func:`render_ssc`, the mmengine
:class:`SSCLocalVisualizer`) and :mod:`.html_viewer` (the offline HTML
viewer). See docs/visualization.md.
"""
from .colors import (EMPTY_COLOR, OCCUPIED_COLOR, UNKNOWN_COLOR,
                     infer_prior_states, label_colors, prior_colors,
                     prior_state_lut)
from .compose import compose_panels, composite_size, save_png
from .html_viewer import (ViewerLayer, label_layer, prior_layer,
                          write_html_viewer)
from .ply import export_panels_ply, write_ply
from .render_open3d import open3d_status, reset_open3d_status
from .scene import Panel, labels_panel, legend_entries, prior_panel, scan_panel
from .visualizer import (BACKENDS, PANEL_NAMES, SSCLocalVisualizer,
                         build_panels, render_panels, render_ssc,
                         resolve_backend, sample_to_arrays)

__all__ = [
    'EMPTY_COLOR', 'OCCUPIED_COLOR', 'UNKNOWN_COLOR', 'infer_prior_states',
    'label_colors', 'prior_colors', 'prior_state_lut', 'compose_panels',
    'composite_size', 'save_png', 'export_panels_ply', 'write_ply',
    'open3d_status', 'reset_open3d_status', 'Panel', 'labels_panel',
    'legend_entries', 'prior_panel', 'scan_panel', 'BACKENDS', 'PANEL_NAMES',
    'SSCLocalVisualizer', 'build_panels', 'render_panels', 'render_ssc',
    'resolve_backend', 'sample_to_arrays', 'ViewerLayer', 'label_layer',
    'prior_layer', 'write_html_viewer'
]
