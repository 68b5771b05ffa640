"""SSA-SC wrapper: prior BEV + raw scan -> SSC logits; weighted CE + Lovász.

:class:`SSASC` feeds the prior **only to the BEV completion U-Net** (paper
§3.1): the one-hot prior folded as for LMSCNet-SS
(:func:`~sscp_plugin.models.utils.prior_to_bev`) beside the 32 PointNet BEV
channels, 704 inputs for 21 states (the 2-state baseline feeds the binary
occupancy, the original's 64). The PointNet and the 3D branch read the raw
scan, so the pipeline must pack ``points``. Initialisation, loss, recipe
and deviations: docs/fidelity.md#ssa-sc-tab-3.
"""
from typing import Dict, List, Optional, Sequence, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ...core.grid import VoxelGrid
from ...core.label_map import IGNORE_INDEX
from ...registry import MODELS
from ...structures import SSCDataSample
from ..losses import (class_weight_tensor, lovasz_softmax,
                      weighted_cross_entropy)
from ..ssc_model import GridSSCModel
from ..utils import (CONV2D_KAIMING_INIT, OCCUPIED_STATE, points_of_batch,
                     prior_to_bev, reference_state)
from .backbone import SSASCBackbone

__all__ = ['SSASC']


@MODELS.register_module()
class SSASC(GridSSCModel):
    """SSA-SC with an S-state input prior in its BEV completion branch.

    Inputs (from :class:`~sscp_plugin.models.SSCDataPreprocessor`)::

        inputs = dict(prior=[B, S, X, Y, Z] one-hot, prior_index=[B, X, Y, Z],
                      points=[(N_b, 4) float32, ...],          # required
                      gt_pts_semantic_mask=[(N_b,) int64, ...])  # seg loss

    A batch's ``z_offset`` comes from the data samples' metainfo (set by the
    dataset) when present, else from ``grid``.

    Args:
        num_states: Number of prior states S (2 vanilla, 3 visibility, 21
            semantics (+ visibility)).
        num_classes: Output classes (20).
        grid: Voxel grid (``VoxelGrid`` or a dict of its fields; default
            SemanticKITTI 256×256×32 at 0.2 m). Its dims must match the
            prior's.
        binary_baseline: With 2 states feed only the OCCUPIED channel
            (32 + 32 = 64 U-Net inputs, the original network).
        class_weights: CE weights: ``'ssasc'`` (= ``'lmscnet'``,
            ``1 / ln(f + 0.001)``), another name, a list, or None.
        ce_weight: Multiplier of the CE loss.
        lovasz_weight: Multiplier of the Lovász loss (0 disables it).
        point_seg_loss_weight: > 0 builds the optional per-point
            segmentation head and adds its CE (default 0: the original's
            behaviour, no segmentation loss).
        point_seg_class_weights: 19 per-point CE weights or None.
        point_label_key: Input key of the GT per-point train ids (0..19,
            0 = unlabeled is ignored) used by the per-point loss.
        dropout: Dropout before the completion head (0.5).
        ignore_index: Ignored target label (255).
        unknown_as_zero: Feed UNKNOWN as the all-zero vector (reference
            coding, as :class:`~sscp_plugin.models.LMSCNetSS`; the input
            width and parameter count stay those of the full one-hot).
            Default False: the paper's literal one-hot.
        shared_rulebook: The 3D blocks compute as the original on spconv
            1.x (default True; docs/fidelity.md#ssa-sc-tab-3).
        data_preprocessor: Preprocessor config (default
            ``SSCDataPreprocessor(one_hot=True, num_states=num_states)``).
        init_cfg: mmengine weight-init config; ``None`` = the original's
            (:data:`~sscp_plugin.models.utils.CONV2D_KAIMING_INIT`),
            ``dict()`` = PyTorch's default initialisation.

    Examples:
        >>> m = SSASC(num_states=21)
        >>> m.backbone.unet.in_channels
        704
        >>> SSASC(num_states=2).backbone.unet.in_channels
        64
        >>> import torch
        >>> model = SSASC(num_states=21, grid=dict(min_bound=(0., -3.2, -2.),
        ...                                        dims=(32, 32, 32))).eval()
        >>> inputs = dict(prior_index=torch.randint(0, 21, (1, 32, 32, 32)),
        ...               points=[torch.rand(100, 4) * 3])
        >>> model(inputs, mode='tensor').shape
        torch.Size([1, 20, 32, 32, 32])
    """

    default_one_hot = True

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 grid: Union[None, dict, VoxelGrid] = None,
                 binary_baseline: bool = True,
                 class_weights: Union[None, str, Sequence[float]] = 'ssasc',
                 ce_weight: float = 1.0,
                 lovasz_weight: float = 1.0,
                 point_seg_loss_weight: float = 0.0,
                 point_seg_class_weights: Optional[Sequence[float]] = None,
                 point_label_key: str = 'gt_pts_semantic_mask',
                 dropout: float = 0.5,
                 ignore_index: int = IGNORE_INDEX,
                 unknown_as_zero: bool = False,
                 shared_rulebook: bool = True,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        if init_cfg is None:
            init_cfg = dict(CONV2D_KAIMING_INIT)
        super().__init__(num_states, num_classes, grid, ignore_index,
                         data_preprocessor, init_cfg)
        self.unknown_as_zero = bool(unknown_as_zero)
        self.binary_baseline = bool(binary_baseline) and self.num_states == 2
        self.point_seg_loss_weight = float(point_seg_loss_weight)
        self.backbone = SSASCBackbone(
            grid=self.grid,
            num_states=None if self.binary_baseline else self.num_states,
            num_classes=self.num_classes,
            dropout=dropout,
            point_seg_head=self.point_seg_loss_weight > 0,
            shared_rulebook=shared_rulebook)
        weight = class_weight_tensor(class_weights, self.num_classes)
        self.register_buffer('class_weight', weight, persistent=False)
        pweight = class_weight_tensor(point_seg_class_weights,
                                      self.num_classes - 1) \
            if point_seg_class_weights is not None else None
        self.register_buffer('point_class_weight', pweight, persistent=False)
        self.ce_weight = float(ce_weight)
        self.lovasz_weight = float(lovasz_weight)
        self.point_label_key = point_label_key

    # ------------------------------------------------------------------ #
    def _bev_input(self, inputs: dict) -> torch.Tensor:
        self._check_grid(inputs)
        if self.binary_baseline:  # one state: occupied, channel = height
            occ = self._prior_index(inputs) == OCCUPIED_STATE
            return prior_to_bev(occ[:, None].float())
        zero = (
            reference_state(self.num_states, self.num_classes)
            if self.unknown_as_zero else None)
        return prior_to_bev(self._prior_one_hot(inputs), zero)

    def _run(self, inputs: dict) -> dict:
        bev = self._bev_input(inputs)
        points = points_of_batch(
            inputs, 'points', bev.shape[0], 'SSASC',
            "SSA-SC needs the raw scan: add 'points' to "
            "PackSSCInputs(keys=(...)) in the pipeline")
        return self.backbone(bev, points, grid=self._batch_grid)

    def _forward(self, inputs: dict) -> torch.Tensor:
        """Logits ``[B, num_classes, X, Y, Z]``."""
        return self._run(inputs)['ssc_logits']

    def loss(self, inputs: dict,
             data_samples: List[SSCDataSample]) -> Dict[str, torch.Tensor]:
        """Weighted CE + Lovász-softmax (+ optional per-point CE).

        Args:
            inputs: Preprocessed inputs.
            data_samples: Samples with ``gt_ssc``.

        Returns:
            ``dict(loss_ce, loss_lovasz[, loss_point_seg])``.
        """
        out = self._run(inputs)
        logits = out['ssc_logits']
        target = self._stack_targets(data_samples, logits.shape[2:],
                                     logits.device)
        losses = dict(loss_ce=self.ce_weight * weighted_cross_entropy(
            logits, target, self.class_weight, self.ignore_index))
        if self.lovasz_weight > 0:
            probs = F.softmax(logits.float(), dim=1)
            losses['loss_lovasz'] = self.lovasz_weight * lovasz_softmax(
                probs, target, 'present', self.ignore_index)
        if self.point_seg_loss_weight > 0:
            labels = points_of_batch(
                inputs, self.point_label_key, logits.shape[0], 'SSASC',
                f'the per-point segmentation loss needs GT point labels: '
                f'load them (LoadPseudoLabels(source="gt") under a KeyMapper '
                f'to {self.point_label_key!r}) and pack that key, or set '
                f'point_seg_loss_weight=0')
            plog, ptgt = [], []
            for lab, keep, lg in zip(labels, out['point_keep'],
                                     out['point_logits']):
                if lab.shape[0] != keep.shape[0]:
                    raise ValueError(f'SSASC: {lab.shape[0]} point labels for '
                                     f'{keep.shape[0]} points')
                t = lab.to(lg.device)[keep].long() - 1
                t[(t < 0) | (t >= lg.shape[1])] = self.ignore_index
                plog.append(lg)
                ptgt.append(t)
            losses['loss_point_seg'] = self.point_seg_loss_weight * \
                weighted_cross_entropy(torch.cat(plog), torch.cat(ptgt),
                                       self.point_class_weight,
                                       self.ignore_index)
        return losses
