"""Convert segmentor outputs into the SemanticKITTI prediction tree.

The pseudo-labels' on-disk contract (``LoadPseudoLabels``,
``tools/eval_pseudo_labels.py``) is one uint32 raw id per point in
``OUT/sequences/XX/predictions/NNNNNN.label``, which WaffleIron and
Pointcept's ``submit/`` already write. One module per other toolbox
(:mod:`.pointcept`, :mod:`.openpcseg`, :mod:`.mmdet3d`) on a shared core
(:mod:`.common`: id spaces, the validate-and-write loop). Files, id spaces,
assumptions and checks:
docs/pseudo_labels.md#converting-other-toolboxes-outputs.
"""
from ..layout import parse_sequence_frame, prediction_label_path
from .common import (DEFAULT_ID_SPACE, ID_SPACES, ConversionReport,
                     id_space_agreement, read_frame_list, scan_point_count,
                     to_raw_ids)
from .mmdet3d import convert_mmdet3d
from .openpcseg import convert_openpcseg
from .pointcept import convert_pointcept

__all__ = [
    'ID_SPACES', 'DEFAULT_ID_SPACE', 'to_raw_ids', 'parse_sequence_frame',
    'prediction_label_path', 'scan_point_count', 'id_space_agreement',
    'ConversionReport', 'convert_pointcept', 'convert_openpcseg',
    'convert_mmdet3d', 'read_frame_list'
]
