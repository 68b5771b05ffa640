"""The SemanticKITTI directory tree: sequence ids, frame ids and every path.

The one place that knows where a frame's files live under
``ROOT/sequences/XX/`` (:data:`FRAME_FILES`: ``velodyne/``, ``labels/``,
``voxels/``, ``predictions/``, ``probs/``; ``poses.txt``, ``calib.txt``) and
the official :data:`SPLITS`. Sequence ids are two digits, frame ids six;
every function takes ints or digit strings and raises :class:`ValueError`
naming anything else, so a bad id fails where it enters, not as a missing
file later. The tree: docs/semantickitti.md#data-layout-and-splits.
"""
import os
import os.path as osp
import re
from typing import Dict, List, Optional, Tuple, Union

from .io import SSCDataError

__all__ = [
    'SPLITS', 'FRAME_FILES', 'VOXEL_KINDS', 'PREDICTION_PATTERN',
    'PROBS_PATTERN', 'sequence_id', 'frame_id', 'sequences_root',
    'sequence_dir', 'frame_path', 'scan_path', 'point_label_path',
    'voxel_path', 'prediction_path', 'prediction_label_path', 'poses_path',
    'calib_path', 'list_frames', 'list_sequence_frames', 'parse_sequence_frame'
]

Id = Union[str, int]

#: The official split (semantic-kitti.yaml): sequence ids per split.
SPLITS: Dict[str, List[str]] = {
    'train': ['00', '01', '02', '03', '04', '05', '06', '07', '09', '10'],
    'val': ['08'],
    'test': [f'{i:02d}' for i in range(11, 22)],
}
SPLITS['trainval'] = sorted(SPLITS['train'] + SPLITS['val'])

#: ``kind: (directory under sequences/XX, suffix)`` of every per-frame file.
FRAME_FILES: Dict[str, Tuple[str, str]] = {
    'velodyne': ('velodyne', '.bin'),
    'labels': ('labels', '.label'),
    'bin': ('voxels', '.bin'),
    'label': ('voxels', '.label'),
    'invalid': ('voxels', '.invalid'),
    'occluded': ('voxels', '.occluded'),
    'predictions': ('predictions', '.label'),
    'probs': ('probs', '.npy'),
}

#: The kinds of ``voxels/`` files (:func:`voxel_path`).
VOXEL_KINDS: Tuple[str, ...] = ('bin', 'label', 'invalid', 'occluded')

#: Path of a frame's predictions relative to a prediction root, formatted
#: with ``seq`` and ``frame`` (the default of the dataset and the point
#: evaluator; a user may point them at another layout).
PREDICTION_PATTERN = 'sequences/{seq}/predictions/{frame}.label'

#: Path of a frame's per-point class scores relative to a prediction root
#: (``tools/make_pseudo_labels.py --probs``; ``LoadPseudoLabels(
#: source='probs')`` reads them with ``pseudo_label_pattern`` set to it).
PROBS_PATTERN = 'sequences/{seq}/probs/{frame}.npy'

_SEQ_DIGITS, _FRAME_DIGITS = 2, 6
_FRAME_STEM = re.compile(r'^\d{6}$')

# parse_sequence_frame: names segmentors and frame lists use
_NAME_SEQ_FRAME = re.compile(r'^(\d{1,2})[_/ ](\d{1,6})(?:_pred)?$')
_NAME_FRAME = re.compile(r'^(\d{1,6})(?:_pred)?$')
_NAME_SEQ_DIR = re.compile(r'(?:^|/)sequences/(\d{1,2})/')


def _digits(value: Id, width: int, what: str) -> str:
    # bool is an int subclass; True as sequence 1 is always a caller bug
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise ValueError(f'{what} {value!r} must be an int or a digit '
                         f'string, not {type(value).__name__}')
    text = str(value).strip() if isinstance(value, str) else str(value)
    if isinstance(value, int) and value < 0:
        raise ValueError(f'{what} {value!r} is negative')
    if not text.isdigit() or not text.isascii():
        raise ValueError(f'{what} {value!r} is not a number (a SemanticKITTI '
                         f'{what} has {width} digits)')
    if int(text) >= 10**width:
        raise ValueError(f'{what} {value!r} has more than {width} digits '
                         f'(at most {10 ** width - 1})')
    return f'{int(text):0{width}d}'


def sequence_id(seq: Id) -> str:
    """Two-digit sequence id (``8`` / ``'8'`` / ``'08'`` -> ``'08'``).

    Args:
        seq: Sequence number, 0..99.

    Returns:
        str: The zero-padded id.

    Raises:
        ValueError: negative, more than two digits, or not a number.

    Examples:
        >>> sequence_id(8), sequence_id('21')
        ('08', '21')
    """
    return _digits(seq, _SEQ_DIGITS, 'sequence')


def frame_id(frame: Id) -> str:
    """Six-digit frame id (``5`` / ``'000005'`` -> ``'000005'``).

    Args:
        frame: Frame number, 0..999999.

    Returns:
        str: The zero-padded id.

    Raises:
        ValueError: negative, more than six digits, or not a number.

    Examples:
        >>> frame_id(5)
        '000005'
    """
    return _digits(frame, _FRAME_DIGITS, 'frame')


def sequences_root(root: str) -> str:
    """``root/sequences``."""
    return osp.join(root, 'sequences')


def sequence_dir(root: str, seq: Id) -> str:
    """``root/sequences/XX``.

    Examples:
        >>> sequence_dir('/r', 8)
        '/r/sequences/08'
    """
    return osp.join(sequences_root(root), sequence_id(seq))


def frame_path(root: str, seq: Id, frame: Id, kind: str) -> str:
    """Path of one per-frame file of :data:`FRAME_FILES` kind ``kind``.

    Args:
        root: Root holding ``sequences/``.
        seq: Sequence id.
        frame: Frame id.
        kind: A key of :data:`FRAME_FILES` (``'velodyne'``, ``'labels'``,
            ``'bin'``, ``'label'``, ``'invalid'``, ``'occluded'``,
            ``'predictions'``, ``'probs'``).

    Raises:
        ValueError: unknown kind or a bad id.
    """
    try:
        sub, suffix = FRAME_FILES[kind]
    except KeyError:
        raise ValueError(f'unknown frame file kind {kind!r}; choose one of '
                         f'{sorted(FRAME_FILES)}') from None
    return osp.join(sequence_dir(root, seq), sub, frame_id(frame) + suffix)


def scan_path(root: str, seq: Id, frame: Id) -> str:
    """``root/sequences/XX/velodyne/NNNNNN.bin``.

    Examples:
        >>> scan_path('/r', 8, 5)
        '/r/sequences/08/velodyne/000005.bin'
    """
    return frame_path(root, seq, frame, 'velodyne')


def point_label_path(root: str, seq: Id, frame: Id) -> str:
    """``root/sequences/XX/labels/NNNNNN.label`` (GT point labels)."""
    return frame_path(root, seq, frame, 'labels')


def voxel_path(root: str, seq: Id, frame: Id, kind: str = 'bin') -> str:
    """``root/sequences/XX/voxels/NNNNNN.{bin,label,invalid,occluded}``.

    Raises:
        ValueError: ``kind`` is not one of :data:`VOXEL_KINDS`, or a bad id.

    Examples:
        >>> voxel_path('/r', '08', '000005', 'invalid')
        '/r/sequences/08/voxels/000005.invalid'
    """
    if kind not in VOXEL_KINDS:
        raise ValueError(f'unknown voxel file kind {kind!r}; choose one of '
                         f'{list(VOXEL_KINDS)}')
    return frame_path(root, seq, frame, kind)


def prediction_path(root: str, seq: Id, frame: Id) -> str:
    """``root/sequences/XX/predictions/NNNNNN.label``.

    The same layout holds per-point pseudo-labels (uint32 per point) and
    SSC submissions (uint16 per voxel).
    """
    return frame_path(root, seq, frame, 'predictions')


def prediction_label_path(out_root: str, sequence: Id, frame: Id) -> str:
    """Alias of :func:`prediction_path` (the converters' historical name)."""
    return prediction_path(out_root, sequence, frame)


def poses_path(root: str, seq: Id) -> str:
    """``root/sequences/XX/poses.txt``."""
    return osp.join(sequence_dir(root, seq), 'poses.txt')


def calib_path(root: str, seq: Id) -> str:
    """``root/sequences/XX/calib.txt``."""
    return osp.join(sequence_dir(root, seq), 'calib.txt')


def list_frames(seq_dir: str, kind: str = 'bin') -> List[str]:
    """Sorted frame ids of a sequence directory that have a ``kind`` file.

    Only six-digit stems count (hidden files, temporary files of an
    interrupted write and other strays are not frames).

    Args:
        seq_dir: A ``sequences/XX`` directory.
        kind: A key of :data:`FRAME_FILES`; ``'bin'`` (``voxels/*.bin``,
            the SSC frames) by default.

    Returns:
        list: ``['000000', '000005', ...]``; empty if the directory is absent.
    """
    try:
        sub, suffix = FRAME_FILES[kind]
    except KeyError:
        raise ValueError(f'unknown frame file kind {kind!r}; choose one of '
                         f'{sorted(FRAME_FILES)}') from None
    directory = osp.join(seq_dir, sub)
    if not osp.isdir(directory):
        return []
    return sorted(
        f[:-len(suffix)] for f in os.listdir(directory)
        if f.endswith(suffix) and _FRAME_STEM.match(f[:-len(suffix)]))


def list_sequence_frames(root: str, seq: Id, kind: str = 'bin') -> List[str]:
    """:func:`list_frames` of ``root/sequences/XX``."""
    return list_frames(sequence_dir(root, seq), kind)


def parse_sequence_frame(name: str,
                         sequence: Optional[Id] = None) -> Tuple[str, str]:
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
        >>> parse_sequence_frame('08_000005_pred.npy')
        ('08', '000005')
        >>> parse_sequence_frame('preds/000005.json', sequence='08')
        ('08', '000005')
    """
    text = str(name).strip().replace('\\', '/')
    base = text.rsplit('/', 1)[-1]
    stem = base.split('.', 1)[0]
    m_pair = _NAME_SEQ_FRAME.match(stem)
    m_frame = _NAME_FRAME.match(stem)
    seq_dir = _NAME_SEQ_DIR.search(text)
    m_entry = _NAME_SEQ_FRAME.match(text)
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
    try:
        return sequence_id(seq), frame_id(frame)
    except ValueError as e:  # a given --sequence of three digits
        raise SSCDataError(f'{name}: {e}') from e
