"""SSA-SC wrapper (:class:`sscp_plugin.models.SSASC`)."""
import pytest
import torch

pytest.importorskip('spconv.pytorch')

from sscp_plugin.models import SSASC  # noqa: E402
from ._common import make_frames, small_grid  # noqa: E402


def test_wrapper_is_registered_and_trains():
    from mmengine.optim import OptimWrapper

    from sscp_plugin.registry import MODELS, build_in_scope
    grid = small_grid((32, 32, 32))
    torch.manual_seed(0)
    model = build_in_scope(
        MODELS,
        dict(
            type='SSASC',
            num_states=21,
            grid=dict(min_bound=grid.min_bound, dims=grid.dims),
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
    grid = small_grid((16, 16, 8))
    model = SSASC(num_states=3, grid=grid).eval()
    seen = []
    model.backbone.register_forward_pre_hook(
        lambda m, a, kw: seen.append(kw['grid']), with_kwargs=True)
    data = model.data_preprocessor(
        make_frames(grid, 3, z_offset=1, n_points=100))
    with torch.no_grad():
        model(**data, mode='predict')
    assert seen[-1].z_offset == 1 and seen[-1].dims == grid.dims
    mixed = model.data_preprocessor(
        make_frames(grid, 3, z_offset=[0, 1], n_points=100))
    with pytest.raises(ValueError, match='different z_offset'):
        model(**mixed, mode='predict')


def test_wrapper_errors_name_the_fix():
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
    with pytest.raises(
            ValueError,
            match=r'built for a \(32, 32, 8\) grid'
            r'.*prior grid is \(16, 16, 8\)'):
        SSASC(num_states=3, grid=small_grid((32, 32, 8)))(data['inputs'])


def test_ssasc_feeds_the_literal_one_hot_or_unknown_as_zero():
    grid = dict(min_bound=(0., -3.2, -2.), voxel_size=0.2, dims=(32, 32, 32))
    index = torch.randint(0, 21, (1, 32, 32, 32))
    ref = SSASC(num_states=21, grid=grid, unknown_as_zero=True)
    lit = SSASC(num_states=21, grid=grid)  # the default: the paper's
    assert not lit.unknown_as_zero
    bev = ref._bev_input(dict(prior_index=index)).view(1, 32, 21, 32, 32)
    full = lit._bev_input(dict(prior_index=index)).view(1, 32, 21, 32, 32)
    assert not bev[:, :, 20].any()
    assert torch.equal(bev[:, :, :20], full[:, :, :20])
    assert torch.equal(full[:, :, 20], (index == 20).permute(0, 3, 1,
                                                             2).float())
