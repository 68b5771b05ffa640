"""SemCityAE with the SSC-Priors release's options against the official code.

The expected numbers are the official code's (``tests/release_checkpoints``
lists the fixtures): its parameter count and state-dict layout, its logits on
real frame 00/000000 for the rule-based and the seed-0 weights, its training
queries and losses on that frame.
"""
import hashlib
import os.path as osp

import numpy as np
import pytest
import torch

from sscp_plugin.models import SemCityAE
from sscp_plugin.models.losses import lovasz_softmax_flat
from sscp_plugin.models.semcity_ae.backbone import normalize_voxel_coords
from sscp_plugin.models.semcity_ae.release import (
    RELEASE_MODEL_OPTIONS, release_class_weights,
    release_to_semcity_state_dict, sample_release_queries)
from sscp_plugin.structures import SSCDataSample
from tests.release_checkpoints import (logits_fixture, official_layout,
                                       real_release_prior, real_release_target,
                                       rule_weights, train_step_fixture)
from .._helpers import n_params, run_slow

DIMS = (256, 256, 32)


def _release_model(**kw) -> SemCityAE:
    return SemCityAE(**dict(RELEASE_MODEL_OPTIONS, **kw))


def test_parameters_and_keys_are_the_official_ones():
    layout = official_layout()
    model = _release_model()
    assert n_params(model) == layout['num_params'] == 824_468
    official = {name: tuple(shape) for name, shape in layout['keys']}
    assert len(official) == 39
    ours = release_to_semcity_state_dict(rule_weights(layout['keys']), model)
    own = model.state_dict()
    assert list(ours) == list(own)  # every key of ours filled, in order
    assert {k: tuple(v.shape) for k, v in ours.items()} == \
        {k: tuple(v.shape) for k, v in own.items()}
    assert sum(v.numel() for v in ours.values()) == sum(
        int(np.prod(s)) for s in official.values())
    # the defaults stay ours: no scene_head, voxel-centre queries
    default = SemCityAE(num_states=21)
    assert n_params(default) == 805_252
    assert default.backbone.encoder.scene_head is None
    assert default.query_coords == 'voxel_centre'
    assert default.train_queries == 'semcity'


def test_release_query_coordinates():
    coords = torch.tensor([[0, 0, 0], [255, 128, 31], [1, 2, 3]])
    q = normalize_voxel_coords(coords, DIMS, 'release')
    want = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 2 * 128 / 255 - 1, 1.0],
                         [2 / 255 - 1, 4 / 255 - 1, 6 / 31 - 1]])
    assert torch.allclose(q, want, atol=1e-7)
    assert float(q.abs().max()) <= 1.0
    centre = normalize_voxel_coords(coords, DIMS)
    assert float(centre[0, 0]) == pytest.approx(-1 + 1 / 256)
    with pytest.raises(ValueError, match='every dim >= 2'):
        normalize_voxel_coords(coords[:1], (4, 4, 1), 'release')
    with pytest.raises(ValueError, match='convention must be one of'):
        normalize_voxel_coords(coords, DIMS, 'corner')
    with pytest.raises(ValueError, match='query_coords must be one of'):
        SemCityAE(num_states=21, query_coords='corner')
    with pytest.raises(ValueError, match='train_queries must be one of'):
        SemCityAE(num_states=21, train_queries='all')


def test_release_class_weights_are_train_pys():
    want = np.float32(train_step_fixture()['ce_weights'])
    assert release_class_weights()[0] == 7.0
    np.testing.assert_array_equal(np.float32(release_class_weights()), want)
    model = _release_model()
    np.testing.assert_array_equal(model.class_weight.numpy(), want)
    with pytest.raises(ValueError, match='20 weights'):
        SemCityAE(
            num_states=21, num_classes=5, class_weights='ssc_priors_release')


def _small_target(seed=0, dims=(8, 6, 4)):
    g = torch.Generator().manual_seed(seed)
    t = torch.zeros(dims, dtype=torch.uint8)
    r = torch.rand(dims, generator=g)
    t[r < 0.3] = torch.randint(
        1, 20, (int((r < 0.3).sum()), ), generator=g).to(torch.uint8)
    t[r > 0.8] = 255
    return t


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_release_queries_order_and_draws():
    """Class voxels in one randperm's order, then a randperm of the empty
    ones cut to the cap, then a randperm of the 255 ones: three draws from
    the global RNG in that order (data/query.py)."""
    t = _small_target()
    occ = torch.nonzero((t > 0) & (t < 20))
    empty = torch.nonzero(t == 0)
    ignored = torch.nonzero(t == 255)
    cap = len(occ) + 10
    torch.manual_seed(7)
    want = torch.cat([
        occ[torch.randperm(len(occ))], empty[torch.randperm(len(empty))[:10]],
        ignored[torch.randperm(len(ignored))]
    ])
    torch.manual_seed(7)
    coords, labels, n = sample_release_queries(t, cap)
    assert torch.equal(coords, want)
    assert n == len(want) == cap + len(ignored)
    x, y, z = coords.unbind(1)
    assert torch.equal(labels, t[x, y, z].long())
    assert len({tuple(c) for c in coords.tolist()}) == n  # distinct
    # a private generator leaves the global RNG alone
    state = torch.get_rng_state()
    a, _, _ = sample_release_queries(t, cap, generator=_gen(1))
    assert torch.equal(torch.get_rng_state(), state)
    b, _, _ = sample_release_queries(t, cap, generator=_gen(1))
    assert torch.equal(a, b)
    # class voxels beyond the cap are all kept, no empty one is drawn
    coords, labels, _ = sample_release_queries(t, 3)
    assert int((labels == 0).sum()) == 0
    assert int(((labels > 0) & (labels < 20)).sum()) == len(occ)
    # None: every voxel
    assert sample_release_queries(t, None)[2] == t.numel()
    with pytest.raises(ValueError, match='labels \\[20\\]'):
        sample_release_queries(torch.full((2, 2, 2), 20, dtype=torch.uint8))
    with pytest.raises(ValueError, match='max_queries'):
        sample_release_queries(t, 0)


def _dense_release_losses(frames, dims, weights):
    """train.py's ``compute_loss`` written out on dense grids: CE over the
    queries (255 ignored), Lovász over every voxel of every frame, the
    non-queried ones label 0 with all-zero probabilities, 255 dropped.

    Args:
        frames: ``(coords, labels, logits)`` per frame.
        dims: Grid dims.
        weights: CE class weights.
    """
    logits = torch.cat([f[2] for f in frames])
    labels = torch.cat([f[1] for f in frames])
    ce = torch.nn.functional.cross_entropy(
        logits, labels, weight=weights, ignore_index=255)
    flat_p, flat_l = [], []
    for coords, labels, logits in frames:
        probs = torch.zeros(*dims, logits.shape[1])
        grid = torch.zeros(dims, dtype=torch.long)
        x, y, z = coords.unbind(1)
        probs[x, y, z] = torch.softmax(logits, 1)
        grid[x, y, z] = labels
        flat_p.append(probs.reshape(-1, logits.shape[1]))
        flat_l.append(grid.reshape(-1))
    flat_p, flat_l = torch.cat(flat_p), torch.cat(flat_l)
    keep = flat_l != 255
    return ce, lovasz_softmax_flat(flat_p[keep], flat_l[keep])


@pytest.mark.parametrize('cap', [30, 1000])
def test_release_loss_equals_the_dense_grid_loss(cap):
    """Our loss without the dense grid equals the release's: the queried
    255 voxels count as queried (not as virtual empties); a model that
    counted them as unqueried empties would differ here."""
    torch.manual_seed(0)
    dims = (8, 6, 4)
    model = _release_model(num_train_queries=cap)
    targets = [_small_target(1, dims), _small_target(2, dims)]
    prior = torch.randint(0, 21, (2, ) + dims)
    samples = []
    for t in targets:
        s = SSCDataSample(metainfo=dict(num_states=21))
        s.gt_ssc = t
        samples.append(s)
    torch.manual_seed(3)
    losses = model.loss(dict(prior_index=prior), samples)
    torch.manual_seed(3)  # the same draws, decoded here
    planes = model.backbone.encode(prior)
    frames = []
    for b, t in enumerate(targets):
        coords, labels, _ = sample_release_queries(t, cap)
        assert int((labels == 255).sum()) > 0
        query = normalize_voxel_coords(coords, dims, 'release')[None]
        frames.append(
            (coords, labels,
             model.backbone.decode(tuple(p[b:b + 1] for p in planes),
                                   query)[0]))
    ce, lovasz = _dense_release_losses(frames, dims, model.class_weight)
    assert losses['loss_ce'].item() == pytest.approx(ce.item(), abs=1e-6)
    assert losses['loss_lovasz'].item() == pytest.approx(
        lovasz.item(), abs=1e-6)


# --------------------------------------------------------------------------- #
# the real frame 00/000000 (the fixtures' input)
@pytest.fixture(scope='module')
def real_prior(real_root):
    return torch.from_numpy(real_release_prior(real_root)).long()


def test_rule_weights_give_the_official_logits(real_prior):
    """~4 s: the rule-based release checkpoint's weights, loaded strictly,
    give the official logits at the fixture's 512 voxels (fp32, CPU)."""
    fix = logits_fixture()
    model = _release_model().eval()
    model.load_state_dict(
        release_to_semcity_state_dict(rule_weights(), model), strict=True)
    coords = torch.from_numpy(fix['coords'].astype(np.int64))
    query = normalize_voxel_coords(coords, DIMS, model.query_coords)[None]
    with torch.no_grad():
        logits = model.backbone(real_prior[None], query)[0]
    diff = float((logits - torch.from_numpy(fix['logits_rule'])).abs().max())
    assert diff <= 1e-5, diff


def test_seed0_initialisation_gives_the_official_logits(real_prior):
    """~4 s: ``torch.manual_seed(0)`` then the model draws the release's
    initial weights (its layers are built in the release's order)."""
    fix = logits_fixture()
    torch.manual_seed(0)
    model = _release_model().eval()
    coords = torch.from_numpy(fix['coords'].astype(np.int64))
    query = normalize_voxel_coords(coords, DIMS, model.query_coords)[None]
    with torch.no_grad():
        logits = model.backbone(real_prior[None], query)[0]
    diff = float((logits - torch.from_numpy(fix['logits_seed0'])).abs().max())
    assert diff <= 1e-5, diff


def _sha(a: torch.Tensor) -> str:
    return hashlib.sha256(
        np.ascontiguousarray(a.numpy().astype(
            np.int64)).tobytes()).hexdigest()


@pytest.fixture(scope='module')
def real_target(real_root):
    return torch.from_numpy(real_release_target(real_root))


def test_release_queries_of_the_real_frame_are_the_official_ones(real_target):
    fix = train_step_fixture()
    values, counts = np.unique(real_target.numpy(), return_counts=True)
    assert {
        str(v): int(c)
        for v, c in zip(values, counts)
    } == fix['target_counts']
    torch.manual_seed(fix['seed_before_get_query'])
    coords, labels, n = sample_release_queries(real_target)
    assert n == fix['num_queries']
    assert _sha(coords) == fix['query_coords_sha256']
    assert _sha(labels) == fix['query_labels_sha256']


@pytest.mark.slow
def test_one_training_step_gives_the_official_losses(request, real_prior,
                                                     real_target):
    """~60 s, ~14 GB: the official step (rule-based weights, seed 123 before
    the queries, fp32): loss_ce, loss_lovasz and the gradient norm."""
    run_slow(request)
    fix = train_step_fixture()
    # the model of the official-recipe config, as tools/train.py builds it
    from mmengine.config import Config

    from sscp_plugin.registry import MODELS
    cfg = Config.fromfile(
        osp.join(
            osp.dirname(
                osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))),
            'configs', 'semcity-ae',
            'semcity-ae_official-sem-wi-vis-dense_1xb1-50e_semantickitti.py'))
    model = MODELS.build(cfg.model).train()
    model.load_state_dict(
        release_to_semcity_state_dict(rule_weights(), model), strict=True)
    sample = SSCDataSample(metainfo=dict(num_states=21))
    sample.gt_ssc = real_target
    torch.manual_seed(fix['seed_before_get_query'])
    losses = model.loss(dict(prior_index=real_prior[None]), [sample])
    ce, lovasz = losses['loss_ce'].item(), losses['loss_lovasz'].item()
    assert abs(ce - float(fix['loss_ce'])) <= 1e-5, ce
    assert abs(lovasz - float(fix['loss_lovasz'])) <= 1e-5, lovasz
    (losses['loss_ce'] + losses['loss_lovasz']).backward()
    norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0))
    assert norm == pytest.approx(float(fix['grad_norm']), rel=1e-5)
