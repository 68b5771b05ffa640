"""JS3C-Net wrapper: scan (+ pseudo-labels, + EMPTY channel) -> SSC logits.

The semantic prior enters as the one-hot per-point pseudo-labels
(``inputs['pts_semantic_mask']``, 19 or 20 channels) beside the remission of
the segmentation branch, the visibility prior as one extra completion
channel (1 where the prior is EMPTY) after densification; the prior grid is
otherwise unused, so ``num_states`` (2, 3 or 21) only says which priors are
on. The loss is JS3C-Net's uncertainty-weighted pair of CEs
(:class:`~sscp_plugin.models.js3c_net.loss.JS3CUncertaintyLoss`). Recipe and
deviations: docs/fidelity.md#js3c-net-tab-3.
"""
from typing import Dict, List, Optional, Sequence, Union

import torch
import torch.nn as nn

from ...core.grid import VoxelGrid
from ...core.label_map import IGNORE_INDEX
from ...core.prior_states import PriorStates
from ...registry import MODELS
from ...structures import SSCDataSample
from ..ssc_model import GridSSCModel
from ..utils import points_of_batch
from .backbone import JS3CNetBackbone
from .loss import JS3CUncertaintyLoss

__all__ = ['JS3CNet']


@MODELS.register_module()
class JS3CNet(GridSSCModel):
    """JS3C-Net with semantic (per-point) and visibility (channel) priors.

    The total loss is ``loss_js3c`` (segmentation CE against the GT point
    train ids of ``inputs[seg_label_key]``, 0 = unlabeled ignored; completion
    CE ignoring 255); ``seg_ce``, ``ssc_ce`` and ``sigma_*`` are logged only.
    Voxel indices use the data samples' ``z_offset``.

    Args:
        num_states: Number of prior states of the data (2, 3 or C + 2).
        num_classes: SSC classes (20).
        semantic_prior: Feed one-hot pseudo-labels to the segmentation
            branch (default: ``num_states == num_seg_classes + 2``).
        visibility_prior: Feed the EMPTY channel (``PriorStates.empty``:
            19 with semantics, 1 without) to the completion head (default:
            ``num_states`` is 3 or C + 2; False for semantics only).
        pseudo_label_channels: 19 (ids 1..19; 0 → zeros) or 20 (0..19).
        grid: Voxel grid (``VoxelGrid`` or dict; default SemanticKITTI).
        num_seg_classes: Point classes C (19).
        seg_scale: Segmentation voxels per metre (10).
        residual_blocks: Residual sparse U-Net blocks (False = JS3C-Net's
            default yaml; True = its released ``args.txt``).
        seg_augment: Random z-rotation / x-flip of the segmentation
            coordinates in training (the original's per-scan augmentation).
        uncertainty_loss: Learnable σ weighting (else ``loss_weights``).
        loss_weights: Fixed ``(w_seg, w_ssc)`` without uncertainty.
        seg_class_weights: ``'js3c'`` (default), a list of 19, or None.
        ssc_class_weights: ``'js3c'`` (default), a list of 20, or None.
        seg_label_key: Input key of the GT per-point train ids of the
            segmentation loss (``'gt_pts_semantic_mask'``; an oracle run,
            whose pseudo-labels are GT, may use ``'pts_semantic_mask'``).
        pseudo_label_key: Input key of the pseudo-labels.
        knn_chunk_elems: Memory bound of one kNN distance block.
        ignore_index: Ignored target label (255).
        data_preprocessor: Preprocessor config (default
            ``SSCDataPreprocessor(one_hot=False, num_states=num_states)``).
        init_cfg: mmengine weight-init config.

    Examples:
        >>> b = JS3CNet(num_states=21).backbone
        >>> b.seg_net.in_channels, b.decoder.stem[0].in_channels
        (20, 36)
        >>> b = JS3CNet(num_states=2).backbone
        >>> b.seg_net.in_channels, b.decoder.stem[0].in_channels
        (1, 35)
        >>> import torch
        >>> model = JS3CNet(num_states=21, grid=dict(min_bound=(0., -3.2, -2.),
        ...                                          dims=(32, 32, 16))).eval()
        >>> inputs = dict(prior_index=torch.randint(0, 21, (1, 32, 32, 16)),
        ...               points=[torch.rand(100, 4) * 3],
        ...               pts_semantic_mask=[torch.randint(0, 20, (100,))])
        >>> model(inputs, mode='tensor').shape
        torch.Size([1, 20, 32, 32, 16])
    """

    default_one_hot = False

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 semantic_prior: Optional[bool] = None,
                 visibility_prior: Optional[bool] = None,
                 pseudo_label_channels: int = 19,
                 grid: Union[None, dict, VoxelGrid] = None,
                 num_seg_classes: int = 19,
                 seg_scale: float = 10.0,
                 residual_blocks: bool = False,
                 seg_augment: bool = True,
                 uncertainty_loss: bool = True,
                 loss_weights: Sequence[float] = (1.0, 0.8),
                 seg_class_weights: Union[None, str, Sequence[float]] = 'js3c',
                 ssc_class_weights: Union[None, str, Sequence[float]] = 'js3c',
                 seg_label_key: str = 'gt_pts_semantic_mask',
                 pseudo_label_key: str = 'pts_semantic_mask',
                 knn_chunk_elems: int = 1 << 24,
                 ignore_index: int = IGNORE_INDEX,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(num_states, num_classes, grid, ignore_index,
                         data_preprocessor, init_cfg)
        c = int(num_seg_classes)
        if self.num_states not in (2, 3, c + 2):
            raise ValueError(f'JS3CNet: num_states must be 2 (vanilla), 3 '
                             f'(visibility) or {c + 2} (semantics), got '
                             f'{self.num_states}')
        sem_layout = self.num_states == c + 2
        if semantic_prior is None:
            semantic_prior = sem_layout
        if visibility_prior is None:
            visibility_prior = self.num_states in (3, c + 2)
        if visibility_prior and self.num_states == 2:
            raise ValueError('JS3CNet: visibility_prior=True needs a prior '
                             'with an EMPTY state (num_states 3 or '
                             f'{c + 2}), got num_states=2')
        self.semantic_prior = bool(semantic_prior)
        self.visibility_prior = bool(visibility_prior)
        # EMPTY state id of the data's layout (prior_states module)
        self.empty_state = PriorStates(sem_layout, True, c).empty \
            if self.visibility_prior else None
        self.seg_label_key = seg_label_key
        self.pseudo_label_key = pseudo_label_key
        self.backbone = JS3CNetBackbone(
            grid=self.grid,
            pseudo_label_channels=int(pseudo_label_channels)
            if self.semantic_prior else 0,
            use_visibility=self.visibility_prior,
            num_seg_classes=c,
            num_classes=self.num_classes,
            residual_blocks=residual_blocks,
            seg_scale=seg_scale,
            seg_augment=seg_augment,
            knn_chunk_elems=knn_chunk_elems)
        self.criterion = JS3CUncertaintyLoss(seg_class_weights,
                                             ssc_class_weights,
                                             self.ignore_index,
                                             uncertainty_loss, loss_weights)

    # ------------------------------------------------------------------ #
    def _run(self, inputs: dict) -> dict:
        self._check_grid(inputs)
        index = self._prior_index(inputs)
        bsz = index.shape[0]
        points = points_of_batch(
            inputs, 'points', bsz, 'JS3CNet',
            "JS3C-Net needs the raw scan: add 'points' to "
            "PackSSCInputs(keys=(...)) in the pipeline")
        labels = None
        if self.semantic_prior:
            labels = points_of_batch(
                inputs, self.pseudo_label_key, bsz, 'JS3CNet',
                f'the semantic prior feeds per-point pseudo-labels: load '
                f'them (LoadPseudoLabels) and add {self.pseudo_label_key!r} '
                f'to PackSSCInputs(keys=(...)), or set semantic_prior=False')
        empty = index == self.empty_state if self.visibility_prior else None
        return self.backbone(points, labels, empty, grid=self._batch_grid)

    def _forward(self, inputs: dict) -> torch.Tensor:
        """Logits ``[B, num_classes, X, Y, Z]``."""
        return self._run(inputs)['ssc_logits']

    def loss(self, inputs: dict,
             data_samples: List[SSCDataSample]) -> Dict[str, torch.Tensor]:
        """Uncertainty-weighted segmentation + completion CE.

        Args:
            inputs: Preprocessed inputs (with GT point labels under
                ``seg_label_key``).
            data_samples: Samples with ``gt_ssc``.

        Returns:
            ``dict(loss_js3c, seg_ce, ssc_ce[, sigma_seg, sigma_ssc])``
            (only ``loss_js3c`` is summed by mmengine).
        """
        out = self._run(inputs)
        logits = out['ssc_logits']
        target = self._stack_targets(data_samples, logits.shape[2:],
                                     logits.device)
        labels = points_of_batch(
            inputs, self.seg_label_key, logits.shape[0], 'JS3CNet',
            f'the segmentation loss needs GT point labels: load them '
            f'(LoadPseudoLabels(source="gt") under a KeyMapper to '
            f'{self.seg_label_key!r}) and pack that key (oracle runs may set '
            f"seg_label_key='pts_semantic_mask')")
        seg_t = []
        for i, (lab, keep) in enumerate(zip(labels, out['seg_keep'])):
            if lab.shape[0] != keep.shape[0]:
                raise ValueError(f'JS3CNet: frame {i}: {lab.shape[0]} point '
                                 f'labels for {keep.shape[0]} points')
            t = lab.to(logits.device)[keep].long() - 1
            t[(t < 0) | (t >= self.backbone.num_seg_classes)] = \
                self.ignore_index
            seg_t.append(t)
        res = self.criterion(
            torch.cat(out['seg_logits']), torch.cat(seg_t), logits, target)
        losses = dict(
            loss_js3c=res['loss'],
            seg_ce=res['loss_seg'].detach(),
            ssc_ce=res['loss_ssc'].detach())
        if self.criterion.uncertainty:
            losses['sigma_seg'] = self.criterion.sigma[0].detach()
            losses['sigma_ssc'] = self.criterion.sigma[1].detach()
        return losses
