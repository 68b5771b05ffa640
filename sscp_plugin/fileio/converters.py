"""Convert segmentor outputs into the SemanticKITTI prediction tree.

The on-disk contract of the pseudo-labels (``LoadPseudoLabels``,
``tools/eval_pseudo_labels.py``) is the SemanticKITTI point-prediction
layout::

    OUT/sequences/XX/predictions/NNNNNN.label    uint32 per point, raw ids

(lower 16 bits = raw semantic id via ``learning_map_inv``, upper 16 bits 0),
which WaffleIron and Pointcept's ``submit/`` already write. This module turns
the other common outputs into it; every file is validated, then written
atomically (:func:`~sscp_plugin.fileio.write_point_labels`).

* **Pointcept** (``SemSegTester``): ``result/<seq>_<frame>_pred.npy``, one
  int per point; default id space ``'zero_based'``.
* **OpenPCSeg** (``infer.py``): ``<OUT>/<10-digit running index>.npy``;
  default ``'learning_map'``.
* **mmdet3d** (``LidarSeg3DInferencer``): ``preds/<scan basename>.json``
  holding ``{"pts_semantic_mask": [...]}``; default ``'zero_based'``.

**Id spaces** (``id_space``) — the integer a file stores for a class:

* ``'learning_map'``: 0 = unlabeled, 1..19 = car..traffic-sign — the train
  ids of ``semantic-kitti.yaml`` (and of this package's
  :class:`~sscp_plugin.core.label_map.LabelMap`), mapped with
  ``train_to_raw``.
* ``'zero_based'``: 0..18 = car..traffic-sign (the unlabeled class dropped,
  everything shifted down by one). ``-1`` (Pointcept's ``ignore_index``) and
  ``19`` (mmdet3d's ``ignore_index = len(classes)``, "unlabeled is the last
  id") become raw 0 (unlabeled).
* ``'raw'``: already raw SemanticKITTI ids (e.g. a ``.npy`` dump of a
  ``.label``); only validated against ``learning_map`` (upper 16 bits, an
  instance id, are dropped).

Assumptions (the toolboxes' exporters were not re-read here; see the README
of this feature): Pointcept and mmdet3d predict 19 classes starting at 0 for
car; OpenPCSeg's SemanticKITTI models keep 0 = unlabeled among 20 outputs;
OpenPCSeg's running index enumerates the scans of the inferred split sorted
by sequence, then frame. Because a wrong guess would shift every class by
one, the converters check the chosen id space against the GT point labels
of the first frame that has them (``check_ids``) and refuse when another
space agrees far better; with ``data_root`` every file's length is also
checked against its scan.

Examples:
    >>> import numpy as np
    >>> to_raw_ids(np.array([0, 8, 18, -1]), 'zero_based').tolist()
    [10, 40, 81, 0]
    >>> to_raw_ids(np.array([1, 9, 0]), 'learning_map').tolist()
    [10, 40, 0]
    >>> parse_sequence_frame('08_000005_pred.npy')
    ('08', '000005')
"""
import glob
import json
import os
import os.path as osp
import re
import sys
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from mmengine.logging import print_log

from ..core.label_map import SEMANTIC_KITTI, LabelMap
from .semantickitti import SSCDataError, read_point_labels, write_point_labels

__all__ = ['ID_SPACES', 'DEFAULT_ID_SPACE', 'to_raw_ids',
           'parse_sequence_frame', 'prediction_label_path',
           'scan_point_count', 'id_space_agreement', 'ConversionReport',
           'convert_pointcept', 'convert_openpcseg', 'convert_mmdet3d',
           'read_frame_list']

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

#: Stem of an OpenPCSeg output: a 10-digit running index.
_INDEX_STEM = re.compile(r'^\d{10}$')
_SEQ_FRAME_STEM = re.compile(r'^(\d{1,2})[_/ ](\d{1,6})(?:_pred)?$')
_FRAME_STEM = re.compile(r'^(\d{1,6})(?:_pred)?$')
_SEQ_DIR = re.compile(r'(?:^|/)sequences/(\d{1,2})/')


# --------------------------------------------------------------------------- #
# ids, names, paths
def to_raw_ids(values: np.ndarray, id_space: str,
               label_map: Optional[LabelMap] = None,
               source: Optional[str] = None) -> np.ndarray:
    """Per-point class ids of ``id_space`` -> raw SemanticKITTI ids.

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


def parse_sequence_frame(name: str,
                         sequence: Optional[Union[str, int]] = None
                         ) -> Tuple[str, str]:
    """Recover ``(sequence, frame)`` from a file name or path.

    Recognised, in order: a ``XX_NNNNNN`` stem (``08_000005_pred.npy``,
    ``08_000005.json``); a bare ``NNNNNN`` stem, with ``sequence`` if given,
    else with the ``XX`` of a ``sequences/XX/`` directory in the path
    (``.../sequences/08/velodyne/000005.bin``); an ``XX/NNNNNN`` or
    ``XX NNNNNN`` frame-list entry. Ids are zero-padded to 2 and 6 digits.

    Args:
        name: File name, path or frame-list entry.
        sequence: Sequence to assume for bare frame numbers.

    Returns:
        tuple: ``('08', '000005')``.

    Raises:
        SSCDataError: the name says neither (the message names it).

    Examples:
        >>> parse_sequence_frame('out/sequences/8/velodyne/5.bin')
        ('08', '000005')
        >>> parse_sequence_frame('preds/000005.json', sequence='08')
        ('08', '000005')
    """
    text = str(name).strip().replace('\\', '/')
    base = text.rsplit('/', 1)[-1]
    stem = base.split('.', 1)[0]
    m_pair = _SEQ_FRAME_STEM.match(stem)
    m_frame = _FRAME_STEM.match(stem)
    seq_dir = _SEQ_DIR.search(text)
    m_entry = _SEQ_FRAME_STEM.match(text)
    if m_pair is not None:
        seq, frame = m_pair.groups()
        if sequence is not None and int(seq) != int(sequence):
            raise SSCDataError(f'{name}: the name says sequence {seq}, but '
                               f'sequence {sequence} was given')
    elif m_frame is not None and sequence is not None:
        seq, frame = str(sequence), m_frame.group(1)
    elif m_frame is not None and seq_dir is not None:
        seq, frame = seq_dir.group(1), m_frame.group(1)
    elif m_entry is not None:
        seq, frame = m_entry.groups()
    else:
        hint = ('; the name is a bare frame number, so give the sequence '
                '(--sequence XX)' if m_frame else '')
        raise SSCDataError(
            f'{name}: cannot tell the sequence and frame from this name '
            '(expected <seq>_<frame>[_pred].ext, .../sequences/<seq>/.../'
            f'<frame>.ext, or <frame>.ext with a known sequence){hint}')
    if not str(seq).isdigit():
        raise SSCDataError(f'{name}: sequence {seq!r} is not a number')
    return f'{int(seq):02d}', f'{int(frame):06d}'


def prediction_label_path(out_root: str, sequence: str, frame: str) -> str:
    """``out_root/sequences/XX/predictions/NNNNNN.label``."""
    return osp.join(out_root, 'sequences', sequence, 'predictions',
                    f'{frame}.label')


def scan_point_count(data_root: str, sequence: str, frame: str) -> int:
    """Point count of ``sequences/XX/velodyne/NNNNNN.bin`` (from its size).

    Raises:
        SSCDataError: the scan is absent or its size is not 16 bytes/point.
    """
    path = osp.join(data_root, 'sequences', sequence, 'velodyne',
                    f'{frame}.bin')
    if not osp.isfile(path):
        raise SSCDataError(f'{path}: no scan for frame {sequence}/{frame}, so '
                           'the prediction length cannot be checked (wrong '
                           '--data-root, or a prediction for a frame that '
                           'does not exist?)')
    size = osp.getsize(path)
    if size % 16:
        raise SSCDataError(f'{path}: scan size {size} bytes is not a '
                           'multiple of 16 (4 float32 per point)')
    return size // 16


def id_space_agreement(values: np.ndarray, gt_raw: np.ndarray,
                       label_map: Optional[LabelMap] = None
                       ) -> Dict[str, float]:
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
        out[space] = (float((pred[scored] == gt[scored]).mean())
                      if scored.any() else 0.0)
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
                frames.append(parse_sequence_frame(line))
            except SSCDataError as e:
                raise SSCDataError(f'{path}:{lineno}: {e}') from e
    return frames


def _scan_frames(data_root: str, sequences: Sequence[Union[str, int]]
                 ) -> List[Tuple[str, str]]:
    """Scans of ``sequences`` sorted by sequence, then frame."""
    frames = []
    for seq in sorted(f'{int(s):02d}' for s in sequences):
        vel = osp.join(data_root, 'sequences', seq, 'velodyne')
        if osp.isdir(vel):
            frames.extend((seq, f[:-4]) for f in sorted(os.listdir(vel))
                          if f.endswith('.bin') and not f.startswith('.'))
    return frames


# --------------------------------------------------------------------------- #
# the conversion loop shared by every format
@dataclass
class _Item:
    source: str                       # file (and entry) the labels come from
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
        lines = [f'{self.fmt}: wrote {len(self.written)} prediction files '
                 f'under {osp.join(self.out_root, "sequences")} ({seqs}); '
                 f'ids read as {self.id_space!r} ({ID_SPACES[self.id_space]})'
                 ]
        if self.replaced:
            lines.append(f'{self.replaced} existing files were replaced')
        if self.id_check:
            lines.append('id-space check vs GT labels (point agreement): '
                         + ', '.join(f'{k} {v:.1%}'
                                     for k, v in self.id_check.items()))
        if not self.lengths_checked:
            lines.append('lengths were not checked against the scans (give '
                         '--data-root to check them)')
        return '\n'.join(lines)


def _check_duplicates(items: Sequence[_Item]) -> None:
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


def _convert(items: List[_Item], fmt: str, out_root: str,
             data_root: Optional[str], id_space: str, label_map: LabelMap,
             check_ids: bool, progress: bool) -> ConversionReport:
    if id_space not in ID_SPACES:
        raise ValueError(f'unknown id_space {id_space!r}; choose one of '
                         f'{sorted(ID_SPACES)}')
    if not items:
        raise SSCDataError(f'{fmt}: nothing to convert')
    _check_duplicates(items)
    items = sorted(items, key=lambda it: (it.sequence, it.frame))
    report = ConversionReport(fmt, id_space, out_root,
                              lengths_checked=data_root is not None)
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
            gt_path = osp.join(data_root, 'sequences', it.sequence, 'labels',
                               f'{it.frame}.label')
            if check_ids and report.id_check is None and osp.isfile(gt_path):
                report.id_check = _check_id_space(values, gt_path, id_space,
                                                  label_map, it.source)
        path = prediction_label_path(out_root, it.sequence, it.frame)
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


def _load_npy(path: str) -> Callable[[], np.ndarray]:
    def load() -> np.ndarray:
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise SSCDataError(f'{path}: cannot read as .npy ({e})') from e
    return load


def _list_sources(src: str, pattern: str, what: str) -> List[str]:
    if osp.isfile(src):
        return [src]
    if not osp.isdir(src):
        raise SSCDataError(f'{src}: no such file or directory')
    files = sorted(f for f in glob.glob(osp.join(src, pattern))
                   if not osp.basename(f).startswith('.'))
    if not files:
        raise SSCDataError(f'{src}: no {pattern} files ({what})')
    return files


# --------------------------------------------------------------------------- #
# the three formats
def convert_pointcept(src: str, out_root: str,
                      data_root: Optional[str] = None,
                      id_space: str = DEFAULT_ID_SPACE['pointcept'],
                      label_map: Optional[LabelMap] = None,
                      check_ids: bool = True,
                      progress: bool = True) -> ConversionReport:
    """Convert Pointcept's ``<seq>_<frame>_pred.npy`` files.

    Pointcept's ``SemSegTester`` saves one int array per scan, named after
    the data name ``<sequence>_<frame>``, in ``exp/.../result/``.

    Args:
        src: The ``result/`` directory (only ``*_pred.npy`` directly in it
            are read; ``submit/`` is already in the target layout) or one
            file.
        out_root: Root of the prediction tree to write.
        data_root: SemanticKITTI root; when given, each file's length is
            checked against its scan and the id space against GT labels.
        id_space: See :data:`ID_SPACES` (default ``'zero_based'``).
        label_map: Label map; SemanticKITTI's by default.
        check_ids: Check the id space on the first frame with GT labels.
        progress: Show a progress bar (stderr).

    Returns:
        ConversionReport: What was written.

    Raises:
        SSCDataError: unparseable names, duplicates, bad ids or lengths
            (the file is named).

    Examples:
        >>> convert_pointcept('exp/semantic_kitti/spunet/result',
        ...                   'preds/spunet')  # doctest: +SKIP
    """
    files = _list_sources(src, '*_pred.npy',
                          'Pointcept writes result/<seq>_<frame>_pred.npy')
    items = []
    for f in files:
        seq, frame = parse_sequence_frame(osp.basename(f))
        items.append(_Item(f, seq, frame, _load_npy(f)))
    return _convert(items, 'pointcept', out_root, data_root, id_space,
                    label_map or SEMANTIC_KITTI, check_ids, progress)


def convert_openpcseg(src: str, out_root: str,
                      data_root: Optional[str] = None,
                      sequences: Optional[Sequence[Union[str, int]]] = None,
                      frame_list: Optional[Union[str, Sequence[Tuple[str,
                                                                     str]]]]
                      = None,
                      sequence: Optional[Union[str, int]] = None,
                      id_space: str = DEFAULT_ID_SPACE['openpcseg'],
                      label_map: Optional[LabelMap] = None,
                      check_ids: bool = True,
                      progress: bool = True) -> ConversionReport:
    """Convert OpenPCSeg's per-scan ``.npy`` predictions.

    OpenPCSeg's ``infer.py`` names outputs by a 10-digit running index
    (``0000000000.npy``...), not by sequence/frame. The index is mapped
    through ``frame_list`` if given, else through the scans of
    ``data_root``'s ``sequences`` sorted by sequence then frame (assumed to
    be the order OpenPCSeg enumerated them). Files already named
    ``<seq>_<frame>.npy`` (or bare ``<frame>.npy`` with ``sequence``) are
    used as named.

    Args:
        src: Output directory of ``infer.py`` (``*.npy``) or one file.
        out_root: Root of the prediction tree to write.
        data_root: SemanticKITTI root (lengths, id check and, without
            ``frame_list``, the index order).
        sequences: Sequences the inference ran on, for the index order
            (e.g. ``SPLITS['val']``).
        frame_list: Explicit index order: a text file for
            :func:`read_frame_list` or a list of ``(seq, frame)``.
        sequence: Sequence of bare ``<frame>.npy`` names.
        id_space: See :data:`ID_SPACES` (default ``'learning_map'``).
        label_map: Label map; SemanticKITTI's by default.
        check_ids: Check the id space on the first frame with GT labels.
        progress: Show a progress bar (stderr).

    Returns:
        ConversionReport: What was written.

    Raises:
        SSCDataError: an index beyond the frame list, names that mix both
            styles, duplicates, bad ids or lengths (the file is named).

    Examples:
        >>> convert_openpcseg('output/infer', 'preds/minkunet',
        ...                   data_root='data/kitti',
        ...                   sequences=['08'])  # doctest: +SKIP
    """
    files = _list_sources(src, '*.npy', 'OpenPCSeg infer.py writes '
                          '<10-digit index>.npy')
    indexed = [f for f in files
               if _INDEX_STEM.match(osp.basename(f)[:-len('.npy')])]
    named = [f for f in files if f not in indexed]
    if indexed and named:
        raise SSCDataError(
            f'{src}: mixes running-index names ({osp.basename(indexed[0])}) '
            f'and sequence/frame names ({osp.basename(named[0])}); convert '
            'them separately')
    items = []
    if indexed:
        if frame_list is not None:
            order = (read_frame_list(frame_list)
                     if isinstance(frame_list, str) else
                     [parse_sequence_frame(f'{s}_{f}') for s, f in frame_list])
            origin = (frame_list if isinstance(frame_list, str)
                      else 'the frame list')
        elif data_root is not None and sequences:
            order = _scan_frames(data_root, sequences)
            origin = (f'the sorted scans of sequences {list(sequences)} '
                      f'under {data_root}')
        else:
            raise SSCDataError(
                f'{src}: OpenPCSeg files are named by a running index; give '
                'the frame order: frame_list (--frame-list FILE) or '
                'data_root + sequences (--data-root ROOT --split/--sequences)')
        if not order:
            raise SSCDataError(f'{src}: the frame order ({origin}) is empty')
        for f in indexed:
            idx = int(osp.basename(f)[:-len('.npy')])
            if idx >= len(order):
                raise SSCDataError(
                    f'{f}: running index {idx} but {origin} has only '
                    f'{len(order)} frames; was the inference run on other '
                    'sequences?')
            seq, frame = order[idx]
            items.append(_Item(f, seq, frame, _load_npy(f)))
        if len(indexed) != len(order):
            print_log(f'{src}: {len(indexed)} index files for {len(order)} '
                      f'frames in {origin}; only those present are converted',
                      logger='current', level=30)
    else:
        for f in named:
            seq, frame = parse_sequence_frame(osp.basename(f), sequence)
            items.append(_Item(f, seq, frame, _load_npy(f)))
    return _convert(items, 'openpcseg', out_root, data_root, id_space,
                    label_map or SEMANTIC_KITTI, check_ids, progress)


def _lidar_path(entry: dict) -> Optional[str]:
    path = entry.get('lidar_path')
    if path is None and isinstance(entry.get('lidar_points'), dict):
        path = entry['lidar_points'].get('lidar_path')
    return str(path) if path is not None else None


def _json_entries(path: str) -> List[dict]:
    try:
        with open(path, encoding='utf-8') as f:
            obj = json.load(f)
    except (OSError, ValueError) as e:
        raise SSCDataError(f'{path}: cannot read as JSON ({e})') from e
    if isinstance(obj, dict) and 'pts_semantic_mask' not in obj:
        for key in ('predictions', 'results', 'data_list'):
            if isinstance(obj.get(key), list):
                obj = obj[key]
                break
    entries = obj if isinstance(obj, list) else [obj]
    for i, e in enumerate(entries):
        if not isinstance(e, dict) or 'pts_semantic_mask' not in e:
            keys = sorted(e) if isinstance(e, dict) else type(e).__name__
            raise SSCDataError(
                f'{path}: entry {i} has no "pts_semantic_mask" (got {keys}); '
                'expected mmdet3d segmentation output: {"pts_semantic_mask": '
                '[...]} per scan, or a list of them with "lidar_path"')
    return entries


def _as_label_array(mask, source: str) -> np.ndarray:
    try:
        arr = np.asarray(mask)
    except ValueError as e:  # ragged nested lists
        raise SSCDataError(f'{source}: "pts_semantic_mask" is not a flat '
                           f'list of labels ({e})') from e
    if arr.dtype == object:
        raise SSCDataError(f'{source}: "pts_semantic_mask" holds non-numeric '
                           'values')
    if np.issubdtype(arr.dtype, np.integer) and arr.size:
        if arr.min() >= np.iinfo(np.int32).min and \
                arr.max() <= np.iinfo(np.int32).max:
            arr = arr.astype(np.int32)
    return arr


def _single_json_mask(path: str, key: Tuple[str, str],
                      sequence: Optional[Union[str, int]]) -> np.ndarray:
    """Mask of a per-scan JSON file, checking it holds one entry whose
    ``lidar_path`` (if any) names the same frame as ``key``."""
    entries = _json_entries(path)
    if len(entries) != 1:
        raise SSCDataError(
            f'{path}: named like a per-scan file (frame {key[0]}/{key[1]}) '
            f'but holds {len(entries)} entries')
    lidar = _lidar_path(entries[0])
    if lidar is not None:
        try:
            other = parse_sequence_frame(lidar, sequence)
        except SSCDataError:
            other = key
        if other != key:
            raise SSCDataError(
                f'{path}: the file name says frame {key[0]}/{key[1]} but its '
                f'"lidar_path" {lidar} says {other[0]}/{other[1]}')
    return _as_label_array(entries[0]['pts_semantic_mask'], path)


def convert_mmdet3d(src: str, out_root: str,
                    data_root: Optional[str] = None,
                    sequence: Optional[Union[str, int]] = None,
                    id_space: str = DEFAULT_ID_SPACE['mmdet3d'],
                    label_map: Optional[LabelMap] = None,
                    check_ids: bool = True,
                    progress: bool = True) -> ConversionReport:
    """Convert mmdet3d's JSON segmentation outputs.

    Two shapes are read:

    * one JSON per scan, ``{"pts_semantic_mask": [...]}`` as
      ``LidarSeg3DInferencer(out_dir=...)`` writes to
      ``out_dir/preds/<scan basename>.json``. The name carries no sequence:
      pass ``sequence`` (run the inferencer once per sequence), or keep
      names ``<seq>_<frame>.json``; a file whose name names no frame is
      placed by its ``lidar_path``, and a ``lidar_path`` that contradicts
      the file name is an error;
    * a JSON list of such dicts (or ``{"predictions": [...]}``), each with a
      ``lidar_path`` (or ``lidar_points.lidar_path``) such as
      ``sequences/08/velodyne/000005.bin``.

    Args:
        src: A ``.json`` file, or a directory of them (its ``preds/``
            subdirectory is used when it holds no JSON itself).
        out_root: Root of the prediction tree to write.
        data_root: SemanticKITTI root; lengths and id space are checked.
        sequence: Sequence of bare ``<frame>.json`` names.
        id_space: See :data:`ID_SPACES` (default ``'zero_based'``: mmdet3d's
            19 classes with car = 0 and 19 = unlabeled).
        label_map: Label map; SemanticKITTI's by default.
        check_ids: Check the id space on the first frame with GT labels.
        progress: Show a progress bar (stderr).

    Returns:
        ConversionReport: What was written.

    Raises:
        SSCDataError: unreadable JSON, entries without a mask or a
            recoverable frame, duplicates, bad ids or lengths (file named).

    Examples:
        >>> convert_mmdet3d('outputs/preds', 'preds/minkunet',
        ...                 sequence='08')  # doctest: +SKIP
    """
    if (osp.isdir(src) and not glob.glob(osp.join(src, '*.json'))
            and osp.isdir(osp.join(src, 'preds'))):
        src = osp.join(src, 'preds')
    files = _list_sources(src, '*.json', 'mmdet3d writes preds/<name>.json')
    items = []
    for f in files:
        try:  # a per-scan file named after its scan: read it when writing
            seq, frame = parse_sequence_frame(f, sequence)
        except SSCDataError as err:
            name_error = err
        else:
            items.append(_Item(f, seq, frame,
                               lambda f=f, key=(seq, frame):
                               _single_json_mask(f, key, sequence)))
            continue
        entries = _json_entries(f)
        if len(entries) == 1 and _lidar_path(entries[0]) is None:
            raise name_error
        if len(entries) == 1:
            seq, frame = parse_sequence_frame(_lidar_path(entries[0]),
                                              sequence)
            del entries  # re-read when writing, to bound memory
            items.append(_Item(f, seq, frame,
                               lambda f=f, key=(seq, frame):
                               _single_json_mask(f, key, sequence)))
            continue
        for i, e in enumerate(entries):
            lidar = _lidar_path(e)
            if lidar is None:
                raise SSCDataError(
                    f'{f}: entry {i} of {len(entries)} has no "lidar_path" '
                    '(or "lidar_points": {"lidar_path"}), and the file name '
                    'names no frame, so its frame is unknown (name per-scan '
                    'files <frame>.json and pass --sequence, or '
                    '<seq>_<frame>.json)')
            try:
                seq, frame = parse_sequence_frame(lidar, sequence)
            except SSCDataError as err:
                raise SSCDataError(f'{f}: entry {i}: {err}') from err
            mask = _as_label_array(e['pts_semantic_mask'], f'{f}[{i}]')
            items.append(_Item(f'{f}[{i}]', seq, frame,
                               lambda m=mask: m))
    return _convert(items, 'mmdet3d', out_root, data_root, id_space,
                    label_map or SEMANTIC_KITTI, check_ids, progress)
