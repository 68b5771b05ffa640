"""What every converter shares: id spaces, frame lists, the conversion loop.

Each toolbox module (:mod:`.pointcept`, :mod:`.openpcseg`, :mod:`.mmdet3d`)
only turns its files into :class:`Item` s; :func:`run_conversion` validates
the ids (:func:`to_raw_ids`), checks lengths and the id space against the
data root, and writes ``OUT/sequences/XX/predictions/NNNNNN.label``.
"""
import glob
import os.path as osp
import sys
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from .. import layout
from ..io import SSCDataError
from ..semantickitti import (read_point_labels, scan_num_points,
                             write_point_labels)

__all__ = [
    'ID_SPACES', 'DEFAULT_ID_SPACE', 'to_raw_ids', 'scan_point_count',
    'id_space_agreement', 'read_frame_list', 'ConversionReport', 'Item',
    'run_conversion', 'list_sources', 'npy_loader', 'scan_frames'
]

#: Supported id spaces and what they mean.
ID_SPACES: Dict[str, str] = {
    'learning_map': '0 = unlabeled, 1..C-1 = classes (semantic-kitti.yaml '
    'train ids)',
    'zero_based': '0..C-2 = classes 1..C-1 (car = 0); -1 and C-1 = '
    'unlabeled',
    'raw': 'raw SemanticKITTI ids (lower 16 bits)',
}

#: Id space each source format writes by default.
DEFAULT_ID_SPACE: Dict[str, str] = {
    'pointcept': 'zero_based',
    'openpcseg': 'learning_map',
    'mmdet3d': 'zero_based',
}


# --------------------------------------------------------------------------- #
# ids and frame lists
def to_raw_ids(values: np.ndarray,
               id_space: str,
               label_map: Optional[LabelMap] = None,
               source: Optional[str] = None) -> np.ndarray:
    """Per-point class ids of ``id_space`` -> raw SemanticKITTI ids.

    ``'raw'`` ids (e.g. a ``.npy`` dump of a ``.label``) are only validated
    against ``learning_map``; their upper 16 bits (an instance id) are
    dropped.

    Args:
        values: (N,) (or (N, 1) / (1, N)) integer labels.
        id_space: One of :data:`ID_SPACES`.
        label_map: Label map (``learning_map_inv``); SemanticKITTI's default.
        source: File name used in error messages.

    Returns:
        np.ndarray: (N,) uint16 raw ids.

    Raises:
        SSCDataError: not a 1-D integer array, or ids outside the space
            (the message names the file, the range found and the space).

    Examples:
        >>> import numpy as np
        >>> to_raw_ids(np.array([[12], [19]]), 'zero_based').tolist()
        [50, 0]
        >>> to_raw_ids(np.array([0, 8, 18, -1]), 'zero_based').tolist()
        [10, 40, 81, 0]
        >>> to_raw_ids(np.array([1, 9, 0]), 'learning_map').tolist()
        [10, 40, 0]
    """
    label_map = label_map or SEMANTIC_KITTI
    where = f'{source}: ' if source else ''
    if id_space not in ID_SPACES:
        raise ValueError(f'unknown id_space {id_space!r}; choose one of '
                         f'{sorted(ID_SPACES)}')
    arr = np.asarray(values)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise SSCDataError(
            f'{where}expected one label per point (a 1-D array), got shape '
            f'{arr.shape}; if these are per-class scores, take the argmax '
            'over the class axis first')
    if arr.size == 0:
        return np.zeros(0, np.uint16)
    if not np.issubdtype(arr.dtype, np.integer):
        raise SSCDataError(f'{where}labels must be integers, got dtype '
                           f'{arr.dtype}')
    arr = arr.astype(np.int64)
    lo, hi = int(arr.min()), int(arr.max())
    n = label_map.num_classes
    if id_space == 'raw':
        if lo < 0 or hi >= 2**32:
            raise SSCDataError(f'{where}raw ids must be unsigned 32-bit, got '
                               f'range [{lo}, {hi}]')
        raw = arr & 0xFFFF
        try:
            label_map.raw_to_train(raw, source=source)
        except ValueError as e:
            raise SSCDataError(str(e)) from e
        return raw.astype(np.uint16)
    if id_space == 'learning_map':
        allowed = (0, n - 1)
        train = arr
    else:  # zero_based
        allowed = (-1, n - 1)
        train = arr + 1
        train[(arr == -1) | (arr == n - 1)] = 0
    if lo < allowed[0] or hi > allowed[1]:
        raise SSCDataError(
            f'{where}label values span [{lo}, {hi}], outside '
            f'[{allowed[0]}, {allowed[1]}] of id space {id_space!r} '
            f'({ID_SPACES[id_space]}); pick the id space the segmentor '
            f'writes (one of {sorted(ID_SPACES)})')
    return label_map.train_to_raw(train).astype(np.uint16)


def scan_point_count(data_root: str, sequence: str, frame: str) -> int:
    """Point count of ``sequences/XX/velodyne/NNNNNN.bin`` (from its size).

    Raises:
        SSCDataError: the scan is absent or its size is not 16 bytes/point.
    """
    path = layout.scan_path(data_root, sequence, frame)
    if not osp.isfile(path):
        raise SSCDataError(f'{path}: no scan for frame {sequence}/{frame}, so '
                           'the prediction length cannot be checked (wrong '
                           '--data-root, or a prediction for a frame that '
                           'does not exist?)')
    return scan_num_points(path)


def id_space_agreement(
        values: np.ndarray,
        gt_raw: np.ndarray,
        label_map: Optional[LabelMap] = None) -> Dict[str, float]:
    """Fraction of scored GT points each id space would label correctly.

    Spaces under which ``values`` are invalid are left out. Used to catch an
    off-by-one id space (car = 0 read as car = 1 shifts every class).

    Args:
        values: (N,) labels as stored by the segmentor.
        gt_raw: (N,) GT raw ids of the same scan.
        label_map: Label map; SemanticKITTI's by default.

    Returns:
        dict: ``{id space: agreement in [0, 1]}``.

    Examples:
        >>> import numpy as np
        >>> gt = np.array([10, 40, 40, 0])
        >>> ag = id_space_agreement(np.array([0, 8, 8, 3]), gt)
        >>> ag['zero_based'], ag['learning_map']
        (1.0, 0.0)
    """
    label_map = label_map or SEMANTIC_KITTI
    gt = label_map.raw_to_train(gt_raw)
    scored = gt != 0
    out = {}
    for space in ID_SPACES:
        try:
            raw = to_raw_ids(values, space, label_map)
        except SSCDataError:
            continue
        if raw.size != gt.size:
            continue
        pred = label_map.raw_to_train(raw)
        out[space] = (
            float(
                (pred[scored] == gt[scored]).mean()) if scored.any() else 0.0)
    return out


def read_frame_list(path: str) -> List[Tuple[str, str]]:
    """Read a frame list: one frame per line (``08 000005``, ``08/000005``,
    ``08_000005`` or a scan path through ``sequences/08/``); ``#`` comments
    and blank lines are skipped.

    Raises:
        SSCDataError: a line names no frame (file and line number given).
    """
    frames = []
    with open(path, encoding='utf-8') as f:
        for lineno, line in enumerate(f, 1):
            line = line.split('#', 1)[0].strip()
            if not line:
                continue
            try:
                frames.append(layout.parse_sequence_frame(line))
            except SSCDataError as e:
                raise SSCDataError(f'{path}:{lineno}: {e}') from e
    return frames


def scan_frames(data_root: str,
                sequences: Sequence[Union[str, int]]) -> List[Tuple[str, str]]:
    """Scans of ``sequences`` sorted by sequence, then frame."""
    frames = []
    for seq in sorted(layout.sequence_id(s) for s in sequences):
        frames.extend(
            (seq, f)
            for f in layout.list_sequence_frames(data_root, seq, 'velodyne'))
    return frames


# --------------------------------------------------------------------------- #
# the conversion loop shared by every format
@dataclass
class Item:
    """One frame to convert: where it comes from and how to load it."""

    source: str  # file (and entry) the labels come from
    sequence: str
    frame: str
    load: Callable[[], np.ndarray]


@dataclass
class ConversionReport:
    """What a conversion wrote.

    Attributes:
        fmt: Source format.
        id_space: Id space the sources were read in.
        out_root: Root of the written tree.
        written: Paths written, in order.
        frames: ``(sequence, frame)`` of each written file.
        replaced: How many of them replaced an existing file.
        id_check: ``{id space: agreement}`` on the checked frame, if any.
        lengths_checked: Whether lengths were checked against the scans.
    """

    fmt: str
    id_space: str
    out_root: str
    written: List[str] = field(default_factory=list)
    frames: List[Tuple[str, str]] = field(default_factory=list)
    replaced: int = 0
    id_check: Optional[Dict[str, float]] = None
    lengths_checked: bool = False

    def per_sequence(self) -> Dict[str, int]:
        """Files written per sequence."""
        counts: Dict[str, int] = {}
        for seq, _ in self.frames:
            counts[seq] = counts.get(seq, 0) + 1
        return dict(sorted(counts.items()))

    def summary(self) -> str:
        """One-paragraph human-readable summary."""
        seqs = ', '.join(f'{s}: {n}' for s, n in self.per_sequence().items())
        lines = [
            f'{self.fmt}: wrote {len(self.written)} prediction files '
            f'under {layout.sequences_root(self.out_root)} ({seqs}); '
            f'ids read as {self.id_space!r} ({ID_SPACES[self.id_space]})'
        ]
        if self.replaced:
            lines.append(f'{self.replaced} existing files were replaced')
        if self.id_check:
            lines.append('id-space check vs GT labels (point agreement): ' +
                         ', '.join(f'{k} {v:.1%}'
                                   for k, v in self.id_check.items()))
        if not self.lengths_checked:
            lines.append('lengths were not checked against the scans (give '
                         '--data-root to check them)')
        return '\n'.join(lines)


def _check_duplicates(items: Sequence[Item]) -> None:
    seen: Dict[Tuple[str, str], str] = {}
    for it in items:
        key = (it.sequence, it.frame)
        if key in seen:
            raise SSCDataError(
                f'{it.source}: frame {key[0]}/{key[1]} is also given by '
                f'{seen[key]}; each frame must come from exactly one source')
        seen[key] = it.source


def _check_id_space(values: np.ndarray, gt_path: str, chosen: str,
                    label_map: LabelMap, source: str) -> Dict[str, float]:
    gt_raw = read_point_labels(gt_path)
    agreement = id_space_agreement(values, gt_raw, label_map)
    best = max(agreement, key=agreement.get) if agreement else chosen
    ours = agreement.get(chosen, 0.0)
    if (best != chosen and agreement[best] > 0.3
            and ours < 0.5 * agreement[best]):
        raise SSCDataError(
            f'{source}: read as id space {chosen!r} the labels agree with '
            f'the GT {gt_path} on {ours:.1%} of the points, but as '
            f'{best!r} ({ID_SPACES[best]}) on {agreement[best]:.1%}; the '
            f'segmentor most likely writes {best!r} ids: pass '
            f'id_space={best!r} (--id-space {best}), or disable the check '
            '(--no-id-check) if the GT is not comparable')
    return agreement


def run_conversion(items: List[Item], fmt: str, out_root: str,
                   data_root: Optional[str], id_space: str,
                   label_map: LabelMap, check_ids: bool,
                   progress: bool) -> ConversionReport:
    """Validate, check and write every item (sorted by sequence, frame).

    Args:
        items: Frames to convert.
        fmt: Source format, for messages and the report.
        out_root: Root of the prediction tree to write.
        data_root: SemanticKITTI root; lengths and the id space are checked
            against it when given.
        id_space: Id space the sources store (:data:`ID_SPACES`).
        label_map: Label map.
        check_ids: Check the id space on the first frame with GT labels.
        progress: Show a progress bar (stderr).

    Returns:
        ConversionReport: What was written.
    """
    if id_space not in ID_SPACES:
        raise ValueError(f'unknown id_space {id_space!r}; choose one of '
                         f'{sorted(ID_SPACES)}')
    if not items:
        raise SSCDataError(f'{fmt}: nothing to convert')
    _check_duplicates(items)
    items = sorted(items, key=lambda it: (it.sequence, it.frame))
    report = ConversionReport(
        fmt, id_space, out_root, lengths_checked=data_root is not None)
    bar = None
    if progress:
        from mmengine.utils import ProgressBar
        bar = ProgressBar(len(items), file=sys.stderr)
    for it in items:
        values = it.load()
        raw = to_raw_ids(values, id_space, label_map, source=it.source)
        if data_root is not None:
            n = scan_point_count(data_root, it.sequence, it.frame)
            if raw.size != n:
                raise SSCDataError(
                    f'{it.source}: {raw.size} labels, but the scan '
                    f'{it.sequence}/{it.frame} under {data_root} has {n} '
                    'points; predictions must cover every point of the scan '
                    'in file order (wrong frame mapping, or a subsampled '
                    'cloud?)')
            gt_path = layout.point_label_path(data_root, it.sequence, it.frame)
            if check_ids and report.id_check is None and osp.isfile(gt_path):
                report.id_check = _check_id_space(values, gt_path, id_space,
                                                  label_map, it.source)
        path = layout.prediction_path(out_root, it.sequence, it.frame)
        if osp.exists(path):
            report.replaced += 1
        write_point_labels(path, raw)
        report.written.append(path)
        report.frames.append((it.sequence, it.frame))
        if bar is not None:
            bar.update()
    if bar is not None:
        sys.stderr.write('\n')
    return report


def npy_loader(path: str) -> Callable[[], np.ndarray]:
    """A loader of one ``.npy`` file (read when the frame is written)."""

    def load() -> np.ndarray:
        try:
            arr = np.load(path, allow_pickle=False)
        except Exception as e:  # noqa: BLE001 - numpy/zipfile/zlib errors
            raise SSCDataError(f'{path}: cannot read as .npy '
                               f'({type(e).__name__}: {e})') from e
        if not isinstance(arr, np.ndarray):  # np.load opened a .npz
            arr.close()
            raise SSCDataError(f'{path}: a .npz archive, not a .npy array')
        return arr

    return load


def list_sources(src: str, pattern: str, what: str) -> List[str]:
    """``src`` itself, or its ``pattern`` files (hidden ones skipped)."""
    if osp.isfile(src):
        return [src]
    if not osp.isdir(src):
        raise SSCDataError(f'{src}: no such file or directory')
    files = sorted(
        f for f in glob.glob(osp.join(src, pattern))
        if not osp.basename(f).startswith('.'))
    if not files:
        raise SSCDataError(f'{src}: no {pattern} files ({what})')
    return files
