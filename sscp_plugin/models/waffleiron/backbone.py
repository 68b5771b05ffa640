"""The WaffleIron backbone: point tokens mixed over 2D projections.

:class:`WaffleIronBackbone` (Puy et al., ICCV 2023; the official
``waffleiron/backbone.py`` of valeoai/WaffleIron, Apache-2.0) stacks
``depth`` layers on tokens ``[B, F, N]``, each a residual
:class:`SpatialMix` (cell average, two depthwise 3x3 convs, read back, over
plane ``l mod P``) and a residual :class:`ChannelMix` (1x1 MLP), both with
LayerScale and :class:`DropPath` (one draw per scan). Module and parameter
names match the official ones (``channel_mix.<l>.{norm,mlp.0,mlp.2,scale}``,
``spatial_mix.<l>.{norm,ffn.0,ffn.2,scale}``), so its state dict loads as is.
"""
from typing import List, Optional, Sequence, Tuple

import torch
import torch.nn as nn

__all__ = [
    'DropPath', 'ChannelLayerNorm', 'ChannelMix', 'SpatialMix',
    'WaffleIronBackbone', 'plane_projections'
]


class DropPath(nn.Module):
    """Stochastic depth on a residual branch, one draw per batch element.

    In training mode a whole branch output of a scan is zeroed with
    probability ``drop_prob`` and otherwise divided by ``1 - drop_prob``;
    in eval mode it is the identity. Test-time augmentation in the
    official evaluation puts these modules (only) back in training mode,
    so that every vote sees another random sub-network.

    Args:
        drop_prob: Probability of dropping the branch.

    Attributes:
        generator: Optional CPU ``torch.Generator`` for the draws (None:
            torch's global generator of ``x``'s device, as the official).
            Seeded test-time votes set it: the draws are then made on the
            CPU and moved to ``x``'s device, so that a seed gives the same
            sub-networks on every device.
    """

    def __init__(self, drop_prob: float = 0.0) -> None:
        super().__init__()
        self.drop_prob = float(drop_prob)
        self.generator: Optional[torch.Generator] = None

    def extra_repr(self) -> str:
        return f'drop_prob={self.drop_prob}'

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.drop_prob == 0.0:
            return x
        keep = 1.0 - self.drop_prob
        shape = (x.shape[0], ) + (1, ) * (x.ndim - 1)
        if self.generator is None:
            draw = torch.rand(shape, dtype=x.dtype, device=x.device)
        else:
            draw = torch.rand(
                shape, generator=self.generator).to(
                    device=x.device, dtype=x.dtype)
        # floor(keep + U[0, 1)) is 1 with probability keep, 0 otherwise
        mask = torch.floor(keep + draw)
        return x / keep * mask


class ChannelLayerNorm(nn.LayerNorm):
    """LayerNorm over the channel axis of a ``[B, C, ...]`` tensor."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.transpose(1, -1)).transpose(1, -1)


def _make_norm(which_norm: str, channels: int) -> nn.Module:
    if which_norm == 'batchnorm':
        return nn.BatchNorm1d(channels)
    if which_norm == 'layernorm':
        return ChannelLayerNorm(channels)
    raise ValueError(f"which_norm must be 'batchnorm' or 'layernorm', got "
                     f'{which_norm!r}')


def _layer_scale(channels: int) -> nn.Conv1d:
    # the official LayerScale is a bias-free depthwise 1x1 Conv1d (weight
    # [C, 1, 1]); kept as such for the checkpoint keys and initialisation
    return nn.Conv1d(channels, channels, 1, bias=False, groups=channels)


class ChannelMix(nn.Module):
    """Residual point-wise MLP: ``x + drop(scale(mlp(norm(x))))``.

    ``mlp``: 1x1 conv, ReLU, 1x1 conv.

    Args:
        channels: Token width ``F``.
        drop_path_prob: Drop-path probability of the branch.
        which_norm: ``'batchnorm'`` or ``'layernorm'``.
    """

    def __init__(self,
                 channels: int,
                 drop_path_prob: float = 0.0,
                 which_norm: str = 'batchnorm') -> None:
        super().__init__()
        self.which_norm = which_norm
        self.norm = _make_norm(which_norm, channels)
        self.mlp = nn.Sequential(
            nn.Conv1d(channels, channels, 1),
            nn.ReLU(inplace=True),
            nn.Conv1d(channels, channels, 1),
        )
        self.scale = _layer_scale(channels)
        self.drop_path = DropPath(drop_path_prob)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """``[B, F, N]`` → ``[B, F, N]``."""
        return tokens + self.drop_path(self.scale(self.mlp(self.norm(tokens))))

    @torch.no_grad()
    def fold_norms(self) -> None:
        """Fold LayerScale into the last conv and, with BatchNorm, the norm
        into the first conv (inference only; both become identities)."""
        if isinstance(self.norm, nn.BatchNorm1d):
            a = self.norm.weight / torch.sqrt(self.norm.running_var +
                                              self.norm.eps)
            c = self.norm.bias - a * self.norm.running_mean
            first = self.mlp[0]
            # bias first: it needs the weight before the rescaling
            first.bias.add_(first.weight[:, :, 0] @ c)
            first.weight.mul_(a[None, :, None])
            self.norm = nn.Identity()
        if isinstance(self.scale, nn.Conv1d):
            s = self.scale.weight[:, 0, 0]
            last = self.mlp[2]
            last.weight.mul_(s[:, None, None])
            last.bias.mul_(s)
            self.scale = nn.Identity()


class SpatialMix(nn.Module):
    """Residual 2D mixing on one projection plane.

    ``x + drop(inflate(scale(ffn(flatten(norm(x))))))``, where ``flatten``
    averages the tokens of each cell of the ``H x W`` grid, ``ffn`` is two
    depthwise 3x3 convolutions with a ReLU between them and ``inflate``
    reads each point's cell back.

    Args:
        channels: Token width ``F``.
        grid_shape: ``(H, W)`` of the plane's grid.
        drop_path_prob: Drop-path probability of the branch.
        which_norm: ``'batchnorm'`` or ``'layernorm'``.
    """

    def __init__(self,
                 channels: int,
                 grid_shape: Sequence[int],
                 drop_path_prob: float = 0.0,
                 which_norm: str = 'batchnorm') -> None:
        super().__init__()
        self.grid_shape = (int(grid_shape[0]), int(grid_shape[1]))
        self.norm = _make_norm(which_norm, channels)
        self.ffn = nn.Sequential(
            nn.Conv2d(channels, channels, 3, padding=1, groups=channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, 3, padding=1, groups=channels),
        )
        self.scale = _layer_scale(channels)
        self.drop_path = DropPath(drop_path_prob)

    def extra_repr(self) -> str:
        return f'grid_shape={self.grid_shape}'

    def forward(self, tokens: torch.Tensor,
                projection: Tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """Mix the tokens over the plane.

        Args:
            tokens: ``[B, F, N]``.
            projection: ``(cells, weights)`` of this plane from
                :func:`plane_projections`: the cell index ``[B, 1, N]`` of
                each point and its averaging weight ``[B, 1, N]``.

        Returns:
            ``[B, F, N]``.
        """
        b, c, _ = tokens.shape
        h, w = self.grid_shape
        cells, weights = projection
        index = cells.expand(-1, c, -1)
        src = self.norm(tokens) * weights
        grid = src.new_zeros((b, c, h * w))
        grid.scatter_add_(2, index, src)
        grid = self.ffn(grid.view(b, c, h, w)).view(b, c, h * w)
        # LayerScale on the grid, before reading it back, as the official
        grid = self.scale(grid)
        return tokens + self.drop_path(torch.gather(grid, 2, index))

    @torch.no_grad()
    def fold_norms(self) -> None:
        """Fold LayerScale into the last depthwise conv (inference only).

        The norm stays: a BN bias folded into the first conv would also
        reach the empty cells, which are zero in the original.
        """
        if isinstance(self.scale, nn.Conv1d):
            s = self.scale.weight[:, 0, 0]
            last = self.ffn[2]
            last.weight.mul_(s[:, None, None, None])
            last.bias.mul_(s)
            self.scale = nn.Identity()


def plane_projections(
        cell_ind: torch.Tensor, occupied: torch.Tensor, grids_shape: Sequence,
        dtype: torch.dtype) -> List[Tuple[torch.Tensor, torch.Tensor]]:
    """Per-plane cell indices and cell-averaging weights of the points.

    Args:
        cell_ind: ``[B, P, N]`` long, cell index of each point on each of
            the ``P`` planes (row-major in that plane's grid).
        occupied: ``[B, N]``, 1 for real points and 0 for zero padding.
        grids_shape: ``P`` grid shapes ``(H, W)``.
        dtype: Dtype of the weights (that of the tokens).

    Returns:
        For each plane, ``(cells [B, 1, N], weights [B, 1, N])`` with
        ``weight = occupied / (count of occupied points in the cell +
        1e-6)``: the official scatter implementation (the one used with
        ``pytorch >= 2``), its ``1e-6`` kept so that the numbers agree.
    """
    if cell_ind.shape[1] != len(grids_shape):
        raise ValueError(f'cell_ind has {cell_ind.shape[1]} planes but the '
                         f'backbone has {len(grids_shape)} grids')
    occ = occupied.unsqueeze(1).to(dtype)
    out = []
    for p, (h, w) in enumerate(grids_shape):
        cells = cell_ind[:, p:p + 1]
        count = occ.new_zeros((occ.shape[0], 1, int(h) * int(w)))
        count.scatter_add_(2, cells, occ)
        out.append((cells, occ / (torch.gather(count, 2, cells) + 1e-6)))
    return out


class WaffleIronBackbone(nn.Module):
    """``depth`` layers of spatial mix then channel mix.

    Args:
        channels: Token width ``F``.
        depth: Number of layers ``L``.
        grids_shape: The ``P`` grid shapes ``(H, W)``; layer ``l`` mixes
            over plane ``l mod P``.
        drop_path_prob: Drop-path probability of every branch.
        which_norm: ``'batchnorm'`` (official default) or ``'layernorm'``.
    """

    def __init__(self,
                 channels: int,
                 depth: int,
                 grids_shape: Sequence[Sequence[int]],
                 drop_path_prob: float = 0.0,
                 which_norm: str = 'batchnorm') -> None:
        super().__init__()
        self.depth = int(depth)
        self.grids_shape = [(int(h), int(w)) for h, w in grids_shape]
        planes = len(self.grids_shape)
        # channel_mix is built first, as in the official module: the
        # state dict then lists the keys in the same order
        self.channel_mix = nn.ModuleList([
            ChannelMix(channels, drop_path_prob, which_norm)
            for _ in range(self.depth)
        ])
        self.spatial_mix = nn.ModuleList([
            SpatialMix(channels, self.grids_shape[d % planes], drop_path_prob,
                       which_norm) for d in range(self.depth)
        ])

    def forward(self, tokens: torch.Tensor, cell_ind: torch.Tensor,
                occupied: torch.Tensor) -> torch.Tensor:
        """Run the layers.

        Args:
            tokens: ``[B, F, N]``.
            cell_ind: ``[B, P, N]`` cell indices per plane.
            occupied: ``[B, N]`` 1 for real points, 0 for padding.

        Returns:
            ``[B, F, N]``.
        """
        projections = plane_projections(cell_ind, occupied, self.grids_shape,
                                        tokens.dtype)
        for d in range(self.depth):
            tokens = self.spatial_mix[d](tokens,
                                         projections[d % len(projections)])
            tokens = self.channel_mix[d](tokens)
        return tokens

    def fold_norms(self) -> None:
        """Fold norms / LayerScales of every block (inference only)."""
        for d in range(self.depth):
            self.channel_mix[d].fold_norms()
            self.spatial_mix[d].fold_norms()
