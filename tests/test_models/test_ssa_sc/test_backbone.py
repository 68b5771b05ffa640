"""SSA-SC backbone: helpers, parameter counts, forward / backward."""
import numpy as np
import pytest
import torch

pytest.importorskip('spconv.pytorch')

# isort: off
from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID  # noqa: E402
from sscp_plugin.models.ssa_sc.backbone import (  # noqa: E402
    SSASCBackbone, scatter_max, ssasc_parameter_breakdown)
# isort: on
from sscp_plugin.models.utils import points_to_voxel_coords  # noqa: E402
from ._common import bev_of, random_points, small_grid  # noqa: E402


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
@pytest.mark.parametrize('z_offset', [0, 1])
def test_point_voxel_coords_match_the_numpy_grid(z_offset):
    grid = small_grid((16, 16, 8), z_offset)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-1, -2.5, -3], [4, 2.5, 0.5], size=(500, 3))
    # exact voxel faces and invalid values
    pts[:5] = [[0.0, 0.0, -2.0], [3.2, 1.6, -0.4], [0.2, -1.6, -1.8],
               [np.nan, 0, 0], [np.inf, 0, 0]]
    pts = pts.astype(np.float32)  # what LoadLidarScan produces
    ref_idx, ref_keep = grid.points_to_voxels(pts)
    idx, keep = points_to_voxel_coords(torch.from_numpy(pts), grid)
    np.testing.assert_array_equal(keep.numpy(), ref_keep)
    np.testing.assert_array_equal(idx.numpy()[ref_keep], ref_idx[ref_keep])


def test_true_voxel_size_not_the_original_0_2008():
    # 51.19 m is in voxel 255 at 0.2 m; the original's 51.2/255 m spacing
    # would put it in voxel 254
    idx, keep = points_to_voxel_coords(
        torch.tensor([[51.19, 25.59, 4.39], [10.1, 0.0, 0.0]]),
        SEMANTIC_KITTI_GRID)
    assert keep.all()
    assert idx.tolist() == [[255, 255, 31], [50, 128, 10]]


def test_scatter_max_matches_a_loop_and_routes_gradients():
    g = torch.Generator().manual_seed(0)
    src = torch.randn(
        40, 3, generator=g, dtype=torch.float64, requires_grad=True)
    index = torch.randint(0, 7, (40, ), generator=g)
    index[:7] = torch.arange(7)  # every segment is hit
    out = scatter_max(src, index, 7)
    ref = torch.stack([src[index == s].max(dim=0).values for s in range(7)])
    torch.testing.assert_close(out, ref)
    out.sum().backward()
    # each (segment, channel) sends gradient 1 to its arg-max row only
    expected = torch.zeros_like(src)
    for s in range(7):
        rows = torch.nonzero(index == s).flatten()
        best = src[rows].argmax(dim=0)
        expected[rows[best], torch.arange(3)] = 1.0
    torch.testing.assert_close(src.grad, expected)


# --------------------------------------------------------------------------
# parameter counts (full SemanticKITTI grid), derived layer by layer here
# --------------------------------------------------------------------------
def _double_conv(i, o):
    # conv3x3 (bias) + BN + conv3x3 (bias) + BN
    return 9 * i * o + o + 2 * o + 9 * o * o + o + 2 * o


def _unet(cin):
    return (2 * cin + _double_conv(cin, 64) + _double_conv(64, 128) +
            _double_conv(128 + 128, 256) + _double_conv(256 + 256, 512) +
            _double_conv(512 + 512, 512) + _double_conv(1536, 512) +
            _double_conv(1024, 256) + _double_conv(512, 128) +
            _double_conv(192, 128) + 128 * 640 + 640)


def _pointnet():
    mlp = 2 * 7 + (7 * 64 + 64) + 2 * 64 + (64 * 128 + 128) + 2 * 128 \
        + (128 * 256 + 256) + 2 * 256 + (256 * 512 + 512)
    return mlp + 2 * (512 * 32 + 32)


def _encoder():
    ctx = 9 * (32 * 16 + 16 * 16 + 32 * 16 + 16 * 16) + 4 * 2 * 16

    def res(i, o):
        return 9 * (2 * i * o + 2 * o * o) + 4 * 2 * o + 27 * o * o

    return ctx + res(16, 32) + res(32, 64) + res(64, 128)


@pytest.mark.parametrize('num_states,unet_in,paper_m', [(None, 64, 26.86),
                                                        (21, 704, 27.23)])
def test_parameter_counts(num_states, unet_in, paper_m):
    parts = ssasc_parameter_breakdown(SSASCBackbone(num_states=num_states))
    assert parts['bev_unet'] == _unet(unet_in)
    assert abs(parts['bev_unet'] / 1e6 - paper_m) <= 0.02 * paper_m
    assert parts['point_net'] == _pointnet()  # 0.21 M
    assert parts['encoder'] == _encoder()  # 1.18 M (no decoder)
    assert parts['point_head'] == 0
    assert parts['total'] == _unet(unet_in) + _pointnet() + _encoder()
    assert abs(parts['total'] / 1e6 -
               (28.25 if num_states is None else 28.61)) < 0.01


def test_input_width_adaptation_changes_only_the_first_bn_and_conv():
    base = SSASCBackbone(num_states=None).state_dict()
    prior = SSASCBackbone(num_states=21).state_dict()
    vis = SSASCBackbone(num_states=3)
    assert prior['unet.inc.0.weight'].shape[1] == 21 * 32 + 32
    assert base['unet.inc.0.weight'].shape[1] == 32 + 32
    assert vis.unet.inc[0].in_channels == 3 * 32 + 32
    changed = {k for k in base if base[k].shape != prior[k].shape}
    assert changed == {
        'unet.input_bn.weight', 'unet.input_bn.bias',
        'unet.input_bn.running_mean', 'unet.input_bn.running_var',
        'unet.inc.0.weight'
    }
    assert set(base) == set(prior)


# --------------------------------------------------------------------------
# forward / backward at reduced grids
# --------------------------------------------------------------------------
def test_forward_backward_with_prior_and_point_head():
    grid = small_grid((32, 32, 32))
    torch.manual_seed(0)
    net = SSASCBackbone(grid=grid, num_states=21, point_seg_head=True)
    pts = [random_points(grid, 1500, 1), random_points(grid, 900, 2)]
    pts[1] = torch.cat(
        [pts[1],
         torch.tensor([[60.0, 0.0, 0.0, 0.1], [-1.0, 0.0, 0.0, 0.1]])])
    prior = torch.randint(0, 21, (2, 32, 32, 32))
    out = net(bev_of(prior, 21), pts)
    logits = out['ssc_logits']
    assert logits.shape == (2, 20, 32, 32, 32)
    assert torch.isfinite(logits).all()
    assert [int(k.sum()) for k in out['point_keep']] == [1500, 900]
    assert out['point_keep'][1][-2:].tolist() == [False, False]
    assert [p.shape for p in out['point_logits']] == [(1500, 19), (900, 19)]
    target = torch.randint(0, 20, (2, 32, 32, 32))
    loss = torch.nn.functional.cross_entropy(logits, target) + sum(
        torch.nn.functional.cross_entropy(p, torch.randint(0, 19, (len(p), )))
        for p in out['point_logits'])
    loss.backward()
    # every built layer takes part (no dead layers)
    missing = [
        n for n, p in net.named_parameters()
        if p.grad is None or not torch.isfinite(p.grad).all()
    ]
    assert missing == []
    assert net.encoder.downs[2].pool.weight.grad.abs().sum() > 0
    assert net.point_net.mlp[1].weight.grad.abs().sum() > 0


def test_forward_backward_baseline_other_height():
    grid = small_grid((32, 32, 16))
    net = SSASCBackbone(grid=grid, num_states=None)
    assert net.unet.in_channels == 16 + 32
    assert net.seg_channels == [64, 128, 256]  # 16 Z / (4, 2, 1)
    occ = torch.rand(1, 32, 32, 16) < 0.1
    out = net(bev_of(occ, None), [random_points(grid, 800, 3)])
    assert out['ssc_logits'].shape == (1, 20, 32, 32, 16)
    assert 'point_logits' not in out
    out['ssc_logits'].logsumexp(1).mean().backward()
    assert all(p.grad is not None for p in net.parameters())


def test_samples_are_independent_and_points_matter():
    grid = small_grid((32, 32, 32))
    torch.manual_seed(1)
    net = SSASCBackbone(grid=grid, num_states=3).eval()
    prior = torch.randint(0, 3, (2, 32, 32, 32))
    bev = bev_of(prior, 3)
    p0, p1 = random_points(grid, 700, 4), random_points(grid, 700, 5)
    with torch.no_grad():
        ref = net(bev, [p0, p1])['ssc_logits']
        # changing sample 1 leaves sample 0 untouched
        bev2 = bev.clone()
        bev2[1] = bev_of(torch.randint(0, 3, (1, 32, 32, 32)), 3)[0]
        other = net(bev2, [p0, random_points(grid, 300, 6)])['ssc_logits']
        torch.testing.assert_close(other[0], ref[0], rtol=1e-5, atol=1e-5)
        # points outside the grid change nothing
        far = torch.tensor([[80.0, 0.0, 0.0, 0.5], [5.0, 40.0, 0.0, 0.5]])
        out_far = net(bev, [torch.cat([p0, far]), p1])['ssc_logits']
        torch.testing.assert_close(out_far, ref, rtol=1e-5, atol=1e-5)
        # the point branch is used: moving sample 0's points changes it
        moved = net(bev, [random_points(grid, 700, 7), p1])['ssc_logits']
        assert (moved[0] - ref[0]).abs().max() > 1e-4
        torch.testing.assert_close(moved[1], ref[1], rtol=1e-5, atol=1e-5)


def test_empty_point_clouds():
    grid = small_grid((16, 16, 8))
    net = SSASCBackbone(grid=grid, num_states=2)
    bev = bev_of(torch.randint(0, 2, (2, 16, 16, 8)), 2)
    empty = torch.zeros(0, 4)
    out = net(bev, [empty, random_points(grid, 50, 8)])
    assert out['ssc_logits'].shape == (2, 20, 16, 16, 8)
    out = net(bev, [empty, empty])  # no point in the whole batch
    assert torch.isfinite(out['ssc_logits']).all()
    out['ssc_logits'].mean().backward()


def test_bad_inputs_raise_clear_errors():
    grid = small_grid((16, 16, 8))
    net = SSASCBackbone(grid=grid, num_states=21)
    pts = [random_points(grid, 10, 0)]
    with pytest.raises(ValueError, match=r'\(B, 168, 16, 16\) \(21 states'):
        net(torch.zeros(1, 8, 16, 16), pts)
    with pytest.raises(ValueError, match='2 point clouds for a batch of 1'):
        net(torch.zeros(1, 168, 16, 16), pts * 2)
    with pytest.raises(ValueError, match=r'points\[0\] must be an \(N, >=4\)'):
        net(torch.zeros(1, 168, 16, 16), [torch.zeros(5, 3)])
    with pytest.raises(ValueError, match='divisible by'):
        SSASCBackbone(grid=small_grid((24, 32, 8)))
