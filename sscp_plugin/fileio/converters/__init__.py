"""Convert segmentor outputs into the SemanticKITTI prediction tree.

One module per toolbox (:mod:`.pointcept`, :mod:`.openpcseg`,
:mod:`.mmdet3d`) on a shared core (:mod:`.common`: id spaces, the
validate-and-write loop); paths come from :mod:`sscp_plugin.fileio.layout`.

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
