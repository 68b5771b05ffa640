"""WaffleIronSegmentor: forward, modes, norm folding, drop path, real scan.

The equality with the official implementation itself is checked outside
the repository (the official code is not vendored); see the module
docstring of :mod:`sscp_plugin.models.waffleiron.model`.
"""
import os.path as osp

import numpy as np
import pytest
import torch

from sscp_plugin.models import WaffleIronSegmentor
from sscp_plugin.ops.waffleiron_inputs import collate
from .._helpers import run_slow

# a coarse, fast stand-in for the KITTI grids (same planes and field of view)
SMALL = dict(nb_channels=16, depth=3, grids_size=((50, 50), (50, 6), (50, 6)))


def _scan(n, seed):
    """``n`` random points inside the KITTI field of view, with remission."""
    g = np.random.default_rng(seed)
    xyz = g.uniform((-30, -30, -2.5), (30, 30, 1.5), (n, 3))
    return np.concatenate([xyz, g.uniform(0, 1, (n, 1))], 1).astype(np.float32)


def _randomise_norms(model, seed):
    """Non-trivial running statistics and LayerScales (fresh ones are the
    identity), so that folding them is really tested."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                c = m.num_features
                m.running_mean.copy_(torch.randn(c, generator=g) * 0.5)
                m.running_var.copy_(torch.rand(c, generator=g) + 0.5)
                m.weight.copy_(1 + 0.3 * torch.randn(c, generator=g))
                m.bias.copy_(0.3 * torch.randn(c, generator=g))
        for name, p in model.named_parameters():
            if name.endswith('scale.weight'):
                p.copy_(torch.rand(p.shape, generator=g) + 0.1)


def _batch(model, scans):
    return collate([model.preprocess_scan(s) for s in scans])


@pytest.fixture(scope='module')
def small_model():
    torch.manual_seed(0)
    model = WaffleIronSegmentor(**SMALL)
    _randomise_norms(model, 1)
    return model.eval()


def test_forward_small_config_finite(small_model):
    scan = _scan(400, 0)
    batch = _batch(small_model, [scan])
    with torch.no_grad():
        logits = small_model(batch, mode='tensor')
    n = batch['feat'].shape[2]
    assert 300 < n <= 400
    assert logits.shape == (1, 19, n)
    assert torch.isfinite(logits).all()
    # full scan through the upsampling indices: one row per input point
    per_point = small_model.forward_scan(scan)
    assert per_point.shape == (400, 19)
    assert torch.isfinite(per_point).all()
    torch.testing.assert_close(per_point, logits[0][:, batch['upsample'][0]].T)


def test_padding_does_not_change_real_points(small_model):
    scans = [_scan(400, 1), _scan(250, 2)]
    batch = _batch(small_model, scans)
    with torch.no_grad():
        both = small_model(batch)
        for b, scan in enumerate(scans):
            alone = small_model(_batch(small_model, [scan]))
            n = batch['num_points'][b]
            torch.testing.assert_close(
                both[b, :, :n], alone[0], rtol=1e-5, atol=1e-5)


def test_embedding_chunks_give_the_same_result(small_model):
    batch = _batch(small_model, [_scan(400, 3)])
    with torch.no_grad():
        whole = small_model(batch)
        small_model.embed.eval_chunk = 37
        try:
            chunked = small_model(batch)
        finally:
            small_model.embed.eval_chunk = 32768
    torch.testing.assert_close(chunked, whole, rtol=1e-6, atol=1e-6)


def test_fold_norms_keeps_outputs():
    torch.manual_seed(0)
    model = WaffleIronSegmentor(**SMALL).eval()
    _randomise_norms(model, 2)
    batch = _batch(model, [_scan(300, 4), _scan(200, 5)])
    with torch.no_grad():
        ref = model(batch)
        model.fold_norms()
        folded = model(batch)
    torch.testing.assert_close(folded, ref, rtol=1e-4, atol=1e-4)
    assert 'embed.norm.weight' not in model.state_dict()
    with pytest.raises(RuntimeError, match='folded'):
        model.train()


def test_drop_path_for_test_time_votes(small_model):
    batch = _batch(small_model, [_scan(300, 6)])
    try:
        with torch.no_grad():
            ref = small_model(batch)
            small_model.set_drop_path(True)
            assert not small_model.training  # BN keeps running statistics
            torch.manual_seed(0)  # which branches drop is random
            votes = [small_model(batch) for _ in range(4)]
        assert any(not torch.allclose(v, ref) for v in votes)
        small_model.set_drop_path(False)
        with torch.no_grad():
            torch.testing.assert_close(small_model(batch), ref)
    finally:
        small_model.eval()


def test_predict_and_loss_modes():
    torch.manual_seed(0)
    model = WaffleIronSegmentor(**SMALL)
    scans = [_scan(300, 7), _scan(200, 8)]
    batch = _batch(model.eval(), scans)
    with torch.no_grad():
        preds = model(batch, mode='predict')
    assert [p.point_logits.shape for p in preds] == [(300, 19), (200, 19)]
    assert preds[1].point_labels.shape == (200, )
    assert int(preds[1].point_labels.max()) < 19
    # loss on the real (network) points; 255 ignored
    g = torch.Generator().manual_seed(0)
    batch['labels'] = [
        torch.randint(0, 19, (n, ), generator=g) for n in batch['num_points']
    ]
    batch['labels'][0][:10] = 255
    model.train()
    losses = model(batch, mode='loss')
    assert set(losses) == {'loss_ce', 'loss_lovasz'}
    total = sum(losses.values())
    assert torch.isfinite(total)
    total.backward()
    assert model.embed.conv1.weight.grad is not None
    with pytest.raises(ValueError, match='unknown mode'):
        model(batch, mode='nope')


def test_full_48_256_on_real_scan(request, real_root):
    """The KITTI 48-256 model on a real scan (random weights): a finite
    score for every point.

    Every 8th point of the scan (its whole field of view, near and far,
    beyond the grid's 50 m too): the 48 layers cost in proportion to the
    kept points (~58 k of the whole scan: ~70 s of one thread). The
    embedding's chunks are smaller than the default 32768 so that the
    neighbourhood term still runs in several, as on a whole scan."""
    run_slow(request)
    torch.set_num_threads(1)
    path = osp.join(real_root, 'sequences', '00', 'velodyne', '000000.bin')
    scan = np.fromfile(path, dtype=np.float32).reshape(-1, 4)[::8]
    assert np.linalg.norm(scan[:, :2], axis=1).max() > 50
    torch.manual_seed(0)
    model = WaffleIronSegmentor(embed_eval_chunk=4096).eval()
    kept = model.preprocess_scan(scan)['feat'].shape[-1]
    assert kept > 3 * 4096
    logits = model.forward_scan(scan)
    assert logits.shape == (scan.shape[0], 19)
    assert torch.isfinite(logits).all()


def test_layernorm_variant():
    # official myLayerNorm(C): LayerNorm over channels, weight/bias [C]
    model = WaffleIronSegmentor(which_norm='layernorm', **SMALL).eval()
    sd = model.state_dict()
    assert tuple(sd['waffleiron.channel_mix.0.norm.weight'].shape) == (16, )
    assert 'waffleiron.spatial_mix.0.norm.running_mean' not in sd
    assert 'embed.norm.running_mean' in sd  # the embedding keeps its BN
    _randomise_norms(model, 3)
    batch = _batch(model, [_scan(200, 9)])
    with torch.no_grad():
        ref = model(batch)
        model.fold_norms()  # LayerScale only: layer norms cannot fold
        folded = model(batch)
    assert torch.isfinite(ref).all()
    torch.testing.assert_close(folded, ref, rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match='which_norm'):
        WaffleIronSegmentor(which_norm='groupnorm', **SMALL)
