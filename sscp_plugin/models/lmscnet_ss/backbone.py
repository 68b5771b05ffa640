"""LMSCNet-SS network (Roldão, de Charette & Verroust-Blondet, 3DV 2020).

Written from the architecture description (``method_and_backbones.md``
§3.1): :class:`LMSCNetSSBackbone`, a 2D U-Net over the bird's-eye view with
the height bins as channels, and its 3D :class:`SegmentationHead3D`. Only
the first convolution's input width depends on the prior: 348,044
parameters with 32 inputs (the original), 532,364 with 21 · 32 (tested).
Against the original: docs/fidelity.md#lmscnet-ss-tab-1-ae-tab-2-ac-tab-3.
"""
from typing import Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..layers.fast_conv import PhaseDilatedConv3d as Conv3d

__all__ = ['LMSCNetSSBackbone', 'SegmentationHead3D']


def _conv_relu(cin: int, cout: int) -> list:
    """Conv2d 3×3 (padding 1) + ReLU, as a list of layers."""
    return [nn.Conv2d(cin, cout, kernel_size=3, padding=1), nn.ReLU()]


class SegmentationHead3D(nn.Module):
    """LMSCNet's 3D segmentation head.

    A 1-channel 3D volume → Conv3d(1, planes) + ReLU → an ASPP-like sum of
    ``len(dilations)`` residual branches (Conv3d-BN-ReLU-Conv3d-BN, no bias,
    dilation d) added to the input and ReLU'd → Conv3d(planes, classes).

    The convolutions are :class:`~sscp_plugin.models.layers.PhaseDilatedConv3d`
    (plain ``nn.Conv3d`` parameters and keys): PyTorch's CPU kernel for
    dilated 3D convolutions is ~30× slower than the phase-folded equivalent,
    which is what makes CPU training of this head feasible.

    Args:
        in_channels: Channels of the input volume (1).
        planes: Hidden width (8).
        num_classes: Output classes (20).
        dilations: Dilations of the branches ((1, 2, 3)).

    Examples:
        >>> head = SegmentationHead3D(1, 8, 20, (1, 2, 3))
        >>> head(torch.zeros(1, 1, 4, 8, 8)).shape
        torch.Size([1, 20, 4, 8, 8])
    """

    def __init__(
        self,
        in_channels: int = 1,
        planes: int = 8,
        num_classes: int = 20,
        dilations: Sequence[int] = (1, 2, 3)) -> None:
        super().__init__()
        self.conv0 = Conv3d(in_channels, planes, kernel_size=3, padding=1)
        self.branches = nn.ModuleList()
        for d in dilations:
            self.branches.append(
                nn.Sequential(
                    Conv3d(
                        planes, planes, 3, padding=d, dilation=d, bias=False),
                    nn.BatchNorm3d(planes), nn.ReLU(),
                    Conv3d(
                        planes, planes, 3, padding=d, dilation=d, bias=False),
                    nn.BatchNorm3d(planes)))
        self.conv_classes = Conv3d(
            planes, num_classes, kernel_size=3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, in, D0, D1, D2]`` → ``[B, num_classes, D0, D1, D2]``."""
        x = F.relu(self.conv0(x))
        y = self.branches[0](x)
        for branch in self.branches[1:]:
            y = y + branch(x)
        return self.conv_classes(F.relu(y + x))


class LMSCNetSSBackbone(nn.Module):
    """LMSCNet-SS: BEV 2D U-Net + 3D segmentation head.

    Input ``[B, in_channels, X, Y]`` (BEV, height folded into channels; the
    wrapper :class:`~sscp_plugin.models.LMSCNetSS` builds it), output logits
    ``[B, num_classes, Z, X, Y]`` with ``Z = height`` (the head convolves
    the ``height`` output channels of the U-Net as a depth axis). ``X`` and
    ``Y`` must be multiples of 8 (three 2× poolings). Conv2d 3×3 + ReLU
    blocks without batch norm and a decoder with multiscale skips; only the
    first conv's input width depends on the prior.

    Args:
        in_channels: Input channels of the first conv (32 for the original
            occupancy input, ``S · 32`` with an S-state one-hot prior).
        height: ``f``, the number of height bins Z (32); every layer width
            derives from it, as in the original.
        num_classes: Output classes (20).
        head_planes: Width of the 3D head (8).
        head_dilations: Dilations of the head's branches ((1, 2, 3)).

    Examples:
        >>> net = LMSCNetSSBackbone(in_channels=32, height=32)
        >>> sum(p.numel() for p in net.parameters())
        348044
        >>> net(torch.zeros(1, 32, 16, 16)).shape
        torch.Size([1, 20, 32, 16, 16])
    """

    def __init__(
        self,
        in_channels: int = 32,
        height: int = 32,
        num_classes: int = 20,
        head_planes: int = 8,
        head_dilations: Sequence[int] = (1, 2, 3)) -> None:
        super().__init__()
        f = int(height)
        if f < 8 or f % 8:
            raise ValueError(f'LMSCNetSSBackbone: height (f) must be a '
                             f'multiple of 8 (>= 8), got {height}')
        self.in_channels = int(in_channels)
        self.height = f
        c2, c3, c4 = int(f * 1.5), int(f * 2), int(f * 2.5)
        o8, o4, o2 = f // 8, f // 4, f // 2
        self.enc1 = nn.Sequential(*_conv_relu(in_channels, f),
                                  *_conv_relu(f, f))
        self.enc2 = nn.Sequential(
            nn.MaxPool2d(2), *_conv_relu(f, c2), *_conv_relu(c2, c2))
        self.enc3 = nn.Sequential(
            nn.MaxPool2d(2), *_conv_relu(c2, c3), *_conv_relu(c3, c3))
        self.enc4 = nn.Sequential(
            nn.MaxPool2d(2), *_conv_relu(c3, c4), *_conv_relu(c4, c4))
        # 1/8 output and its upsamplings to 1/2 and 1/1.
        self.conv_out_1_8 = nn.Conv2d(c4, o8, 3, padding=1)
        self.up_1_8_to_1_2 = nn.ConvTranspose2d(o8, o8, 4, stride=4)
        self.up_1_8_to_1_1 = nn.ConvTranspose2d(o8, o8, 8, stride=8)
        # 1/4
        self.up_1_8_to_1_4 = nn.ConvTranspose2d(o8, o8, 6, stride=2, padding=2)
        self.conv_1_4 = nn.Conv2d(c3 + o8, c3, 3, padding=1)
        self.conv_out_1_4 = nn.Conv2d(c3, o4, 3, padding=1)
        self.up_1_4_to_1_1 = nn.ConvTranspose2d(o4, o4, 4, stride=4)
        # 1/2
        self.up_1_4_to_1_2 = nn.ConvTranspose2d(o4, o4, 6, stride=2, padding=2)
        self.conv_1_2 = nn.Conv2d(c2 + o4 + o8, c2, 3, padding=1)
        self.conv_out_1_2 = nn.Conv2d(c2, o2, 3, padding=1)
        # 1/1
        self.up_1_2_to_1_1 = nn.ConvTranspose2d(o2, o2, 6, stride=2, padding=2)
        self.conv_1_1 = nn.Conv2d(o8 + o4 + o2 + f, f, 3, padding=1)
        self.head = SegmentationHead3D(1, head_planes, num_classes,
                                       head_dilations)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[B, in_channels, X, Y]`` → logits ``[B, classes, Z, X, Y]``."""
        if x.dim() != 4 or x.shape[1] != self.in_channels:
            raise ValueError(
                f'LMSCNetSSBackbone: expected [B, {self.in_channels}, X, Y], '
                f'got {tuple(x.shape)}')
        if x.shape[2] % 8 or x.shape[3] % 8:
            raise ValueError('LMSCNetSSBackbone: X and Y must be multiples '
                             f'of 8, got {tuple(x.shape[2:])}')
        s1 = self.enc1(x)
        s2 = self.enc2(s1)
        s4 = self.enc3(s2)
        s8 = self.enc4(s4)
        out8 = self.conv_out_1_8(s8)
        h = torch.cat([self.up_1_8_to_1_4(out8), s4], 1)
        out4 = self.conv_out_1_4(F.relu(self.conv_1_4(h)))
        h = torch.cat([self.up_1_4_to_1_2(out4), s2,
                       self.up_1_8_to_1_2(out8)], 1)
        out2 = self.conv_out_1_2(F.relu(self.conv_1_2(h)))
        h = torch.cat([
            self.up_1_2_to_1_1(out2), s1,
            self.up_1_4_to_1_1(out4),
            self.up_1_8_to_1_1(out8)
        ], 1)
        out1 = F.relu(self.conv_1_1(h))  # [B, f = Z, X, Y]
        return self.head(out1.unsqueeze(1))  # [B, classes, Z, X, Y]
