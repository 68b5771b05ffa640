"""SemCity-AE wrapper: parameters, queries, dense inference, modes."""
import itertools

import numpy as np
import pytest
import torch
from mmengine.optim import OptimWrapper

from sscp_plugin.models import (SemCityAE, dense_voxel_coords,
                                near_surface_free_mask,
                                sample_training_queries)
from sscp_plugin.models.semcity_ae.backbone import (SemCityTriplaneAE,
                                                    normalize_voxel_coords)
from sscp_plugin.registry import MODELS, build_in_scope
from sscp_plugin.structures import SSCDataSample
from .._helpers import make_batch, n_params, run_slow

ANCHOR = 805_236  # 20-entry embedding, method_and_backbones.md §3.4


@pytest.mark.parametrize('num_states', [2, 21])
def test_parameter_counts(num_states):
    n = n_params(SemCityAE(num_states=num_states))
    assert abs(n - ANCHOR) <= 0.02 * ANCHOR
    assert n == ANCHOR + 16 * (num_states - 20)  # only the embedding changes
    assert n_params(SemCityTriplaneAE(num_states=20)) == ANCHOR
    emb = SemCityAE(num_states=num_states).backbone.encoder.embedding
    assert emb.num_embeddings == num_states


def _brute_near_free(t, trunc=2.0):
    """Free voxels whose nearest non-free voxel is within ``trunc``."""
    t = np.asarray(t)
    nonfree = np.argwhere(t != 0)
    out = np.zeros(t.shape, bool)
    for p in np.argwhere(t == 0):
        if len(nonfree):
            d = np.sqrt(((nonfree - p)**2).sum(1)).min()
            out[tuple(p)] = d <= trunc
    return out


def _target(dims=(10, 9, 6), seed=0):
    g = torch.Generator().manual_seed(seed)
    t = torch.zeros(dims, dtype=torch.uint8)
    occ = torch.rand(dims, generator=g) < 0.04
    t[occ] = torch.randint(1, 20, (int(occ.sum()), ), generator=g).to(t.dtype)
    t[7:, 6:, 4:] = 255
    return t


def test_near_surface_mask_matches_brute_force_edt():
    t = _target()
    got = near_surface_free_mask(t, 2.0).numpy()
    np.testing.assert_array_equal(got, _brute_near_free(t.numpy(), 2.0))
    # radius 1.5 includes the 18-neighbourhood only
    np.testing.assert_array_equal(
        near_surface_free_mask(t, 1.5).numpy(),
        _brute_near_free(t.numpy(), 1.5))


def _as_set(coords):
    return {tuple(c) for c in coords.tolist()}


def test_training_queries_content():
    t = _target()
    occ = _as_set(torch.nonzero((t > 0) & (t != 255)))
    near = _as_set(torch.from_numpy(np.argwhere(_brute_near_free(t.numpy()))))
    cap = len(occ) + len(near) + 30
    coords, labels, n_unique = sample_training_queries(
        t, cap, generator=torch.Generator().manual_seed(1))
    assert coords.shape == (cap, 3) and labels.shape == (cap, )
    assert n_unique == cap
    got = _as_set(coords)
    assert len(got) == cap  # distinct
    assert occ <= got  # every occupied voxel
    assert near <= got  # every near-surface free one
    x, y, z = coords.t()
    assert torch.equal(labels, t[x, y, z].long())  # labels = target there
    assert not (labels == 255).any()  # ignored never queried
    far = got - occ - near
    assert len(far) == 30 and all(t[c] == 0 for c in far)


def test_training_queries_caps_and_padding():
    t = _target()
    occ = _as_set(torch.nonzero((t > 0) & (t != 255)))
    # cap below the occupied count: all occupied voxels are still there
    coords, labels, n = sample_training_queries(t, 5)
    assert _as_set(coords) == occ and n == len(occ)
    # more than the grid holds: repeats of occupied voxels pad to the cap
    valid = int((t != 255).sum())
    coords, labels, n = sample_training_queries(t, valid + 17)
    assert coords.shape[0] == valid + 17 and n == valid
    assert len(_as_set(coords[:n])) == valid
    assert _as_set(coords[n:]) <= occ
    assert not (labels == 255).any()
    # None = every non-ignored voxel once
    coords, _, n = sample_training_queries(t, None)
    assert n == valid == coords.shape[0] == len(_as_set(coords))
    with pytest.raises(ValueError, match='labels'):
        sample_training_queries(
            torch.full((2, 2, 2), 30, dtype=torch.uint8), 10)


def test_dense_coords_cover_every_voxel_once():
    dims = (3, 4, 5)
    chunks = [
        dense_voxel_coords(dims, s, min(s + 7, 60)) for s in range(0, 60, 7)
    ]
    allc = torch.cat(chunks).tolist()
    assert len(allc) == 60
    assert sorted(map(tuple, allc)) == list(
        itertools.product(range(3), range(4), range(5)))


def test_normalised_coords_are_voxel_centres():
    q = normalize_voxel_coords(torch.tensor([[0, 0, 0], [3, 1, 7]]), (4, 2, 8))
    expected = [[-0.75, -0.5, -0.875], [0.75, 0.5, 0.875]]
    assert torch.allclose(q, torch.tensor(expected))


def test_plane_sampling_axes():
    """xy/xz/yz planes are indexed by (x, y), (x, z), (y, z) of the query."""
    dims = (8, 6, 4)  # planes are 4x3 (xy), 4x4, 3x4
    hx = torch.arange(4.0)[:, None]  # plane row coordinates
    planes = (
        (hx + 100 * torch.arange(3.0)[None]).expand(1, 1, 4, 3),  # xy
        (1e4 * hx + 0 * torch.arange(4.0)[None]).expand(1, 1, 4, 4),  # xz
        (1e6 * torch.arange(4.0)[None]).expand(1, 1, 3, 4))  # yz: z
    coords = torch.tensor([[3, 2, 1], [4, 3, 2], [5, 2, 3]])
    feat = SemCityTriplaneAE.sample_planes(
        planes,
        normalize_voxel_coords(coords, dims)[None])[0, :, 0]
    for (x, y, z), f in zip(coords.tolist(), feat.tolist()):
        px = (x + 0.5) / 2 - 0.5  # x, y at half resolution
        py = (y + 0.5) / 2 - 0.5
        ref = (px + 100 * py) + 1e4 * px + 1e6 * z  # z at full resolution
        assert f == pytest.approx(ref, rel=1e-5)


def test_dense_inference_covers_every_voxel(monkeypatch):
    dims = (8, 6, 4)
    model = SemCityAE(num_states=3, inference_chunk=37).eval()
    data = model.data_preprocessor(make_batch(dims, 3, n=2))
    seen = []
    decode = model.backbone.decode

    def spy(planes, query):
        seen.append(query[0].clone())
        return decode(planes, query)

    monkeypatch.setattr(model.backbone, 'decode', spy)
    with torch.no_grad():
        labels = model.predict_labels(data['inputs'])
    n = int(np.prod(dims))
    assert len(seen) == 2 * int(np.ceil(n / 37))
    q = torch.cat(seen)
    size = torch.tensor(dims, dtype=torch.float32)
    idx = torch.round((q + 1) * size / 2 - 0.5).long()
    for b in range(2):
        part = idx[b * n:(b + 1) * n].tolist()
        assert sorted(map(tuple, part)) == list(
            itertools.product(*(range(d) for d in dims)))
    monkeypatch.undo()
    with torch.no_grad():
        logits = model(**data, mode='tensor')
    assert logits.shape == (2, 20) + dims
    assert torch.equal(labels, logits.argmax(1).to(torch.uint8))
    # the same as decoding all voxels at once
    model.inference_chunk = 10**6
    with torch.no_grad():
        assert torch.equal(labels, model.predict_labels(data['inputs']))


def test_loss_predict_tensor_reduced_grid():
    torch.manual_seed(0)
    dims = (16, 16, 8)
    model = SemCityAE(num_states=21, num_train_queries=300)
    assert not model.data_preprocessor.one_hot
    data = model.data_preprocessor(make_batch(dims, 21))
    losses = model(**data, mode='loss')
    assert set(losses) == {'loss_ce', 'loss_lovasz'}
    assert all(torch.isfinite(v) for v in losses.values())
    sum(losses.values()).backward()
    emb = model.backbone.encoder.embedding.weight.grad
    assert emb is not None and emb.abs().sum() > 0
    model.eval()
    with torch.no_grad():
        gts = [s.gt_ssc.clone() for s in data['data_samples']]
        logits = model(**data, mode='tensor')
        out = model(**data, mode='predict')
    assert logits.shape == (2, 20) + dims
    for i, s in enumerate(out):
        assert isinstance(s, SSCDataSample)
        assert s.pred_ssc.dtype == torch.uint8 and s.pred_ssc.shape == dims
        assert int(s.pred_ssc.max()) <= 19
        assert torch.equal(s.gt_ssc, gts[i])
        assert s.metainfo['token'] == f'08/{i:06d}'


def test_loss_options_and_ignore():
    torch.manual_seed(0)
    dims = (8, 8, 4)
    batch = make_batch(dims, 2, n=1)
    model = SemCityAE(num_states=2, num_train_queries=100, lovasz_weight=0)
    data = model.data_preprocessor(batch)
    assert set(model(**data, mode='loss')) == {'loss_ce'}
    # an all-ignored target: nothing is queried, the loss is finite
    data['data_samples'][0].gt_ssc = torch.full(dims, 255, dtype=torch.uint8)
    losses = SemCityAE(num_states=2)(**data, mode='loss')
    assert all(torch.isfinite(v) for v in losses.values())


def test_wrong_num_states_and_registry_train_step():
    model = build_in_scope(
        MODELS, dict(type='SemCityAE', num_states=3, num_train_queries=64))
    with pytest.raises(ValueError, match=r'num_states=21.*num_states=3'):
        model.data_preprocessor(make_batch((8, 8, 4), 21, n=1))
    batch = make_batch((8, 8, 4), 3, n=1)
    batch['inputs']['prior'][0][0, 0, 0] = 5
    with pytest.raises(ValueError, match='state id 5'):
        model.data_preprocessor(batch)
    with pytest.raises(ValueError, match='must be even'):
        model(dict(prior_index=torch.zeros(1, 7, 8, 4, dtype=torch.long)))
    wrapper = OptimWrapper(torch.optim.Adam(model.parameters(), lr=1e-3))
    before = model.backbone.encoder.embedding.weight.detach().clone()
    log = model.train_step(make_batch((8, 8, 4), 3), wrapper)
    assert torch.isfinite(log['loss'])
    assert not torch.equal(before, model.backbone.encoder.embedding.weight)


@pytest.mark.slow
def test_full_resolution_dense_predict(request, monkeypatch):
    """The (256, 256, 32) grid through the default encoder, planes and chunk
    (2**18 voxels: 8 chunks): ``mode='predict'`` (chunked argmax) equals the
    argmax of ``mode='tensor'`` (the full logits volume).

    The decoder MLP is narrowed (``mlp_hidden=16``; its width is not a
    resolution path, and at 256 wide it alone cost ~40 s of one CPU thread
    per pass; the full-width release model decodes the full grid in
    ``tests/test_tools/test_release_eval.py``). The planes and each chunk's
    logits are computed once, by the predict pass: the tensor pass must ask
    for the same prior and the same chunks in the same order, and assembles
    the volume from those logits."""
    run_slow(request)
    torch.manual_seed(0)
    model = SemCityAE(num_states=21, mlp_hidden=16).eval()
    data = model.data_preprocessor(
        make_batch((256, 256, 32), 21, n=1, with_gt=False))
    encode, decode = model.backbone.encode, model.backbone.decode
    encoded, decoded = [], []

    def encode_once(index):
        if encoded:
            assert torch.equal(index, encoded[0][0])
        else:
            encoded.append((index.clone(), encode(index)))
        return encoded[0][1]

    def decode_once(planes, query):
        assert all(map(torch.equal, planes, encoded[0][1]))  # batch of 1
        n = len(decoded)
        if n < 8:  # the predict pass
            decoded.append((query.clone(), decode(planes, query)))
            return decoded[-1][1]
        decoded.append(None)  # the tensor pass: the same chunk again
        assert torch.equal(query, decoded[n - 8][0])
        return decoded[n - 8][1]

    monkeypatch.setattr(model.backbone, 'encode', encode_once)
    monkeypatch.setattr(model.backbone, 'decode', decode_once)
    with torch.no_grad():
        out = model(**data, mode='predict')
        logits = model(data['inputs'], mode='tensor')
    assert len(encoded) == 1 and len(decoded) == 16
    assert [q.shape[1] for q, _ in decoded[:8]] == [2**18] * 8
    pred = out[0].pred_ssc
    assert pred.shape == (256, 256, 32) and pred.dtype == torch.uint8
    assert logits.shape == (1, model.num_classes, 256, 256, 32)
    # chunked argmax decoding == argmax of the full logits volume
    assert torch.equal(pred, logits[0].argmax(0).to(torch.uint8))
    assert int(pred.max()) < model.num_classes
    assert len(torch.unique(pred)) > 1  # not a constant grid
