"""SemanticKITTI SSC submission writer and checker.

:class:`SubmissionWriter` writes ``DIR/sequences/XX/predictions/NNNNNN.label``
atomically: one uint16 raw id per voxel (train ids through
``learning_map_inv``), ``[x, y, z]`` with z fastest, what
``evaluate_completion.py`` and the benchmark's validator read.
:func:`check_submission` applies the server's rules to a folder or zip (and
checks the values); :func:`write_submission_zip` writes the archive. See
docs/semantickitti.md#submissions-to-the-benchmark-server.
"""
import os
import os.path as osp
import re
import time
import zipfile
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..core.grid import SEMANTIC_KITTI_GRID
from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import SSCDataError, atomic_output, layout, write_voxel_labels
from ..utils.arrays import to_numpy

__all__ = [
    'SubmissionWriter', 'submission_path', 'write_ssc_prediction',
    'sample_token', 'sample_sequence_frame', 'SubmissionReport',
    'SubmissionError', 'check_submission', 'write_submission_zip',
    'DESCRIPTION_FILE', 'DESCRIPTION_TEMPLATE'
]


def sample_token(sample: Mapping) -> str:
    """A printable name of a data sample (``'08/000000'`` or its index)."""
    if sample.get('token'):
        return str(sample['token'])
    seq, frame = sample.get('sequence'), sample.get('frame_id')
    if seq is not None and frame is not None:
        return f'{seq}/{frame}'
    if sample.get('sample_idx') is not None:
        return f'sample {sample["sample_idx"]}'
    return '<unnamed sample>'


def sample_sequence_frame(sample: Mapping) -> Tuple[str, str]:
    """``(sequence, frame_id)`` of a data sample, zero-padded (``'08'``,
    ``'000000'``), from its ``sequence``/``frame_id`` meta or its ``token``.

    Raises:
        KeyError: neither is present.
    """
    seq, frame = sample.get('sequence'), sample.get('frame_id')
    if (seq is None or frame is None) and sample.get('token'):
        parts = str(sample['token']).replace('\\', '/').split('/')
        if len(parts) == 2:
            seq, frame = parts
    if seq is None or frame is None:
        raise KeyError(
            f'{sample_token(sample)}: the data sample has no `sequence`/'
            '`frame_id` (or `token`) metainfo, so its submission path is '
            "unknown; keep them in PackSSCInputs' meta_keys")
    return (_padded(str(seq),
                    layout.sequence_id), _padded(str(frame), layout.frame_id))


def _padded(value: str, pad) -> str:
    # also names pictures of other data: non-KITTI ids stay as given
    try:
        return pad(value)
    except ValueError:
        return value


def submission_path(root: str, sequence: Union[str, int],
                    frame_id: Union[str, int]) -> str:
    """``root/sequences/XX/predictions/NNNNNN.label``.

    Raises:
        ValueError: ``sequence`` or ``frame_id`` is not a SemanticKITTI id.

    Examples:
        >>> submission_path('out', 8, 5)
        'out/sequences/08/predictions/000005.label'
    """
    return layout.prediction_path(root, sequence, frame_id)


def write_ssc_prediction(path: str,
                         pred: Any,
                         label_map: LabelMap = SEMANTIC_KITTI,
                         dims: Optional[Sequence[int]] = None) -> None:
    """Write one ``[x, y, z]`` grid of train ids as uint16 raw ids.

    Args:
        path: Output ``.label`` path (parents are created).
        pred: Train ids 0..C-1 (numpy or torch), ``[x, y, z]``.
        label_map: Provides ``train_to_raw`` (``learning_map_inv``).
        dims: Expected grid shape (e.g. ``(256, 256, 32)``); checked if given.

    Raises:
        SSCDataError: wrong rank/shape, or values outside the train ids.
    """
    arr = to_numpy(pred)
    if arr.ndim != 3:
        raise SSCDataError(f'{path}: a prediction must be a 3-D [x, y, z] '
                           f'grid, got shape {arr.shape}')
    if dims is not None and tuple(arr.shape) != tuple(dims):
        raise SSCDataError(f'{path}: prediction shape {arr.shape} differs '
                           f'from the expected grid {tuple(dims)}')
    if not np.issubdtype(arr.dtype, np.integer):
        raise SSCDataError(f'{path}: predictions must be integer train ids, '
                           f'got dtype {arr.dtype}')
    try:
        raw = label_map.train_to_raw(arr)
    except ValueError as e:
        raise SSCDataError(f'{path}: {e}') from e
    write_voxel_labels(path, np.ascontiguousarray(raw, dtype=np.uint16))


class SubmissionWriter:
    """Write model predictions in the SemanticKITTI SSC submission layout.

    Predictions of flipped samples (``flip_x``/``flip_y`` metainfo set by
    ``RandomFlipSSC``) are flipped back first, so files are always in the
    scan's own frame.

    Args:
        out_dir: Submission root; files go to
            ``out_dir/sequences/XX/predictions/NNNNNN.label``.
        label_map: Label map providing ``learning_map_inv``.
        dims: Optional expected grid shape checked on every prediction.

    Examples:
        >>> import tempfile
        >>> path = SubmissionWriter(tempfile.mkdtemp()).write(dict(
        ...     pred_ssc=np.ones((256, 256, 32), np.uint8),
        ...     sequence='11', frame_id='000005'))
        >>> path.endswith('sequences/11/predictions/000005.label')
        True
    """

    def __init__(self,
                 out_dir: str,
                 label_map: Optional[LabelMap] = None,
                 dims: Optional[Sequence[int]] = None) -> None:
        if not out_dir:
            raise ValueError('SubmissionWriter needs an output directory')
        self.out_dir = str(out_dir)
        self.label_map = label_map or SEMANTIC_KITTI
        self.dims = tuple(dims) if dims is not None else None
        self.num_written = 0

    def write(self, sample: Any) -> str:
        """Write one data sample's ``pred_ssc``; return the file path.

        Args:
            sample: Dict or data element with ``pred_ssc`` and
                ``sequence``/``frame_id`` (or ``token``) metainfo.

        Returns:
            str: The path written.
        """
        if hasattr(sample, 'to_dict'):
            sample = sample.to_dict()
        if 'pred_ssc' not in sample:
            raise KeyError(f'{sample_token(sample)}: no `pred_ssc` to write')
        seq, frame = sample_sequence_frame(sample)
        pred = to_numpy(sample['pred_ssc'])
        if sample.get('flip_x'):
            pred = pred[::-1]
        if sample.get('flip_y'):
            pred = pred[:, ::-1]
        path = submission_path(self.out_dir, seq, frame)
        write_ssc_prediction(path, pred, self.label_map, self.dims)
        self.num_written += 1
        return path


# --------------------------------------------------------------------------- #
# checking and zipping a submission for the benchmark server (CodaLab)

#: The optional file the server's validator accepts at the zip root.
DESCRIPTION_FILE = 'description.txt'
#: The template the benchmark's README asks ``description.txt`` to follow.
DESCRIPTION_TEMPLATE = ('method name: \nmethod description: \nproject url: \n'
                        'publication url: \nbibtex: \n'
                        'organization or affiliation: \n')
_SEQUENCES_DIR = 'sequences'
_ENTRY = re.compile(r'^sequences/(\d{2})/predictions/(\d{6})\.label$')


class SubmissionError(ValueError):
    """A submission cannot be checked or zipped (bad arguments or a refused
    check); the message is one line."""


@dataclass
class SubmissionReport:
    """What :func:`check_submission` found.

    Attributes:
        path: The folder or ``.zip`` checked.
        kind: ``'folder'`` or ``'zip'``.
        task: ``'completion'``.
        split: The split the expected frames come from (or ``None``).
        sequences: Sequence ids checked.
        completeness_checked: Whether the expected frames were listed from a
            dataset tree (``data_root``); if not, only the files present
            were checked for format.
        expected: Number of frames expected (0 if not listed).
        found: Number of prediction files present (``.label`` entries).
        valid: Prediction files that passed every format check.
        missing: Expected entries (``sequences/XX/predictions/NNNNNN.label``)
            absent from the submission.
        bad: ``(entry, reason)`` of every file that fails a check.
        extra: Entries the server would refuse as unneeded.
        errors: Structural problems (zip name, directory level, directory
            entries, dataset tree).
        notes: Warnings that do not make the submission fail.
        size_bytes: Size of the archive (zip) or of the files a zip would
            hold (folder, uncompressed).
        has_description: Whether ``description.txt`` is present.
    """
    path: str
    kind: str
    task: str = 'completion'
    split: Optional[str] = None
    sequences: List[str] = field(default_factory=list)
    completeness_checked: bool = False
    expected: int = 0
    found: int = 0
    valid: int = 0
    missing: List[str] = field(default_factory=list)
    bad: List[Tuple[str, str]] = field(default_factory=list)
    extra: List[str] = field(default_factory=list)
    errors: List[str] = field(default_factory=list)
    notes: List[str] = field(default_factory=list)
    size_bytes: int = 0
    has_description: bool = False

    @property
    def ok(self) -> bool:
        """``True`` if nothing is missing, bad, extra or wrong."""
        return not (self.missing or self.bad or self.extra or self.errors)

    @property
    def size_mib(self) -> float:
        """:attr:`size_bytes` in MiB."""
        return self.size_bytes / 2**20

    def problems(self) -> str:
        """One line: the counts of what is wrong (``''`` if :attr:`ok`)."""
        kinds = (('missing', self.missing), ('bad', self.bad),
                 ('extra', self.extra), ('structural error', self.errors))
        return ', '.join(f'{len(v)} {name}' for name, v in kinds if v)

    def summary(self, max_items: int = 10) -> str:
        """A few lines for a terminal or a log.

        Args:
            max_items: List at most this many entries per kind of problem.

        Returns:
            str: The report, first line ``... OK`` or ``... NOT ACCEPTED``.
        """
        status = 'OK' if self.ok else 'NOT ACCEPTED (' + self.problems() + ')'
        seqs = _sequence_range(self.sequences)
        what = f'sequences {seqs}' if seqs else 'no sequences'
        if self.split:
            what += f', split {self.split}'
        if self.completeness_checked:
            frames = (f'{self.found} prediction files for {self.expected} '
                      f'expected frames ({what})')
        else:
            frames = (f'{self.found} prediction files ({what}); completeness '
                      'not checked (no data_root to list the frames from)')
        size = (f'{self.size_bytes:,} bytes ({self.size_mib:.1f} MiB'
                f'{", uncompressed" if self.kind == "folder" else ""})')
        lines = [
            f'submission {self.path} ({self.kind}, {self.task}): {status}',
            f'  frames: {frames}; {self.valid} valid',
            f'  size: {size}; description.txt: '
            f'{"yes" if self.has_description else "no"}',
        ]
        lines += [f'  error: {e}' for e in self.errors]
        for name, items in (('missing', self.missing), ('bad', [
                f'{entry}: {why}' for entry, why in self.bad
        ]), ('extra', self.extra)):
            if items:
                more = (f' (first {max_items} of {len(items)})'
                        if len(items) > max_items else '')
                lines.append(f'  {name}{more}: ' +
                             '; '.join(items[:max_items]))
        lines += [f'  note: {n}' for n in self.notes]
        return '\n'.join(lines)


def _sequence_range(seqs: Sequence[str]) -> str:
    """``'11-21'`` for a run of consecutive ids, else ``'08, 11'``."""
    if not seqs:
        return ''
    nums = [int(s) for s in seqs]
    if len(nums) > 2 and nums == list(range(nums[0], nums[-1] + 1)):
        return f'{seqs[0]}-{seqs[-1]}'
    return ', '.join(seqs)


def _entry(seq: str, frame: str) -> str:
    """The zip entry of a frame (always ``/``-separated)."""
    return f'{_SEQUENCES_DIR}/{seq}/predictions/{frame}.label'


class _Source:
    """The files of a submission folder or zip, as zip-style entry names."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.prefix = ''  # an extra directory level found in the archive

    def files(self) -> Dict[str, int]:
        """``{entry: uncompressed size}`` of every file."""
        raise NotImplementedError

    def read(self, entry: str) -> bytes:
        raise NotImplementedError

    def close(self) -> None:
        pass


class _FolderSource(_Source):

    def __init__(self, path: str, report: SubmissionReport) -> None:
        super().__init__(path)
        self.report = report

    def files(self) -> Dict[str, int]:
        out, hidden = _folder_files(self.path)
        if hidden:
            self.report.notes.append(
                f'{len(hidden)} hidden file(s) ignored, not zipped (e.g. '
                f'{hidden[0]}: the temp file of an interrupted write?)')
        return {entry: osp.getsize(full) for entry, full in out.items()}

    def read(self, entry: str) -> bytes:
        with open(osp.join(self.path, *entry.split('/')), 'rb') as f:
            return f.read()


class _ZipSource(_Source):

    def __init__(self, path: str, report: SubmissionReport) -> None:
        super().__init__(path)
        self.report = report
        self.zf = zipfile.ZipFile(path)
        self.dirs = set()

    def files(self) -> Dict[str, int]:
        out: Dict[str, int] = {}
        names = []
        for info in self.zf.infolist():
            if info.filename.endswith('/'):
                self.dirs.add(info.filename)
            else:
                names.append(info.filename)
                if info.filename in out:
                    self.report.bad.append(
                        (info.filename, 'duplicate entry in the zip'))
                out[info.filename] = info.file_size
        # an extra directory level: 'sub/sequences/...' instead of 'sequences/'
        if names and not any(
                n.startswith(_SEQUENCES_DIR + '/') for n in names):
            tops = {n.split('/', 1)[0] for n in names if '/' in n}
            if len(tops) == 1:
                top = tops.pop() + '/'
                if any(
                        n.startswith(top + _SEQUENCES_DIR + '/')
                        for n in names):
                    self.prefix = top
                    self.report.errors.append(
                        f'extra directory level {top!r}: the entries must '
                        f'start with {_SEQUENCES_DIR}/ at the zip root (zip '
                        'the contents of the submission folder, not the '
                        'folder)')
        if self.prefix:
            n = len(self.prefix)
            out = {
                k[n:]: v
                for k, v in out.items() if k.startswith(self.prefix)
            }
            self.dirs = {d[n:] for d in self.dirs if d.startswith(self.prefix)}
        return out

    def read(self, entry: str) -> bytes:
        return self.zf.read(self.prefix + entry)

    def close(self) -> None:
        self.zf.close()


def _folder_files(root: str) -> Tuple[Dict[str, str], List[str]]:
    """The files of a submission folder that belong in its zip:
    ``({entry: path}, [hidden entries skipped])`` — everything under
    ``sequences/`` but hidden names, and ``description.txt``."""
    out: Dict[str, str] = {}
    hidden: List[str] = []
    desc = osp.join(root, DESCRIPTION_FILE)
    if osp.isfile(desc):
        out[DESCRIPTION_FILE] = desc
    base = osp.join(root, _SEQUENCES_DIR)
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames.sort()
        rel = osp.relpath(dirpath, root).replace(os.sep, '/')
        for name in sorted(filenames):
            entry = f'{rel}/{name}'
            if name.startswith('.') or '/.' in rel:
                hidden.append(entry)
            else:
                out[entry] = osp.join(dirpath, name)
    return out, hidden


def check_submission(path: str,
                     data_root: Optional[str] = None,
                     split: Optional[str] = 'test',
                     sequences: Optional[Sequence[Union[str, int]]] = None,
                     task: str = 'completion',
                     check_values: bool = True,
                     label_map: LabelMap = SEMANTIC_KITTI,
                     dims: Optional[Sequence[int]] = None) -> SubmissionReport:
    """Check a SemanticKITTI SSC submission the way the benchmark server's
    validator does (``validate_submission.py --task completion``), and more.

    The server's rules: a ``.zip`` whose root holds ``sequences/XX/
    predictions/NNNNNN.label`` (no extra directory level), with explicit
    directory entries ``sequences/``, ``sequences/XX/`` and
    ``sequences/XX/predictions/``; one file per ``voxels/NNNNNN.bin`` of the
    test sequences 11-21 (every 5th scan), each ``prod(dims)`` uint16
    values; no other file except an optional ``description.txt`` at the
    root. Checked here in addition: every value is a raw id of the label
    map's ``learning_map_inv`` (the server ignores other values, so a
    prediction of train ids scores nothing), duplicate zip entries.

    Args:
        path: A submission folder (holding ``sequences/``) or a ``.zip``.
        data_root: Dataset tree (``sequences/XX/voxels/*.bin``) to list the
            expected frames from; without it only the files present are
            checked (the report says so).
        split: Split of :data:`~sscp_plugin.fileio.layout.SPLITS` whose
            sequences are checked (``'test'``: 11-21), unless ``sequences``
            (then only named in the report).
        sequences: Sequence ids to check instead of the split's.
        task: Only ``'completion'`` (semantic scene completion).
        check_values: Read every file and check its values (the slow part).
        label_map: Provides the valid raw ids (``learning_map_inv``).
        dims: Grid shape, default ``SEMANTIC_KITTI_GRID.dims``.

    Returns:
        SubmissionReport: ``.ok``, the counts and lists, ``.summary()``.

    Raises:
        SubmissionError: unknown task or split, or ``path`` is neither a
            folder nor a readable zip file.
    """
    if task != 'completion':
        raise SubmissionError(f'task {task!r} is not supported; only '
                              "'completion' (semantic scene completion)")
    if sequences is not None:
        seqs = sorted({layout.sequence_id(s) for s in sequences})
    elif split is not None:
        if split not in layout.SPLITS:
            raise SubmissionError(f'unknown split {split!r}; choose one of '
                                  f'{sorted(layout.SPLITS)} or give sequences')
        seqs = list(layout.SPLITS[split])
    else:
        seqs = None
    dims = tuple(dims) if dims is not None else SEMANTIC_KITTI_GRID.dims
    path = os.fspath(path)
    is_zip = osp.isfile(path)
    report = SubmissionReport(
        path=path, kind='zip' if is_zip else 'folder', task=task, split=split)
    if is_zip:
        if not zipfile.is_zipfile(path):
            raise SubmissionError(f'{path}: not a zip file')
        if not path.endswith('.zip'):
            report.errors.append('the file name must end with ".zip" (the '
                                 'server refuses other names)')
        source: _Source = _ZipSource(path, report)
        report.size_bytes = osp.getsize(path)
    elif osp.isdir(path):
        source = _FolderSource(path, report)
    else:
        raise SubmissionError(f'{path}: no such folder or zip file')
    try:
        _check(source, report, data_root, seqs, dims,
               label_map if check_values else None)
    finally:
        source.close()
    return report


def _check(source: _Source, report: SubmissionReport, data_root: Optional[str],
           seqs: Optional[List[str]], dims: Tuple[int, ...],
           label_map: Optional[LabelMap]) -> None:
    files = source.files()
    if report.kind == 'folder':
        report.size_bytes = sum(files.values())
        if not osp.isdir(osp.join(source.path, _SEQUENCES_DIR)):
            inner = [
                d for d in sorted(os.listdir(source.path))
                if osp.isdir(osp.join(source.path, d, _SEQUENCES_DIR))
            ]
            hint = (f' (it is one level down, in {inner[0]}/)'
                    if inner else '')
            report.errors.append(
                f'no {_SEQUENCES_DIR}/ folder in {source.path}{hint}')
    report.has_description = files.pop(DESCRIPTION_FILE, None) is not None
    present: Dict[str, Tuple[str, str]] = {}
    for entry in sorted(files):
        m = _ENTRY.match(entry)
        if m is None or (seqs is not None and m.group(1) not in seqs):
            report.extra.append(entry)
        else:
            present[entry] = (m.group(1), m.group(2))
    report.found = len(present)
    if seqs is None:
        seqs = sorted({seq for seq, _ in present.values()})
    elif data_root is None:
        empty = sorted(set(seqs) - {seq for seq, _ in present.values()})
        if empty:
            report.errors.append('no prediction files for sequence(s) ' +
                                 ', '.join(empty))
    report.sequences = list(seqs)

    # the frames the server expects: one per voxels/NNNNNN.bin
    if data_root is not None:
        report.completeness_checked = True
        expected = set()
        for seq in seqs:
            frames = layout.list_sequence_frames(data_root, seq, 'bin')
            if not frames:
                report.errors.append(
                    f'{layout.sequence_dir(data_root, seq)}: no voxels/*.bin'
                    ', so its frames cannot be listed')
            expected.update(_entry(seq, f) for f in frames)
        report.expected = len(expected)
        report.missing = sorted(expected - set(present))
        unexpected = sorted(set(present) - expected)
        report.extra = sorted(report.extra + unexpected)
        for entry in unexpected:
            del present[entry]
    if report.kind == 'zip':
        wanted = [_SEQUENCES_DIR + '/'] + [
            f'{_SEQUENCES_DIR}/{s}/{d}' for s in seqs
            for d in ('', 'predictions/')
        ]
        absent = [d for d in wanted if d not in source.dirs]
        if absent:
            report.errors.append(
                f'no directory entries {", ".join(absent[:4])}'
                f'{", ..." if len(absent) > 4 else ""} (the server requires '
                'them: write the zip with write_submission_zip or `zip -r`)')
    if set(seqs) != set(layout.SPLITS['test']):
        report.notes.append(
            'the benchmark server expects all the test sequences '
            f'{_sequence_range(layout.SPLITS["test"])}')
    if not report.has_description:
        report.notes.append(
            f'no {DESCRIPTION_FILE} (optional for the server; the '
            'leaderboard asks for one: method name, description, urls, '
            'bibtex, affiliation)')

    nbytes = int(np.prod(dims)) * 2
    valid_ids = None
    if label_map is not None:
        valid_ids = np.zeros(2**16, bool)
        valid_ids[list(label_map.learning_map_inv.values())] = True
    bad = {entry for entry, _ in report.bad}
    for entry in sorted(present):
        if entry in bad:
            continue
        size = files[entry]
        if size != nbytes:
            report.bad.append(
                (entry, f'{size:,} bytes, expected {nbytes:,} (uint16 per '
                 f'voxel of the {"x".join(map(str, dims))} grid)'))
            continue
        if valid_ids is not None:
            why = _bad_values(source.read(entry), valid_ids)
            if why:
                report.bad.append((entry, why))
                continue
        report.valid += 1
    report.bad.sort()


def _bad_values(data: bytes, valid_ids: np.ndarray) -> str:
    """Why the uint16 values of ``data`` are not all valid raw ids
    (``''`` if they are)."""
    values = np.frombuffer(data, dtype='<u2')
    wrong = ~valid_ids[values]
    if not wrong.any():
        return ''
    odd = np.unique(values[wrong])
    msg = (f'{int(wrong.sum()):,} values are not raw ids of '
           f'learning_map_inv (e.g. {", ".join(map(str, odd[:5]))})')
    if values.max() < int(valid_ids.sum()):
        msg += '; they look like train ids: map them through learning_map_inv'
    return msg


def _dir_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=time.localtime()[:6])
    info.external_attr = (0o40755 << 16) | 0x10  # unix dir + MS-DOS dir flag
    return info


def write_submission_zip(submission_dir: str,
                         zip_path: Optional[str] = None,
                         description: Optional[str] = None) -> Tuple[str, int]:
    """Zip a submission folder in the layout the benchmark server takes.

    The archive holds, at its root, the directory entries ``sequences/``,
    ``sequences/XX/``, ``sequences/XX/predictions/`` and the files under
    ``sequences/`` (hidden names, e.g. temp files, skipped), plus
    ``description.txt`` (``description`` if given, else the folder's own if
    it has one); ZIP_DEFLATED. Written to a temp file that replaces
    ``zip_path`` only when complete. Run :func:`check_submission` first.

    Args:
        submission_dir: Folder holding ``sequences/XX/predictions/``.
        zip_path: Output; default ``<submission_dir>.zip``. Must end with
            ``.zip`` (the server refuses other names).
        description: Text of ``description.txt`` (see
            :data:`DESCRIPTION_TEMPLATE`).

    Returns:
        tuple: ``(zip_path, size in bytes)``.

    Raises:
        SubmissionError: no ``sequences/`` folder, or a bad ``zip_path``.
    """
    submission_dir = os.fspath(submission_dir)
    if zip_path is None:
        zip_path = submission_dir.rstrip('/\\') + '.zip'
    zip_path = os.fspath(zip_path)
    if not zip_path.endswith('.zip'):
        raise SubmissionError(f'{zip_path}: the archive name must end with '
                              '".zip" (the server refuses other names)')
    if not osp.isdir(osp.join(submission_dir, _SEQUENCES_DIR)):
        raise SubmissionError(
            f'{submission_dir}: no {_SEQUENCES_DIR}/ folder to zip')
    files, _ = _folder_files(submission_dir)
    if description is not None:
        files.pop(DESCRIPTION_FILE, None)
    dirs = set()
    for entry in files:
        parts = entry.split('/')[:-1]
        dirs.update('/'.join(parts[:i]) + '/'
                    for i in range(1,
                                   len(parts) + 1))
    with atomic_output(zip_path) as tmp:
        with zipfile.ZipFile(
                tmp, 'w', compression=zipfile.ZIP_DEFLATED,
                allowZip64=True) as zf:
            for d in sorted(dirs):
                zf.writestr(_dir_info(d), b'')
            if description is not None:
                zf.writestr(DESCRIPTION_FILE, description)
            for entry in sorted(files):
                zf.write(files[entry], entry)
    return zip_path, osp.getsize(zip_path)
