"""Data sample of one SSC frame (mmengine ``BaseDataElement``)."""
from mmengine.structures import BaseDataElement

__all__ = ['SSCDataSample']


class SSCDataSample(BaseDataElement):
    """One frame's targets and predictions.

    Data fields (tensors or arrays, canonical ``[x, y, z]`` layout):
        - ``gt_ssc``: uint8; 0 empty, 1..19 classes, 255 ignore.
        - ``pred_ssc``: uint8; 0 empty, 1..19 classes.

    Meta fields: ``token`` (``'08/000000'``), ``sequence``, ``frame_id``,
    ``sample_idx``, ``num_states`` and whatever the pack transform was asked
    to keep.

    Examples:
        >>> import torch
        >>> s = SSCDataSample(metainfo=dict(token='08/000000'))
        >>> s.gt_ssc = torch.zeros(4, 4, 2, dtype=torch.uint8)
        >>> 'gt_ssc' in s
        True
    """

    @property
    def gt_ssc(self):
        return self._gt_ssc

    @gt_ssc.setter
    def gt_ssc(self, value):
        self.set_field(value, '_gt_ssc')

    @gt_ssc.deleter
    def gt_ssc(self):
        del self._gt_ssc

    @property
    def pred_ssc(self):
        return self._pred_ssc

    @pred_ssc.setter
    def pred_ssc(self, value):
        self.set_field(value, '_pred_ssc')

    @pred_ssc.deleter
    def pred_ssc(self):
        del self._pred_ssc
