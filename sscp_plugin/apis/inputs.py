"""What the inferencer is called on: scan files, folders, globs, arrays.

:func:`list_scans` turns any of them into :class:`ScanInput` items with
unique output names; :func:`scan_info` builds the data info the test
pipeline reads (a scan inside a SemanticKITTI tree gets its tree's label
and voxel paths, as :class:`SemanticKittiSSCDataset` gives them).
"""
import glob
import os.path as osp
import re
from dataclasses import dataclass
from typing import List, Optional, Sequence, Union

import numpy as np

from ..fileio import SSCDataError, layout
from ..fileio.point_clouds import SCAN_EXTENSIONS

__all__ = ['ScanInput', 'list_scans', 'tree_frame', 'label_candidates']

_TREE_SCAN = re.compile(r'(.*)[/\\]sequences[/\\](\d+)[/\\]velodyne[/\\]'
                        r'(\d+)\.bin$')


@dataclass
class ScanInput:
    """One scan to complete.

    Attributes:
        name: Output name (relative path without extension, ``/``-separated).
        path: The scan file, or None for an array input.
        points: The ``(N, 3|4)`` array of an array input.
    """
    name: str
    path: Optional[str] = None
    points: Optional[np.ndarray] = None

    @property
    def source(self) -> str:
        """The file, or ``<array NAME>``, for messages."""
        return self.path if self.path else f'<array {self.name}>'


def _is_scan_file(path: str) -> bool:
    return osp.isfile(path) and \
        osp.splitext(path)[1].lower() in SCAN_EXTENSIONS


def _expand(item: str) -> List[str]:
    if osp.isdir(item):
        found = sorted(
            p for p in glob.glob(osp.join(item, '**', '*'), recursive=True)
            if _is_scan_file(p))
        if not found:
            kinds = ', '.join(SCAN_EXTENSIONS)
            raise SSCDataError(f'{item}: no scan file ({kinds}) in the '
                               'folder')
        return found
    if any(c in item for c in '*?['):
        found = sorted(
            p for p in glob.glob(item, recursive=True) if osp.isfile(p))
        if not found:
            raise SSCDataError(f'{item}: the pattern matches no file')
        return found
    return [item]  # a file (checked when it is read: one bad scan of many)


def list_scans(inputs: Union[str, np.ndarray, Sequence]) -> List[ScanInput]:
    """Scans of a path, a folder, a glob, an array, or a list of those.

    Output names are the paths relative to the inputs' common folder
    (without extension), so scans of several folders never share a name.

    Raises:
        SSCDataError: an empty folder or pattern, a duplicate name.
    """
    items = [inputs] if isinstance(inputs, (str, np.ndarray)) or hasattr(
        inputs, '__fspath__') else list(inputs)
    files, scans = [], []
    for i, item in enumerate(items):
        if isinstance(item, np.ndarray):
            scans.append(ScanInput(name=f'array_{i:06d}', points=item))
        else:
            files.extend(_expand(str(item)))
    if files:
        absolute = [osp.abspath(f) for f in files]
        root = osp.dirname(absolute[0]) if len(absolute) == 1 else \
            osp.commonpath([osp.dirname(a) for a in absolute])
        for f, a in zip(files, absolute):
            rel = osp.splitext(osp.relpath(a, root))[0].replace('\\', '/')
            scans.append(ScanInput(name=rel, path=f))
    names = [s.name for s in scans]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise SSCDataError(f'inputs: several scans would write {dup[:3]} '
                           '(the same file twice, or one stem with two '
                           'extensions); pass each scan once')
    return scans


def tree_frame(path: Optional[str]):
    """``(data_root, sequence, frame)`` of a ``sequences/XX/velodyne/
    NNNNNN.bin`` scan, else None."""
    if not path:
        return None
    m = _TREE_SCAN.match(osp.abspath(path))
    if m is None:
        return None
    root, seq, frame = m.groups()
    try:
        return root, layout.sequence_id(seq), layout.frame_id(frame)
    except ValueError:
        return None


def label_candidates(labels: Optional[str], scan: ScanInput,
                     exts: Sequence[str]) -> List[str]:
    """Where a scan's per-point label file may be, most specific first.

    ``labels`` is a file (one scan), a folder (``DIR/<stem><ext>``, then
    ``DIR/<name><ext>``), a pattern with ``{stem}`` / ``{name}`` (and
    ``{seq}`` / ``{frame}`` for scans of a SemanticKITTI tree), or None:
    next to the scan (``<scan dir>/<stem><ext>``).

    Raises:
        SSCDataError: a pattern field the scan does not have.
    """
    stem = osp.basename(scan.name)
    if labels is None:
        if scan.path is None:
            return []
        base = osp.join(osp.dirname(scan.path), stem)
        return [base + e for e in exts]
    if '{' in labels:
        tree = tree_frame(scan.path)
        fields = dict(stem=stem, name=scan.name)
        if tree is not None:
            fields.update(seq=tree[1], frame=tree[2])
        try:
            return [labels.format(**fields)]
        except (KeyError, IndexError, ValueError) as e:
            raise SSCDataError(
                f'{scan.source}: the labels pattern {labels!r} has a field '
                f'this scan lacks ({e}); fields: {sorted(fields)}') from e
    if osp.isdir(labels):
        out = [osp.join(labels, stem + e) for e in exts]
        out += [osp.join(labels, scan.name + e) for e in exts]
        return out
    return [labels]
