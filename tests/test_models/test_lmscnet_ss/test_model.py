"""LMSCNet-SS wrapper: parameter counts, input layout, loss/predict/tensor."""
import pytest
import torch
from mmengine.optim import OptimWrapper

from sscp_plugin.models import LMSCNetSS, SSCDataPreprocessor, prior_to_bev
from sscp_plugin.registry import MODELS, build_in_scope
from sscp_plugin.structures import SSCDataSample
from .._helpers import make_batch, n_params, run_slow

ANCHORS = {2: 348_044, 21: 532_364}  # method_and_backbones.md §3.1


@pytest.mark.parametrize('num_states', [2, 21])
def test_parameter_counts(num_states):
    n = n_params(LMSCNetSS(num_states=num_states))
    assert abs(n - ANCHORS[num_states]) <= 0.01 * ANCHORS[num_states]
    assert n == ANCHORS[num_states]  # exact layer-by-layer count


def test_first_conv_width_follows_num_states():
    for s, cin in ((2, 32), (3, 96), (21, 672)):
        conv = LMSCNetSS(num_states=s).backbone.enc1[0]
        assert conv.in_channels == cin
    # 2 states, both channels fed: only the first conv grows (+32*32*9).
    full = LMSCNetSS(num_states=2, binary_baseline=False)
    assert full.backbone.enc1[0].in_channels == 64
    assert n_params(full) - ANCHORS[2] == 32 * 32 * 9


def test_bev_channel_order_is_z_major():
    s, dims = 3, (4, 6, 5)
    oh = torch.zeros((1, s) + dims)
    oh[0, 1, 2, 3, 4] = 1.0  # state 1 at x=2, y=3, z=4
    oh[0, 2, 0, 5, 0] = 1.0  # state 2 at x=0, y=5, z=0
    bev = prior_to_bev(oh)
    assert bev.shape == (1, 5 * s, 4, 6)
    hot = torch.nonzero(bev[0]).tolist()
    assert sorted(hot) == sorted([[4 * s + 1, 2, 3], [0 * s + 2, 0, 5]])
    # the wrapper uses exactly this layout for its first conv
    model = LMSCNetSS(num_states=3, height=8)
    idx = torch.full((1, 8, 8, 8), 2, dtype=torch.uint8)
    idx[0, 1, 2, 7] = 0
    x = model._bev_input(dict(prior_index=idx))
    assert x.shape == (1, 24, 8, 8)
    assert x[0, 7 * 3 + 0, 1, 2] == 1 and x[0, 7 * 3 + 2, 1, 2] == 0
    # baseline: only the OCCUPIED channel (state 0), one per height bin
    base = LMSCNetSS(num_states=2, height=8)
    x = base._bev_input(dict(prior_index=(idx == 2).to(torch.uint8)))
    assert x.shape == (1, 8, 8, 8)
    assert x[0, 7, 1, 2] == 1 and x.sum() == 1


def test_wrong_num_states_is_a_clear_error():
    model = LMSCNetSS(num_states=21, height=16)
    batch = make_batch((16, 16, 16), num_states=3, n=1)
    with pytest.raises(ValueError, match=r'num_states=3.*num_states=21'):
        model.data_preprocessor(batch)
    with pytest.raises(ValueError, match='data_preprocessor.num_states=3'):
        LMSCNetSS(
            num_states=21,
            data_preprocessor=dict(type='SSCDataPreprocessor', num_states=3))
    with pytest.raises(ValueError, match='num_states must be an int'):
        LMSCNetSS(num_states=1)
    # a state id beyond num_states: rejected where the data enters
    batch = make_batch((16, 16, 16), num_states=21, n=1)
    batch['inputs']['prior'][0][0, 0, 0] = 21
    with pytest.raises(ValueError, match='state id 21 but num_states=21'):
        model.data_preprocessor(batch)
    # grid height the network was not built for
    with pytest.raises(ValueError, match='model.height'):
        model(dict(prior_index=torch.zeros(1, 16, 16, 32, dtype=torch.uint8)))


@pytest.mark.parametrize('num_states,dims,height', [(21, (16, 16, 32), 32),
                                                    (2, (16, 24, 16), 16),
                                                    (3, (24, 16, 8), 8)])
def test_loss_predict_tensor_reduced_grid(num_states, dims, height):
    torch.manual_seed(0)
    model = LMSCNetSS(num_states=num_states, height=height)
    data = model.data_preprocessor(make_batch(dims, num_states))
    # tensor
    logits = model(**data, mode='tensor')
    assert logits.shape == (2, 20) + dims
    # loss + backward
    losses = model(**data, mode='loss')
    assert set(losses) == {'loss_ce'}
    assert torch.isfinite(losses['loss_ce'])
    losses['loss_ce'].backward()
    first = model.backbone.enc1[0].weight.grad
    assert first is not None and first.abs().sum() > 0
    assert model.backbone.head.conv_classes.weight.grad.abs().sum() > 0
    # loss equals the weighted CE of the tensor-mode logits
    gt = torch.stack([s.gt_ssc for s in data['data_samples']]).long()
    ref = torch.nn.functional.cross_entropy(
        logits, gt, weight=model.class_weight, ignore_index=255)
    assert float(losses['loss_ce'].detach()) == pytest.approx(
        float(ref.detach()), rel=1e-5)
    # predict
    model.eval()
    with torch.no_grad():
        ref_logits = model(**data, mode='tensor')
        gts = [s.gt_ssc.clone() for s in data['data_samples']]
        out = model(**data, mode='predict')
    assert len(out) == 2 and all(isinstance(s, SSCDataSample) for s in out)
    for i, s in enumerate(out):
        assert s.pred_ssc.dtype == torch.uint8 and s.pred_ssc.shape == dims
        assert int(s.pred_ssc.max()) <= 19
        assert torch.equal(s.pred_ssc, ref_logits[i].argmax(0).to(torch.uint8))
        assert torch.equal(s.gt_ssc, gts[i])
        assert s.metainfo['token'] == f'08/{i:06d}'


def test_predict_without_samples_and_loss_without_gt():
    model = LMSCNetSS(num_states=2, height=8).eval()
    data = model.data_preprocessor(
        make_batch((8, 8, 8), 2, n=1, with_gt=False))
    with torch.no_grad():
        out = model(data['inputs'], None, mode='predict')
    assert out[0].pred_ssc.shape == (8, 8, 8)
    with pytest.raises(KeyError, match='has no gt_ssc'):
        model(**data, mode='loss')
    with pytest.raises(ValueError, match="mode must be"):
        model(**data, mode='nope')


def test_registry_and_train_step():
    torch.manual_seed(0)
    model = build_in_scope(MODELS,
                           dict(type='LMSCNetSS', num_states=3, height=8))
    assert isinstance(model.data_preprocessor, SSCDataPreprocessor)
    assert model.data_preprocessor.one_hot and \
        model.data_preprocessor.num_states == 3
    wrapper = OptimWrapper(torch.optim.Adam(model.parameters(), lr=1e-3))
    before = model.backbone.enc1[0].weight.detach().clone()
    log = model.train_step(make_batch((16, 16, 8), 3), wrapper)
    assert 'loss' in log and torch.isfinite(log['loss'])
    assert not torch.equal(before, model.backbone.enc1[0].weight)
    preds = model.val_step(make_batch((16, 16, 8), 3))
    assert preds[0].pred_ssc.dtype == torch.uint8


def test_full_resolution_forward():
    """One (256, 256, 32) forward, 21 states (~2-3 s on 2 CPU cores)."""
    model = LMSCNetSS(num_states=21).eval()
    data = model.data_preprocessor(
        make_batch((256, 256, 32), 21, n=1, with_gt=False))
    # Record the logits of the predict pass itself ('tensor' mode returns
    # the same _forward): one full-resolution forward instead of two.
    seen = []
    forward = model._forward
    model._forward = lambda inputs: seen.append(forward(inputs)) or seen[-1]
    with torch.no_grad():
        out = model(**data, mode='predict')
    assert len(seen) == 1
    logits = seen[0]
    pred = out[0].pred_ssc
    assert pred.shape == (256, 256, 32) and pred.dtype == torch.uint8
    assert logits.shape == (1, model.num_classes, 256, 256, 32)
    # the labels are the logits' argmax, in the class range
    assert torch.equal(pred, logits[0].argmax(0).to(torch.uint8))
    assert int(pred.max()) < model.num_classes


@pytest.mark.slow
def test_full_resolution_forward_backward(request):
    run_slow(request)
    model = LMSCNetSS(num_states=21)
    data = model.data_preprocessor(make_batch((256, 256, 32), 21, n=1))
    model(**data, mode='loss')['loss_ce'].backward()
    assert model.backbone.enc1[0].weight.grad.abs().sum() > 0


@pytest.mark.parametrize('num_states,unknown', [(21, 20), (3, 2)])
def test_unknown_is_fed_as_the_zero_vector(num_states, unknown):
    torch.manual_seed(0)
    model = LMSCNetSS(
        num_states=num_states, height=8, unknown_as_zero=True).eval()
    assert model.unknown_as_zero and not model.shared_occupancy
    index = torch.randint(0, num_states, (1, 8, 8, 8))
    bev = model._bev_input(dict(prior_index=index))
    z, state = 8, num_states
    bev = bev.view(1, z, state, 8, 8)  # channel = z * S + state
    assert not bev[:, :, unknown].any()
    # every other state stays one-hot where it occurs
    expected = torch.zeros(1, z, state, 8, 8)
    for s in range(state):
        if s != unknown:
            expected[0, :, s] = (index[0] == s).permute(2, 0, 1).float()
    assert torch.equal(bev, expected)
    literal = LMSCNetSS(num_states=num_states, height=8)  # the default
    assert not literal.unknown_as_zero and not literal.shared_occupancy
    full = literal._bev_input(dict(prior_index=index)).view(1, z, state, 8, 8)
    assert torch.equal(full.sum(2), torch.ones(1, z, 8, 8))
    # the paper's literal one-hot: UNKNOWN's own channel is 1 where it occurs
    assert torch.equal(full[:, :, unknown],
                       (index == unknown).permute(0, 3, 1, 2).float())
    # same parameter count either way (the published first-conv width)
    assert n_params(model) == n_params(literal)


def test_reference_coding_ignores_the_unknown_weights():
    torch.manual_seed(0)
    model = LMSCNetSS(num_states=21, height=8, unknown_as_zero=True).eval()
    index = torch.randint(0, 21, (1, 8, 8, 8))
    with torch.no_grad():
        before = model(dict(prior_index=index))
        w = model.backbone.enc1[0].weight.view(8, 8, 21, 3, 3)
        w[:, :, 20] += 1.0  # the UNKNOWN slice
        after = model(dict(prior_index=index))
        w[:, :, 19] += 1.0  # the EMPTY slice does matter
        moved = model(dict(prior_index=index))
    assert torch.equal(before, after)
    assert not torch.allclose(after, moved)


def test_shared_occupancy_coding():
    """The UNKNOWN slot carries "occupied by any class"; the rest stays
    one-hot; UNKNOWN voxels are all zeros (an option, with semantics)."""
    torch.manual_seed(0)
    model = LMSCNetSS(
        num_states=21, height=8, unknown_as_zero=True,
        shared_occupancy=True).eval()
    assert model.shared_occupancy
    index = torch.randint(0, 21, (1, 8, 8, 8))
    bev = model._bev_input(dict(prior_index=index)).view(1, 8, 21, 8, 8)
    zyx = index[0].permute(2, 0, 1)  # [z, x, y], as the BEV channels
    for s in range(20):  # classes 0..18 and EMPTY (19): one-hot
        assert torch.equal(bev[0, :, s], (zyx == s).float())
    assert torch.equal(bev[0, :, 20], (zyx < 19).float())  # any class
    assert not bev[0].permute(1, 0, 2, 3)[:, zyx == 20].any()  # UNKNOWN: 0
    # no semantics, no change: visibility-only and the baseline
    for states in (3, 2):
        assert not LMSCNetSS(
            num_states=states,
            height=8,
            unknown_as_zero=True,
            shared_occupancy=True).shared_occupancy
    assert not LMSCNetSS(
        num_states=21, height=8, shared_occupancy=True).shared_occupancy
    assert n_params(model) == n_params(LMSCNetSS(num_states=21, height=8))


def test_shared_occupancy_is_a_reparametrisation():
    """Same function family: a shared-occupancy model with first-conv
    weights W equals a reference-coding model whose class weights are
    W_c + W_occ (and whose UNKNOWN weights are irrelevant)."""
    torch.manual_seed(0)
    shared = LMSCNetSS(
        num_states=21, height=8, unknown_as_zero=True,
        shared_occupancy=True).eval()
    ref = LMSCNetSS(num_states=21, height=8, unknown_as_zero=True).eval()
    ref.load_state_dict(shared.state_dict())
    with torch.no_grad():
        w = ref.backbone.enc1[0].weight.view(8, 8, 21, 3, 3)
        w[:, :, :19] += w[:, :, 20:21].clone()
        w[:, :, 20] = 123.0  # multiplies zeros under reference coding
        index = torch.randint(0, 21, (2, 8, 8, 8))
        a = shared(dict(prior_index=index))
        b = ref(dict(prior_index=index))
    torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
