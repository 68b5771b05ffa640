"""SemCity's triplane autoencoder (Lee et al., CVPR 2024), as an SSC network.

Written from the architecture description (``method_and_backbones.md``
§3.4): :class:`TriplaneEncoder` (the prior's widened embedding, 3D convs,
axis-mean projection to the xy / xz / yz planes),
:class:`TriplaneGroupResBlock` over the planes and an implicit
:class:`SkipConcatMLP` decoding query points, assembled in
:class:`SemCityTriplaneAE`; :func:`normalize_voxel_coords` has both query
conventions. Against SemCity and the release:
docs/fidelity.md#semcity-ae-tab-1-fj-tab-2-df-tab-3-the-paper-the-release-ours.
"""
from typing import List, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

__all__ = [
    'SemCityTriplaneAE', 'TriplaneEncoder', 'TriplaneGroupResBlock',
    'SkipConcatMLP', 'positional_encoding', 'normalize_voxel_coords',
    'QUERY_COORDS'
]

Planes = Tuple[torch.Tensor, torch.Tensor, torch.Tensor]

#: Query-coordinate conventions of :func:`normalize_voxel_coords`.
QUERY_COORDS = ('voxel_centre', 'release')


def normalize_voxel_coords(coords: torch.Tensor,
                           dims: Sequence[int],
                           convention: str = 'voxel_centre') -> torch.Tensor:
    """Integer voxel indices ``[..., 3]`` → plane-sampling coordinates.

    Args:
        coords: ``[..., 3]`` indices (x, y, z).
        dims: Grid dims ``(X, Y, Z)``.
        convention: ``'voxel_centre'`` — ``2 (i + 0.5) / n - 1``, inside
            ``(-1, 1)``; ``'release'`` — the SSC-Priors release's (and
            SemCity's) ``2 i / (n - 1) - 1`` clamped to ``[-1, 1]``, with
            the release's float32 operation order (bit-equal queries).

    Returns:
        Float32 ``[..., 3]``.

    Examples:
        >>> normalize_voxel_coords(torch.tensor([[0, 1, 3]]), (2, 2, 4))
        tensor([[-0.5000,  0.5000,  0.7500]])
        >>> normalize_voxel_coords(torch.tensor([[0, 1, 3]]), (2, 2, 4),
        ...                        'release')
        tensor([[-1.,  1.,  1.]])
    """
    size = torch.as_tensor(
        list(dims), dtype=torch.float32, device=coords.device)
    if convention == 'voxel_centre':
        return (coords.float() + 0.5) * (2.0 / size) - 1.0
    if convention == 'release':
        if min(int(d) for d in dims) < 2:
            raise ValueError("normalize_voxel_coords: convention 'release' "
                             f'divides by n - 1 and needs every dim >= 2, got '
                             f'{tuple(dims)}')
        return (2 * coords.float() / (size - 1) - 1).clamp(-1, 1)
    raise ValueError(f'normalize_voxel_coords: convention must be one of '
                     f'{QUERY_COORDS}, got {convention!r}')


def positional_encoding(x: torch.Tensor, num_freqs: int = 6) -> torch.Tensor:
    """``[sin(2^k x), cos(2^k x)]`` for ``k = 0..num_freqs-1``.

    Args:
        x: ``[..., D]`` coordinates.
        num_freqs: Number of frequencies.

    Returns:
        ``[..., 2 · num_freqs · D]``, ordered sin k=0, cos k=0, sin k=1...

    Examples:
        >>> positional_encoding(torch.zeros(1, 3)).shape
        torch.Size([1, 36])
    """
    feats = []
    for k in range(num_freqs):
        feats += [torch.sin(x * (2.0**k)), torch.cos(x * (2.0**k))]
    return torch.cat(feats, dim=-1)


class _ResBlock3d(nn.Module):
    """``x + IN(conv(LeakyReLU(IN(conv(x)))))`` with replicate padding."""

    def __init__(self, channels: int, kernel_size: Sequence[int],
                 padding_mode: str) -> None:
        super().__init__()
        pad = tuple(k // 2 for k in kernel_size)
        self.body = nn.Sequential(
            nn.Conv3d(
                channels,
                channels,
                kernel_size,
                padding=pad,
                padding_mode=padding_mode), nn.InstanceNorm3d(channels),
            nn.LeakyReLU(0.1),
            nn.Conv3d(
                channels,
                channels,
                kernel_size,
                padding=pad,
                padding_mode=padding_mode), nn.InstanceNorm3d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Residual update of ``[B, C, X, Y, Z]``."""
        # body first: the sum takes its (contiguous) memory layout, so the
        # next conv runs the release's kernel and rounds as it does
        return self.body(x) + x


class TriplaneEncoder(nn.Module):
    """Embedding + 3D conv encoder + axis-mean triplane projection.

    ``nn.Embedding(num_states, 16)`` of the integer prior (SSC-Priors widens
    SemCity's 20-class embedding to the prior's states), Conv3d 5×5×3
    (replicate padding), a residual block (conv-IN-LeakyReLU(0.1)-conv-IN), a
    Conv3d k(2, 2, 1) s(2, 2, 1) downsampling (+ IN), a second residual
    block; then the axis means to the xy / xz / yz planes, InstanceNorm2d
    and ``tanh(0.5 x)``.

    Args:
        num_states: Embedding entries (prior states).
        channels: Feature width (16).
        kernel_size: 3D kernel (5, 5, 3).
        padding_mode: Conv padding mode ('replicate').
        scene_head: Add the release's last conv (``kernel_size``, no norm,
            no activation) after the second residual block.

    Examples:
        >>> enc = TriplaneEncoder(num_states=3)
        >>> xy, xz, yz = enc(torch.zeros(1, 8, 6, 4, dtype=torch.long))
        >>> [tuple(p.shape) for p in (xy, xz, yz)]
        [(1, 16, 4, 3), (1, 16, 4, 4), (1, 16, 3, 4)]
    """

    def __init__(self,
                 num_states: int,
                 channels: int = 16,
                 kernel_size: Sequence[int] = (5, 5, 3),
                 padding_mode: str = 'replicate',
                 scene_head: bool = False) -> None:
        super().__init__()
        self.num_states = int(num_states)
        self.embedding = nn.Embedding(self.num_states, channels)
        pad = tuple(k // 2 for k in kernel_size)
        self.conv_in = nn.Conv3d(
            channels,
            channels,
            tuple(kernel_size),
            padding=pad,
            padding_mode=padding_mode)
        self.block1 = _ResBlock3d(channels, tuple(kernel_size), padding_mode)
        self.down = nn.Sequential(
            nn.Conv3d(channels, channels, (2, 2, 1), stride=(2, 2, 1)),
            nn.InstanceNorm3d(channels))
        self.block2 = _ResBlock3d(channels, tuple(kernel_size), padding_mode)
        # Built here, after block2, so that one seed gives the release's
        # initial weights: its layers draw from the RNG in this order.
        self.scene_head = nn.Conv3d(
            channels,
            channels,
            tuple(kernel_size),
            padding=pad,
            padding_mode=padding_mode) if scene_head else None
        self.plane_norm = nn.InstanceNorm2d(channels)

    def forward(self, index: torch.Tensor) -> Planes:
        """``[B, X, Y, Z]`` state ids → planes xy ``[B, C, X/2, Y/2]``,
        xz ``[B, C, X/2, Z]``, yz ``[B, C, Y/2, Z]``."""
        x = self.embedding(index.long()).permute(0, 4, 1, 2, 3)
        x = self.block1(self.conv_in(x))
        x = self.block2(self.down(x))  # [B, C, X/2, Y/2, Z]
        if self.scene_head is not None:
            x = self.scene_head(x)
        planes = (x.mean(dim=4), x.mean(dim=3), x.mean(dim=2))
        return tuple(torch.tanh(0.5 * self.plane_norm(p)) for p in planes)


def _compose(planes: Sequence[torch.Tensor]) -> Tuple[torch.Tensor, list]:
    """Zero-pad three planes to a common size and stack them channel-wise."""
    h = max(p.shape[2] for p in planes)
    w = max(p.shape[3] for p in planes)
    padded = [F.pad(p, (0, w - p.shape[3], 0, h - p.shape[2])) for p in planes]
    return torch.cat(padded, dim=1), [tuple(p.shape[2:]) for p in planes]


def _decompose(stacked: torch.Tensor, sizes: list) -> List[torch.Tensor]:
    """Inverse of :func:`_compose`: crop the three planes back out."""
    c = stacked.shape[1] // 3
    return [
        stacked[:, i * c:(i + 1) * c, :hh, :ww]
        for i, (hh, ww) in enumerate(sizes)
    ]


class TriplaneGroupResBlock(nn.Module):
    """Grouped-conv ResNet block over the three planes (one group each).

    ``out = conv2(SiLU(IN_plane(conv1(x)))) + shortcut(x)``, per-plane
    affine InstanceNorm and a 1×1 grouped shortcut; ``conv2`` is
    zero-initialised (the block starts as its shortcut), as in SemCity. The
    planes are zero-padded to a common size and stacked channel-wise, which
    equals three zero-padded per-plane convolutions.

    Args:
        in_channels: Per-plane input channels (16).
        out_channels: Per-plane output channels (64).
        kernel_size: Odd 2D kernel size (5).

    Examples:
        >>> blk = TriplaneGroupResBlock(16, 64, 5)
        >>> sum(p.numel() for p in blk.parameters())
        388032
    """

    def __init__(self,
                 in_channels: int = 16,
                 out_channels: int = 64,
                 kernel_size: int = 5) -> None:
        super().__init__()
        if kernel_size % 2 == 0:
            raise ValueError('TriplaneGroupResBlock: kernel_size must be odd')
        pad = kernel_size // 2
        cin, cout = 3 * in_channels, 3 * out_channels
        self.conv1 = nn.Conv2d(cin, cout, kernel_size, padding=pad, groups=3)
        self.norms = nn.ModuleList(
            nn.InstanceNorm2d(out_channels, eps=1e-6, affine=True)
            for _ in range(3))
        self.conv2 = nn.Conv2d(cout, cout, kernel_size, padding=pad, groups=3)
        nn.init.zeros_(self.conv2.weight)
        nn.init.zeros_(self.conv2.bias)
        self.shortcut = (
            nn.Conv2d(cin, cout, 1, groups=3)
            if cin != cout else nn.Identity())

    def forward(self, planes: Sequence[torch.Tensor]) -> Planes:
        """Three planes ``[B, in, H_i, W_i]`` → ``[B, out, H_i, W_i]``."""
        x, sizes = _compose(planes)
        h = _decompose(self.conv1(x), sizes)
        h, _ = _compose([n(p) for n, p in zip(self.norms, h)])
        # x * sigmoid(x), not F.silu: the release's rounding, bit for bit
        h = self.conv2(h * torch.sigmoid(h)) + self.shortcut(x)
        return tuple(_decompose(h, sizes))


class SkipConcatMLP(nn.Module):
    """MLP with the input concatenated again half way (SemCity's decoder).

    ``Linear(in, H) + ReLU`` and ``hidden_layers // 2`` more
    ``Linear(H, H) + ReLU``; then ``cat(input, h)`` → ``Linear(in + H, H) +
    ReLU``, ``hidden_layers // 2 - 1`` ``Linear(H, H) + ReLU`` and
    ``Linear(H, out)``.

    Args:
        in_channels: Input width (100).
        out_channels: Output width (number of classes).
        hidden_channels: Hidden width (256).
        hidden_layers: Number of hidden layers (4, even).

    Examples:
        >>> mlp = SkipConcatMLP(100, 20, 256, 4)
        >>> sum(p.numel() for p in mlp.parameters())
        319764
    """

    def __init__(self,
                 in_channels: int = 100,
                 out_channels: int = 20,
                 hidden_channels: int = 256,
                 hidden_layers: int = 4) -> None:
        super().__init__()
        if hidden_layers < 2 or hidden_layers % 2:
            raise ValueError('SkipConcatMLP: hidden_layers must be even and '
                             f'>= 2, got {hidden_layers}')
        first = [nn.Linear(in_channels, hidden_channels), nn.ReLU()]
        for _ in range(hidden_layers // 2):
            first += [nn.Linear(hidden_channels, hidden_channels), nn.ReLU()]
        second = [
            nn.Linear(in_channels + hidden_channels, hidden_channels),
            nn.ReLU()
        ]
        for _ in range(hidden_layers // 2 - 1):
            second += [nn.Linear(hidden_channels, hidden_channels), nn.ReLU()]
        second.append(nn.Linear(hidden_channels, out_channels))
        self.first = nn.Sequential(*first)
        self.second = nn.Sequential(*second)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``[..., in]`` → ``[..., out]``."""
        return self.second(torch.cat([x, self.first(x)], dim=-1))


class SemCityTriplaneAE(nn.Module):
    """The triplane autoencoder: prior volume → planes → logits at queries.

    Use :meth:`encode` once per frame and :meth:`decode` for any number of
    query chunks (dense inference), or :meth:`forward` for both. Decoding
    samples the three planes bilinearly at the queries, sums them, adds a
    sin/cos positional encoding (6 frequencies ``2^k``, 36 values) and runs
    the MLP (100 -> 256 -> ``num_classes``). Parameters: 320 (embedding, 20
    entries; ``16 · num_states`` in general) + 97,120 (encoder) + 388,032
    (triplane block) + 319,764 (MLP) = 805,236; the release's ``scene_head``
    adds 19,216.

    Args:
        num_states: Embedding entries (prior states).
        num_classes: Output classes (20).
        feat_channels: Encoder / plane width (16).
        up_channels: Decoder plane width (64).
        mlp_hidden: MLP hidden width (256).
        mlp_layers: MLP hidden layers (4).
        pos_freqs: Positional-encoding frequencies (6).
        kernel_size: Encoder 3D kernel ((5, 5, 3)).
        plane_kernel: Triplane block kernel (5).
        padding_mode: Encoder conv padding ('replicate').
        scene_head: The release's last encoder conv
            (:class:`TriplaneEncoder`).

    Examples:
        >>> net = SemCityTriplaneAE(num_states=20)
        >>> sum(p.numel() for p in net.parameters())
        805236
        >>> release = SemCityTriplaneAE(num_states=21, scene_head=True)
        >>> sum(p.numel() for p in release.parameters())
        824468
        >>> q = torch.zeros(1, 7, 3)
        >>> net(torch.zeros(1, 8, 8, 4, dtype=torch.long), q).shape
        torch.Size([1, 7, 20])
    """

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 feat_channels: int = 16,
                 up_channels: int = 64,
                 mlp_hidden: int = 256,
                 mlp_layers: int = 4,
                 pos_freqs: int = 6,
                 kernel_size: Sequence[int] = (5, 5, 3),
                 plane_kernel: int = 5,
                 padding_mode: str = 'replicate',
                 scene_head: bool = False) -> None:
        super().__init__()
        self.pos_freqs = int(pos_freqs)
        self.encoder = TriplaneEncoder(num_states, feat_channels, kernel_size,
                                       padding_mode, scene_head)
        self.plane_block = TriplaneGroupResBlock(feat_channels, up_channels,
                                                 plane_kernel)
        self.mlp = SkipConcatMLP(up_channels + 6 * self.pos_freqs, num_classes,
                                 mlp_hidden, mlp_layers)

    def encode(self, index: torch.Tensor) -> Planes:
        """Prior ``[B, X, Y, Z]`` → decoder planes (``up_channels`` wide).

        ``X`` and ``Y`` must be even (one 2× downsampling).
        """
        if index.dim() != 4:
            raise ValueError('SemCityTriplaneAE: expected a [B, X, Y, Z] '
                             f'prior, got {tuple(index.shape)}')
        if index.shape[1] % 2 or index.shape[2] % 2:
            raise ValueError('SemCityTriplaneAE: X and Y must be even, got '
                             f'{tuple(index.shape[1:])}')
        return self.plane_block(self.encoder(index))

    @staticmethod
    def sample_planes(planes: Planes, query: torch.Tensor) -> torch.Tensor:
        """Bilinear plane features at ``query [B, N, 3]`` (x, y, z in
        ``[-1, 1]``), summed over the planes → ``[B, N, C]``."""
        b, n, _ = query.shape
        qx, qy, qz = query.unbind(-1)
        # grid_sample's grid[..., 0] runs along W (last dim), [..., 1] along H.
        pairs = ((qy, qx), (qz, qx), (qz, qy))  # xy [X,Y], xz [X,Z], yz [Y,Z]
        feat = 0
        for plane, (w, h) in zip(planes, pairs):
            grid = torch.stack([w, h], dim=-1).view(b, 1, n, 2)
            sampled = F.grid_sample(
                plane,
                grid.to(plane.dtype),
                mode='bilinear',
                padding_mode='border',
                align_corners=False)  # [B, C, 1, N]
            feat = feat + sampled[:, :, 0].transpose(1, 2)
        return feat

    def decode(self, planes: Planes, query: torch.Tensor) -> torch.Tensor:
        """Logits ``[B, N, num_classes]`` at normalised ``query [B, N, 3]``."""
        feat = self.sample_planes(planes, query)
        pe = positional_encoding(query, self.pos_freqs).to(feat.dtype)
        return self.mlp(torch.cat([feat, pe], dim=-1))

    def forward(self, index: torch.Tensor,
                query: torch.Tensor) -> torch.Tensor:
        """Encode ``index [B, X, Y, Z]`` and decode ``query [B, N, 3]``."""
        return self.decode(self.encode(index), query)
