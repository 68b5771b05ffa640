"""The ``sscp-infer`` job: every scan through the inferencer and the writers.

A bad scan is reported and skipped, the others are still written; a rerun
skips the scans whose files all exist; a summary with the time per stage
closes the run (docs/inference.md).
"""
import logging
import os.path as osp
import sys
import time
from dataclasses import dataclass, field
from typing import Dict, List, Sequence, Tuple

import numpy as np
from mmengine.logging import print_log

from ..engine.checkpoint_layouts import pipeline_priors
from ..fileio import SSCDataError
from .inferencer import STAGES, SSCInferencer
from .inputs import list_scans
from .outputs import (DEFAULT_OUTPUTS, OUTPUT_KINDS, output_paths, scan_done,
                      write_folder_viewer, write_scan_outputs)

__all__ = ['InferSummary', 'infer_scans', 'VIEWER_MODES']

#: ``--viewer``: one HTML per scan, one per run with a frame slider, none.
VIEWER_MODES = ('folder', 'scan', 'none')


@dataclass
class InferSummary:
    """What a run did.

    Attributes:
        written: Names of the scans written.
        skipped: Names of the scans already complete.
        failed: ``(scan, one-line reason)`` of the scans that failed.
        outside: Points outside the grid per written scan.
        seconds: Per written scan, the seconds of each stage and ``total``.
        viewer: The folder viewer's path, if one was written.
    """
    written: List[str] = field(default_factory=list)
    skipped: List[str] = field(default_factory=list)
    failed: List[Tuple[str, str]] = field(default_factory=list)
    outside: Dict[str, Tuple[int, int]] = field(default_factory=dict)
    seconds: List[Dict[str, float]] = field(default_factory=list)
    viewer: str = ''

    def stage_medians(self) -> Dict[str, float]:
        """Median seconds per stage over the written scans."""
        if not self.seconds:
            return {}
        keys = list(STAGES) + ['other', 'total']
        return {
            k: float(np.median([row.get(k, 0.0) for row in self.seconds]))
            for k in keys
        }

    def lines(self) -> List[str]:
        """The closing summary."""
        out = [
            f'sscp-infer: {len(self.written)} written, {len(self.skipped)} '
            f'skipped (already complete), {len(self.failed)} failed'
        ]
        med = self.stage_medians()
        if med:
            parts = ', '.join(f'{k} {1e3 * med[k]:.0f} ms'
                              for k in list(STAGES) + ['other']
                              if med[k] > 0 or k in ('forward', 'other'))
            out.append(f'median per scan: {1e3 * med["total"]:.0f} ms '
                       f'({parts})')
        for scan, reason in self.failed:
            out.append(f'failed: {scan}: {reason}')
        if self.outside:
            n_out = sum(v[0] for v in self.outside.values())
            n_all = sum(v[1] for v in self.outside.values())
            worst = max(self.outside, key=lambda k: self.outside[k][0])
            out.append(f'points outside the grid: {n_out} of {n_all} '
                       f'({100.0 * n_out / max(n_all, 1):.1f} %; most in '
                       f'{worst}: {self.outside[worst][0]})')
        if self.viewer:
            out.append(f'viewer: {self.viewer}')
        return out

    def to_dict(self) -> dict:
        """JSON-ready record (``infer_summary.json``)."""
        return dict(
            written=self.written,
            skipped=self.skipped,
            failed=[dict(scan=s, reason=r) for s, r in self.failed],
            points_outside_grid={
                k: dict(outside=v[0], points=v[1])
                for k, v in self.outside.items()
            },
            seconds=dict(zip(self.written, self.seconds)),
            median_seconds=self.stage_medians())


def _one_line(err: BaseException) -> str:
    return ' '.join(str(err).split())


def infer_scans(inferencer: SSCInferencer,
                inputs,
                out_dir: str,
                outputs: Sequence[str] = DEFAULT_OUTPUTS,
                save_probs: bool = False,
                viewer: str = 'folder',
                overwrite: bool = False,
                progress: bool = True) -> InferSummary:
    """Complete and write every scan of ``inputs``.

    Args:
        inferencer: The model.
        inputs: File, folder, glob, array or list (:func:`list_scans`).
        out_dir: Output folder; a scan's files are ``out_dir/NAME.*`` (NAME
            = its path relative to the inputs' common folder).
        outputs: Kinds of :data:`OUTPUT_KINDS` per scan.
        save_probs: Store float16 class probabilities in the ``.npz``.
        viewer: One of :data:`VIEWER_MODES`.
        overwrite: Redo scans whose files exist.
        progress: mmengine progress bar on stderr.

    Returns:
        :class:`InferSummary`.

    Raises:
        SSCDataError: inputs that list no scan (an empty folder).
        ValueError: unknown output kinds or viewer mode.
    """
    kinds = list(dict.fromkeys(outputs))
    bad = [k for k in kinds if k not in OUTPUT_KINDS]
    if bad:
        raise ValueError(f'unknown outputs {bad}; choose from {OUTPUT_KINDS}')
    if viewer not in VIEWER_MODES:
        raise ValueError(f'viewer must be one of {VIEWER_MODES}, got '
                         f'{viewer!r}')
    if viewer == 'scan' and 'html' not in kinds:
        kinds.append('html')
    if viewer == 'folder' and 'npz' not in kinds:
        kinds.append('npz')  # the folder viewer reads the scans' .npz
    priors = pipeline_priors(inferencer.cfg, 'test')
    coding = priors.coding if priors is not None else 'states'
    scans = list_scans(inputs)
    summary = InferSummary()
    bar = None
    if progress and len(scans) > 1:
        from mmengine.utils import ProgressBar
        bar = ProgressBar(len(scans), file=sys.stderr)
    for i, scan in enumerate(scans):
        paths = output_paths(out_dir, scan.name, kinds)
        if not overwrite and scan_done(paths):
            summary.skipped.append(scan.name)
        else:
            try:
                _one_scan(inferencer, scan, i, paths, coding, save_probs,
                          summary)
            except (SSCDataError, ValueError, OSError) as e:
                reason = _one_line(e)
                if reason.startswith(f'{scan.source}: '):  # named already
                    reason = reason[len(scan.source) + 2:]
                summary.failed.append((scan.source, reason))
                print_log(
                    f'sscp-infer: {scan.source}: {reason}',
                    logger='current',
                    level=logging.WARNING)
        if bar is not None:
            bar.update()
    if bar is not None:
        sys.stderr.write('\n')
    if viewer == 'folder':
        done = [
            s.name for s in scans
            if osp.isfile(output_paths(out_dir, s.name, ['npz'])['npz'])
        ]
        if done:
            summary.viewer = write_folder_viewer(
                osp.join(out_dir, 'viewer.html'),
                [output_paths(out_dir, n, ['npz'])['npz'] for n in done], done)
    if summary.written or summary.failed:
        import json

        from ..fileio import atomic_write_bytes
        atomic_write_bytes(
            osp.join(out_dir, 'infer_summary.json'),
            json.dumps(summary.to_dict(), indent=1).encode())
    return summary


def _one_scan(inferencer, scan, index, paths, coding, save_probs,
              summary) -> None:
    t_start = time.perf_counter()
    inferencer.new_scan()
    data, (prepared, ) = next(_prepare_one(inferencer, scan, index))
    sample = inferencer.forward(data)[0]
    frame = dict(prepared)
    frame['pred'] = sample.pred_ssc.cpu().numpy().astype(np.uint8)
    for key in ('prior', 'gt_ssc'):
        if frame.get(key) is not None:
            frame[key] = np.asarray(
                frame[key].cpu() if hasattr(frame[key], 'cpu') else frame[key])
    if save_probs:
        frame['probs'] = inferencer.probabilities(data)
    t0 = time.perf_counter()
    write_scan_outputs(paths, frame, coding, header=scan.name)
    inferencer._tick('write', t0)
    total = time.perf_counter() - t_start
    row = {k: inferencer.timings[k][-1] for k in STAGES}
    row['other'] = max(0.0, total - sum(row.values()))
    row['total'] = total
    summary.seconds.append(row)
    n_out = int(prepared.get('num_points_outside_grid') or 0)
    n_all = int(len(
        prepared['points'])) if prepared.get('points') is not None else 0
    summary.outside[scan.name] = (n_out, n_all)
    summary.written.append(scan.name)
    print_log(
        f'{scan.name}: {n_out} of {n_all} points outside the grid'
        if n_out else f'{scan.name}: every point inside the grid',
        logger='current',
        level=logging.DEBUG)


def _prepare_one(inferencer, scan, index):
    from mmengine.dataset import pseudo_collate
    prepared = inferencer.prepare(scan, index)
    yield pseudo_collate([prepared.pop('packed')]), [prepared]
