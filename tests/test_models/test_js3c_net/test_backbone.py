"""JS3C-Net backbone: helpers, parameter counts, forward / backward."""
import numpy as np
import pytest
import torch

pytest.importorskip('spconv.pytorch')

from sscp_plugin.models.js3c_net.backbone import (  # noqa: E402
    JS3CNetBackbone, PixelShuffle3d, SparseUNet, js3cnet_parameter_breakdown,
    knn_indices, pool_points_to_voxels, pseudo_label_onehot)
from sscp_plugin.models.js3c_net.loss import JS3CUncertaintyLoss  # noqa: E402
from ._common import decoder_input, random_points, small_grid  # noqa: E402


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def test_knn_matches_a_full_sort_across_chunks():
    g = torch.Generator().manual_seed(0)
    q = torch.rand(300, 3, generator=g, dtype=torch.float64)
    s = torch.rand(120, 3, generator=g, dtype=torch.float64)
    idx = knn_indices(q, s, 8, chunk_elems=1000)  # 8 queries per chunk
    d = ((q[:, None] - s[None])**2).sum(-1)
    ref = d.argsort(dim=1)[:, :8]
    torch.testing.assert_close(
        torch.gather(d, 1, idx), torch.gather(d, 1, ref))
    with pytest.raises(ValueError, match='at least k=8'):
        knn_indices(q, s[:5], 8)


def test_pooling_averages_the_first_five_points_in_scan_order():
    g = torch.Generator().manual_seed(1)
    keys = torch.randint(0, 6, (60, ), generator=g)
    feats = torch.randn(60, 4, generator=g, dtype=torch.float64)
    uk, vf = pool_points_to_voxels(feats, keys, 5)
    assert uk.tolist() == sorted(set(keys.tolist()))
    for key, row in zip(uk.tolist(), vf):
        first = [i for i in range(60) if keys[i] == key][:5]
        torch.testing.assert_close(row, feats[first].mean(0))


def test_pseudo_label_onehot_19_and_20_channels():
    lab = torch.tensor([0, 1, 5, 19, 255])
    oh19 = pseudo_label_onehot(lab, 19)
    assert oh19.shape == (5, 19)
    assert oh19[0].sum() == 0 and oh19[4].sum() == 0  # unlabeled / ignore
    assert oh19[1, 0] == 1 and oh19[2, 4] == 1 and oh19[3, 18] == 1
    oh20 = pseudo_label_onehot(lab, 20)
    assert oh20[0, 0] == 1 and oh20[1, 1] == 1 and oh20[3, 19] == 1
    assert oh20[4].sum() == 0
    assert oh20.sum() == 4


def test_pixel_shuffle_3d_layout():
    r = 2
    x = torch.arange(
        1 * 16 * 2 * 3 * 2, dtype=torch.float32).reshape(1, 16, 2, 3, 2)
    y = PixelShuffle3d(r)(x)
    assert y.shape == (1, 2, 4, 6, 4)
    for c in range(2):
        for i in range(r):
            for j in range(r):
                for k in range(r):
                    ch = c * 8 + (i * r + j) * r + k
                    torch.testing.assert_close(y[0, c, i::r, j::r, k::r],
                                               x[0, ch])


# --------------------------------------------------------------------------
# parameter counts, derived layer by layer here
# --------------------------------------------------------------------------
PLANES = [16 * (i + 1) for i in range(7)]


def _unet(residual):
    total = 0
    for lvl, a in enumerate(PLANES):
        if residual:
            block = 2 * a + 27 * a * a + 2 * a + 27 * a * a
        else:
            block = 2 * a + 27 * a * a
        total += block
        if lvl == len(PLANES) - 1:
            break
        b = PLANES[lvl + 1]
        total += 2 * a + 8 * a * b + 2 * b + 8 * a * b  # down + up
        if residual:  # 2a -> a with a 1x1 shortcut
            total += 2 * 2 * a + 27 * 2 * a * a + 2 * a + 27 * a * a \
                + 2 * a * a
        else:
            total += 2 * 2 * a + 27 * 2 * a * a
    return total


def _seg(in_ch, residual=False):
    return 27 * in_ch * 16 + _unet(residual) + 2 * 16 + (16 * 16 + 2 * 16) \
        + (16 * 19 + 19)


def _cbr(i, o, k=3):
    return k**3 * i * o + o + 2 * o


def _completion(in_ch):
    dec = _cbr(in_ch, 16, 7) + _cbr(16, 32) + _cbr(32, 32) + _cbr(16, 32) \
        + 3 * _cbr(32, 32) + 6 * _cbr(32, 32) + _cbr(96, 64, 1) \
        + (64 * 20 + 20)
    inter = 10 * 16 + 2 * 16 + 36 * 20 + 2 * 20
    up = 20 * 160 + 160 + 2 * 160
    return dec + inter + up


def test_sparse_unet_parameter_count():
    assert sum(p.numel() for p in SparseUNet(PLANES).parameters()) \
        == _unet(False)
    assert sum(p.numel() for p in SparseUNet(
        PLANES, residual_blocks=True).parameters()) == _unet(True)


@pytest.mark.parametrize('pseudo,vis', [(0, False), (19, True), (20, True)])
def test_parameter_counts(pseudo, vis):
    parts = js3cnet_parameter_breakdown(
        JS3CNetBackbone(pseudo_label_channels=pseudo, use_visibility=vis))
    assert parts['segmentation'] == _seg(1 + pseudo)
    # docs/priors.md's 2.69 M is the segmentation network
    assert abs(parts['segmentation'] / 1e6 - 2.69) <= 0.05 * 2.69
    assert parts['completion'] == _completion(35 + int(vis))
    assert parts['total'] == _seg(1 + pseudo) + _completion(35 + int(vis))


def test_input_width_adaptation():
    base = JS3CNetBackbone()
    sem = JS3CNetBackbone(pseudo_label_channels=20)
    vis = JS3CNetBackbone(use_visibility=True)
    assert base.seg_net.input_conv.in_channels == 1
    assert sem.seg_net.input_conv.in_channels == 21
    assert JS3CNetBackbone(pseudo_label_channels=19).seg_net.in_channels == 20
    assert base.decoder.stem[0].in_channels == 35
    assert vis.decoder.stem[0].in_channels == 36
    sb, ss, sv = base.state_dict(), sem.state_dict(), vis.state_dict()
    assert set(sb) == set(ss) == set(sv)
    assert {k
            for k in sb
            if sb[k].shape != ss[k].shape} == {'seg_net.input_conv.weight'}
    assert {k
            for k in sb
            if sb[k].shape != sv[k].shape} == {'decoder.stem.0.weight'}


# --------------------------------------------------------------------------
# forward / backward at a reduced grid
# --------------------------------------------------------------------------
def _inputs(grid, n=(900, 700), seed=0, margin=1.0):
    pts = [random_points(grid, m, seed + i, margin) for i, m in enumerate(n)]
    g = torch.Generator().manual_seed(seed)
    labs = [torch.randint(0, 20, (m, ), generator=g) for m in n]
    empty = torch.rand((len(n), ) + grid.dims, generator=g) < 0.3
    return pts, labs, empty


def test_forward_backward_with_both_priors_and_the_loss():
    grid = small_grid()
    torch.manual_seed(0)
    np.random.seed(0)
    net = JS3CNetBackbone(
        grid=grid, pseudo_label_channels=19, use_visibility=True)
    loss_fn = JS3CUncertaintyLoss()
    pts, labs, empty = _inputs(grid)
    pts[0] = torch.cat([pts[0], torch.tensor([[float('nan'), 0, 0, 0]])])
    labs[0] = torch.cat([labs[0], torch.tensor([3])])
    out = net(pts, labs, empty)
    assert out['ssc_logits'].shape == (2, 20) + grid.dims
    assert [s.shape for s in out['seg_logits']] == [(900, 19), (700, 19)]
    assert out['seg_keep'][0][-1].item() is False
    seg_target = torch.cat([lab[k]
                            for lab, k in zip(labs, out['seg_keep'])]) - 1
    seg_target[seg_target < 0] = 255
    ssc_target = torch.randint(0, 20, (2, ) + grid.dims)
    ssc_target[:, :4] = 255
    losses = loss_fn(
        torch.cat(out['seg_logits']), seg_target, out['ssc_logits'],
        ssc_target)
    assert all(torch.isfinite(v) for v in losses.values())
    losses['loss'].backward()
    missing = [
        n for n, p in net.named_parameters()
        if p.grad is None or not torch.isfinite(p.grad).all()
    ]
    assert missing == []
    assert loss_fn.sigma.grad is not None
    # the interaction module and the segmentation U-Net both learn
    assert net.interaction.relation[0].weight.grad.abs().sum() > 0
    assert net.seg_net.unet.pre[6][0].conv1.weight.grad.abs().sum() > 0


@pytest.mark.parametrize('z_offset', [0, 1])
def test_point_voxel_features_land_in_the_grid_voxels(z_offset):
    """No "+1 on z" hack: the pooled features sit exactly in the voxels the
    VoxelGrid (with its z_offset) assigns to the points."""
    grid = small_grid(z_offset=z_offset)
    net = JS3CNetBackbone(grid=grid).eval()
    pts = random_points(grid, 400, 3, margin=0.5)
    x, _ = decoder_input(net, [pts])
    assert x.shape == (1, 35) + grid.dims
    idx, keep = grid.points_to_voxels(pts.numpy())
    expected = np.zeros(grid.dims, dtype=bool)
    expected[tuple(idx[keep].T)] = True
    occupied = (x[0].abs().sum(0) > 0).numpy()
    np.testing.assert_array_equal(occupied, expected)
    if z_offset:
        assert not occupied[:, :, 0].any()  # v1.0: layer 0 stays empty


def test_visibility_channel_and_pseudo_labels_reach_the_network():
    grid = small_grid()
    torch.manual_seed(2)
    net = JS3CNetBackbone(
        grid=grid, pseudo_label_channels=20, use_visibility=True).eval()
    pts, labs, empty = _inputs(grid, seed=4)
    x, ref = decoder_input(net, pts, labs, empty)
    assert x.shape[1] == 36
    torch.testing.assert_close(x[:, 35], empty.float())
    with torch.no_grad():
        flipped = net(pts, labs, ~empty)
        relabel = net(pts, [torch.randint(0, 20, lab.shape) for lab in labs],
                      empty)
    assert (flipped['ssc_logits'] - ref['ssc_logits']).abs().max() > 1e-4
    torch.testing.assert_close(flipped['seg_logits'][0], ref['seg_logits'][0])
    assert (relabel['seg_logits'][0] - ref['seg_logits'][0]).abs().max() \
        > 1e-4


def test_samples_are_independent():
    grid = small_grid()
    torch.manual_seed(3)
    net = JS3CNetBackbone(
        grid=grid, pseudo_label_channels=19, use_visibility=True).eval()
    pts, labs, empty = _inputs(grid, seed=5)
    with torch.no_grad():
        ref = net(pts, labs, empty)
        other_pts = random_points(grid, 300, 11, margin=1.0)
        other = net([pts[0], other_pts],
                    [labs[0], torch.randint(0, 20, (300, ))],
                    torch.stack([empty[0], ~empty[1]]))
    torch.testing.assert_close(
        other['ssc_logits'][0], ref['ssc_logits'][0], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(
        other['seg_logits'][0], ref['seg_logits'][0], rtol=1e-4, atol=1e-4)


def test_bad_inputs_raise_clear_errors():
    grid = small_grid((16, 16, 8))
    pts = [random_points(grid, 20, 0)]
    plain = JS3CNetBackbone(grid=grid)
    both = JS3CNetBackbone(
        grid=grid, pseudo_label_channels=19, use_visibility=True)
    empty = torch.zeros(1, 16, 16, 8, dtype=torch.bool)
    with pytest.raises(ValueError, match='pseudo_labels must be a list of 1'):
        both(pts, None, empty)
    with pytest.raises(
            ValueError, match=r'pseudo_labels\[0\] must have '
            r'shape \(20,\)'):
        both(pts, [torch.zeros(3, dtype=torch.long)], empty)
    with pytest.raises(
            ValueError,
            match=r'empty_mask must be a \(1, 16, 16, '
            r'8\) bool tensor'):
        both(pts, [torch.zeros(20, dtype=torch.long)], empty[:, :8])
    with pytest.raises(ValueError, match='built with use_visibility=False'):
        plain(pts, None, empty)
    with pytest.raises(ValueError, match='no finite point'):
        plain([torch.full((3, 4), float('nan'))])
    with pytest.raises(ValueError, match='must be even'):
        JS3CNetBackbone(grid=small_grid((16, 16, 7)))
