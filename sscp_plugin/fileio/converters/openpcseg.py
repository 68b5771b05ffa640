"""OpenPCSeg (``infer.py``): ``<OUT>/<10-digit running index>.npy``."""
import os.path as osp
import re
from typing import Optional, Sequence, Tuple, Union

from mmengine.logging import print_log

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from ..io import SSCDataError
from ..layout import parse_sequence_frame
from .common import (DEFAULT_ID_SPACE, ConversionReport, Item, list_sources,
                     npy_loader, read_frame_list, run_conversion, scan_frames)

__all__ = ['convert_openpcseg']

#: Stem of an OpenPCSeg output: a 10-digit running index.
_INDEX_STEM = re.compile(r'^\d{10}$')


def convert_openpcseg(src: str,
                      out_root: str,
                      data_root: Optional[str] = None,
                      sequences: Optional[Sequence[Union[str, int]]] = None,
                      frame_list: Optional[Union[str,
                                                 Sequence[Tuple[str,
                                                                str]]]] = None,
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
    files = list_sources(src, '*.npy', 'OpenPCSeg infer.py writes '
                         '<10-digit index>.npy')
    indexed = [
        f for f in files if _INDEX_STEM.match(osp.basename(f)[:-len('.npy')])
    ]
    named = [f for f in files if f not in indexed]
    if indexed and named:
        raise SSCDataError(
            f'{src}: mixes running-index names ({osp.basename(indexed[0])}) '
            f'and sequence/frame names ({osp.basename(named[0])}); convert '
            'them separately')
    items = []
    if indexed:
        if frame_list is not None:
            order = (
                read_frame_list(frame_list) if isinstance(frame_list, str) else
                [parse_sequence_frame(f'{s}_{f}') for s, f in frame_list])
            origin = (
                frame_list
                if isinstance(frame_list, str) else 'the frame list')
        elif data_root is not None and sequences:
            order = scan_frames(data_root, sequences)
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
            items.append(Item(f, seq, frame, npy_loader(f)))
        if len(indexed) != len(order):
            print_log(
                f'{src}: {len(indexed)} index files for {len(order)} '
                f'frames in {origin}; only those present are converted',
                logger='current',
                level=30)
    else:
        for f in named:
            seq, frame = parse_sequence_frame(osp.basename(f), sequence)
            items.append(Item(f, seq, frame, npy_loader(f)))
    return run_conversion(items, 'openpcseg', out_root, data_root, id_space,
                          label_map or SEMANTIC_KITTI, check_ids, progress)
