"""JS3C-Net wrapper (:class:`sscp_plugin.models.JS3CNet`)."""
import numpy as np
import pytest
import torch

pytest.importorskip('spconv.pytorch')

from sscp_plugin.models import JS3CNet  # noqa: E402
from ._common import decoder_input, make_frames, small_grid  # noqa: E402


def test_wrapper_is_registered_and_trains():
    from mmengine.optim import OptimWrapper

    from sscp_plugin.registry import MODELS, build_in_scope
    grid = small_grid()
    torch.manual_seed(0)
    model = build_in_scope(
        MODELS,
        dict(
            type='JS3CNet',
            num_states=21,
            grid=dict(min_bound=grid.min_bound, dims=grid.dims)))
    assert isinstance(model, JS3CNet)
    assert model.semantic_prior and model.visibility_prior
    assert model.empty_state == 19
    optim = OptimWrapper(torch.optim.Adam(model.parameters(), lr=1e-2))
    sigma0 = model.criterion.sigma.detach().clone()
    log = model.train_step(make_frames(grid, 21), optim)
    assert {'loss', 'loss_js3c', 'seg_ce', 'ssc_ce', 'sigma_seg',
            'sigma_ssc'} <= set(log)
    torch.testing.assert_close(log['loss'], log['loss_js3c'])
    assert not torch.equal(sigma0, model.criterion.sigma.detach())
    model.eval()
    with torch.no_grad():
        data = model.data_preprocessor(make_frames(grid, 21, seed=3))
        preds = model(**data, mode='predict')
        logits = model(**data, mode='tensor')
    assert [p.pred_ssc.shape for p in preds] == [grid.dims] * 2
    torch.testing.assert_close(preds[0].pred_ssc,
                               logits[0].argmax(0).to(torch.uint8))


@pytest.mark.parametrize('num_states,vis_kw,empty_state',
                         [(21, {}, 19), (3, {}, 1),
                          (21, dict(visibility_prior=False), None),
                          (2, {}, None)])
def test_wrapper_prior_routing(num_states, vis_kw, empty_state):
    grid = small_grid((16, 16, 8))
    model = JS3CNet(num_states=num_states, grid=grid, **vis_kw).eval()
    assert model.empty_state == empty_state
    assert model.backbone.seg_net.in_channels == (20
                                                  if num_states == 21 else 1)
    data = model.data_preprocessor(make_frames(grid, num_states, n_points=200))
    x, _ = decoder_input(model, data['inputs'])
    if empty_state is None:
        assert x.shape[1] == 35
    else:
        assert x.shape[1] == 36
        torch.testing.assert_close(
            x[:, 35], (data['inputs']['prior_index'] == empty_state).float())
    if num_states == 21:  # the pseudo-labels reach the segmentation branch
        other = dict(data['inputs'])
        other['pts_semantic_mask'] = [(m + 1) % 20
                                      for m in other['pts_semantic_mask']]
        with torch.no_grad():
            a = model._run(data['inputs'])['seg_logits'][0]
            b = model._run(other)['seg_logits'][0]
        assert (a - b).abs().max() > 1e-4


def test_wrapper_uses_the_samples_z_offset():
    grid = small_grid((16, 16, 8))
    model = JS3CNet(num_states=2, grid=grid).eval()
    for z in (0, 1):
        batch = make_frames(grid, 2, n=1, z_offset=z, n_points=300)
        data = model.data_preprocessor(batch)
        seen = {}
        h = model.backbone.decoder.register_forward_pre_hook(
            lambda m, a: seen.__setitem__('x', a[0].detach()))
        with torch.no_grad():
            model(**data, mode='predict')
        h.remove()
        pts = data['inputs']['points'][0].numpy()
        idx, keep = grid.with_z_offset(z).points_to_voxels(pts)
        expected = np.zeros(grid.dims, dtype=bool)
        expected[tuple(idx[keep].T)] = True
        np.testing.assert_array_equal((seen['x'][0].abs().sum(0) > 0).numpy(),
                                      expected)


def test_wrapper_errors_name_the_fix():
    grid = small_grid((16, 16, 8))
    model = JS3CNet(num_states=21, grid=grid)
    data = model.data_preprocessor(make_frames(grid, 21, n=1, n_points=50))
    for key, match in (('points', "add 'points' to PackSSCInputs"),
                       ('pts_semantic_mask', 'feeds per-point pseudo-labels'),
                       ('gt_pts_semantic_mask', 'needs GT point labels')):
        inputs = dict(data['inputs'])
        inputs.pop(key)
        with pytest.raises(KeyError, match=match):
            model(inputs, data['data_samples'], mode='loss')
    with pytest.raises(ValueError, match='needs a prior with an EMPTY state'):
        JS3CNet(num_states=2, visibility_prior=True)
    with pytest.raises(ValueError, match='num_states must be 2'):
        JS3CNet(num_states=5)
