"""Batch the packed point-segmentation samples for WaffleIron.

:class:`~sscp_plugin.datasets.transforms.PackPointSegInputs` packs one scan
as numpy arrays; mmengine's default ``pseudo_collate`` turns a batch into
``dict(inputs=dict(feat=[...], cell_ind=[...], ...), data_samples=[...])``.
:class:`WaffleIronDataPreprocessor` pads and stacks the scans as the
official ``Collate`` (:func:`~sscp_plugin.ops.waffleiron_inputs.
collate`), keeps the per-scan ``labels`` as a list (the loss takes each
scan's real points) and moves everything to the model's device.
"""
from typing import Dict, List, Mapping, Optional

import numpy as np
import torch
from mmengine.model import BaseDataPreprocessor

from ...ops.waffleiron_inputs import collate
from ...registry import MODELS

__all__ = ['WaffleIronDataPreprocessor']

_SCAN_KEYS = ('feat', 'cell_ind', 'neighbors_emb', 'upsample')


def _per_scan(inputs) -> List[Dict[str, np.ndarray]]:
    """``pseudo_collate``'s dict of lists (or a list of dicts) -> scans."""
    if isinstance(inputs, Mapping):
        n = len(inputs['feat'])
        return [{
            k: inputs[k][i]
            for k in inputs if inputs[k] is not None
        } for i in range(n)]
    return [dict(s) for s in inputs]


def _numpy(value) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.cpu().numpy()
    return np.asarray(value)


@MODELS.register_module()
class WaffleIronDataPreprocessor(BaseDataPreprocessor):
    """Pad, stack and move a batch of packed scans.

    Args:
        num_points: Pad every scan to this many points (None: to the
            largest of the batch, as the official trainer).
        non_blocking: Passed to ``Tensor.to``.

    Returns (of ``forward``):
        ``dict(inputs=..., data_samples=...)`` with the inputs of
        :class:`~sscp_plugin.models.waffleiron.WaffleIronSegmentor`:
        ``feat``, ``cell_ind``, ``neighbors_emb``, ``occupied_cells``,
        ``num_points``, ``upsample`` (None on training batches) and
        ``labels`` (list of per-scan ``[M_b]`` long, when packed).
    """

    def __init__(self,
                 num_points: Optional[int] = None,
                 non_blocking: bool = False) -> None:
        super().__init__(non_blocking=non_blocking)
        self.num_points = num_points

    def forward(self, data: dict, training: bool = False) -> dict:
        scans = _per_scan(data['inputs'])
        samples = [{
            k: _numpy(s[k])
            for k in _SCAN_KEYS if k in s
        } for s in scans]
        batch = collate(samples, num_points=self.num_points)
        if all('labels' in s for s in scans):
            batch['labels'] = [
                torch.from_numpy(_numpy(s['labels']).astype(np.int64))
                for s in scans
            ]
        out = dict(inputs=batch, data_samples=data.get('data_samples'))
        return self.cast_data(out)

    def __repr__(self) -> str:
        return f'{type(self).__name__}(num_points={self.num_points})'
