"""SSA-SC wrapper: prior BEV + raw scan → SSC logits; weighted CE + Lovász.

The prior goes **only into the BEV completion U-Net** (paper §3.1): the
one-hot prior ``[B, S, X, Y, Z]`` is folded into ``[B, Z·S, X, Y]`` with
channel ``z · S + state`` (the same layout as LMSCNet-SS,
:func:`~sscp_plugin.models.lmscnet.prior_to_bev`) and concatenated with the
32 PointNet BEV channels — 704 inputs for 21 states. The vanilla baseline
(``num_states == 2``: OCCUPIED = 0, UNKNOWN = 1) feeds the binary occupancy
(state 0), 32 channels + 32 = the original's 64 (``binary_baseline=True``).
UNKNOWN is fed as the zero vector by default (``unknown_as_zero``; reference
coding, see :mod:`sscp_plugin.models.lmscnet`).
The PointNet and the 3D segmentation branch are unchanged and read the raw
scan, so the pipeline must pack ``points``.

Loss (``SSA_SC.py`` of the original): class-weighted CE with
``1 / ln(f + 0.001)`` weights (LMSCNet frequencies) + Lovász-softmax on the
softmax of the logits, both ignoring 255. As in the original (and in the
paper's runs) the segmentation branch gets **no direct loss** by default;
``point_seg_loss_weight > 0`` builds a per-point segmentation head on the 3D
branch's features and adds a per-point CE against GT point labels (read from
``inputs[point_label_key]``, train ids 0..19, 0 = unlabeled is ignored).

Recipe of the paper: Adam 1e-3, lr × 0.98 per epoch, 80 epochs, batch 2.

Inputs (from :class:`~sscp_plugin.models.SSCDataPreprocessor`)::

    inputs = dict(prior=[B, S, X, Y, Z] one-hot, prior_index=[B, X, Y, Z],
                  points=[(N_b, 4) float32, ...],           # required
                  gt_pts_semantic_mask=[(N_b,) int64, ...])  # seg loss only

The grid's ``z_offset`` of a batch is taken from the data samples'
``z_offset`` metainfo (set by the dataset) when present, else from
``grid``.

Examples:
    >>> import torch
    >>> from sscp_plugin.models.ssasc import SSASC
    >>> model = SSASC(num_states=21, grid=dict(min_bound=(0., -3.2, -2.),
    ...                                        dims=(32, 32, 32))).eval()
    >>> inputs = dict(prior_index=torch.randint(0, 21, (1, 32, 32, 32)),
    ...               points=[torch.rand(100, 4) * 3])
    >>> model(inputs, mode='tensor').shape
    torch.Size([1, 20, 32, 32, 32])
"""
from typing import Dict, List, Optional, Sequence, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ..core.label_map import IGNORE_INDEX
from ..registry import MODELS
from ..structures import SSCDataSample
from .backbones.ssasc import SSASCBackbone, occupancy_to_bev
from .lmscnet import prior_to_bev, reference_state
from .losses import class_weight_tensor, lovasz_softmax, weighted_cross_entropy
from .ssc_model import BaseSSCModel

__all__ = ['SSASC', 'grid_of_batch', 'points_of_batch']

OCCUPIED_STATE = 0  # state 0 is OCCUPIED / the first class in every layout


def _as_grid(grid: Union[None, dict, VoxelGrid]) -> VoxelGrid:
    return VoxelGrid.coerce(grid)


def grid_of_batch(grid: VoxelGrid, data_samples: Optional[Sequence],
                  owner: str) -> VoxelGrid:
    """``grid`` with the ``z_offset`` the data samples carry (if any).

    Args:
        grid: The model's grid.
        data_samples: The batch's samples (their ``z_offset`` metainfo).
        owner: Model name for error messages.

    Returns:
        VoxelGrid: the grid of this batch.

    Raises:
        ValueError: if the samples of one batch disagree.

    Examples:
        >>> from sscp_plugin.structures import SSCDataSample
        >>> s = SSCDataSample(metainfo=dict(z_offset=1))
        >>> grid_of_batch(SEMANTIC_KITTI_GRID, [s], 'M').z_offset
        1
    """
    offsets = set()
    for s in data_samples or []:
        z = (getattr(s, 'metainfo', None) or {}).get('z_offset')
        if z is not None:
            offsets.add(int(z))
    if len(offsets) > 1:
        raise ValueError(f'{owner}: the frames of one batch have different '
                         f'z_offset values {sorted(offsets)} (mixed v1.0 / '
                         'v1.1 voxel data)')
    return grid.with_z_offset(offsets.pop()) if offsets else grid


def points_of_batch(inputs: dict, key: str, batch_size: int, owner: str,
                    hint: str) -> List[torch.Tensor]:
    """Per-frame tensors ``inputs[key]`` as a list of ``batch_size`` items.

    Args:
        inputs: Preprocessed inputs.
        key: Input key (``'points'``, ``'pts_semantic_mask'``, ...).
        batch_size: Number of frames.
        owner: Model name for error messages.
        hint: How to fix a missing key.

    Returns:
        list of tensors.

    Raises:
        KeyError: the key (or a frame's entry) is missing.
        ValueError: wrong number of frames.
    """
    value = inputs.get(key)
    if value is None:
        raise KeyError(f'{owner}: inputs have no {key!r}; {hint}')
    if isinstance(value, torch.Tensor):
        value = [value] if value.dim() in (1, 2) and batch_size == 1 \
            else list(value)
    value = list(value)
    if len(value) != batch_size:
        raise ValueError(f'{owner}: {len(value)} entries of {key!r} for a '
                         f'batch of {batch_size} frames')
    for i, v in enumerate(value):
        if v is None:
            raise KeyError(f'{owner}: frame {i} of the batch has no {key!r}; '
                           f'{hint}')
    return value


@MODELS.register_module()
class SSASC(BaseSSCModel):
    """SSA-SC with an S-state input prior in its BEV completion branch.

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
        point_label_key: Input key of the GT per-point train ids used by
            the per-point loss.
        dropout: Dropout before the completion head (0.5).
        ignore_index: Ignored target label (255).
        unknown_as_zero: Feed UNKNOWN as the all-zero vector (reference
            coding, as :class:`~sscp_plugin.models.LMSCNetSS`; the input
            width and parameter count stay those of the full one-hot).
        data_preprocessor: Preprocessor config (default
            ``SSCDataPreprocessor(one_hot=True, num_states=num_states)``).
        init_cfg: mmengine weight-init config.

    Examples:
        >>> m = SSASC(num_states=21)
        >>> m.backbone.unet.in_channels
        704
        >>> SSASC(num_states=2).backbone.unet.in_channels
        64
    """

    default_one_hot = True

    def __init__(self, num_states: int, num_classes: int = 20,
                 grid: Union[None, dict, VoxelGrid] = None,
                 binary_baseline: bool = True,
                 class_weights: Union[None, str, Sequence[float]] = 'ssasc',
                 ce_weight: float = 1.0, lovasz_weight: float = 1.0,
                 point_seg_loss_weight: float = 0.0,
                 point_seg_class_weights: Optional[Sequence[float]] = None,
                 point_label_key: str = 'gt_pts_semantic_mask',
                 dropout: float = 0.5,
                 ignore_index: int = IGNORE_INDEX,
                 unknown_as_zero: bool = True,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(num_states, num_classes, ignore_index,
                         data_preprocessor, init_cfg)
        self.grid = _as_grid(grid)
        self.unknown_as_zero = bool(unknown_as_zero)
        self.binary_baseline = bool(binary_baseline) and self.num_states == 2
        self.point_seg_loss_weight = float(point_seg_loss_weight)
        self.backbone = SSASCBackbone(
            grid=self.grid,
            num_states=None if self.binary_baseline else self.num_states,
            num_classes=self.num_classes, dropout=dropout,
            point_seg_head=self.point_seg_loss_weight > 0)
        weight = class_weight_tensor(class_weights, self.num_classes)
        self.register_buffer('class_weight', weight, persistent=False)
        pweight = class_weight_tensor(point_seg_class_weights,
                                      self.num_classes - 1) \
            if point_seg_class_weights is not None else None
        self.register_buffer('point_class_weight', pweight, persistent=False)
        self.ce_weight = float(ce_weight)
        self.lovasz_weight = float(lovasz_weight)
        self.point_label_key = point_label_key
        self._batch_grid: Optional[VoxelGrid] = None

    # ------------------------------------------------------------------ #
    def forward(self, inputs: dict,
                data_samples: Optional[List[SSCDataSample]] = None,
                mode: str = 'tensor'):
        """See :meth:`BaseSSCModel.forward`; also picks the batch's grid
        (``z_offset`` metainfo of ``data_samples``)."""
        self._batch_grid = grid_of_batch(self.grid, data_samples,
                                         type(self).__name__)
        try:
            return super().forward(inputs, data_samples, mode)
        finally:
            self._batch_grid = None

    def _bev_input(self, inputs: dict) -> torch.Tensor:
        shape = self._grid_shape(inputs)
        if tuple(shape) != tuple(self.grid.dims):
            raise ValueError(
                f'SSASC: the model was built for a {self.grid.dims} grid '
                f'(model.grid), but the prior grid is {tuple(shape)}')
        if self.binary_baseline:
            occ = self._prior_index(inputs) == OCCUPIED_STATE
            return occupancy_to_bev(occ).contiguous()
        zero = (reference_state(self.num_states, self.num_classes)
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
                    raise ValueError(
                        f'SSASC: {lab.shape[0]} point labels for '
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
