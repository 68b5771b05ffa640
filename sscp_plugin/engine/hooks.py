"""Hooks of ``sscp_plugin`` (registered in the ``sscp`` HOOKS registry).

:class:`SSCVisualizationHook` saves one picture (scan | prior | prediction |
GT, see :mod:`sscp_plugin.visualization`) per test sample. ``tools/test.py
CONFIG CKPT --show-dir DIR`` adds it; in a config::

    custom_hooks = [dict(type='SSCVisualizationHook', out_dir='vis',
                         interval=1, backend='auto')]
"""
import logging
import os.path as osp
from typing import Any, Optional, Sequence

from mmengine.dist import get_rank
from mmengine.hooks import Hook
from mmengine.logging import print_log

from ..registry import HOOKS

__all__ = ['SSCVisualizationHook']


def _select(value: Any, i: int) -> Any:
    """Item ``i`` of a collated batch entry (a list or a stacked tensor)."""
    if value is None:
        return None
    if isinstance(value, (list, tuple)):
        return value[i]
    if hasattr(value, 'shape') and getattr(value, 'ndim', 0) >= 1:
        return value[i]
    return value


@HOOKS.register_module()
class SSCVisualizationHook(Hook):
    """Write a PNG of every ``interval``-th test sample (and ``.ply`` files).

    Each picture shows the scan, the prior (classes in the SemanticKITTI
    palette, EMPTY light cyan, UNKNOWN dark grey), the prediction and the GT
    side by side, from the test batch's inputs and the model's output data
    samples (``pred_ssc``/``gt_ssc``). The scan comes from the inputs'
    ``points`` or, if the pipeline did not pack them, from the sample's
    ``lidar_path``.

    Files are named after the sample token (``08_000000.png``), so every
    rank of a distributed test writes its own samples under unique names
    (a sample the distributed sampler repeats to pad the last batch is
    written twice with the same content; writes are atomic). ``interval``
    and ``max_samples`` count the samples this rank sees.

    Args:
        out_dir: Output directory, used as given (relative paths are
            relative to the current directory). Default:
            ``<work_dir>/<timestamp>/vis``.
        interval: Draw every ``interval``-th sample.
        max_samples: Stop after this many pictures per rank (None: all).
        backend: ``'auto'``, ``'open3d'`` or ``'matplotlib'`` (see
            :func:`sscp_plugin.visualization.resolve_backend`).
        panels: Panels to draw, from ``('scan', 'prior', 'pred', 'gt')``.
        panel_size: ``(width, height)`` of each panel in pixels.
        side_view: matplotlib backend: add the vertical slice.
        ply: Also export ``.ply`` files to ``<out_dir>/ply``.
        ply_mode: ``'points'`` or ``'cubes'``.
        hide_unscored: Hide predicted voxels where the GT is 255 (not
            scored by the metric).

    Examples:
        >>> hook = SSCVisualizationHook(out_dir='vis', interval=2)
        >>> hook.interval
        2
    """

    priority = 'LOW'

    def __init__(self,
                 out_dir: Optional[str] = None,
                 interval: int = 1,
                 max_samples: Optional[int] = None,
                 backend: str = 'auto',
                 panels: Sequence[str] = ('scan', 'prior', 'pred', 'gt'),
                 panel_size: Sequence[int] = (480, 400),
                 side_view: bool = True,
                 ply: bool = False,
                 ply_mode: str = 'points',
                 hide_unscored: bool = True) -> None:
        if int(interval) < 1:
            raise ValueError(f'SSCVisualizationHook: interval must be >= 1, '
                             f'got {interval}')
        if max_samples is not None and int(max_samples) < 0:
            raise ValueError(f'SSCVisualizationHook: max_samples must be >= '
                             f'0, got {max_samples}')
        from ..visualization import SSCLocalVisualizer
        self.out_dir = out_dir
        self.interval = int(interval)
        self.max_samples = None if max_samples is None else int(max_samples)
        self.ply = bool(ply)
        # validates backend, panels and ply_mode now, not at the first sample
        self._visualizer = SSCLocalVisualizer(
            name=f'sscp_visualization_hook_{id(self)}',
            backend=backend,
            panel_size=panel_size,
            side_view=side_view,
            panels=panels,
            ply_mode=ply_mode,
            hide_unscored=hide_unscored)
        self._seen = 0
        self._written = 0

    # ------------------------------------------------------------------ #
    def before_test(self, runner) -> None:
        """Resolve the output directory, backend and dataset palette."""
        from ..visualization import resolve_backend
        if self.out_dir is None:
            self.out_dir = osp.join(runner.work_dir, runner.timestamp, 'vis')
        self._seen = self._written = 0
        vis = self._visualizer
        try:
            vis.dataset_meta = dict(runner.test_dataloader.dataset.metainfo)
        except Exception:  # noqa: BLE001 -- a dataset without metainfo
            pass
        used = resolve_backend(vis.backend)
        vis.backend = used  # probe once; all samples use the same backend
        print_log(
            f'SSCVisualizationHook: rank {get_rank()} writes pictures '
            f'({used} backend) to {osp.abspath(self.out_dir)}',
            logger='current')

    def after_test_iter(self,
                        runner,
                        batch_idx: int,
                        data_batch: Any = None,
                        outputs: Optional[Sequence] = None) -> None:
        """Draw the batch's samples that fall on the interval."""
        if not outputs:
            return
        inputs = (data_batch or {}).get('inputs', {}) \
            if isinstance(data_batch, dict) else {}
        for i, sample in enumerate(outputs):
            self._seen += 1
            if (self._seen - 1) % self.interval:
                continue
            if self.max_samples is not None and \
                    self._written >= self.max_samples:
                return
            frame_inputs = {k: _select(v, i) for k, v in inputs.items()} \
                if isinstance(inputs, dict) else {}
            stem = self._stem(sample, batch_idx, i)
            out_file = osp.join(self.out_dir, f'{stem}.png')
            try:
                self._visualizer.draw_sample(
                    frame_inputs,
                    sample,
                    out_file=out_file,
                    ply_dir=osp.join(self.out_dir, 'ply')
                    if self.ply else None)
            except (ValueError, KeyError, OSError) as e:
                print_log(
                    f'SSCVisualizationHook: could not draw {stem}: {e}',
                    logger='current',
                    level=logging.WARNING)
                continue
            self._written += 1

    def after_test(self, runner) -> None:
        """Log how many pictures were written."""
        print_log(
            f'SSCVisualizationHook: rank {get_rank()} wrote '
            f'{self._written} picture(s) to '
            f'{osp.abspath(self.out_dir)}',
            logger='current')

    @staticmethod
    def _stem(sample: Any, batch_idx: int, i: int) -> str:
        from ..evaluation.submission import sample_sequence_frame
        meta = dict(getattr(sample, 'metainfo', None) or {})
        try:
            seq, frame = sample_sequence_frame(meta)
            return f'{seq}_{frame}'
        except KeyError:
            if meta.get('sample_idx') is not None:
                return f'sample_{int(meta["sample_idx"]):06d}'
            return f'rank{get_rank()}_batch{batch_idx:06d}_{i}'
