"""Tests of SSA-SC: ``sscp_plugin.models.backbones.ssasc`` + its wrapper."""
import numpy as np
import pytest
import torch

pytest.importorskip('spconv.pytorch')

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid  # noqa: E402
from sscp_plugin.models.backbones.ssasc import (  # noqa: E402
    SSASCBackbone, occupancy_to_bev, points_to_voxel_coords,
    prior_to_bev_onehot, scatter_max, ssasc_parameter_breakdown)


@pytest.fixture(autouse=True, scope='module')
def _one_thread():
    # the machine is shared: one intra-op thread is much faster under load
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def small_grid(dims=(32, 32, 32), z_offset=0) -> VoxelGrid:
    return VoxelGrid(min_bound=(0.0, -dims[1] * 0.1, -2.0), voxel_size=0.2,
                     dims=dims, z_offset=z_offset)


def random_points(grid: VoxelGrid, n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    lo = torch.tensor(grid.min_bound)
    ext = torch.tensor(grid.dims, dtype=torch.float32) * grid.voxel_size
    xyz = lo + torch.rand(n, 3, generator=g) * ext
    return torch.cat([xyz, torch.rand(n, 1, generator=g)], dim=1)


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
    src = torch.randn(40, 3, generator=g, dtype=torch.float64,
                      requires_grad=True)
    index = torch.randint(0, 7, (40,), generator=g)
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


def test_prior_onehot_bev_layout_is_height_major():
    prior = torch.full((1, 4, 4, 3), 2, dtype=torch.uint8)
    prior[0, 1, 2, 0] = 0
    prior[0, 3, 0, 2] = 4
    bev = prior_to_bev_onehot(prior, 5)
    assert bev.shape == (1, 15, 4, 4)
    # channel z * S + s at (x, y)
    assert bev[0, 0 * 5 + 0, 1, 2] == 1 and bev[0, 0 * 5 + 2, 1, 2] == 0
    assert bev[0, 2 * 5 + 4, 3, 0] == 1
    assert bev[0, 1 * 5 + 2].sum() == 16  # height 1 is all state 2
    assert torch.all(bev.view(1, 3, 5, 4, 4).sum(2) == 1)
    with pytest.raises(ValueError, match=r'state ids must lie in \[0, 4\)'):
        prior_to_bev_onehot(prior, 4)
    occ = torch.zeros(1, 4, 4, 3, dtype=torch.bool)
    occ[0, 1, 2, 1] = True
    assert occupancy_to_bev(occ)[0, 1, 1, 2] == 1
    assert occupancy_to_bev(occ).sum() == 1


# --------------------------------------------------------------------------
# parameter counts (full SemanticKITTI grid), derived layer by layer here
# --------------------------------------------------------------------------
def _double_conv(i, o):
    # conv3x3 (bias) + BN + conv3x3 (bias) + BN
    return 9 * i * o + o + 2 * o + 9 * o * o + o + 2 * o


def _unet(cin):
    return (2 * cin + _double_conv(cin, 64) + _double_conv(64, 128)
            + _double_conv(128 + 128, 256) + _double_conv(256 + 256, 512)
            + _double_conv(512 + 512, 512) + _double_conv(1536, 512)
            + _double_conv(1024, 256) + _double_conv(512, 128)
            + _double_conv(192, 128) + 128 * 640 + 640)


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
    assert parts['point_net'] == _pointnet()           # 0.21 M
    assert parts['encoder'] == _encoder()              # 1.18 M (no decoder)
    assert parts['point_head'] == 0
    assert parts['total'] == _unet(unet_in) + _pointnet() + _encoder()
    assert abs(parts['total'] / 1e6 - (28.25 if num_states is None
                                        else 28.61)) < 0.01


def test_input_width_adaptation_changes_only_the_first_bn_and_conv():
    base = SSASCBackbone(num_states=None).state_dict()
    prior = SSASCBackbone(num_states=21).state_dict()
    vis = SSASCBackbone(num_states=3)
    assert prior['unet.inc.0.weight'].shape[1] == 21 * 32 + 32
    assert base['unet.inc.0.weight'].shape[1] == 32 + 32
    assert vis.unet.inc[0].in_channels == 3 * 32 + 32
    changed = {k for k in base if base[k].shape != prior[k].shape}
    assert changed == {'unet.input_bn.weight', 'unet.input_bn.bias',
                       'unet.input_bn.running_mean',
                       'unet.input_bn.running_var', 'unet.inc.0.weight'}
    assert set(base) == set(prior)


# --------------------------------------------------------------------------
# forward / backward at reduced grids
# --------------------------------------------------------------------------
def test_forward_backward_with_prior_and_point_head():
    grid = small_grid((32, 32, 32))
    torch.manual_seed(0)
    net = SSASCBackbone(grid=grid, num_states=21, point_seg_head=True)
    pts = [random_points(grid, 1500, 1), random_points(grid, 900, 2)]
    pts[1] = torch.cat([pts[1], torch.tensor([[60.0, 0.0, 0.0, 0.1],
                                              [-1.0, 0.0, 0.0, 0.1]])])
    prior = torch.randint(0, 21, (2, 32, 32, 32))
    out = net(net.prior_to_bev(prior), pts)
    logits = out['ssc_logits']
    assert logits.shape == (2, 20, 32, 32, 32)
    assert torch.isfinite(logits).all()
    assert [int(k.sum()) for k in out['point_keep']] == [1500, 900]
    assert out['point_keep'][1][-2:].tolist() == [False, False]
    assert [p.shape for p in out['point_logits']] == [(1500, 19), (900, 19)]
    target = torch.randint(0, 20, (2, 32, 32, 32))
    loss = torch.nn.functional.cross_entropy(logits, target) + sum(
        torch.nn.functional.cross_entropy(p, torch.randint(0, 19, (len(p),)))
        for p in out['point_logits'])
    loss.backward()
    # every built layer takes part (no dead layers)
    missing = [n for n, p in net.named_parameters()
               if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == []
    assert net.encoder.downs[2].pool.weight.grad.abs().sum() > 0
    assert net.point_net.mlp[1].weight.grad.abs().sum() > 0


def test_forward_backward_baseline_other_height():
    grid = small_grid((32, 32, 16))
    net = SSASCBackbone(grid=grid, num_states=None)
    assert net.unet.in_channels == 16 + 32
    assert net.seg_channels == [64, 128, 256]  # 16 Z / (4, 2, 1)
    occ = torch.rand(1, 32, 32, 16) < 0.1
    out = net(occupancy_to_bev(occ), [random_points(grid, 800, 3)])
    assert out['ssc_logits'].shape == (1, 20, 32, 32, 16)
    assert 'point_logits' not in out
    out['ssc_logits'].logsumexp(1).mean().backward()
    assert all(p.grad is not None for p in net.parameters())


def test_samples_are_independent_and_points_matter():
    grid = small_grid((32, 32, 32))
    torch.manual_seed(1)
    net = SSASCBackbone(grid=grid, num_states=3).eval()
    prior = torch.randint(0, 3, (2, 32, 32, 32))
    bev = net.prior_to_bev(prior)
    p0, p1 = random_points(grid, 700, 4), random_points(grid, 700, 5)
    with torch.no_grad():
        ref = net(bev, [p0, p1])['ssc_logits']
        # changing sample 1 leaves sample 0 untouched
        bev2 = bev.clone()
        bev2[1] = net.prior_to_bev(torch.randint(0, 3, (1, 32, 32, 32)))[0]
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
    bev = net.prior_to_bev(torch.randint(0, 2, (2, 16, 16, 8)))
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


# --------------------------------------------------------------------------
# the mmengine wrapper (sscp_plugin.models.ssasc.SSASC)
# --------------------------------------------------------------------------
def make_frames(grid, num_states, n=2, seed=0, z_offset=None, n_points=600):
    """Pipeline-like batch: PackSSCInputs outputs, pseudo-collated."""
    from mmengine.dataset import pseudo_collate

    from sscp_plugin.datasets.transforms.formatting import PackSSCInputs
    g = np.random.default_rng(seed)
    pack = PackSSCInputs(keys=('prior', 'points', 'pts_semantic_mask',
                               'gt_pts_semantic_mask'))
    frames = []
    for i in range(n):
        gt = np.where(g.random(grid.dims) < 0.15,
                      g.integers(1, 20, grid.dims), 0).astype(np.uint8)
        gt[g.random(grid.dims) < 0.1] = 255
        res = dict(
            prior=g.integers(0, num_states, grid.dims).astype(np.uint8),
            points=random_points(grid, n_points, seed + i).numpy(),
            pts_semantic_mask=g.integers(0, 20, n_points),
            gt_pts_semantic_mask=g.integers(0, 20, n_points),
            gt_ssc=gt, token=f'08/{i:06d}', num_states=num_states)
        if z_offset is not None:
            res['z_offset'] = z_offset[i] if isinstance(z_offset, list) \
                else z_offset
        frames.append(pack(res))
    return pseudo_collate(frames)


def test_wrapper_is_registered_and_trains():
    from mmengine.optim import OptimWrapper

    from sscp_plugin.models.ssasc import SSASC
    from sscp_plugin.registry import MODELS
    grid = small_grid((32, 32, 32))
    torch.manual_seed(0)
    model = MODELS.build(dict(type='SSASC', num_states=21,
                              grid=dict(min_bound=grid.min_bound,
                                        dims=grid.dims),
                              point_seg_loss_weight=0.5))
    assert isinstance(model, SSASC)
    assert model.backbone.unet.in_channels == 704
    optim = OptimWrapper(torch.optim.Adam(model.parameters(), lr=1e-3))
    batch = make_frames(grid, 21)
    before = model.backbone.unet.inc[0].weight.detach().clone()
    log = model.train_step(batch, optim)
    assert {'loss', 'loss_ce', 'loss_lovasz', 'loss_point_seg'} <= set(log)
    assert all(torch.isfinite(v) for v in log.values())
    assert not torch.equal(before, model.backbone.unet.inc[0].weight)
    model.eval()
    with torch.no_grad():
        data = model.data_preprocessor(batch)
        preds = model(**data, mode='predict')
        logits = model(**data, mode='tensor')
    assert [p.pred_ssc.shape for p in preds] == [grid.dims] * 2
    assert preds[0].pred_ssc.dtype == torch.uint8
    assert preds[0].token == '08/000000' and 'gt_ssc' in preds[0]
    assert logits.shape == (2, 20) + grid.dims
    torch.testing.assert_close(preds[1].pred_ssc,
                               logits[1].argmax(0).to(torch.uint8))


def test_wrapper_default_has_no_segmentation_loss_and_baseline_input():
    from sscp_plugin.models.ssasc import SSASC
    grid = small_grid((16, 16, 8))
    model = SSASC(num_states=2, grid=grid)
    assert model.backbone.point_head is None
    assert model.backbone.unet.in_channels == 8 + 32
    data = model.data_preprocessor(make_frames(grid, 2, n=2, n_points=200))
    bev = model._bev_input(data['inputs'])
    expected = (data['inputs']['prior_index'] == 0).float().permute(0, 3, 1, 2)
    torch.testing.assert_close(bev, expected)
    losses = model(**data, mode='loss')
    assert set(losses) == {'loss_ce', 'loss_lovasz'}


def test_wrapper_takes_z_offset_from_the_samples():
    from sscp_plugin.models.ssasc import SSASC
    grid = small_grid((16, 16, 8))
    model = SSASC(num_states=3, grid=grid).eval()
    seen = []
    model.backbone.register_forward_pre_hook(
        lambda m, a, kw: seen.append(kw['grid']), with_kwargs=True)
    data = model.data_preprocessor(make_frames(grid, 3, z_offset=1,
                                               n_points=100))
    with torch.no_grad():
        model(**data, mode='predict')
    assert seen[-1].z_offset == 1 and seen[-1].dims == grid.dims
    mixed = model.data_preprocessor(make_frames(grid, 3, z_offset=[0, 1],
                                                n_points=100))
    with pytest.raises(ValueError, match='different z_offset'):
        model(**mixed, mode='predict')


def test_wrapper_errors_name_the_fix():
    from sscp_plugin.models.ssasc import SSASC
    grid = small_grid((16, 16, 8))
    model = SSASC(num_states=3, grid=grid, point_seg_loss_weight=1.0)
    data = model.data_preprocessor(make_frames(grid, 3, n=2, n_points=50))
    no_points = dict(data['inputs'])
    no_points.pop('points')
    with pytest.raises(KeyError, match="add 'points' to PackSSCInputs"):
        model(no_points, data['data_samples'], mode='loss')
    no_gt = dict(data['inputs'])
    no_gt.pop('gt_pts_semantic_mask')
    with pytest.raises(KeyError, match='needs GT point labels'):
        model(no_gt, data['data_samples'], mode='loss')
    with pytest.raises(ValueError, match=r'built for a \(32, 32, 8\) grid'
                                         r'.*prior grid is \(16, 16, 8\)'):
        SSASC(num_states=3, grid=small_grid((32, 32, 8)))(data['inputs'])


def test_ssasc_feeds_unknown_as_zero():
    from sscp_plugin.models.ssasc import SSASC as _SSASC
    grid = dict(min_bound=(0., -3.2, -2.), voxel_size=0.2, dims=(32, 32, 32))
    index = torch.randint(0, 21, (1, 32, 32, 32))
    ref = _SSASC(num_states=21, grid=grid)
    lit = _SSASC(num_states=21, grid=grid, unknown_as_zero=False)
    bev = ref._bev_input(dict(prior_index=index)).view(1, 32, 21, 32, 32)
    full = lit._bev_input(dict(prior_index=index)).view(1, 32, 21, 32, 32)
    assert not bev[:, :, 20].any()
    assert torch.equal(bev[:, :, :20], full[:, :, :20])
    assert torch.equal(full[:, :, 20], (index == 20).permute(0, 3, 1, 2)
                       .float())
