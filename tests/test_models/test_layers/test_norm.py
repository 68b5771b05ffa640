"""``batch_norm_rows``: plain batch norm, and running stats for one row."""
import torch
import torch.nn as nn

from sscp_plugin.models.layers import batch_norm_rows


def test_batch_norm_rows():
    torch.manual_seed(0)
    bn = nn.BatchNorm1d(3).train()
    x = torch.randn(6, 3)
    torch.testing.assert_close(
        batch_norm_rows(bn, x),
        nn.BatchNorm1d(3).train()(x))
    bn.running_mean.fill_(1.0)
    before = bn.running_mean.clone()
    one = batch_norm_rows(bn, torch.full((1, 3), 2.0))
    # (2 - 1) / sqrt(var + eps) with the running var, stats unchanged
    torch.testing.assert_close(
        one,
        bn.weight.detach()[None] / torch.sqrt(bn.running_var + bn.eps))
    torch.testing.assert_close(bn.running_mean, before)
