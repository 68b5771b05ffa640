"""JS3C-Net's uncertainty-weighted loss."""
import torch
import torch.nn.functional as F

from sscp_plugin.core.class_frequencies import (JS3C_FREQUENCIES,
                                                JS3C_SEG_FREQUENCIES)
from sscp_plugin.models.js3c_net.loss import JS3CUncertaintyLoss


def test_uncertainty_loss_formula_and_class_weights():
    torch.manual_seed(0)
    loss_fn = JS3CUncertaintyLoss()
    assert torch.all((loss_fn.sigma >= 0.2) & (loss_fn.sigma <= 1.0))
    seg = torch.randn(30, 19)
    seg_t = torch.randint(0, 19, (30, ))
    seg_t[:3] = 255
    ssc = torch.randn(2, 20, 3, 3, 2)
    ssc_t = torch.randint(0, 20, (2, 3, 3, 2))
    ssc_t[0, 0] = 255
    out = loss_fn(seg, seg_t, ssc, ssc_t)
    w_seg = torch.tensor(
        (JS3C_SEG_FREQUENCIES.max() / JS3C_SEG_FREQUENCIES)**(1 / 3),
        dtype=torch.float32)
    w_ssc = torch.tensor(
        (JS3C_FREQUENCIES.max() / JS3C_FREQUENCIES)**(1 / 3),
        dtype=torch.float32)
    l_seg = F.cross_entropy(seg, seg_t, weight=w_seg, ignore_index=255)
    l_ssc = F.cross_entropy(ssc, ssc_t, weight=w_ssc, ignore_index=255)
    s1, s2 = loss_fn.sigma.detach()
    expected = l_seg / s1 ** 2 + l_ssc / s2 ** 2 + 2 * torch.log(s1) \
        + 2 * torch.log(s2)
    torch.testing.assert_close(out['loss_seg'], l_seg)
    torch.testing.assert_close(out['loss_ssc'], l_ssc)
    torch.testing.assert_close(out['loss'].detach(), expected)
    fixed = JS3CUncertaintyLoss(uncertainty=False)(seg, seg_t, ssc, ssc_t)
    torch.testing.assert_close(fixed['loss'], 1.0 * l_seg + 0.8 * l_ssc)
