"""Validate a SemanticKITTI-format SSC tree (``tools/check_dataset.py``).

Per sequence it counts the frames (``voxels/*.bin``) and which modalities
each frame has, checks every file's size without reading it, reads the
values of a few frames per sequence (label ids known to the label map,
``.bin``/``.invalid`` overlap) and detects the voxel z offset (v1.1 = 0,
v1.0 = +1) by voxelizing scans and comparing with ``voxels/*.bin``.
"""
import os.path as osp
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid, detect_z_offset
from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import (SSCDataError, layout, read_point_labels, read_scan,
                      read_voxel_labels, read_voxel_mask)
from ..fileio.semantickitti import check_file_size

__all__ = ['SequenceReport', 'check_dataset', 'format_report']

MODALITIES = {
    # report column: (layout file kind, file format of fileio's size rules)
    'velodyne': ('velodyne', 'scan'),
    'labels': ('labels', 'point_labels'),
    'voxel_label': ('label', 'voxel_labels'),
    'invalid': ('invalid', 'voxel_mask'),
    'occluded': ('occluded', 'voxel_mask'),
}


@dataclass
class SequenceReport:
    """What :func:`check_dataset` found in one sequence."""

    sequence: str
    frames: int = 0
    present: Dict[str, int] = field(default_factory=dict)
    errors: List[str] = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)
    z_offset_iou: Dict[int, List[float]] = field(default_factory=dict)

    @property
    def z_offset(self) -> Optional[int]:
        """Offset with the best median IoU, or None without evidence."""
        if not self.z_offset_iou or not any(self.z_offset_iou.values()):
            return None
        return max(
            self.z_offset_iou, key=lambda k: np.median(self.z_offset_iou[k]))

    def median_iou(self, offset: int) -> float:
        vals = self.z_offset_iou.get(offset, [])
        return float(np.median(vals)) if vals else float('nan')


def _size_error(path: str,
                fmt: str,
                dims,
                num_points: Optional[int] = None) -> Optional[str]:
    """The reader's complaint about ``path``'s size (from ``os.stat``)."""
    try:
        check_file_size(path, fmt, dims, num_points)
    except SSCDataError as e:
        return str(e)
    return None


def _check_sequence(data_root: str, seq: str, grid: VoxelGrid,
                    label_map: LabelMap, deep_frames: int,
                    pred_root: Optional[str], progress) -> SequenceReport:
    rep = SequenceReport(seq)
    frames = layout.list_sequence_frames(data_root, seq, 'bin')
    rep.frames = len(frames)
    if not frames:
        rep.warnings.append(f'{layout.sequence_dir(data_root, seq)}: no '
                            'voxels/*.bin (no SSC frames)')
        return rep
    dims = grid.dims
    # column: (root, layout kind, format)
    mods = {m: (data_root, kind, fmt) for m, (kind, fmt) in MODALITIES.items()}
    if pred_root is not None:
        mods['predictions'] = (pred_root, 'predictions', 'point_labels')
    counts = {m: 0 for m in mods}
    # Read values of a few evenly spaced frames, preferring frames with a
    # scan (needed for the z-offset evidence).
    scans = set(layout.list_sequence_frames(data_root, seq, 'velodyne'))
    with_scan = [f for f in frames if f in scans]
    pool = with_scan or frames
    deep = set(pool[int(k)] for k in np.linspace(
        0,
        len(pool) - 1, min(deep_frames, len(pool)))) if deep_frames else set()
    for frame in frames:
        bin_path = layout.voxel_path(data_root, seq, frame, 'bin')
        err = _size_error(bin_path, 'voxel_mask', dims)
        if err:
            rep.errors.append(err)
        paths = {}
        num_points = None
        for m, (root, kind, fmt) in mods.items():
            path = layout.frame_path(root, seq, frame, kind)
            if osp.isfile(path):
                counts[m] += 1
                paths[m] = path
                # labels are checked against the scan's count (velodyne
                # comes first in mods), else for a whole number of labels
                err = _size_error(path, fmt, dims, num_points)
                if m == 'velodyne' and err is None:
                    num_points = osp.getsize(path) // 16
                if err:
                    rep.errors.append(err)
        if frame in deep:
            _deep_check(rep, bin_path, paths, grid, label_map)
        if progress is not None:
            progress.update()
    rep.present = counts
    for m, c in counts.items():
        if c < rep.frames:
            rep.warnings.append(f'{seq}: {m} missing for '
                                f'{rep.frames - c}/{rep.frames} frames')
    return rep


def _deep_check(rep: SequenceReport, bin_path: str, paths: Dict[str, str],
                grid: VoxelGrid, label_map: LabelMap) -> None:
    try:
        occ = read_voxel_mask(bin_path, grid.dims)
        if 'invalid' in paths:
            inv = read_voxel_mask(paths['invalid'], grid.dims)
            both = int(np.logical_and(occ, inv).sum())
            if both:
                rep.warnings.append(f'{bin_path}: {both} voxels are both '
                                    'occupied (.bin) and invalid')
        if 'voxel_label' in paths:
            label_map.raw_to_ssc(
                read_voxel_labels(paths['voxel_label'], grid.dims),
                source=paths['voxel_label'])
        if 'velodyne' in paths:
            pts = read_scan(paths['velodyne'])
            for m in ('labels', 'predictions'):
                if m in paths:
                    label_map.raw_to_train(
                        read_point_labels(paths[m], len(pts)), source=paths[m])
            finite = np.isfinite(pts).all(axis=1)
            if not finite.all():
                rep.warnings.append(
                    f'{paths["velodyne"]}: '
                    f'{int((~finite).sum())} non-finite points')
            for off, iou in detect_z_offset(pts[finite], occ, grid).items():
                rep.z_offset_iou.setdefault(off, []).append(iou)
    except (SSCDataError, ValueError) as e:
        rep.errors.append(str(e))


def check_dataset(data_root: str,
                  splits: Sequence[str] = ('train', 'val', 'test'),
                  sequences: Optional[Sequence[str]] = None,
                  pseudo_label_root: Optional[str] = None,
                  deep_frames: int = 3,
                  grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                  label_map: LabelMap = SEMANTIC_KITTI,
                  progress: bool = True) -> Dict[str, List[SequenceReport]]:
    """Check a tree; returns ``{split: [SequenceReport, ...]}``.

    Args:
        data_root: Root holding ``sequences/``.
        splits: Official splits to check (ignored with ``sequences``).
        sequences: Explicit sequence ids (reported under ``'custom'``).
        pseudo_label_root: Also check ``sequences/XX/predictions/*.label``
            under this root.
        deep_frames: Frames per sequence whose values are read (label ids,
            overlap, z offset); 0 checks sizes only.
        grid: Grid geometry (its ``z_offset`` is ignored).
        label_map: Label maps used to validate raw ids.
        progress: Show a progress bar.
    """
    seq_root = layout.sequences_root(data_root)
    if not osp.isdir(seq_root):
        raise FileNotFoundError(f'{seq_root}: not a SemanticKITTI tree (no '
                                'sequences/ directory)')
    if sequences is not None:
        plan = {'custom': [layout.sequence_id(s) for s in sequences]}
    else:
        plan = {s: layout.SPLITS[s] for s in splits}
    todo = {
        seq
        for seqs in plan.values()
        for seq in seqs if osp.isdir(layout.sequence_dir(data_root, seq))
    }
    total = sum(
        len(layout.list_sequence_frames(data_root, s, 'bin')) for s in todo)
    bar = None
    if progress and total:
        from mmengine.utils import ProgressBar
        bar = ProgressBar(total)
    reports: Dict[str, List[SequenceReport]] = {}
    for split, seqs in plan.items():
        reports[split] = []
        for seq in seqs:
            seq_dir = layout.sequence_dir(data_root, seq)
            if not osp.isdir(seq_dir):
                rep = SequenceReport(seq)
                rep.warnings.append(f'{seq_dir}: sequence absent')
                reports[split].append(rep)
                continue
            reports[split].append(
                _check_sequence(data_root, seq, grid, label_map, deep_frames,
                                pseudo_label_root or None, bar))
    if bar is not None:
        print()
    return reports


def format_report(reports: Dict[str, List[SequenceReport]]) -> str:
    """Markdown summary table, then the errors and warnings."""
    mods = ['velodyne', 'labels', 'voxel_label', 'invalid', 'occluded']
    if any('predictions' in r.present for rs in reports.values() for r in rs):
        mods.append('predictions')
    head = (['split', 'seq', 'frames'] + mods +
            ['errors', 'z-off IoU(0)', 'z-off IoU(+1)', 'z_offset'])
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    errors, warnings = [], []
    for split, reps in reports.items():
        for r in reps:
            if not r.frames and not r.present:
                warnings += r.warnings
                continue
            z = r.z_offset
            row = [split, r.sequence, str(r.frames)]
            row += [str(r.present.get(m, 0)) for m in mods]
            row += [
                str(len(r.errors)), f'{r.median_iou(0):.3f}',
                f'{r.median_iou(1):.3f}', '?' if z is None else f'{z:+d}'
            ]
            lines.append('| ' + ' | '.join(row) + ' |')
            errors += r.errors
            warnings += r.warnings
    offsets = {
        r.z_offset
        for rs in reports.values()
        for r in rs if r.z_offset is not None
    }
    if len(offsets) == 1:
        off = offsets.pop()
        kind = {
            0: 'v1.1 (re-generated)',
            1: 'v1.0 (one-layer upward shift)'
        }.get(off, 'unusual')
        lines.append(f'\nDetected voxel z_offset: {off:+d} -> {kind} data; '
                     f'set `z_offset={off}` in the dataset config.')
    elif offsets:
        lines.append(f'\nInconsistent z offsets across sequences: '
                     f'{sorted(offsets)}')
    if errors:
        lines.append(f'\n{len(errors)} error(s):')
        lines += [f'  - {e}' for e in errors[:50]]
        if len(errors) > 50:
            lines.append(f'  ... and {len(errors) - 50} more')
    if warnings:
        lines.append(f'\n{len(warnings)} warning(s):')
        lines += [f'  - {w}' for w in warnings[:50]]
    return '\n'.join(lines)
