"""JS3C-Net (joint semantic segmentation and scene completion) on spconv 2.

A re-implementation written from the architecture facts in
``shared/reference/method_and_backbones.md`` §3.3: the point segmentation
network (:class:`JS3CSegmentationNet`, a :class:`SparseUNet`), the
point-to-voxel pooling, the completion head (:class:`SSCNetDecoder`), the
point-voxel interaction and the upsampling, assembled in
:class:`JS3CNetBackbone`. Plain ``nn.Module`` classes; the wrapper is
:mod:`.model`, the loss :mod:`.loss`. How it differs from the original:
docs/fidelity.md#js3c-net-tab-3.
"""
import math
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ...core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from ...utils.spconv_compat import apply_spconv_cpu_fix, make_sparse_tensor
from ..layers import batch_norm_rows
from ..utils import points_to_voxel_coords

__all__ = [
    'JS3CNetBackbone', 'JS3CSegmentationNet', 'SparseUNet', 'SSCNetDecoder',
    'PointVoxelInteraction', 'PixelShuffle3d', 'knn_indices',
    'pool_points_to_voxels', 'pseudo_label_onehot',
    'js3cnet_parameter_breakdown'
]


# --------------------------------------------------------------------------
# torch-op helpers
# --------------------------------------------------------------------------
def knn_indices(query: torch.Tensor,
                support: torch.Tensor,
                k: int,
                chunk_elems: int = 1 << 24) -> torch.Tensor:
    """Indices of the ``k`` nearest support points of every query point.

    Brute force with ``torch.cdist`` + ``topk``, in query chunks so that a
    chunk's distance matrix holds at most ``chunk_elems`` entries.

    Args:
        query: (M, 3) float points.
        support: (S, 3) float points, ``S >= k``.
        k: Number of neighbours.
        chunk_elems: Memory bound of one distance block.

    Returns:
        (M, k) int64 indices into ``support``, nearest first.

    Examples:
        >>> import torch
        >>> knn_indices(torch.tensor([[0., 0, 0]]),
        ...             torch.tensor([[5., 0, 0], [1., 0, 0], [2., 0, 0]]),
        ...             2).tolist()
        [[1, 2]]
    """
    if support.shape[0] < k:
        raise ValueError(f'knn_indices: need at least k={k} support points, '
                         f'got {support.shape[0]}')
    step = max(1, int(chunk_elems) // max(1, support.shape[0]))
    out = []
    for start in range(0, query.shape[0], step):
        d = torch.cdist(query[start:start + step], support)
        out.append(d.topk(k, dim=1, largest=False, sorted=True).indices)
    if not out:
        return query.new_zeros((0, k), dtype=torch.long)
    return torch.cat(out)


def pool_points_to_voxels(
        feats: torch.Tensor,
        keys: torch.Tensor,
        max_points: int = 5) -> Tuple[torch.Tensor, torch.Tensor]:
    """Mean of the first ``max_points`` rows of every key (scan order).

    Args:
        feats: (N, C) per-point features.
        keys: (N,) int64 voxel key of every point.
        max_points: How many points per voxel are averaged (``fuse_k``).

    Returns:
        tuple: ``(voxel_keys, voxel_feats)`` — the sorted unique keys (V,)
        and (V, C) mean features.

    Examples:
        >>> import torch
        >>> f = torch.tensor([[1.], [2.], [3.], [10.]])
        >>> k, v = pool_points_to_voxels(f, torch.tensor([7, 7, 7, 2]), 2)
        >>> k.tolist(), v.flatten().tolist()
        ([2, 7], [10.0, 1.5])
    """
    n = keys.shape[0]
    if n == 0:
        return keys.new_zeros(0), feats.new_zeros(0, feats.shape[1])
    order = torch.argsort(keys, stable=True)
    sk = keys[order]
    uniq, counts = torch.unique_consecutive(sk, return_counts=True)
    first = torch.cumsum(counts, 0) - counts
    rank = torch.arange(
        n, device=keys.device) - torch.repeat_interleave(first, counts)
    group = torch.repeat_interleave(
        torch.arange(uniq.shape[0], device=keys.device), counts)
    sel = rank < max_points
    summed = feats.new_zeros(uniq.shape[0],
                             feats.shape[1]).index_add(0, group[sel],
                                                       feats[order[sel]])
    num = torch.clamp(counts, max=max_points).to(feats.dtype)
    return uniq, summed / num[:, None]


def pseudo_label_onehot(labels: torch.Tensor, channels: int) -> torch.Tensor:
    """One-hot per-point pseudo-labels.

    Args:
        labels: (N,) integer train ids (0 = unlabeled, 1..19, 255 = none).
        channels: 19 (ids 1..19 → channels 0..18; 0 and anything else →
            zeros; WaffleIron never emits 0) or 20 (ids 0..19 → channels
            0..19; anything else → zeros).

    Returns:
        (N, channels) float32.

    Examples:
        >>> import torch
        >>> oh = pseudo_label_onehot(torch.tensor([1, 0, 19]), 19)
        >>> oh.argmax(1).tolist()
        [0, 0, 18]
        >>> pseudo_label_onehot(torch.tensor([0]), 19).sum().item()
        0.0
    """
    if channels not in (19, 20):
        raise ValueError(f'pseudo_label_channels must be 19 or 20, got '
                         f'{channels}')
    lab = labels.long() - (1 if channels == 19 else 0)
    valid = (lab >= 0) & (lab < channels)
    oh = F.one_hot(torch.where(valid, lab, torch.zeros_like(lab)),
                   channels).to(torch.float32)
    return oh * valid[:, None].to(torch.float32)


class PixelShuffle3d(nn.Module):
    """3D pixel shuffle: (B, C·r³, D, H, W) → (B, C, D·r, H·r, W·r).

    Input channel ``c·r³ + (i·r + j)·r + l`` goes to output position
    ``(d·r + i, h·r + j, w·r + l)``.

    Args:
        upscale_factor: r.

    Examples:
        >>> import torch
        >>> PixelShuffle3d(2)(torch.zeros(1, 16, 3, 4, 5)).shape
        torch.Size([1, 2, 6, 8, 10])
    """

    def __init__(self, upscale_factor: int = 2) -> None:
        super().__init__()
        self.r = int(upscale_factor)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, d, h, w = x.shape
        r = self.r
        if c % r**3:
            raise ValueError(f'PixelShuffle3d: {c} channels is not divisible '
                             f'by {r ** 3}')
        x = x.reshape(b, c // r**3, r, r, r, d, h, w)
        x = x.permute(0, 1, 5, 2, 6, 3, 7, 4)
        return x.reshape(b, c // r**3, d * r, h * r, w * r)


# --------------------------------------------------------------------------
# segmentation branch
# --------------------------------------------------------------------------
class _BNReLU(nn.Module):
    """BatchNorm1d + ReLU on the features of a SparseConvTensor."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.bn = nn.BatchNorm1d(channels)

    def forward(self, x):
        return x.replace_feature(F.relu(batch_norm_rows(self.bn, x.features)))


class _SparseBlock(nn.Module):
    """VGG block (BN-ReLU-SubM) or residual block (2 × BN-ReLU-SubM + skip)."""

    def __init__(self, cin: int, cout: int, key: str, residual: bool) -> None:
        super().__init__()
        import spconv.pytorch as spconv
        self.residual = residual
        self.bnrelu1 = _BNReLU(cin)
        self.conv1 = spconv.SubMConv3d(
            cin, cout, 3, padding=1, bias=False, indice_key=key)
        if residual:
            self.bnrelu2 = _BNReLU(cout)
            self.conv2 = spconv.SubMConv3d(
                cout, cout, 3, padding=1, bias=False, indice_key=key)
            # "network in network" 1x1 shortcut as a Linear on the features
            # (spconv's own 1x1 conv reads its weight as view(in, out))
            self.shortcut = None if cin == cout else nn.Linear(
                cin, cout, bias=False)

    def forward(self, x):
        y = self.conv1(self.bnrelu1(x))
        if not self.residual:
            return y
        y = self.conv2(self.bnrelu2(y))
        skip = x.features if self.shortcut is None else \
            self.shortcut(x.features)
        return y.replace_feature(y.features + skip)


class SparseUNet(nn.Module):
    """The ``scn.UNet`` design on spconv 2.

    Level ``l`` (planes ``a_l``): ``reps`` blocks; if not the last level:
    BN-ReLU + ``SparseConv3d(a_l → a_{l+1}, 2, stride 2)``, the next level,
    BN-ReLU + ``SparseInverseConv3d(a_{l+1} → a_l, 2)``, concatenation with
    the level's own features (2·a_l) and ``reps`` blocks (the first
    2·a_l → a_l).

    Args:
        planes: Widths per level (JS3C-Net: 16, 32, ..., 112).
        reps: Blocks per level and side (1).
        residual_blocks: Residual instead of VGG blocks (False in JS3C-Net's
            default yaml, True in its released ``args.txt``).

    Examples:
        >>> net = SparseUNet([16 * (i + 1) for i in range(7)])
        >>> sum(p.numel() for p in net.parameters())
        2688192
    """

    def __init__(self,
                 planes: Sequence[int],
                 reps: int = 1,
                 residual_blocks: bool = False) -> None:
        super().__init__()
        import spconv.pytorch as spconv
        apply_spconv_cpu_fix()
        self.planes = [int(p) for p in planes]
        n = len(self.planes)
        self.pre = nn.ModuleList()
        self.down = nn.ModuleList()
        self.up = nn.ModuleList()
        self.post = nn.ModuleList()
        for lvl, a in enumerate(self.planes):
            key = f'subm{lvl}'
            self.pre.append(
                nn.Sequential(*[
                    _SparseBlock(a, a, key, residual_blocks)
                    for _ in range(reps)
                ]))
            if lvl == n - 1:
                break
            b = self.planes[lvl + 1]
            self.down.append(
                nn.Sequential(
                    _BNReLU(a),
                    spconv.SparseConv3d(
                        a, b, 2, stride=2, bias=False,
                        indice_key=f'down{lvl}')))
            self.up.append(
                nn.Sequential(
                    _BNReLU(b),
                    spconv.SparseInverseConv3d(
                        b, a, 2, bias=False, indice_key=f'down{lvl}')))
            self.post.append(
                nn.Sequential(*[
                    _SparseBlock(2 *
                                 a if i == 0 else a, a, key, residual_blocks)
                    for i in range(reps)
                ]))

    @property
    def num_levels(self) -> int:
        """Number of resolution levels."""
        return len(self.planes)

    def _level(self, x, lvl: int):
        x = self.pre[lvl](x)
        if lvl == self.num_levels - 1:
            return x
        y = self.up[lvl](self._level(self.down[lvl](x), lvl + 1))
        # the inverse conv restores exactly x's sites in x's order
        return self.post[lvl](
            x.replace_feature(torch.cat([x.features, y.features], dim=1)))

    def forward(self, x):
        """SparseConvTensor (planes[0] channels) → same sites, planes[0]."""
        return self._level(x, 0)


class JS3CSegmentationNet(nn.Module):
    """JS3C-Net's point segmentation network (the "2.69 M" part).

    ``SubMConv3d(in -> m)`` and a 7-level :class:`SparseUNet` (planes 16 ..
    112) on the segmentation voxels; the voxel features go back to the
    points, then BN-ReLU, the residual "shape embedding" (1x1 + BN +
    LeakyReLU(0.2)) and ``Linear(m -> num_classes)``.

    Args:
        in_channels: Per-point input width (1 remission + pseudo-label
            channels).
        num_classes: Segmentation classes (19: car .. traffic-sign).
        m: Base width (16).
        num_levels: U-Net levels (7 → planes 16..112).
        reps: Blocks per level side.
        residual_blocks: Residual U-Net blocks.
        shape_embedding: Build the residual 1×1 "shape embedding" (used with
            the interaction module, as in the original).

    Returns (forward):
        tuple: ``(logits (N, num_classes), feat (N, m))``.
    """

    def __init__(self,
                 in_channels: int = 1,
                 num_classes: int = 19,
                 m: int = 16,
                 num_levels: int = 7,
                 reps: int = 1,
                 residual_blocks: bool = False,
                 shape_embedding: bool = True) -> None:
        super().__init__()
        import spconv.pytorch as spconv
        apply_spconv_cpu_fix()
        self.in_channels = int(in_channels)
        self.m = int(m)
        self.input_conv = spconv.SubMConv3d(
            in_channels, m, 3, padding=1, bias=False, indice_key='subm0')
        self.unet = SparseUNet([m * (i + 1) for i in range(num_levels)], reps,
                               residual_blocks)
        self.out_bn = nn.BatchNorm1d(m)
        self.shape_embedding = None
        if shape_embedding:
            self.shape_embedding = nn.Sequential(
                nn.Linear(m, m, bias=False), nn.BatchNorm1d(m),
                nn.LeakyReLU(0.2))
        self.classifier = nn.Linear(m, num_classes)

    @property
    def stride(self) -> int:
        """Spatial divisor the sparse volume must respect (2^(levels-1))."""
        return 2**(self.unet.num_levels - 1)

    def forward(self, feats: torch.Tensor, coords: torch.Tensor,
                batch_size: int) -> Tuple[torch.Tensor, torch.Tensor]:
        """Run the network on voxelized points.

        Args:
            feats: (N, in_channels) per-point features.
            coords: (N, 4) int64 ``[batch, i, j, k]`` non-negative voxel
                coordinates at the segmentation resolution.
            batch_size: B.

        Returns:
            tuple: per-point ``logits`` (N, num_classes) and ``feat``
            (N, m) (the shape-embedding output, fed to the completion).
        """
        if feats.shape[1] != self.in_channels:
            raise ValueError(f'JS3CSegmentationNet: expected '
                             f'{self.in_channels} per-point channels, got '
                             f'{feats.shape[1]}')
        vox, inv = torch.unique(coords, dim=0, return_inverse=True)
        counts = torch.bincount(inv, minlength=vox.shape[0]).to(feats.dtype)
        vfeat = feats.new_zeros(vox.shape[0], feats.shape[1]).index_add(
            0, inv, feats) / counts[:, None]
        extent = vox[:, 1:].amax(dim=0) + 1
        shape = [
            int(math.ceil(int(e) / self.stride) * self.stride) for e in extent
        ]
        x = make_sparse_tensor(
            vfeat,
            vox,
            shape,
            batch_size,
            name='JS3C-Net segmentation voxels',
            check_bounds=False)
        x = self.unet(self.input_conv(x))
        pfeat = F.relu(batch_norm_rows(self.out_bn, x.features))[inv]
        if self.shape_embedding is not None:
            feat = self.shape_embedding(pfeat)
            return self.classifier(feat + pfeat), feat
        return self.classifier(pfeat), pfeat


# --------------------------------------------------------------------------
# completion branch
# --------------------------------------------------------------------------
def _cbr(cin: int,
         cout: int,
         k: int = 3,
         stride: int = 1,
         dilation: int = 1) -> nn.Sequential:
    pad = dilation * (k // 2)
    return nn.Sequential(
        nn.Conv3d(cin, cout, k, stride=stride, padding=pad, dilation=dilation),
        nn.BatchNorm3d(cout), nn.ReLU(inplace=True))


class SSCNetDecoder(nn.Module):
    """SSCNet-style dense completion head (output at half resolution).

    A 7x7x7 stride-2 conv (-> 16), two residual blocks at ``m``, three
    two-conv blocks (dilation 1, 2, 2), the last three concatenated, then
    1x1 (96 -> 64) and 1x1 (-> ``num_classes``).

    Args:
        in_channels: Input width (35, or 36 with the visibility channel).
        m: Width of the residual / dilated blocks (32).
        num_classes: Output classes (20).

    Examples:
        >>> import torch
        >>> SSCNetDecoder(35)(torch.zeros(1, 35, 8, 8, 4)).shape
        torch.Size([1, 20, 4, 4, 2])
    """

    def __init__(self,
                 in_channels: int,
                 m: int = 32,
                 num_classes: int = 20) -> None:
        super().__init__()
        self.stem = _cbr(in_channels, 16, k=7, stride=2)
        self.res1_main = nn.Sequential(_cbr(16, m), _cbr(m, m))
        self.res1_skip = _cbr(16, m)
        self.res2_main = nn.Sequential(_cbr(m, m), _cbr(m, m))
        self.res2_skip = _cbr(m, m)
        self.blocks = nn.ModuleList(
            nn.ModuleList([_cbr(m, m, dilation=d),
                           _cbr(m, m, dilation=d)]) for d in (1, 2, 2))
        hidden = (3 * m) * 2 // 3
        self.pred = nn.Sequential(
            _cbr(3 * m, hidden, k=1), nn.Conv3d(hidden, num_classes, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in, X, Y, Z) → (B, num_classes, X/2, Y/2, Z/2)."""
        x = self.stem(x)
        x = self.res1_main(x) + self.res1_skip(x)
        x = self.res2_main(x) + self.res2_skip(x)
        outs = []
        for conv_a, conv_b in self.blocks:
            a = conv_a(x)
            x = a + conv_b(a)
            outs.append(x)
        return self.pred(torch.cat(outs, dim=1))


class PointVoxelInteraction(nn.Module):
    """kNN point-voxel interaction of JS3C-Net (torch ops, no nanoflann).

    Every half-resolution voxel takes its ``k`` nearest point-voxels (the
    full-resolution voxels that hold points, :func:`knn_indices`), weights
    their detached features with an MLP of the 10-d relative geometry
    ``[offset, query, neighbour, distance]``, averages them and fuses them
    with the logits (``FC(16 + 20 -> 20)`` + BN + LeakyReLU(0.2)).

    Args:
        feat_channels: Width of the point-voxel features (16).
        num_classes: Width of the completion logits (20).
        k: Neighbours per query (8).
        chunk_elems: Memory bound of one kNN distance block.
    """

    def __init__(self,
                 feat_channels: int = 16,
                 num_classes: int = 20,
                 k: int = 8,
                 chunk_elems: int = 1 << 24) -> None:
        super().__init__()
        self.k = int(k)
        self.chunk_elems = int(chunk_elems)
        self.relation = nn.Sequential(
            nn.Linear(10, feat_channels, bias=False),
            nn.BatchNorm1d(feat_channels), nn.LeakyReLU(0.2))
        self.fuse = nn.Sequential(
            nn.Linear(feat_channels + num_classes, num_classes, bias=False),
            nn.BatchNorm1d(num_classes), nn.LeakyReLU(0.2))

    def forward(
            self, logits: torch.Tensor, query_xyz: torch.Tensor,
            support: Sequence[Tuple[torch.Tensor,
                                    torch.Tensor]]) -> torch.Tensor:
        """Fuse point-voxel features into the half-resolution logits.

        Args:
            logits: (B, C, X', Y', Z') half-resolution completion logits.
            query_xyz: (X'·Y'·Z', 3) metric centres of the half-resolution
                voxels (row-major, z fastest).
            support: per sample ``(xyz (S_b, 3), feat (S_b, feat_channels))``
                of the full-resolution voxels that hold points.

        Returns:
            (B, C, X', Y', Z') fused logits.
        """
        b, c, nx, ny, nz = logits.shape
        q_feat = logits.permute(0, 2, 3, 4, 1).reshape(b, -1, c)
        fused = []
        for i in range(b):
            s_xyz, s_feat = support[i]
            n_s = s_xyz.shape[0]
            if n_s == 0:
                upd = q_feat.new_zeros(q_feat.shape[1], s_feat.shape[1])
            else:
                k = min(self.k, n_s)
                idx = knn_indices(query_xyz, s_xyz, k, self.chunk_elems)
                nbr = s_xyz[idx]  # M k 3
                centre = query_xyz[:, None, :].expand_as(nbr)
                offset = nbr - centre
                rel = torch.cat(
                    [offset, centre, nbr,
                     offset.norm(dim=-1, keepdim=True)],
                    dim=-1)
                w = self.relation(rel.reshape(-1, 10)).reshape(
                    idx.shape[0], k, -1)
                upd = (w * s_feat[idx]).mean(dim=1)
            fused.append(torch.cat([upd, q_feat[i]], dim=1))
        out = self.fuse(torch.cat(fused, dim=0))
        return out.reshape(b, nx, ny, nz, c).permute(0, 4, 1, 2, 3)


# --------------------------------------------------------------------------
# the network
# --------------------------------------------------------------------------
class JS3CNetBackbone(nn.Module):
    """JS3C-Net backbone (segmentation + completion + interaction).

    The points are voxelized at ``1 / seg_scale`` m (the mean of a voxel's
    point features, like ``scn.InputLayer(mode=4)``) for the segmentation
    network, whose input is the remission plus, with the semantic prior, the
    one-hot pseudo-labels. Every SSC voxel (indices from ``grid`` with the
    batch's ``z_offset``) takes the mean ``[19 logits, 16 features]`` of its
    first ``fuse_k`` points in scan order; the densified 35 channels (36 with
    the EMPTY channel of the visibility prior) go through
    :class:`SSCNetDecoder` and :class:`PointVoxelInteraction`, then a 1x1
    conv 20 -> 160 + BN + ReLU + :class:`PixelShuffle3d` (x2) gives
    ``(B, 20, X, Y, Z)``.

    Args:
        grid: SSC voxel grid (dims even; defaults to SemanticKITTI).
        pseudo_label_channels: 0 (no semantic prior), 19 or 20 one-hot
            pseudo-label channels concatenated to the remission
            (:func:`pseudo_label_onehot`).
        use_visibility: Concatenate the EMPTY-voxel channel to the completion
            input (36 instead of 35 channels).
        num_seg_classes: Point classes (19).
        num_classes: SSC classes incl. empty (20).
        m_seg: Segmentation base width (16).
        m_completion: Completion width (32).
        num_levels: Segmentation U-Net levels (7).
        reps: Blocks per U-Net level side (1).
        residual_blocks: Residual U-Net blocks (False = the default yaml).
        seg_scale: Segmentation voxels per metre (10 → 0.1 m, the default
            yaml; the released ``args.txt`` uses 20).
        fuse_k: Points averaged per SSC voxel (5).
        knn_k: Neighbours in the interaction module (8).
        interaction: Build the interaction module (True).
        seg_augment: In training mode, randomly rotate (about z) and flip
            (x) the *segmentation* coordinates (the original's per-scan
            augmentation of that branch; the SSC grid is never augmented
            here). Evaluation is deterministic.
        knn_chunk_elems: Memory bound of one kNN distance block.

    Examples:
        >>> JS3CNetBackbone(pseudo_label_channels=20).seg_net.in_channels
        21
        >>> JS3CNetBackbone(use_visibility=True).decoder.stem[0].in_channels
        36
        >>> import torch
        >>> from sscp_plugin.core.grid import VoxelGrid
        >>> grid = VoxelGrid(min_bound=(0.0, -3.2, -2.0), dims=(32, 32, 16))
        >>> net = JS3CNetBackbone(grid=grid, pseudo_label_channels=19,
        ...               use_visibility=True).eval()
        >>> pts = (torch.rand(200, 4) * torch.tensor([6.4, 6.4, 3.2, 1.0])
        ...        + torch.tensor([0.0, -3.2, -2.0, 0.0]))
        >>> out = net([pts], pseudo_labels=[torch.randint(1, 20, (200,))],
        ...           empty_mask=torch.zeros(1, 32, 32, 16, dtype=torch.bool))
        >>> out['ssc_logits'].shape, out['seg_logits'][0].shape
        (torch.Size([1, 20, 32, 32, 16]), torch.Size([200, 19]))
    """

    def __init__(self,
                 grid: VoxelGrid = SEMANTIC_KITTI_GRID,
                 pseudo_label_channels: int = 0,
                 use_visibility: bool = False,
                 num_seg_classes: int = 19,
                 num_classes: int = 20,
                 m_seg: int = 16,
                 m_completion: int = 32,
                 num_levels: int = 7,
                 reps: int = 1,
                 residual_blocks: bool = False,
                 seg_scale: float = 10.0,
                 fuse_k: int = 5,
                 knn_k: int = 8,
                 interaction: bool = True,
                 seg_augment: bool = True,
                 knn_chunk_elems: int = 1 << 24) -> None:
        super().__init__()
        grid = VoxelGrid.coerce(grid, 'JS3CNetBackbone')
        if any(d % 2 for d in grid.dims):
            raise ValueError(f'JS3CNetBackbone: grid dims must be even (half-'
                             f'resolution head + x2 upsampling), got '
                             f'{grid.dims}')
        if pseudo_label_channels not in (0, 19, 20):
            raise ValueError(f'JS3CNetBackbone: pseudo_label_channels must '
                             f'be 0, 19 or 20, got {pseudo_label_channels}')
        apply_spconv_cpu_fix()
        self.grid = grid
        self.pseudo_label_channels = int(pseudo_label_channels)
        self.use_visibility = bool(use_visibility)
        self.num_seg_classes = int(num_seg_classes)
        self.num_classes = int(num_classes)
        self.seg_scale = float(seg_scale)
        self.fuse_k = int(fuse_k)
        self.seg_augment = bool(seg_augment)
        self.seg_net = JS3CSegmentationNet(
            1 + self.pseudo_label_channels,
            num_seg_classes,
            m_seg,
            num_levels,
            reps,
            residual_blocks,
            shape_embedding=interaction)
        self.voxel_channels = num_seg_classes + m_seg
        self.decoder = SSCNetDecoder(
            self.voxel_channels + int(self.use_visibility), m_completion,
            num_classes)
        self.interaction = PointVoxelInteraction(
            m_seg, num_classes, knn_k, knn_chunk_elems) if interaction \
            else None
        self.upsample = nn.Sequential(
            nn.Conv3d(num_classes, num_classes * 8, 1),
            nn.BatchNorm3d(num_classes * 8), nn.ReLU(inplace=True),
            PixelShuffle3d(2))

    # ------------------------------------------------------------------ #
    def resolve_grid(self, grid: Optional[VoxelGrid]) -> VoxelGrid:
        """The grid of a batch: ``self.grid`` or a z_offset variant of it.

        Args:
            grid: None, or a grid that differs from ``self.grid`` at most in
                ``z_offset`` (the data's v1.0 / v1.1 layer shift).

        Raises:
            ValueError: for another geometry.
        """
        return self.grid.batch_grid(grid, type(self).__name__)

    def _check_inputs(self, points, pseudo_labels, empty_mask) -> None:
        if len(points) == 0:
            raise ValueError('JS3CNetBackbone: empty batch')
        for i, p in enumerate(points):
            if not isinstance(p, torch.Tensor) or p.ndim != 2 \
                    or p.shape[1] < 4:
                raise ValueError(
                    f'JS3CNetBackbone: points[{i}] must be an (N, >=4) tensor '
                    f'[x, y, z, intensity], got '
                    f'{tuple(getattr(p, "shape", ()))}')
        if self.pseudo_label_channels:
            if pseudo_labels is None or len(pseudo_labels) != len(points):
                raise ValueError(
                    f'JS3CNetBackbone: built with pseudo_label_channels='
                    f'{self.pseudo_label_channels}, so pseudo_labels must be '
                    f'a list of {len(points)} (N,) label tensors')
            for i, (p, lab) in enumerate(zip(points, pseudo_labels)):
                if lab.shape != (p.shape[0], ):
                    raise ValueError(
                        f'JS3CNetBackbone: pseudo_labels[{i}] must have shape '
                        f'({p.shape[0]},) (one per point), got '
                        f'{tuple(lab.shape)}')
        elif pseudo_labels is not None:
            raise ValueError('JS3CNetBackbone: pseudo_labels given but the '
                             'network was built with pseudo_label_channels=0')
        expected = (len(points), ) + tuple(self.grid.dims)  # z_offset-free
        if self.use_visibility:
            got = None if empty_mask is None else tuple(empty_mask.shape)
            if empty_mask is None or tuple(empty_mask.shape) != expected:
                raise ValueError(
                    f'JS3CNetBackbone: built with use_visibility=True, so '
                    f'empty_mask must be a {expected} bool tensor (True where '
                    f'the prior voxel is EMPTY), got {got}')
        elif empty_mask is not None:
            raise ValueError('JS3CNetBackbone: empty_mask given but the '
                             'network was built with use_visibility=False')

    def _seg_coords(self, xyz: torch.Tensor) -> torch.Tensor:
        """Non-negative integer segmentation coordinates of one scan."""
        xyz = xyz.double()
        if self.training and self.seg_augment:
            theta = float(np.random.uniform(0.0, 2.0 * np.pi))
            c, s = math.cos(theta), math.sin(theta)
            rot = xyz.new_tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            if np.random.rand() < 0.5:
                rot = rot @ xyz.new_tensor([[-1.0, 0, 0], [0, 1.0, 0],
                                            [0, 0, 1.0]])
            xyz = xyz @ rot.T
        q = torch.floor(xyz * self.seg_scale).long()
        return q - q.amin(dim=0) if q.shape[0] else q

    def forward(
        self,
        points: Sequence[torch.Tensor],
        pseudo_labels: Optional[Sequence[torch.Tensor]] = None,
        empty_mask: Optional[torch.Tensor] = None,
        grid: Optional[VoxelGrid] = None
    ) -> Dict[str, Union[torch.Tensor, List[torch.Tensor]]]:
        """Run JS3C-Net.

        Args:
            points: B tensors (N_b, >=4) ``[x, y, z, intensity, ...]`` in the
                velodyne frame, metres. Every finite point goes through the
                segmentation branch; those inside the SSC grid also feed the
                completion head.
            pseudo_labels: With ``pseudo_label_channels > 0``: B tensors
                (N_b,) of per-point train ids (0..19, 255), one per point of
                ``points`` (:func:`pseudo_label_onehot`). Must be None
                otherwise.
            empty_mask: With ``use_visibility``: (B, X, Y, Z) bool, True
                where the visibility prior says EMPTY (state
                ``PriorStates.empty``). Must be None otherwise.
            grid: Optional grid of this batch; only its ``z_offset`` may
                differ from ``self.grid`` (:meth:`resolve_grid`).

        Returns:
            dict:
                * ``ssc_logits`` — (B, num_classes, X, Y, Z);
                * ``seg_logits`` — B tensors (n_b, 19) for the finite points
                  (class ``c`` = train id ``c + 1``);
                * ``seg_keep`` — B bool masks (N_b,) of those points.

        Raises:
            ValueError: on missing / extra / mis-shaped inputs, or a batch
                without any finite point.
        """
        self._check_inputs(points, pseudo_labels, empty_mask)
        grid = self.resolve_grid(grid)
        bsz = len(points)
        nx, ny, nz = grid.dims
        device = points[0].device

        # ---- segmentation branch on all finite points
        feats, coords, keeps, xyzs = [], [], [], []
        for b, p in enumerate(points):
            keep = torch.isfinite(p[:, :4]).all(dim=1)
            keeps.append(keep)
            p = p[keep].float()
            f = [p[:, 3:4]]
            if self.pseudo_label_channels:
                f.append(
                    pseudo_label_onehot(pseudo_labels[b][keep].to(device),
                                        self.pseudo_label_channels))
            feats.append(torch.cat(f, dim=1))
            q = self._seg_coords(p[:, :3])
            coords.append(torch.cat([torch.full_like(q[:, :1], b), q], 1))
            xyzs.append(p[:, :3])
        feats = torch.cat(feats)
        if feats.shape[0] == 0:
            raise ValueError('JS3CNetBackbone: the batch has no finite point')
        seg_logits, seg_feat = self.seg_net(feats, torch.cat(coords), bsz)

        # ---- point -> SSC voxel pooling of [logits, feat]
        xyz = torch.cat(xyzs)
        bids = torch.cat([
            torch.full((x.shape[0], ), b, dtype=torch.long, device=device)
            for b, x in enumerate(xyzs)
        ])
        vidx, inside = points_to_voxel_coords(xyz, grid)
        key = ((bids * nx + vidx[:, 0]) * ny + vidx[:, 1]) * nz + vidx[:, 2]
        feeding = torch.cat([seg_logits, seg_feat], dim=1)
        vkeys, vfeat = pool_points_to_voxels(feeding[inside], key[inside],
                                             self.fuse_k)
        dense = vfeat.new_zeros(bsz * nx * ny * nz, vfeat.shape[1])
        dense = dense.index_copy(0, vkeys, vfeat)
        dense = dense.view(bsz, nx, ny, nz, -1).permute(0, 4, 1, 2, 3)
        if self.use_visibility:
            vis = empty_mask.to(device=device, dtype=dense.dtype)[:, None]
            dense = torch.cat([dense, vis], dim=1)

        # ---- completion at half resolution, interaction, upsampling
        half = self.decoder(dense)
        if self.interaction is not None:
            half = self.interaction(half, self._half_centres(device, grid),
                                    self._support(vkeys, vfeat, bsz, grid))
        logits = self.upsample(half)
        counts = [int(k.sum()) for k in keeps]
        return {
            'ssc_logits': logits,
            'seg_logits': list(torch.split(seg_logits, counts)),
            'seg_keep': keeps
        }

    def _half_centres(self, device, grid: VoxelGrid) -> torch.Tensor:
        """Metric centres of the half-resolution voxels (z fastest).

        Half voxel ``k`` covers full-resolution layers ``2k, 2k + 1`` of the
        (shifted) grid, so its metric z undoes ``z_offset`` like the point
        voxels' centres do.
        """
        nx, ny, nz = (d // 2 for d in grid.dims)
        ii, jj, kk = torch.meshgrid(
            torch.arange(nx, device=device),
            torch.arange(ny, device=device),
            torch.arange(nz, device=device),
            indexing='ij')
        idx = torch.stack([ii, jj, kk], dim=-1).reshape(-1, 3).float()
        lo = torch.tensor(grid.min_bound, device=device)
        xyz = lo + (idx + 0.5) * (2 * grid.voxel_size)
        xyz[:, 2] -= grid.z_offset * grid.voxel_size
        return xyz

    def _support(self, vkeys: torch.Tensor, vfeat: torch.Tensor, bsz: int,
                 grid: VoxelGrid) -> List[Tuple[torch.Tensor, torch.Tensor]]:
        """Per sample: centres and (detached) 16-d features of point voxels."""
        nx, ny, nz = grid.dims
        z = vkeys % nz
        y = (vkeys // nz) % ny
        x = (vkeys // (nz * ny)) % nx
        b = vkeys // (nz * ny * nx)
        idx = torch.stack([x, y, z - grid.z_offset], dim=1).float()
        lo = torch.tensor(grid.min_bound, device=vkeys.device)
        xyz = lo + (idx + 0.5) * grid.voxel_size
        feat = vfeat[:, self.num_seg_classes:].detach()
        return [(xyz[b == i], feat[b == i]) for i in range(bsz)]


def js3cnet_parameter_breakdown(net: JS3CNetBackbone) -> Dict[str, int]:
    """Parameter count of every part of a :class:`JS3CNetBackbone`.

    Default configuration: segmentation network 2,689,267 with remission
    only (2,697,475 / 2,697,907 with 19 / 20 pseudo-label channels), the
    "2.69 M" of the JS3C-Net README (the part its training script reports
    as "Segmentation head parameters", all that runs as a segmenter);
    completion 509,676 (decoder 505,044 + interaction 952 + upsampling
    3,680; 35 input channels); whole network 3,198,943 (3,212,639 /
    3,213,071 with 19 / 20 pseudo-label channels and the visibility
    channel; the wrapper's loss adds 2 σ's), ≈ 19 % above 2.69 M. With
    ``residual_blocks=True`` the U-Net alone has 4.33 M (whole network
    4,843,775, consistent with the released 18.5 MB checkpoint).

    Args:
        net: The network.

    Returns:
        dict: ``segmentation`` (the "2.69 M" network), ``unet`` (its sparse
        U-Net), ``decoder``, ``interaction``, ``upsample``, ``completion``
        (decoder + interaction + upsample) and ``total``.

    Examples:
        >>> js3cnet_parameter_breakdown(JS3CNetBackbone())['unet']
        2688192
    """

    def count(m: Optional[nn.Module]) -> int:
        return 0 if m is None else sum(p.numel() for p in m.parameters())

    parts = {
        'segmentation': count(net.seg_net),
        'unet': count(net.seg_net.unet),
        'decoder': count(net.decoder),
        'interaction': count(net.interaction),
        'upsample': count(net.upsample),
    }
    parts['completion'] = parts['decoder'] + parts['interaction'] \
        + parts['upsample']
    parts['total'] = count(net)
    return parts
