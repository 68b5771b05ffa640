"""Losses of the SSC models: class-weighted cross-entropy and Lovász-softmax.

:func:`weighted_cross_entropy` / :class:`SSCCrossEntropyLoss` and
:func:`lovasz_softmax` / :class:`LovaszSoftmaxLoss`. Lovász-softmax (Berman,
Rannen Triki & Blaschko, CVPR 2018) is written from the paper's definition,
vectorised over classes with torch ops, not taken from any code base;
``num_unqueried_empty`` gives SemCity's dense-grid value without the dense
grid (:func:`lovasz_softmax_flat`).
"""
from typing import Optional, Sequence, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..core.class_frequencies import class_weights as _resolve_weights
from ..core.label_map import IGNORE_INDEX

__all__ = [
    'weighted_cross_entropy', 'lovasz_softmax', 'lovasz_softmax_flat',
    'class_weight_tensor', 'SSCCrossEntropyLoss', 'LovaszSoftmaxLoss'
]


def class_weight_tensor(spec: Union[None, str, Sequence[float], dict],
                        num_classes: int = 20) -> Optional[torch.Tensor]:
    """Class weights of a loss config as a float32 tensor (or None).

    Args:
        spec: None, a name understood by
            :func:`sscp_plugin.core.class_frequencies.class_weights`
            (``'lmscnet'``, ``'semcity'``, ...) or explicit weights.
        num_classes: Number of classes.

    Returns:
        A ``[num_classes]`` float32 tensor, or None.

    Examples:
        >>> class_weight_tensor('lmscnet').shape
        torch.Size([20])
    """
    weights = _resolve_weights(spec, num_classes)
    return None if weights is None else torch.as_tensor(
        weights, dtype=torch.float32)


def weighted_cross_entropy(logits: torch.Tensor,
                           target: torch.Tensor,
                           weight: Optional[torch.Tensor] = None,
                           ignore_index: int = IGNORE_INDEX) -> torch.Tensor:
    """Class-weighted cross-entropy that ignores ``ignore_index``.

    Same value as :func:`torch.nn.functional.cross_entropy` with
    ``reduction='mean'`` (the sum of weighted per-voxel losses divided by the
    sum of the weights of the non-ignored targets), except that a batch in
    which every target is ignored gives 0 (connected to the graph) instead
    of NaN.

    Args:
        logits: ``[N, C, ...]`` or ``[N, C]`` raw scores.
        target: ``[N, ...]`` or ``[N]`` integer labels (any int dtype).
        weight: Optional ``[C]`` class weights.
        ignore_index: Label excluded from the loss.

    Returns:
        Scalar loss.

    Examples:
        >>> logits = torch.zeros(2, 3)
        >>> loss = weighted_cross_entropy(logits, torch.tensor([0, 255]))
        >>> round(float(loss), 4)
        1.0986
    """
    target = target.long()
    if logits.shape[0] != target.shape[0] or \
            logits.shape[2:] != target.shape[1:]:
        raise ValueError(f'weighted_cross_entropy: logits '
                         f'{tuple(logits.shape)} and target '
                         f'{tuple(target.shape)} do not match')
    valid = target != ignore_index
    if not bool(valid.any()):
        return logits.sum() * 0.0
    bad = valid & ((target < 0) | (target >= logits.shape[1]))
    if bool(bad.any()):
        raise ValueError(
            f'weighted_cross_entropy: target holds labels '
            f'{torch.unique(target[bad]).tolist()} outside 0..'
            f'{logits.shape[1] - 1} (and not ignore_index={ignore_index})')
    if weight is not None:
        weight = weight.to(device=logits.device, dtype=logits.dtype)
    return F.cross_entropy(
        logits, target, weight=weight, ignore_index=ignore_index)


def lovasz_softmax_flat(probs: torch.Tensor,
                        labels: torch.Tensor,
                        classes: Union[str, Sequence[int]] = 'present',
                        num_unqueried_empty: int = 0,
                        empty_index: int = 0) -> torch.Tensor:
    """Lovász-softmax of flat probabilities.

    The convex Lovász extension of the Jaccard loss on the per-class errors
    ``m_c(i) = |[y_i == c] - p_c(i)|``: with the errors of class ``c``
    sorted in decreasing order, ``loss_c = sum_i m_(i) * (J(i) - J(i-1))``,
    ``J(i)`` the Jaccard loss ``|M| / |F ∪ M|`` of the set ``M`` of the ``i``
    largest errors and ``F`` the entries of class ``c``; the loss is the mean
    of ``loss_c`` over ``classes``. SemCity evaluates it on a dense grid
    filled only at the queries (other voxels: zero probabilities, label 0).
    Such a voxel has error 1 for class 0 and 0 (not in ``F``) for the other
    classes, so it leaves classes 1..19 unchanged and adds ``M`` maximal
    false negatives to class 0: added analytically here (they sort first, so
    class 0's running intersection starts at ``M``), equal to the dense
    value (tested) without the ``[B, 20, X, Y, Z]`` grid.

    Args:
        probs: ``[P, C]`` class probabilities (softmax outputs).
        labels: ``[P]`` labels in ``0..C-1`` (ignored entries removed
            already).
        classes: ``'present'`` (classes that occur in ``labels``, plus
            ``empty_index`` when ``num_unqueried_empty > 0``), ``'all'`` or
            an explicit list of class ids to average over.
        num_unqueried_empty: Number ``M`` of extra virtual entries with label
            ``empty_index`` and all-zero probabilities (SemCity's dense grid
            filled only at the queries; see above).
        empty_index: The class of those virtual entries.

    Returns:
        Scalar loss (0, connected to the graph, if nothing is averaged).

    Examples:
        >>> p = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
        >>> float(lovasz_softmax_flat(p, torch.tensor([0, 1])))
        0.0
    """
    if probs.dim() != 2 or labels.dim() != 1 or \
            probs.shape[0] != labels.shape[0]:
        raise ValueError(f'lovasz_softmax_flat: expected probs [P, C] and '
                         f'labels [P], got {tuple(probs.shape)} and '
                         f'{tuple(labels.shape)}')
    num_classes = probs.shape[1]
    extra = int(num_unqueried_empty)
    if extra < 0:
        raise ValueError('lovasz_softmax_flat: num_unqueried_empty must be '
                         f'>= 0, got {extra}')
    if probs.shape[0] == 0 and extra == 0:
        return probs.sum() * 0.0
    labels = labels.long()
    fg = F.one_hot(labels, num_classes).to(probs.dtype)  # [P, C]
    errors = (fg - probs).abs()
    errors_sorted, order = torch.sort(errors, dim=0, descending=True)
    fg_sorted = torch.gather(fg, 0, order)
    # Virtual leading entries (error 1, foreground) of the empty class.
    offset = torch.zeros(num_classes, dtype=probs.dtype, device=probs.device)
    if extra:
        offset[empty_index] = float(extra)
    gts = fg.sum(0) + offset  # |F| per class
    inter = gts - offset - torch.cumsum(fg_sorted, 0)  # |F \ M| ...
    union = gts + torch.cumsum(1.0 - fg_sorted, 0)  # |F ∪ M|
    jaccard = 1.0 - inter / union.clamp(min=1e-12)  # J after i+1 errors
    # J before the first real entry: M virtual errors -> M / |F|.
    j_prev0 = torch.where(gts > 0, offset / gts.clamp(min=1e-12),
                          torch.zeros_like(gts))
    grad = torch.cat([jaccard[:1] - j_prev0[None], jaccard[1:] -
                      jaccard[:-1]], 0) if jaccard.shape[0] else jaccard
    per_class = (errors_sorted * grad).sum(0) + j_prev0  # virtual errors = 1
    if classes == 'present':
        mask = gts > 0
    elif classes == 'all':
        mask = torch.ones(num_classes, dtype=torch.bool, device=probs.device)
    else:
        mask = torch.zeros(num_classes, dtype=torch.bool, device=probs.device)
        mask[torch.as_tensor(list(classes), device=probs.device).long()] = True
    if not bool(mask.any()):
        return probs.sum() * 0.0
    return per_class[mask].mean()


def lovasz_softmax(probs: torch.Tensor,
                   labels: torch.Tensor,
                   classes: Union[str, Sequence[int]] = 'present',
                   ignore_index: Optional[int] = IGNORE_INDEX,
                   num_unqueried_empty: int = 0,
                   empty_index: int = 0) -> torch.Tensor:
    """Lovász-softmax over a batch (all voxels of all frames pooled).

    Args:
        probs: ``[B, C, ...]`` or ``[P, C]`` probabilities.
        labels: ``[B, ...]`` or ``[P]`` labels.
        classes: See :func:`lovasz_softmax_flat`.
        ignore_index: Label whose entries are dropped (None: keep all).
        num_unqueried_empty: See :func:`lovasz_softmax_flat`.
        empty_index: See :func:`lovasz_softmax_flat`.

    Returns:
        Scalar loss.

    Examples:
        >>> probs = torch.full((1, 2, 4), 0.5)
        >>> float(lovasz_softmax(probs, torch.tensor([[0, 0, 1, 1]])))
        0.5
    """
    if probs.dim() > 2:
        c = probs.shape[1]
        probs = probs.movedim(1, -1).reshape(-1, c)
        labels = labels.reshape(-1)
    if ignore_index is not None:
        keep = labels != ignore_index
        probs, labels = probs[keep], labels[keep]
    if labels.numel() and (int(labels.min()) < 0
                           or int(labels.max()) >= probs.shape[1]):
        raise ValueError('lovasz_softmax: labels outside 0..'
                         f'{probs.shape[1] - 1}: '
                         f'{torch.unique(labels).tolist()}')
    return lovasz_softmax_flat(probs, labels, classes, num_unqueried_empty,
                               empty_index)


class SSCCrossEntropyLoss(nn.Module):
    """Class-weighted CE over SSC voxels, ignoring 255.

    Args:
        class_weights: None, ``'lmscnet'`` (``1/ln(f+0.001)``),
            ``'semcity'`` / ``'js3c'`` (``(max/f)^(1/3)``) or a list.
        num_classes: Number of classes.
        ignore_index: Ignored label.
        loss_weight: Multiplier of the loss.

    Examples:
        >>> loss = SSCCrossEntropyLoss('lmscnet')
        >>> float(loss(torch.zeros(1, 20, 2), torch.tensor([[255, 255]])))
        0.0
    """

    def __init__(self,
                 class_weights: Union[None, str, Sequence[float]] = None,
                 num_classes: int = 20,
                 ignore_index: int = IGNORE_INDEX,
                 loss_weight: float = 1.0) -> None:
        super().__init__()
        weight = class_weight_tensor(class_weights, num_classes)
        self.register_buffer('class_weight', weight, persistent=False)
        self.ignore_index = ignore_index
        self.loss_weight = float(loss_weight)

    def forward(self, logits: torch.Tensor,
                target: torch.Tensor) -> torch.Tensor:
        """Weighted CE of ``logits [N, C, ...]`` vs ``target [N, ...]``."""
        return self.loss_weight * weighted_cross_entropy(
            logits, target, self.class_weight, self.ignore_index)


class LovaszSoftmaxLoss(nn.Module):
    """Lovász-softmax on logits (softmax applied here).

    Args:
        classes: ``'present'``, ``'all'`` or a list of class ids.
        ignore_index: Ignored label (None: none).
        loss_weight: Multiplier of the loss.

    Examples:
        >>> loss = LovaszSoftmaxLoss()
        >>> logits = torch.tensor([[[9.0, -9.0], [-9.0, 9.0]]])  # [1, 2, 2]
        >>> float(loss(logits, torch.tensor([[0, 1]]))) < 1e-6
        True
    """

    def __init__(self,
                 classes: Union[str, Sequence[int]] = 'present',
                 ignore_index: Optional[int] = IGNORE_INDEX,
                 loss_weight: float = 1.0) -> None:
        super().__init__()
        self.classes = classes
        self.ignore_index = ignore_index
        self.loss_weight = float(loss_weight)

    def forward(self,
                logits: torch.Tensor,
                target: torch.Tensor,
                num_unqueried_empty: int = 0) -> torch.Tensor:
        """Loss of ``logits [N, C, ...]`` (or ``[P, C]``) vs ``target``."""
        probs = F.softmax(logits.float(), dim=1)
        return self.loss_weight * lovasz_softmax(probs, target, self.classes,
                                                 self.ignore_index,
                                                 num_unqueried_empty)
