"""JS3C-Net's loss: uncertainty-weighted segmentation + completion CE."""
from typing import Dict, Sequence, Union

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ...core.class_frequencies import (JS3C_FREQUENCIES, JS3C_SEG_FREQUENCIES,
                                       cube_root_inverse_weights)

__all__ = ['JS3CUncertaintyLoss']


class JS3CUncertaintyLoss(nn.Module):
    """Uncertainty-weighted sum of segmentation and completion CE.

    ``L = L_seg / σ_seg² + L_c / σ_c² + 2 log σ_seg + 2 log σ_c`` with two
    learnable σ's (initialised uniformly in [0.2, 1], as the original).
    Class weights are JS3C-Net's ``(max f / f)^(1/3)``: per-point counts for
    the 19 segmentation classes, voxel counts for the 20 SSC classes.

    Args:
        seg_class_weights: 19 segmentation weights (default: from
            ``JS3C_SEG_FREQUENCIES``), or None for unweighted.
        ssc_class_weights: 20 completion weights (default: from
            ``JS3C_FREQUENCIES``), or None.
        ignore_index: Label ignored by both terms (255).
        uncertainty: Learn the σ's; if False, use the fixed
            ``loss_weights``.
        loss_weights: ``(w_seg, w_c)`` for ``uncertainty=False`` (the
            original's (1.0, 0.8)).

    Examples:
        >>> import torch
        >>> loss = JS3CUncertaintyLoss()
        >>> out = loss(torch.randn(5, 19), torch.tensor([0, 1, 2, 255, 18]),
        ...            torch.randn(1, 20, 2, 2, 2),
        ...            torch.zeros(1, 2, 2, 2, dtype=torch.long))
        >>> sorted(out)
        ['loss', 'loss_seg', 'loss_ssc']
    """

    def __init__(
        self,
        seg_class_weights: Union[str, Sequence[float], None] = 'js3c',
        ssc_class_weights: Union[str, Sequence[float], None] = 'js3c',
        ignore_index: int = 255,
        uncertainty: bool = True,
        loss_weights: Sequence[float] = (1.0, 0.8)
    ) -> None:
        super().__init__()
        if isinstance(seg_class_weights, str):
            seg_class_weights = cube_root_inverse_weights(JS3C_SEG_FREQUENCIES)
        if isinstance(ssc_class_weights, str):
            ssc_class_weights = cube_root_inverse_weights(JS3C_FREQUENCIES)
        self.register_buffer(
            'seg_weight',
            None if seg_class_weights is None else torch.as_tensor(
                np.asarray(seg_class_weights), dtype=torch.float32))
        self.register_buffer(
            'ssc_weight',
            None if ssc_class_weights is None else torch.as_tensor(
                np.asarray(ssc_class_weights), dtype=torch.float32))
        self.ignore_index = int(ignore_index)
        self.uncertainty = bool(uncertainty)
        self.loss_weights = tuple(float(w) for w in loss_weights)
        if self.uncertainty:
            self.sigma = nn.Parameter(torch.empty(2).uniform_(0.2, 1.0))

    def forward(self, seg_logits: torch.Tensor, seg_target: torch.Tensor,
                ssc_logits: torch.Tensor,
                ssc_target: torch.Tensor) -> Dict[str, torch.Tensor]:
        """Compute the loss.

        Args:
            seg_logits: (N, 19) per-point logits.
            seg_target: (N,) int64 targets 0..18 (= train id − 1), others
                ``ignore_index``.
            ssc_logits: (B, 20, X, Y, Z) completion logits.
            ssc_target: (B, X, Y, Z) int64 targets 0..19 / ``ignore_index``.

        Returns:
            dict: ``loss`` (total), ``loss_seg``, ``loss_ssc``.
        """
        w_seg = None if self.seg_weight is None else \
            self.seg_weight.to(seg_logits.dtype)
        w_ssc = None if self.ssc_weight is None else \
            self.ssc_weight.to(ssc_logits.dtype)
        seg_target = seg_target.long()
        if bool((seg_target != self.ignore_index).any()):
            loss_seg = F.cross_entropy(
                seg_logits,
                seg_target,
                weight=w_seg,
                ignore_index=self.ignore_index)
        else:  # no labelled point: a zero that keeps the graph
            loss_seg = seg_logits.sum() * 0.0
        loss_ssc = F.cross_entropy(
            ssc_logits,
            ssc_target.long(),
            weight=w_ssc,
            ignore_index=self.ignore_index)
        if self.uncertainty:
            s_seg, s_c = self.sigma[0], self.sigma[1]
            loss = loss_seg / s_seg ** 2 + loss_ssc / s_c ** 2 \
                + 2 * torch.log(s_seg) + 2 * torch.log(s_c)
        else:
            loss = self.loss_weights[0] * loss_seg \
                + self.loss_weights[1] * loss_ssc
        return {'loss': loss, 'loss_seg': loss_seg, 'loss_ssc': loss_ssc}
