"""SemanticKITTI SSC submission writer.

Writes ``DIR/sequences/XX/predictions/NNNNNN.label``: one uint16 **raw** id
per voxel (train ids through ``learning_map_inv``), ``[x, y, z]`` order with
z fastest — exactly what ``evaluate_completion.py`` and the benchmark's
validator read. Every file is written atomically
(:func:`sscp_plugin.fileio.write_voxel_labels`).

Examples:
    >>> import numpy as np, tempfile
    >>> out = tempfile.mkdtemp()
    >>> path = SubmissionWriter(out).write(dict(
    ...     pred_ssc=np.ones((256, 256, 32), np.uint8),
    ...     sequence='11', frame_id='000005'))
    >>> path.endswith('sequences/11/predictions/000005.label')
    True
"""
from typing import Any, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import SSCDataError, layout, write_voxel_labels
from ..utils.arrays import to_numpy

__all__ = [
    'SubmissionWriter', 'submission_path', 'write_ssc_prediction',
    'sample_token', 'sample_sequence_frame'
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
        >>> writer = SubmissionWriter('work_dirs/submission')  # doctest: +SKIP
        >>> writer.write(data_sample)  # doctest: +SKIP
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
