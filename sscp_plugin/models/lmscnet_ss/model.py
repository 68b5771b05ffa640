"""LMSCNet-SS wrapper: the prior as BEV channels, weighted CE.

:class:`LMSCNetSS` folds the one-hot prior ``[B, S, X, Y, Z]`` into the BEV
image ``[B, Z·S, X, Y]`` (channel ``z · S + state``: "each height bin
carries the full one-hot vector"); only the first convolution sees this
width, the rest is the original LMSCNet-SS. The 2-state baseline feeds the
OCCUPIED channel alone, the original binary input. Input codings:
docs/priors.md#how-the-backbones-take-the-prior; initialisation and recipe:
docs/fidelity.md#lmscnet-ss-tab-1-ae-tab-2-ac-tab-3.
"""
from typing import Dict, List, Optional, Sequence, Union

import torch
import torch.nn as nn

from ...core.label_map import IGNORE_INDEX
from ...core.prior_states import states_from_count
from ...registry import MODELS
from ...structures import SSCDataSample
from ..losses import class_weight_tensor, weighted_cross_entropy
from ..ssc_model import BaseSSCModel
from ..utils import (CONV2D_KAIMING_INIT, OCCUPIED_STATE, prior_to_bev,
                     reference_state)
from .backbone import LMSCNetSSBackbone

__all__ = ['LMSCNetSS', 'LMSCNET_INIT_CFG']

#: The original's ``weights_init`` (kaiming-uniform ``Conv2d``, zero bias).
LMSCNET_INIT_CFG = CONV2D_KAIMING_INIT


@MODELS.register_module()
class LMSCNetSS(BaseSSCModel):
    """LMSCNet-SS with an S-state input prior.

    Args:
        num_states: Number of prior states S (input width ``S · height``;
            ``height`` when ``num_states == 2`` and ``binary_baseline``).
        num_classes: Output classes (20).
        height: Number of height bins Z of the grid (32); all widths of the
            network derive from it, as in the original.
        binary_baseline: With 2 states, feed only the OCCUPIED channel (the
            original's 32 inputs and 348,044 parameters); False feeds both
            (64 inputs).
        unknown_as_zero: Feed UNKNOWN as the all-zero vector (reference
            coding, docs/priors.md#how-the-backbones-take-the-prior); False
            (default) feeds the paper's literal one-hot vector.
        shared_occupancy: With semantic states and ``unknown_as_zero``,
            feed "occupied by any class" (the sum of the class channels) in
            the UNKNOWN slot (same docs section); ignored otherwise (with 3
            states OCCUPIED is shared already). Default False.
        class_weights: CE class weights: ``'lmscnet'`` (``1/ln(f+0.001)``
            of LMSCNet's frequencies), another name, a list, None, or
            ``dict(counts=[...], scheme='cube_root')`` -- the weights of
            your data's own voxel counts (``tools/class_frequencies.py``).
        loss_weight: Multiplier of the CE loss.
        ignore_index: Ignored target label (255).
        data_preprocessor: Preprocessor config (default
            ``SSCDataPreprocessor(one_hot=True, num_states=num_states)``).
        init_cfg: mmengine weight-init config; ``None`` =
            :data:`LMSCNET_INIT_CFG` (the original's), ``dict()`` = PyTorch's
            default initialisation.

    Examples:
        >>> model = LMSCNetSS(num_states=2)
        >>> sum(p.numel() for p in model.parameters())
        348044
        >>> logits = model(dict(prior_index=torch.zeros(1, 16, 16, 32,
        ...                                             dtype=torch.uint8)))
        >>> logits.shape
        torch.Size([1, 20, 16, 16, 32])
    """

    default_one_hot = True

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 height: int = 32,
                 binary_baseline: bool = True,
                 class_weights: Union[None, str, Sequence[float],
                                      dict] = 'lmscnet',
                 loss_weight: float = 1.0,
                 ignore_index: int = IGNORE_INDEX,
                 unknown_as_zero: bool = False,
                 shared_occupancy: bool = False,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        if init_cfg is None:
            init_cfg = dict(LMSCNET_INIT_CFG)
        super().__init__(num_states, num_classes, ignore_index,
                         data_preprocessor, init_cfg)
        self.height = int(height)
        self.unknown_as_zero = bool(unknown_as_zero)
        layout = (
            states_from_count(self.num_states, self.num_classes -
                              1) if self.num_states > 2 else None)
        self.shared_occupancy = (
            bool(shared_occupancy) and self.unknown_as_zero
            and layout is not None and layout.semantic)
        self.binary_baseline = bool(binary_baseline) and self.num_states == 2
        states_in = 1 if self.binary_baseline else self.num_states
        self.backbone = LMSCNetSSBackbone(
            in_channels=states_in * self.height,
            height=self.height,
            num_classes=self.num_classes)
        weight = class_weight_tensor(class_weights, self.num_classes)
        self.register_buffer('class_weight', weight, persistent=False)
        self.loss_weight = float(loss_weight)

    def _bev_input(self, inputs: dict) -> torch.Tensor:
        shape = self._grid_shape(inputs)
        if shape[2] != self.height:
            raise ValueError(
                f'LMSCNetSS: the model was built for Z={self.height} height '
                f'bins (model.height), but the prior grid is {shape}; set '
                f'model.height={shape[2]} or use a Z={self.height} grid')
        if self.binary_baseline:  # one state: occupied, channel = height
            occ = self._prior_index(inputs) == OCCUPIED_STATE
            return prior_to_bev(occ[:, None].float())
        zero = (
            reference_state(self.num_states, self.num_classes)
            if self.unknown_as_zero else None)
        one_hot = self._prior_one_hot(inputs)
        if self.shared_occupancy:  # classes are states 0 .. C-1
            coded = one_hot.clone()
            coded[:, zero] = one_hot[:, :self.num_classes - 1].sum(1)
            return prior_to_bev(coded)
        return prior_to_bev(one_hot, zero)

    def _forward(self, inputs: dict) -> torch.Tensor:
        """Logits ``[B, num_classes, X, Y, Z]``."""
        out = self.backbone(self._bev_input(inputs))  # [B, C, Z, X, Y]
        return out.permute(0, 1, 3, 4, 2)

    def loss(self, inputs: dict,
             data_samples: List[SSCDataSample]) -> Dict[str, torch.Tensor]:
        """Class-weighted CE over all voxels, ignoring 255.

        Args:
            inputs: Preprocessed inputs.
            data_samples: Samples with ``gt_ssc``.

        Returns:
            ``dict(loss_ce=...)``.
        """
        logits = self._forward(inputs)
        target = self._stack_targets(data_samples, logits.shape[2:],
                                     logits.device)
        return dict(loss_ce=self.loss_weight * weighted_cross_entropy(
            logits, target, self.class_weight, self.ignore_index))
