"""SSA-SC (semantic segmentation-assisted scene completion) on spconv 2.

A re-implementation written from the architecture facts in
``shared/reference/method_and_backbones.md`` §3.2 (the public SSA-SC code
has no licence; nothing is copied from it): a PointNet point branch
(:class:`PointNetFeatureNet`), the sparse 3D semantic branch
(:class:`AsymmetricSparseEncoder`) and the BEV completion U-Net
(:class:`BEVCompletionUNet`), assembled in :class:`SSASCBackbone`; the
wrapper is :mod:`.model`. Against the original (voxel size, block order,
the shared rulebook): docs/fidelity.md#ssa-sc-tab-3.
"""
from typing import Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ...core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ...utils.spconv_compat import apply_spconv_cpu_fix, make_sparse_tensor
from ..layers import batch_norm_rows
from ..utils import points_to_voxel_coords

__all__ = [
    'SSASCBackbone', 'PointNetFeatureNet', 'AsymmetricSparseEncoder',
    'BEVCompletionUNet', 'scatter_max', 'ssasc_parameter_breakdown'
]

#: Channel-sum group sizes of the 1/2, 1/4, 1/8 3D features (512 → 128/256/512
#: on the SemanticKITTI grid).
SEG_GROUPS = (4, 2, 1)


# --------------------------------------------------------------------------
# helpers (torch ops only)
# --------------------------------------------------------------------------
def scatter_max(src: torch.Tensor, index: torch.Tensor,
                num_segments: int) -> torch.Tensor:
    """Per-segment maximum of rows (``torch_scatter.scatter_max`` values).

    Args:
        src: (N, C) features.
        index: (N,) int64 segment id of every row, in ``[0, num_segments)``.
        num_segments: Number of output rows; every segment must be hit at
            least once (empty segments would hold ``-inf`` otherwise — they
            are set to 0).

    Returns:
        (num_segments, C) tensor; differentiable (the gradient goes to the
        arg-max rows, split evenly between ties).

    Examples:
        >>> import torch
        >>> scatter_max(torch.tensor([[1.], [5.], [3.]]),
        ...             torch.tensor([0, 0, 1]), 2).tolist()
        [[5.0], [3.0]]
    """
    out = src.new_full((num_segments, src.shape[1]), float('-inf'))
    out = out.scatter_reduce(
        0,
        index[:, None].expand(-1, src.shape[1]),
        src,
        reduce='amax',
        include_self=False)
    return torch.where(torch.isfinite(out), out, torch.zeros_like(out))


# --------------------------------------------------------------------------
# point branch
# --------------------------------------------------------------------------
class PointNetFeatureNet(nn.Module):
    """Per-point MLP of SSA-SC: BN(7) → 64 → 128 → 256 → 512.

    Args:
        in_channels: Per-point feature width (7).
        widths: Hidden / output widths.

    Examples:
        >>> import torch
        >>> PointNetFeatureNet()(torch.randn(5, 7)).shape
        torch.Size([5, 512])
    """

    def __init__(
        self,
        in_channels: int = 7,
        widths: Sequence[int] = (64, 128, 256, 512)) -> None:
        super().__init__()
        layers: List[nn.Module] = [nn.BatchNorm1d(in_channels)]
        prev = in_channels
        for i, w in enumerate(widths):
            layers.append(nn.Linear(prev, w))
            if i < len(widths) - 1:
                layers += [nn.BatchNorm1d(w), nn.ReLU(inplace=True)]
            prev = w
        self.mlp = nn.Sequential(*layers)
        self.out_channels = prev

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, in_channels) → (N, 512)."""
        return self.mlp(x)


# --------------------------------------------------------------------------
# 3D sparse semantic branch
# --------------------------------------------------------------------------
def _subm(cin: int, cout: int, kernel: Tuple[int, int, int], key: str):
    import spconv.pytorch as spconv
    return spconv.SubMConv3d(
        cin,
        cout,
        kernel,
        padding=tuple(k // 2 for k in kernel),
        bias=False,
        indice_key=key)


K133 = (1, 3, 3)
K313 = (3, 1, 3)


class _ConvActBN(nn.Module):
    """Sparse conv → LeakyReLU → BN (the original's order) on a sparse tensor.
    """

    def __init__(self, conv: nn.Module, channels: int) -> None:
        super().__init__()
        self.conv = conv
        self.act = nn.LeakyReLU(0.01)
        self.bn = nn.BatchNorm1d(channels)

    def forward(self, x):
        x = self.conv(x)
        return x.replace_feature(
            batch_norm_rows(self.bn, self.act(x.features)))


def _block_kernels(first: Tuple[int, int, int], second: Tuple[int, int, int],
                   level: int, shared_rulebook: bool, block: str):
    """Kernels and keys of a block's four convs (short1, short2, res1, res2).

    The code names ``first, second, second, first``; with the original's
    shared rulebook all four compute with ``first`` (docs/fidelity.md) under
    one key of the block's own (``block``: the context block and the first
    res block share a resolution but not a kernel).
    """
    if shared_rulebook:
        key = f'{block}{level}_rulebook'
        return [(first, key)] * 4
    keys = {
        first: f'l{level}_{"".join(map(str, first))}',
        second: f'l{level}_{"".join(map(str, second))}'
    }
    return [(k, keys[k]) for k in (first, second, second, first)]


class SparseResContextBlock(nn.Module):
    """Residual context block: (1,3,3)→(3,1,3) ‖ (3,1,3)→(1,3,3) as written.

    With ``shared_rulebook`` (default) every conv computes with the 1×3×3
    kernel, as the original does on spconv 1.x
    (docs/fidelity.md#ssa-sc-tab-3).

    Args:
        in_channels: Input width.
        out_channels: Output width.
        level: Resolution level (used for spconv ``indice_key``\\ s).
        shared_rulebook: The original's computation (see above).
    """

    def __init__(self,
                 in_channels: int,
                 out_channels: int,
                 level: int = 0,
                 shared_rulebook: bool = True) -> None:
        super().__init__()
        (k1, s1), (k2, s2), (k3, s3), (k4, s4) = _block_kernels(
            K133, K313, level, shared_rulebook, 'context')
        self.short1 = _ConvActBN(
            _subm(in_channels, out_channels, k1, s1), out_channels)
        self.short2 = _ConvActBN(
            _subm(out_channels, out_channels, k2, s2), out_channels)
        self.res1 = _ConvActBN(
            _subm(in_channels, out_channels, k3, s3), out_channels)
        self.res2 = _ConvActBN(
            _subm(out_channels, out_channels, k4, s4), out_channels)

    def forward(self, x):
        s = self.short2(self.short1(x))
        r = self.res2(self.res1(x))
        return r.replace_feature(r.features + s.features)


class SparseResBlock(nn.Module):
    """Residual block (3,1,3)→(1,3,3) ‖ (1,3,3)→(3,1,3) + stride-2 conv.

    With ``shared_rulebook`` (default) every SubM conv computes with the
    3×1×3 kernel, as the original does on spconv 1.x
    (docs/fidelity.md#ssa-sc-tab-3).

    Args:
        in_channels: Input width.
        out_channels: Output width.
        level: Resolution level of the input (output is ``level + 1``).
        shared_rulebook: The original's computation (see above).
    """

    def __init__(self,
                 in_channels: int,
                 out_channels: int,
                 level: int,
                 shared_rulebook: bool = True) -> None:
        super().__init__()
        import spconv.pytorch as spconv
        (k1, s1), (k2, s2), (k3, s3), (k4, s4) = _block_kernels(
            K313, K133, level, shared_rulebook, 'res')
        self.short1 = _ConvActBN(
            _subm(in_channels, out_channels, k1, s1), out_channels)
        self.short2 = _ConvActBN(
            _subm(out_channels, out_channels, k2, s2), out_channels)
        self.res1 = _ConvActBN(
            _subm(in_channels, out_channels, k3, s3), out_channels)
        self.res2 = _ConvActBN(
            _subm(out_channels, out_channels, k4, s4), out_channels)
        self.pool = spconv.SparseConv3d(
            out_channels,
            out_channels,
            3,
            stride=2,
            padding=1,
            bias=False,
            indice_key=f'down{level}')

    def forward(self, x):
        s = self.short2(self.short1(x))
        r = self.res2(self.res1(x))
        return self.pool(r.replace_feature(r.features + s.features))


class AsymmetricSparseEncoder(nn.Module):
    """The part of SSA-SC's 3D branch that runs: context block + 3 res blocks.

    ``ResContextBlock(32 -> 16)`` and three ``ResBlock`` s 16 -> 32 -> 64 ->
    128, each ending with a stride-2 ``SparseConv3d``, on the voxel features.

    Args:
        in_channels: Voxel feature width (32).
        init_channels: Width of the context block (16); the res blocks
            double it each level (32, 64, 128).
        num_down: Number of stride-2 res blocks (3).
        shared_rulebook: One kernel shape per block, as the original
            computes (docs/fidelity.md#ssa-sc-tab-3); False = the asymmetric
            kernels.

    Returns (forward):
        tuple: ``(context, [down_1, down_2, down_3])`` SparseConvTensors at
        full, 1/2, 1/4 and 1/8 resolution.
    """

    def __init__(self,
                 in_channels: int = 32,
                 init_channels: int = 16,
                 num_down: int = 3,
                 shared_rulebook: bool = True) -> None:
        super().__init__()
        apply_spconv_cpu_fix()
        self.context = SparseResContextBlock(in_channels, init_channels, 0,
                                             shared_rulebook)
        widths = [init_channels * 2**i for i in range(num_down + 1)]
        self.downs = nn.ModuleList(
            SparseResBlock(widths[i], widths[i + 1], i, shared_rulebook)
            for i in range(num_down))
        self.out_channels = widths[1:]

    def forward(self, x):
        ctx = self.context(x)
        outs = []
        cur = ctx
        for block in self.downs:
            cur = block(cur)
            outs.append(cur)
        return ctx, outs


# --------------------------------------------------------------------------
# BEV completion U-Net
# --------------------------------------------------------------------------
class DoubleConv(nn.Sequential):
    """(Conv3×3 → BN → LeakyReLU) × 2 (convs with bias, as counted)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(
            nn.Conv2d(in_channels, out_channels, 3, padding=1),
            nn.BatchNorm2d(out_channels), nn.LeakyReLU(0.01, inplace=True),
            nn.Conv2d(out_channels, out_channels, 3, padding=1),
            nn.BatchNorm2d(out_channels), nn.LeakyReLU(0.01, inplace=True))


class _Up(nn.Module):

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = DoubleConv(in_channels, out_channels)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = F.interpolate(
            x, size=skip.shape[-2:], mode='bilinear', align_corners=True)
        return self.conv(torch.cat([skip, x], dim=1))


class BEVCompletionUNet(nn.Module):
    """SSA-SC's 2D completion U-Net fed with the 3D branch's features.

    Input BN + :class:`DoubleConv`, 4 max-pool down blocks (blocks 2..4 take
    the concatenation of the previous level and the 3D branch's feature of
    the same resolution), 4 bilinear up blocks, dropout and a 1×1 head of
    ``num_classes · Z`` channels (20 classes × 32 heights).

    Args:
        in_channels: Input width (BEV prior/occupancy + 32 point channels:
            64 for the baseline, 704 for 21 states).
        seg_channels: Widths of the injected 3D features at 1/2, 1/4, 1/8
            (128, 256, 512 on the SemanticKITTI grid).
        num_classes: Output classes (20).
        grid_z: Number of heights Z (32); the head has ``num_classes · Z``
            channels.
        dropout: Dropout before the 1×1 head (0.5).

    Examples:
        >>> import torch
        >>> net = BEVCompletionUNet(64, grid_z=32)
        >>> sum(p.numel() for p in net.parameters())
        26860928
    """

    def __init__(self,
                 in_channels: int,
                 seg_channels: Sequence[int] = (128, 256, 512),
                 num_classes: int = 20,
                 grid_z: int = 32,
                 dropout: float = 0.5) -> None:
        super().__init__()
        s1, s2, s3 = (int(c) for c in seg_channels)
        self.in_channels = int(in_channels)
        self.num_classes = int(num_classes)
        self.grid_z = int(grid_z)
        self.input_bn = nn.BatchNorm2d(in_channels)
        self.inc = DoubleConv(in_channels, 64)
        self.down1 = DoubleConv(64, 128)
        self.down2 = DoubleConv(128 + s1, 256)
        self.down3 = DoubleConv(256 + s2, 512)
        self.down4 = DoubleConv(512 + s3, 512)
        self.up1 = _Up(512 + s3 + 512, 512)
        self.up2 = _Up(256 + s2 + 512, 256)
        self.up3 = _Up(128 + s1 + 256, 128)
        self.up4 = _Up(64 + 128, 128)
        self.dropout = nn.Dropout(dropout)
        self.head = nn.Conv2d(128, num_classes * grid_z, 1)

    def forward(self, x: torch.Tensor,
                seg_feats: Sequence[torch.Tensor]) -> torch.Tensor:
        """Run the U-Net.

        Args:
            x: (B, in_channels, X, Y) input.
            seg_feats: 3D features (B, s_l, X/2^l, Y/2^l) for l = 1, 2, 3.

        Returns:
            (B, num_classes, X, Y, Z) logits (a permuted view).
        """
        f1, f2, f3 = seg_feats
        x1 = self.inc(self.input_bn(x))
        x2 = torch.cat([self.down1(F.max_pool2d(x1, 2)), f1], dim=1)
        x3 = torch.cat([self.down2(F.max_pool2d(x2, 2)), f2], dim=1)
        x4 = torch.cat([self.down3(F.max_pool2d(x3, 2)), f3], dim=1)
        x5 = self.down4(F.max_pool2d(x4, 2))
        u = self.up1(x5, x4)
        u = self.up2(u, x3)
        u = self.up3(u, x2)
        u = self.up4(u, x1)
        out = self.head(self.dropout(u))
        b, _, h, w = out.shape
        return out.view(b, self.num_classes, self.grid_z, h,
                        w).permute(0, 1, 3, 4, 2)


# --------------------------------------------------------------------------
# the network
# --------------------------------------------------------------------------
class SSASCBackbone(nn.Module):
    """SSA-SC backbone (point branch + sparse 3D branch + BEV U-Net).

    Point branch: :class:`PointNetFeatureNet` on the 7-d features ``[xyz -
    voxel centre, xyz, intensity]``, max-pooled (:func:`scatter_max`) once
    per BEV cell and once per voxel of ``grid`` (the true 0.2 m grid, with
    its ``z_offset``), each then ``Linear(512, 32) + ReLU``; the BEV features
    get a 3×3 stride-1 max-pool. The 1/2, 1/4 and 1/8 outputs of the 3D
    branch are densified, flattened over height (channel ``c · Z' + z``) and
    summed over groups of (4, 2, 1) adjacent channels (adjacent heights):
    128 / 256 / 512 channels for the U-Net, whose input is the BEV prior
    (``bev_channels``) and the 32 point channels.

    Args:
        grid: Voxel grid (dims must be divisible by 16 in x, y and by 8 in
            z; defaults to the SemanticKITTI 256×256×32 grid at 0.2 m).
        num_states: Number of prior states S; the BEV input then has
            ``S · Z`` channels (one-hot per height, see
            :func:`~sscp_plugin.models.utils.prior_to_bev`). ``None`` =
            baseline: binary occupancy, ``Z`` channels.
        num_classes: SSC classes including empty (20).
        point_feat_channels: Width of the compressed point features (32).
        init_channels: Width of the 3D context block (16).
        dropout: Dropout before the completion head (0.5).
        point_seg_head: Build an optional per-point segmentation head
            (``Linear(16 + 32 + 64 + 128 → num_classes - 1)`` on the 3D
            branch's features gathered at every point's voxel, all four
            resolutions). Off by default: the original gives the
            segmentation branch no direct loss and has no such head.
        shared_rulebook: The 3D blocks compute as the original does on
            spconv 1.x, one kernel shape per block
            (docs/fidelity.md#ssa-sc-tab-3); False builds the asymmetric
            kernels its code names.

    Examples:
        >>> net = SSASCBackbone(num_states=21)
        >>> net.bev_channels, net.unet.in_channels
        (672, 704)
        >>> SSASCBackbone(num_states=None).unet.in_channels
        64
        >>> import torch
        >>> from sscp_plugin.core.grid import VoxelGrid
        >>> from sscp_plugin.models import one_hot_prior
        >>> from sscp_plugin.models.utils import prior_to_bev
        >>> grid = VoxelGrid(min_bound=(0.0, -3.2, -2.0), dims=(32, 32, 32))
        >>> net = SSASCBackbone(grid=grid, num_states=21).eval()
        >>> prior = torch.randint(0, 21, (1, 32, 32, 32))
        >>> bev = prior_to_bev(one_hot_prior(prior, 21))
        >>> bev.shape
        torch.Size([1, 672, 32, 32])
        >>> pts = torch.tensor([[1.0, 0.0, 0.0, 0.5], [2.0, 1.0, 1.0, 0.1]])
        >>> out = net(bev, [pts])
        >>> out['ssc_logits'].shape
        torch.Size([1, 20, 32, 32, 32])
    """

    def __init__(self,
                 grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                 num_states: Optional[int] = None,
                 num_classes: int = 20,
                 point_feat_channels: int = 32,
                 init_channels: int = 16,
                 dropout: float = 0.5,
                 point_seg_head: bool = False,
                 shared_rulebook: bool = True) -> None:
        super().__init__()
        grid = VoxelGrid.coerce(grid, 'SSASCBackbone')
        nx, ny, nz = grid.dims
        if nx % 16 or ny % 16 or nz % 8:
            raise ValueError(f'SSASCBackbone: grid dims must be divisible by '
                             f'(16, 16, 8) (4 BEV poolings, 3 height '
                             f'poolings), got {grid.dims}')
        apply_spconv_cpu_fix()
        self.grid = grid
        self.num_states = None if num_states is None else int(num_states)
        self.num_classes = int(num_classes)
        self.bev_channels = nz * (self.num_states or 1)
        self.init_channels = int(init_channels)

        self.point_net = PointNetFeatureNet(7)
        self.bev_compress = nn.Sequential(
            nn.Linear(self.point_net.out_channels, point_feat_channels),
            nn.ReLU(inplace=True))
        self.voxel_compress = nn.Sequential(
            nn.Linear(self.point_net.out_channels, point_feat_channels),
            nn.ReLU(inplace=True))
        self.encoder = AsymmetricSparseEncoder(
            point_feat_channels,
            init_channels,
            num_down=3,
            shared_rulebook=shared_rulebook)
        # flattened width of level l: C_l * Z / 2^l, then group-summed
        flat = [
            c * nz // 2**(i + 1)
            for i, c in enumerate(self.encoder.out_channels)
        ]
        if any(f % g for f, g in zip(flat, SEG_GROUPS)):
            raise ValueError(f'SSASCBackbone: flattened 3D widths {flat} are '
                             f'not divisible by the group sizes '
                             f'{SEG_GROUPS}')
        self.seg_channels = [f // g for f, g in zip(flat, SEG_GROUPS)]
        self.unet = BEVCompletionUNet(self.bev_channels + point_feat_channels,
                                      self.seg_channels, num_classes, nz,
                                      dropout)
        self.point_head = None
        if point_seg_head:
            width = init_channels + sum(self.encoder.out_channels)
            self.point_head = nn.Linear(width, num_classes - 1)

    # ------------------------------------------------------------------ #
    def resolve_grid(self, grid: Optional[VoxelGrid]) -> VoxelGrid:
        """The grid of a batch: ``self.grid`` or a z_offset variant of it.

        Args:
            grid: None, or a grid that differs from ``self.grid`` at most in
                ``z_offset`` (e.g. the data's v1.0 / v1.1 shift).

        Raises:
            ValueError: for another geometry (the layers are sized for it).
        """
        return self.grid.batch_grid(grid, type(self).__name__)

    def _check_inputs(self, bev: torch.Tensor,
                      points: Sequence[torch.Tensor]) -> None:
        nx, ny, _ = self.grid.dims
        if not isinstance(bev, torch.Tensor) or bev.ndim != 4:
            raise ValueError(f'SSASCBackbone: bev input must be (B, C, X, Y), '
                             f'got {tuple(getattr(bev, "shape", ()))}')
        if bev.shape[1] != self.bev_channels or tuple(
                bev.shape[2:]) != (nx, ny):
            what = (f'{self.num_states} states x {self.grid.dims[2]} heights'
                    if self.num_states else
                    f'{self.grid.dims[2]} occupancy heights (baseline)')
            raise ValueError(
                f'SSASCBackbone: bev input must be (B, {self.bev_channels}, '
                f'{nx}, {ny}) ({what}), got {tuple(bev.shape)}')
        if len(points) != bev.shape[0]:
            raise ValueError(f'SSASCBackbone: got {len(points)} point clouds '
                             f'for a batch of {bev.shape[0]}')
        for i, p in enumerate(points):
            if not isinstance(p, torch.Tensor) or p.ndim != 2 \
                    or p.shape[1] < 4:
                raise ValueError(
                    f'SSASCBackbone: points[{i}] must be an (N, >=4) tensor '
                    f'[x, y, z, intensity], got '
                    f'{tuple(getattr(p, "shape", ()))}')

    def _point_features(self, points: Sequence[torch.Tensor], grid: VoxelGrid):
        """In-grid points → 7-d features, batch ids, voxel coords, masks."""
        feats, batch_ids, coords, keeps = [], [], [], []
        vs = grid.voxel_size
        for b, p in enumerate(points):
            p = p.float()
            idx, keep = points_to_voxel_coords(p[:, :3], grid)
            keeps.append(keep)
            p, idx = p[keep], idx[keep]
            centre_idx = idx.double()
            centre_idx[:, 2] -= grid.z_offset
            centre = (p.new_tensor(grid.min_bound, dtype=torch.float64) +
                      (centre_idx + 0.5) * vs).float()
            feats.append(
                torch.cat([p[:, :3] - centre, p[:, :3], p[:, 3:4]], dim=1))
            batch_ids.append(
                torch.full((p.shape[0], ),
                           b,
                           dtype=torch.long,
                           device=p.device))
            coords.append(idx)
        return (torch.cat(feats), torch.cat(batch_ids), torch.cat(coords),
                keeps)

    def forward(
        self,
        bev: torch.Tensor,
        points: Sequence[torch.Tensor],
        grid: Optional[VoxelGrid] = None
    ) -> Dict[str, Union[torch.Tensor, List[torch.Tensor]]]:
        """Run SSA-SC.

        Args:
            bev: (B, C_bev, X, Y) float BEV input. With a prior
                (``num_states = S``): ``C_bev = S · Z``, channel ``z·S + s``
                is 1 where voxel ``(x, y, z)`` is in state ``s``
                (:func:`~sscp_plugin.models.utils.prior_to_bev`). Baseline
                (``num_states=None``): ``C_bev = Z``, channel ``z`` is the
                binary occupancy of height ``z``. Same ``[x, y]`` orientation
                as the canonical grid.
            points: B tensors (N_b, >=4) ``[x, y, z, intensity, ...]`` in the
                velodyne frame, metres (extra columns are ignored). Points
                outside the grid are dropped; a sample may have no points.
            grid: Optional grid of this batch; only its ``z_offset`` may
                differ from ``self.grid`` (the data's v1.0 / v1.1 layer
                shift, see :meth:`resolve_grid`).

        Returns:
            dict:
                * ``ssc_logits`` — (B, num_classes, X, Y, Z) logits in the
                  canonical ``[x, y, z]`` layout;
                * ``point_keep`` — B bool masks (N_b,) of the points that
                  fell inside the grid (and were used);
                * ``point_logits`` — only with ``point_seg_head``: B tensors
                  (n_b, num_classes - 1) for the kept points, class ``c``
                  = train id ``c + 1`` (1..19).

        Raises:
            ValueError: on input of the wrong shape or width.
        """
        self._check_inputs(bev, points)
        grid = self.resolve_grid(grid)
        nx, ny, nz = grid.dims
        bsz = bev.shape[0]
        feats, bids, coords, keeps = self._point_features(points, grid)
        pfeat = self._run_point_net(feats)

        # ---- BEV pooling of point features
        bev_key = (bids * nx + coords[:, 0]) * ny + coords[:, 1]
        cells, cell_inv = torch.unique(bev_key, return_inverse=True)
        cell_feat = self.bev_compress(
            scatter_max(pfeat, cell_inv, cells.numel()))
        bev_pts = bev.new_zeros(bsz * nx * ny, cell_feat.shape[1])
        bev_pts = bev_pts.index_copy(0, cells, cell_feat.to(bev.dtype))
        bev_pts = bev_pts.view(bsz, nx, ny, -1).permute(0, 3, 1, 2)
        bev_pts = F.max_pool2d(bev_pts, 3, stride=1, padding=1)

        # ---- voxel pooling + sparse 3D branch
        vox_key = bev_key * nz + coords[:, 2]
        voxels, vox_inv = torch.unique(vox_key, return_inverse=True)
        vox_feat = self.voxel_compress(
            scatter_max(pfeat, vox_inv, voxels.numel()))
        seg_bev, gathered = self._semantic_branch(vox_feat, voxels, bsz,
                                                  vox_inv, coords, bids)

        # ---- completion
        logits = self.unet(torch.cat([bev, bev_pts], dim=1), seg_bev)
        out: Dict[str, Union[torch.Tensor, List[torch.Tensor]]] = {
            'ssc_logits': logits,
            'point_keep': keeps
        }
        if self.point_head is not None:
            plog = self.point_head(gathered)
            counts = [int(k.sum()) for k in keeps]
            out['point_logits'] = list(torch.split(plog, counts))
        return out

    def _run_point_net(self, feats: torch.Tensor) -> torch.Tensor:
        if feats.shape[0] > 1 or not self.training:
            return self.point_net(feats)
        if feats.shape[0] == 0:
            return feats.new_zeros(0, self.point_net.out_channels)
        # BatchNorm1d cannot normalise a single row in training mode; a lone
        # in-grid point in the whole batch is run with running statistics.
        was = [m.training for m in self.point_net.modules()]
        self.point_net.eval()
        try:
            return self.point_net(feats)
        finally:
            for m, t in zip(self.point_net.modules(), was):
                m.train(t)

    def _semantic_branch(self, vox_feat, voxels, bsz, vox_inv, coords, bids):
        """Sparse encoder → three BEV feature maps (+ per-point gathers)."""
        nx, ny, nz = self.grid.dims
        widths = self.encoder.out_channels
        if voxels.numel() == 0:  # no point in the whole batch
            seg_bev = [
                vox_feat.new_zeros(bsz, c, nx // 2**(i + 1), ny // 2**(i + 1))
                for i, c in enumerate(self.seg_channels)
            ]
            gathered = vox_feat.new_zeros(0, sum(widths) + self.init_channels)
            return seg_bev, gathered
        z = voxels % nz
        y = (voxels // nz) % ny
        x = (voxels // (nz * ny)) % nx
        b = voxels // (nz * ny * nx)
        sp = make_sparse_tensor(
            vox_feat,
            torch.stack([b, x, y, z], dim=1), (nx, ny, nz),
            bsz,
            name='SSA-SC voxels',
            check_bounds=False)
        ctx, downs = self.encoder(sp)
        seg_bev, dense_levels = [], []
        for i, (t, g) in enumerate(zip(downs, SEG_GROUPS)):
            d = t.dense()  # B C X' Y' Z'
            dense_levels.append(d)
            bb, c, xx, yy, zz = d.shape
            flat = d.permute(0, 1, 4, 2, 3).reshape(bb, c * zz, xx, yy)
            seg_bev.append(flat.view(bb, c * zz // g, g, xx, yy).sum(2))
        gathered = None
        if self.point_head is not None:
            # ctx rows follow the voxel order (SubM keeps the input indices)
            parts = [ctx.features[vox_inv]]
            for i, d in enumerate(dense_levels):
                c = coords // 2**(i + 1)
                parts.append(
                    d.permute(0, 2, 3, 4, 1)[bids, c[:, 0], c[:, 1], c[:, 2]])
            gathered = torch.cat(parts, dim=1)
        return seg_bev, gathered


def ssasc_parameter_breakdown(net: SSASCBackbone) -> Dict[str, int]:
    """Parameter count of every part of an :class:`SSASCBackbone`.

    On the full 256×256×32 grid: BEV U-Net 26,860,928 (input 64) /
    27,230,848 (input 704); PointNet + compressions 207,182; sparse encoder
    1,176,960; total 28,245,070 (baseline) / 28,614,990 (21 states).

    Args:
        net: The network.

    Returns:
        dict: ``point_net`` (PointNet + both compressions), ``encoder``
        (sparse 3D branch), ``bev_unet``, ``point_head`` and ``total``.

    Examples:
        >>> ssasc_parameter_breakdown(SSASCBackbone())['encoder']
        1176960
    """

    def count(m: Optional[nn.Module]) -> int:
        return 0 if m is None else sum(p.numel() for p in m.parameters())

    parts = {
        'point_net':
        count(net.point_net) + count(net.bev_compress) +
        count(net.voxel_compress),
        'encoder':
        count(net.encoder),
        'bev_unet':
        count(net.unet),
        'point_head':
        count(net.point_head),
    }
    parts['total'] = count(net)
    return parts
