"""Batch norm that tolerates a single row in training mode."""
import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = ['batch_norm_rows']


def batch_norm_rows(bn: nn.BatchNorm1d, feats: torch.Tensor) -> torch.Tensor:
    """``bn(feats)`` for ``(N, C)`` rows, also for ``N == 1`` in training.

    A single active site (tiny scans at the coarsest sparse U-Net level) is
    normalised with the running statistics instead of raising, as batch
    statistics of one row are undefined.

    Args:
        bn: The batch-norm layer.
        feats: ``(N, C)`` features (a SparseConvTensor's ``features``).

    Returns:
        The normalised features.

    Examples:
        >>> bn = nn.BatchNorm1d(3).train()
        >>> batch_norm_rows(bn, torch.ones(1, 3)).shape
        torch.Size([1, 3])
    """
    if bn.training and feats.shape[0] < 2:
        return F.batch_norm(feats, bn.running_mean, bn.running_var, bn.weight,
                            bn.bias, False, 0.0, bn.eps)
    return bn(feats)
