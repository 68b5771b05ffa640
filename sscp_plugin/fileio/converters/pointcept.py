"""Pointcept (``SemSegTester``): ``result/<seq>_<frame>_pred.npy``."""
import os.path as osp
from typing import Optional

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from ..layout import parse_sequence_frame
from .common import (DEFAULT_ID_SPACE, ConversionReport, Item, list_sources,
                     npy_loader, run_conversion)

__all__ = ['convert_pointcept']


def convert_pointcept(src: str,
                      out_root: str,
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
    files = list_sources(src, '*_pred.npy',
                         'Pointcept writes result/<seq>_<frame>_pred.npy')
    items = []
    for f in files:
        seq, frame = parse_sequence_frame(osp.basename(f))
        items.append(Item(f, seq, frame, npy_loader(f)))
    return run_conversion(items, 'pointcept', out_root, data_root, id_space,
                          label_map or SEMANTIC_KITTI, check_ids, progress)
