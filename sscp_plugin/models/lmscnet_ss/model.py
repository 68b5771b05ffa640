"""LMSCNet-SS wrapper: the prior as BEV channels, weighted CE.

Input layout ("each height bin carries the full one-hot vector"): the
one-hot prior ``[B, S, X, Y, Z]`` becomes the BEV image ``[B, Z·S, X, Y]``
with **channel = z · S + state** — the S channels of height bin 0 first,
then those of bin 1, and so on. Only the first convolution of the network
sees this width; everything after it is the original LMSCNet-SS.

Vanilla baseline (``num_states == 2``: OCCUPIED = 0, UNKNOWN = 1): the two
states are complementary, so by default (``binary_baseline=True``) only the
OCCUPIED channel is fed — exactly the original binary occupancy input with
``Z = 32`` channels and the original 348,044 parameters. Set
``binary_baseline=False`` to feed both channels (64 inputs) instead.

UNKNOWN as the reference state (``unknown_as_zero=True``, the default): the
S channels of a height bin are one-hot, so the UNKNOWN channel is exactly
``1 - (sum of the others)`` — it carries no information beyond a per-bin
bias, but it is 1 in ~90 % of the voxels. Fed as is, its weights act as a
dense bias with a 288-fold fan-in that Adam moves by ``lr`` per weight and
step, and the network learns much more slowly (demo, same schedule: 69.5 /
10.3 IoU / mIoU with it, 78.3 / 14.7 without). With ``unknown_as_zero``
UNKNOWN is fed as the all-zero vector (reference coding) — the same coding
as the binary baseline, whose only channel is OCCUPIED. The first conv keeps
the published ``S · 32`` input width (532,364 parameters for 21 states); the
UNKNOWN slice of its kernel multiplies zeros and keeps its initial values.
``unknown_as_zero=False`` feeds the literal one-hot vector.

Shared occupancy (``shared_occupancy=True``, the default with semantics):
the UNKNOWN slot of each height bin -- zero under reference coding --
carries "occupied by any class" (the sum of the C class channels), so an
occupied voxel of class c activates channel c *and* the shared occupancy
channel. This is a fixed linear re-coding of the one-hot vector, so the
first conv computes exactly the same family of functions (weights ``W``
here equal weights ``W_c + W_occ`` under reference coding, tested), but the
geometry is learned through one set of weights shared by every class, as in
the binary baseline, instead of separately for each (class, height) pair:
a rare class's voxels no longer start as holes. Demo, same recipe, 3 seeds
(README "Demo results"): the reference coding left the prior model's IoU
below the baseline's in 2 of 3 runs. Without semantics (3 states) the
OCCUPIED state is shared already and nothing changes.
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
from ..utils import OCCUPIED_STATE, prior_to_bev, reference_state
from .backbone import LMSCNetSSBackbone

__all__ = ['LMSCNetSS']


@MODELS.register_module()
class LMSCNetSS(BaseSSCModel):
    """LMSCNet-SS with an S-state input prior.

    Args:
        num_states: Number of prior states S (input width ``S · height``;
            ``height`` when ``num_states == 2`` and ``binary_baseline``).
        num_classes: Output classes (20).
        height: Number of height bins Z of the grid (32); all widths of the
            network derive from it, as in the original.
        binary_baseline: With 2 states, feed only the OCCUPIED channel.
        unknown_as_zero: Feed UNKNOWN as the all-zero vector (reference
            coding, see the module docstring); False feeds the literal
            one-hot vector.
        shared_occupancy: With semantic states and ``unknown_as_zero``,
            feed "occupied by any class" in the UNKNOWN slot (see the module
            docstring); ignored otherwise.
        class_weights: CE class weights: ``'lmscnet'`` (``1/ln(f+0.001)``
            of LMSCNet's frequencies), another name, a list, None, or
            ``dict(counts=[...], scheme='cube_root')`` -- the weights of
            your data's own voxel counts (``tools/class_frequencies.py``).
        loss_weight: Multiplier of the CE loss.
        ignore_index: Ignored target label (255).
        data_preprocessor: Preprocessor config (default
            ``SSCDataPreprocessor(one_hot=True, num_states=num_states)``).
        init_cfg: mmengine weight-init config.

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
                 unknown_as_zero: bool = True,
                 shared_occupancy: bool = True,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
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
