"""SSC pictures: scan | prior | prediction | GT side by side, headless.

:func:`render_ssc` is the one entry point (``tools/visualize.py``,
:class:`SSCLocalVisualizer`, the ``SSCVisualizationHook``): it builds the
panels of a frame, renders each with the chosen backend (``'open3d'``,
``'matplotlib'`` or ``'auto'``: open3d when its probe succeeds, else
matplotlib with a logged warning saying why), tiles them with titles and a
legend, optionally writes the PNG and ``.ply`` files, and returns the
picture. The backends: docs/visualization.md#renderers.
"""
import logging
import os.path as osp
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from mmengine.logging import print_log
from mmengine.visualization import Visualizer

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI, LabelMap
from ..core.prior_states import PriorStates
from ..fileio import read_scan
from ..registry import VISUALIZERS
from ..utils.arrays import to_numpy
from .colors import as_palette, infer_prior_states
from .compose import compose_panels, save_png
from .ply import PLY_MODES, export_panels_ply
from .render_matplotlib import render_panel_matplotlib
from .scene import (Panel, labels_panel, legend_entries, prior_panel,
                    sample_grid, scan_panel)

__all__ = [
    'BACKENDS', 'PANEL_NAMES', 'resolve_backend', 'build_panels',
    'render_panels', 'render_ssc', 'sample_to_arrays', 'SSCLocalVisualizer',
    'describe_prior'
]

BACKENDS = ('auto', 'open3d', 'matplotlib')
#: Panel keys, in picture order.
PANEL_NAMES = ('scan', 'prior', 'pred', 'gt')
_WARNED: Dict[str, bool] = {}


def resolve_backend(backend: str = 'auto',
                    timeout: Optional[float] = None) -> str:
    """``'open3d'`` or ``'matplotlib'`` for a requested backend.

    Args:
        backend: ``'auto'``, ``'open3d'`` or ``'matplotlib'``.
        timeout: Seconds for the (cached) open3d probe.

    Returns:
        str: The backend to use.

    Raises:
        ValueError: unknown backend.
        RuntimeError: ``'open3d'`` was asked for but cannot render here
            (the message says why and what to install).
    """
    if backend not in BACKENDS:
        raise ValueError(f'backend must be one of {BACKENDS}, got '
                         f'{backend!r}')
    if backend == 'matplotlib':
        return backend
    from .render_open3d import open3d_status
    ok, reason = open3d_status(timeout)
    if ok:
        return 'open3d'
    if backend == 'open3d':
        raise RuntimeError(f"backend='open3d' is not usable: {reason}. Use "
                           "backend='matplotlib' (or 'auto') for the "
                           "bird's-eye-view fallback.")
    if not _WARNED.get(reason):
        _WARNED[reason] = True
        print_log(
            f'SSC visualisation: {reason}; falling back to the '
            "matplotlib bird's-eye view.",
            logger='current',
            level=logging.WARNING)
    return 'matplotlib'


def describe_prior(states: PriorStates) -> str:
    """Short human description of a prior layout."""
    if states.semantic:
        return f'semantic + visibility, {states.num_states} states'
    if states.visibility:
        return 'visibility only, 3 states'
    return 'occupancy only (baseline), 2 states'


def _np(x) -> Optional[np.ndarray]:
    return None if x is None else to_numpy(x)


def build_panels(points=None,
                 prior=None,
                 pred=None,
                 gt=None,
                 *,
                 grid: Optional[VoxelGrid] = None,
                 z_offset: int = 0,
                 num_states: Optional[int] = None,
                 label_map: LabelMap = SEMANTIC_KITTI,
                 palette: Optional[Sequence] = None,
                 class_names: Optional[Sequence[str]] = None,
                 titles: Optional[Mapping[str, str]] = None,
                 hide_unscored: bool = True) -> List[Panel]:
    """The panels of one frame, in the order scan, prior, pred, GT.

    Missing inputs (None) are skipped. The grid geometry is
    ``SEMANTIC_KITTI_GRID`` with the grids' own shape and ``z_offset``.

    Args:
        points: ``(N, >=3)`` scan (velodyne frame), or None.
        prior: uint8 state-id grid ``[x, y, z]``, or None.
        pred: Train-id grid (0 empty, 1..C-1), or None.
        gt: Train-id grid (255 = ignore), or None.
        grid: Explicit geometry (default: see above).
        z_offset: Layer shift of the data (v1.0 voxels: 1).
        num_states: Prior layout (the sample's ``num_states`` metainfo);
            guessed from the prior's values when None.
        label_map: Provides palette and class names unless given.
        palette: ``(C, 3)`` RGB train-id palette.
        class_names: The C train-id names (0 = empty).
        titles: Override panel titles by key (``'scan'``, ``'prior'``,
            ``'pred'``, ``'gt'``).
        hide_unscored: With a GT, hide predicted voxels where the GT is
            255 (never observed / ignored class): the official metric does
            not score them and models fill them arbitrarily.

    Returns:
        list: :class:`~sscp_plugin.visualization.scene.Panel` objects.

    Raises:
        ValueError: grids of different shapes, or bad values (the message
            names the panel).
    """
    palette = as_palette(palette if palette is not None else label_map.palette)
    class_names = tuple(class_names or label_map.class_names)
    grids = {
        k: _np(v)
        for k, v in (('prior', prior), ('pred', pred), ('gt', gt))
        if v is not None
    }
    shapes = {k: tuple(v.shape) for k, v in grids.items()}
    if len(set(shapes.values())) > 1:
        raise ValueError(f'the grids of one picture must have one shape, got '
                         f'{shapes}')
    if grid is None:
        dims = next(iter(shapes.values()), SEMANTIC_KITTI_GRID.dims)
        grid = sample_grid(dims, z_offset)
    titles = dict(titles or {})
    panels = []
    if points is not None:
        panels.append(
            scan_panel(
                _np(points), grid, titles.get('scan',
                                              'scan (colour = height)')))
    if 'prior' in grids:
        states = infer_prior_states(num_states,
                                    len(palette) - 1, grids['prior'])
        panels.append(
            prior_panel(
                grids['prior'], states, grid,
                titles.get('prior', f'prior ({describe_prior(states)})'),
                palette, class_names))
    if 'pred' in grids:
        pred_grid, pred_title = grids['pred'], 'prediction'
        if hide_unscored and 'gt' in grids:
            pred_grid = np.where(grids['gt'] == IGNORE_INDEX, 0, pred_grid)
            pred_title = 'prediction (unscored voxels hidden)'
        panels.append(
            labels_panel(pred_grid, grid, titles.get('pred', pred_title),
                         'pred', palette, class_names))
    if 'gt' in grids:
        panels.append(
            labels_panel(grids['gt'], grid, titles.get('gt', 'ground truth'),
                         'gt', palette, class_names))
    return panels


def render_panels(panels: Sequence[Panel],
                  backend: str = 'auto',
                  panel_size: Sequence[int] = (480, 400),
                  side_view: bool = True) -> Tuple[List[np.ndarray], str]:
    """Render each panel; returns ``(images, backend_used)``."""
    used = resolve_backend(backend)
    if used == 'open3d':
        from .render_open3d import render_panel_open3d
        return [render_panel_open3d(p, panel_size) for p in panels], used
    return [render_panel_matplotlib(p, panel_size, side_view)
            for p in panels], used


def render_ssc(out_file: Optional[str] = None,
               points=None,
               prior=None,
               pred=None,
               gt=None,
               *,
               backend: str = 'auto',
               panel_size: Sequence[int] = (480, 400),
               side_view: bool = True,
               ncols: Optional[int] = None,
               header: Optional[str] = None,
               ply_dir: Optional[str] = None,
               ply_mode: str = 'points',
               ply_stem: Optional[str] = None,
               **panel_kwargs) -> np.ndarray:
    """Render a frame's panels into one picture (and optional files).

    Args:
        out_file: PNG path to write (atomically), or None.
        points, prior, pred, gt: See :func:`build_panels`.
        backend: ``'auto'``, ``'open3d'`` or ``'matplotlib'``.
        panel_size: ``(width, height)`` of every panel in pixels.
        side_view: matplotlib backend: add the vertical slice.
        ncols: Panels per row (default: one row).
        header: Text before the view description in the line above the
            panels (e.g. the frame token).
        ply_dir: Also write ``<ply_dir>/<ply_stem>_<panel>.ply``.
        ply_mode: ``'points'`` or ``'cubes'``.
        ply_stem: File prefix of the ``.ply`` files (default: the PNG's
            stem, else ``'sample'``).
        **panel_kwargs: ``grid``, ``z_offset``, ``num_states``,
            ``label_map``, ``palette``, ``class_names``, ``titles``,
            ``hide_unscored``.

    Returns:
        np.ndarray: The uint8 RGB picture.

    Raises:
        ValueError: nothing to draw, or bad inputs.

    Examples:
        >>> gt = np.zeros((8, 8, 4), np.uint8); gt[:, :, 0] = 9   # road
        >>> img = render_ssc(gt=gt, pred=gt, backend='matplotlib',
        ...                  panel_size=(160, 160))
        >>> img.shape[1]    # two panels of 160 px
        320
    """
    if ply_mode not in PLY_MODES:
        raise ValueError(f'ply_mode must be one of {PLY_MODES}, got '
                         f'{ply_mode!r}')
    panels = build_panels(points, prior, pred, gt, **panel_kwargs)
    if not panels:
        raise ValueError('render_ssc: nothing to draw (no scan, prior, '
                         'prediction or GT given)')
    images, used = render_panels(panels, backend, panel_size, side_view)
    view = ('3-D, seen from behind and above the sensor'
            if used == 'open3d' else "bird's-eye view (forward = up)" +
            (' + x-z slice through the sensor' if side_view else ''))
    header = f'{header}  -  {view}' if header else view
    image = compose_panels(images, [p.title for p in panels],
                           legend_entries(panels), ncols, header)
    if out_file:
        save_png(out_file, image)
    if ply_dir:
        stem = ply_stem or (osp.splitext(osp.basename(out_file))[0]
                            if out_file else 'sample')
        export_panels_ply(panels, ply_dir, stem, ply_mode)
    return image


# --------------------------------------------------------------------------- #
def _meta(sample: Any) -> dict:
    if sample is None:
        return {}
    if hasattr(sample, 'metainfo'):
        return dict(sample.metainfo)
    return {
        k: v
        for k, v in dict(sample).items() if k not in ('gt_ssc', 'pred_ssc')
    }


def _field(sample: Any, key: str):
    if sample is None:
        return None
    if hasattr(sample, 'metainfo'):
        return sample.get(key) if key in sample else None
    return dict(sample).get(key)


def _mirror_points(points: np.ndarray, meta: Mapping,
                   grid: VoxelGrid) -> np.ndarray:
    """Apply the sample's recorded flips (RandomFlipSSC) to file points."""
    out = np.array(points, dtype=np.float32, copy=True)
    for axis, key in ((1, 'flip_y'), (0, 'flip_x')):
        if meta.get(key):
            centre = grid.min_bound[axis] + grid.dims[axis] * \
                grid.voxel_size / 2.0
            out[:, axis] = 2.0 * centre - out[:, axis]
    return out


def sample_to_arrays(data_input: Optional[Mapping] = None,
                     data_sample: Any = None,
                     read_points: bool = True) -> Dict[str, Any]:
    """The arrays of one packed frame, ready for :func:`render_ssc`.

    Args:
        data_input: The frame's ``inputs`` dict (``prior``, maybe
            ``points``), as ``PackSSCInputs`` makes it.
        data_sample: Its :class:`~sscp_plugin.structures.SSCDataSample` (or
            a dict) with ``gt_ssc``/``pred_ssc`` and metainfo.
        read_points: Without ``points`` in the inputs, read the scan from the
            metainfo's ``lidar_path`` (flips recorded by ``RandomFlipSSC``
            are applied; skipped for grids that are not the full grid, e.g.
            crops, which the file's points would not match).

    Returns:
        dict: ``points``, ``prior``, ``pred``, ``gt`` (arrays or None),
        ``z_offset``, ``num_states``, ``token``.
    """
    data_input = dict(data_input or {})
    meta = _meta(data_sample)
    prior = _np(data_input.get('prior'))
    if prior is not None and prior.ndim == 4:  # one-hot (S, X, Y, Z)
        prior = prior.argmax(axis=0).astype(np.uint8)
    gt, pred = _np(_field(data_sample,
                          'gt_ssc')), _np(_field(data_sample, 'pred_ssc'))
    dims = next((a.shape for a in (prior, pred, gt) if a is not None),
                SEMANTIC_KITTI_GRID.dims)
    z_offset = int(meta.get('z_offset') or 0)
    points = _np(data_input.get('points'))
    path = meta.get('lidar_path')
    if points is None and read_points and path:
        if tuple(dims) == tuple(SEMANTIC_KITTI_GRID.dims) and osp.isfile(path):
            points = _mirror_points(
                read_scan(path), meta, sample_grid(dims, z_offset))
        elif tuple(dims) != tuple(SEMANTIC_KITTI_GRID.dims):
            print_log(
                f'SSC visualisation: {meta.get("token", path)}: the '
                f'grid is {tuple(dims)} (a crop?), so the scan of '
                f'{path} is not drawn',
                logger='current',
                level=logging.WARNING)
    token = meta.get('token')
    if token is None and meta.get('sequence') is not None:
        token = f'{meta["sequence"]}/{meta.get("frame_id")}'
    return dict(
        points=points,
        prior=prior,
        pred=pred,
        gt=gt,
        z_offset=z_offset,
        num_states=meta.get('num_states'),
        token=token)


@VISUALIZERS.register_module()
class SSCLocalVisualizer(Visualizer):
    """mmengine ``Visualizer`` drawing SSC frames (scan | prior | pred | GT).

    :meth:`add_datasample` sends a picture to the vis backends
    (``LocalVisBackend``, TensorBoard, ...) or writes it to ``out_file``;
    :meth:`draw_sample` only returns it. The ``SSCVisualizationHook`` (and
    ``tools/visualize.py``) use an instance of their own to write PNGs.

    Args:
        name: Instance name (mmengine ``ManagerMixin``).
        backend: ``'auto'``, ``'open3d'`` or ``'matplotlib'``.
        panel_size: ``(width, height)`` of each panel in pixels.
        side_view: matplotlib backend: add the vertical slice.
        panels: Which panels to draw, from ``('scan', 'prior', 'pred',
            'gt')``.
        ply_mode: ``'points'`` or ``'cubes'`` for ``.ply`` export.
        hide_unscored: Hide predicted voxels where the GT is 255.
        vis_backends: mmengine vis backend configs.
        save_dir: Directory of the vis backends.
        **kwargs: Passed to :class:`mmengine.visualization.Visualizer`.

    Examples:
        >>> import torch
        >>> from sscp_plugin.structures import SSCDataSample
        >>> vis = SSCLocalVisualizer(name='doc', backend='matplotlib',
        ...                          panel_size=(120, 120))
        >>> s = SSCDataSample(metainfo=dict(token='08/000000'))
        >>> s.gt_ssc = torch.zeros(8, 8, 4, dtype=torch.uint8)
        >>> vis.draw_sample(dict(), s).shape[1]
        120
    """

    def __init__(self,
                 name: str = 'visualizer',
                 backend: str = 'auto',
                 panel_size: Sequence[int] = (480, 400),
                 side_view: bool = True,
                 panels: Sequence[str] = PANEL_NAMES,
                 ply_mode: str = 'points',
                 hide_unscored: bool = True,
                 vis_backends: Optional[List[dict]] = None,
                 save_dir: Optional[str] = None,
                 **kwargs) -> None:
        super().__init__(
            name=name, vis_backends=vis_backends, save_dir=save_dir, **kwargs)
        if backend not in BACKENDS:
            raise ValueError(f'backend must be one of {BACKENDS}, got '
                             f'{backend!r}')
        bad = [p for p in panels if p not in PANEL_NAMES]
        if bad:
            raise ValueError(f'unknown panels {bad}; choose from '
                             f'{PANEL_NAMES}')
        if ply_mode not in PLY_MODES:
            raise ValueError(f'ply_mode must be one of {PLY_MODES}, got '
                             f'{ply_mode!r}')
        self.backend = backend
        self.panel_size = tuple(int(s) for s in panel_size)
        self.side_view = bool(side_view)
        self.panels = tuple(panels)
        self.ply_mode = ply_mode
        self.hide_unscored = bool(hide_unscored)

    def _style(self) -> dict:
        meta = self.dataset_meta or {}
        out = {}
        if meta.get('palette') is not None:
            out['palette'] = np.asarray(meta['palette'])
        if meta.get('classes') is not None:
            out['class_names'] = tuple(meta['classes'])
        return out

    def draw_sample(self,
                    data_input: Optional[Mapping],
                    data_sample: Any,
                    draw_gt: bool = True,
                    draw_pred: bool = True,
                    out_file: Optional[str] = None,
                    ply_dir: Optional[str] = None) -> np.ndarray:
        """Render one packed frame; optionally write PNG / ``.ply`` files.

        Args:
            data_input: The frame's ``inputs`` dict.
            data_sample: Its data sample (``gt_ssc``, ``pred_ssc``,
                metainfo).
            draw_gt: Draw the GT panel when available.
            draw_pred: Draw the prediction panel when available.
            out_file: PNG path, or None.
            ply_dir: Directory for ``.ply`` files, or None.

        Returns:
            np.ndarray: The uint8 RGB picture.
        """
        arrays = sample_to_arrays(
            data_input, data_sample, read_points='scan' in self.panels)
        keep = {'scan': 'points', 'prior': 'prior', 'pred': 'pred', 'gt': 'gt'}
        if not draw_gt:
            arrays['gt'] = None
        if not draw_pred:
            arrays['pred'] = None
        inputs = {
            v: (arrays[v] if k in self.panels else None)
            for k, v in keep.items()
        }
        token = arrays['token']
        stem = token.replace('/', '_') if token else None
        return render_ssc(
            out_file,
            **inputs,
            backend=self.backend,
            panel_size=self.panel_size,
            side_view=self.side_view,
            header=token,
            ply_dir=ply_dir,
            ply_mode=self.ply_mode,
            ply_stem=stem,
            z_offset=arrays['z_offset'],
            num_states=arrays['num_states'],
            hide_unscored=self.hide_unscored,
            **self._style())

    def add_datasample(self,
                       name: str,
                       data_input: Optional[Mapping],
                       data_sample: Any = None,
                       draw_gt: bool = True,
                       draw_pred: bool = True,
                       show: bool = False,
                       out_file: Optional[str] = None,
                       ply_dir: Optional[str] = None,
                       step: int = 0) -> np.ndarray:
        """Draw a frame; write ``out_file`` or send it to the vis backends.

        Args:
            name: Image name for the vis backends.
            data_input: The frame's ``inputs`` dict.
            data_sample: Its data sample.
            draw_gt: Draw the GT panel.
            draw_pred: Draw the prediction panel.
            show: Unsupported headless; ignored with a warning.
            out_file: Write the PNG here instead of the backends.
            ply_dir: Also export ``.ply`` files.
            step: Global step for the vis backends.

        Returns:
            np.ndarray: The picture.
        """
        image = self.draw_sample(data_input, data_sample, draw_gt, draw_pred,
                                 out_file, ply_dir)
        if show:
            print_log(
                'SSCLocalVisualizer: show=True is not supported '
                '(headless); write files with out_file',
                logger='current',
                level=logging.WARNING)
        if out_file is None:
            self.add_image(name, image, step)
        return image
