"""mmdet3d (``LidarSeg3DInferencer``): ``preds/<scan>.json`` segmentation
outputs."""
import glob
import json
import os.path as osp
from typing import List, Optional, Tuple, Union

import numpy as np

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from ..io import SSCDataError
from ..layout import parse_sequence_frame
from .common import (DEFAULT_ID_SPACE, ConversionReport, Item, list_sources,
                     run_conversion)

__all__ = ['convert_mmdet3d']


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


def convert_mmdet3d(src: str,
                    out_root: str,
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
    files = list_sources(src, '*.json', 'mmdet3d writes preds/<name>.json')
    items = []
    for f in files:
        try:  # a per-scan file named after its scan: read it when writing
            seq, frame = parse_sequence_frame(f, sequence)
        except SSCDataError as err:
            name_error = err
        else:
            items.append(
                Item(
                    f,
                    seq,
                    frame,
                    lambda f=f, key=(seq, frame): _single_json_mask(
                        f, key, sequence)))
            continue
        entries = _json_entries(f)
        if len(entries) == 1 and _lidar_path(entries[0]) is None:
            raise name_error
        if len(entries) == 1:
            seq, frame = parse_sequence_frame(
                _lidar_path(entries[0]), sequence)
            del entries  # re-read when writing, to bound memory
            items.append(
                Item(
                    f,
                    seq,
                    frame,
                    lambda f=f, key=(seq, frame): _single_json_mask(
                        f, key, sequence)))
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
            items.append(Item(f'{f}[{i}]', seq, frame, lambda m=mask: m))
    return run_conversion(items, 'mmdet3d', out_root, data_root, id_space,
                          label_map or SEMANTIC_KITTI, check_ids, progress)
