import pytest
import torch
import torch.nn.functional as F

from sscp_plugin.models.layers import PhaseDilatedConv3d, phase_dilated_conv3d


@pytest.mark.parametrize('dilation', [1, 2, 3, (1, 2, 3)])
@pytest.mark.parametrize('shape', [(2, 3, 8, 12, 6), (1, 2, 7, 10, 5)])
def test_matches_native_dilated_conv(dilation, shape):
    """Forward and gradients equal F.conv3d, incl. sizes not divisible by d."""
    torch.manual_seed(0)
    d = (dilation, ) * 3 if isinstance(dilation, int) else dilation
    conv = PhaseDilatedConv3d(shape[1], 4, 3, padding=d, dilation=d).double()
    x = torch.randn(*shape, dtype=torch.float64, requires_grad=True)
    ref = F.conv3d(x, conv.weight, conv.bias, padding=d, dilation=d)
    out = conv(x)
    assert out.shape == ref.shape
    torch.testing.assert_close(out, ref)
    g = torch.randn_like(ref)
    gx, gw, gb = torch.autograd.grad((out * g).sum(),
                                     (x, conv.weight, conv.bias))
    rx, rw, rb = torch.autograd.grad((ref * g).sum(),
                                     (x, conv.weight, conv.bias))
    torch.testing.assert_close(gx, rx)
    torch.testing.assert_close(gw, rw)
    torch.testing.assert_close(gb, rb)


def test_state_dict_is_plain_conv3d():
    fast = PhaseDilatedConv3d(2, 3, 3, padding=2, dilation=2, bias=False)
    plain = torch.nn.Conv3d(2, 3, 3, padding=2, dilation=2, bias=False)
    plain.load_state_dict(fast.state_dict())
    x = torch.randn(1, 2, 6, 6, 6)
    torch.testing.assert_close(fast(x), plain(x), atol=1e-5, rtol=1e-5)


def test_non_same_padding_falls_back():
    conv = PhaseDilatedConv3d(1, 1, 3, padding=0, dilation=2)
    x = torch.randn(1, 1, 9, 9, 9)
    torch.testing.assert_close(
        conv(x), F.conv3d(x, conv.weight, conv.bias, dilation=2))


def test_even_kernel_rejected():
    with pytest.raises(ValueError, match='odd kernel'):
        phase_dilated_conv3d(
            torch.zeros(1, 1, 4, 4, 4),
            torch.zeros(1, 1, 2, 2, 2),
            dilation=(2, 2, 2))
