"""Dilated 3D convolution that stays on PyTorch's fast CPU path.

On CPU, PyTorch runs a dilated ``Conv3d`` through ``slow_conv_dilated3d``,
about 10× slower than the undilated oneDNN kernel in ``channels_last_3d``.
A 3×3×3 convolution with dilation ``d`` is exactly an undilated one on each
of the ``d³`` phase sub-grids ``x[..., a::d, b::d, c::d]`` (zero padding
included, once every spatial size is a multiple of ``d``), so
:class:`PhaseDilatedConv3d` folds the phases into the batch, runs the fast
kernel and unfolds; parameters, result (to float rounding) and state-dict
keys are those of :class:`torch.nn.Conv3d`. Other devices keep the native op.
"""
from typing import Sequence

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ['phase_dilated_conv3d', 'PhaseDilatedConv3d']


def phase_dilated_conv3d(
    x: torch.Tensor,
    weight: torch.Tensor,
    bias: torch.Tensor = None,
    dilation: Sequence[int] = (1, 1, 1)
) -> torch.Tensor:
    """``F.conv3d(x, w, b, padding=d*(k//2), dilation=d)`` via phase folding.

    Args:
        x: ``[B, C, D, H, W]``.
        weight: ``[C_out, C, kd, kh, kw]`` with odd kernel sizes.
        bias: ``[C_out]`` or None.
        dilation: Per-axis dilation.

    Returns:
        torch.Tensor: ``[B, C_out, D, H, W]`` ("same" padding).

    Examples:
        >>> x, w = torch.randn(1, 2, 6, 6, 6), torch.randn(3, 2, 3, 3, 3)
        >>> ref = F.conv3d(x, w, padding=2, dilation=2)
        >>> torch.allclose(phase_dilated_conv3d(x, w, dilation=(2, 2, 2)),
        ...                ref, atol=1e-5)
        True
    """
    d = tuple(int(v) for v in dilation)
    k = weight.shape[2:]
    if any(s % 2 == 0 for s in k):
        raise ValueError(f'odd kernel sizes required, got {tuple(k)}')
    pad_same = tuple(s // 2 for s in k)
    b, c, *size = x.shape
    # Pad at the far end to multiples of d: those zeros are exactly the
    # zeros the dilated conv's own padding would read.
    extra = [(-n) % di for n, di in zip(size, d)]
    if any(extra):
        x = F.pad(x, (0, extra[2], 0, extra[1], 0, extra[0]))
    full = [n + e for n, e in zip(size, extra)]
    sub = [n // di for n, di in zip(full, d)]
    # [B, C, s0, d0, s1, d1, s2, d2] -> [B, d0, d1, d2, C, s0, s1, s2]
    xp = x.reshape(b, c, sub[0], d[0], sub[1], d[1], sub[2], d[2])
    xp = xp.permute(0, 3, 5, 7, 1, 2, 4, 6).reshape(b * d[0] * d[1] * d[2], c,
                                                    *sub)
    xp = xp.contiguous(memory_format=torch.channels_last_3d)
    y = F.conv3d(
        xp,
        weight.contiguous(memory_format=torch.channels_last_3d),
        bias,
        padding=pad_same)
    co = y.shape[1]
    y = y.reshape(b, d[0], d[1], d[2], co,
                  *sub).permute(0, 4, 5, 1, 6, 2, 7, 3)
    y = y.reshape(b, co, *full)
    if any(extra):
        y = y[:, :, :size[0], :size[1], :size[2]]
    return y.contiguous()


class PhaseDilatedConv3d(nn.Conv3d):
    """:class:`torch.nn.Conv3d` ("same" padding) with a fast CPU dilation.

    A drop-in replacement (same parameters and state-dict keys): on CPU a
    dilated kernel goes through :func:`phase_dilated_conv3d`, an undilated
    one through the ``channels_last_3d`` oneDNN kernel; elsewhere the native
    op runs unchanged.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        same = all(
            p == d * (k // 2)
            for p, d, k in zip(self.padding, self.dilation, self.kernel_size))
        if (x.device.type != 'cpu' or self.groups != 1 or not same
                or self.padding_mode != 'zeros'
                or any(s != 1 for s in self.stride)):
            return super().forward(x)
        if all(d == 1 for d in self.dilation):
            y = F.conv3d(
                x.contiguous(memory_format=torch.channels_last_3d),
                self.weight.contiguous(memory_format=torch.channels_last_3d),
                self.bias,
                padding=self.padding)
            return y.contiguous()
        return phase_dilated_conv3d(x, self.weight, self.bias, self.dilation)
