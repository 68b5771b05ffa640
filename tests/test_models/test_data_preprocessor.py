"""SSCDataPreprocessor: collate shapes, one-hot values/dtype/device/order."""
import numpy as np
import pytest
import torch
from mmengine.dataset import default_collate, pseudo_collate

from sscp_plugin.models import SSCDataPreprocessor, one_hot_prior
from sscp_plugin.registry import MODELS, build_in_scope
from sscp_plugin.structures import SSCDataSample

DIMS = (8, 6, 4)


def _frames(num_states=21, n=2, seed=0, with_points=True):
    g = torch.Generator().manual_seed(seed)
    frames = []
    for i in range(n):
        prior = torch.randint(0, num_states, DIMS, generator=g).to(torch.uint8)
        gt = torch.randint(0, 20, DIMS, generator=g).to(torch.uint8)
        gt[0] = 255
        sample = SSCDataSample(
            metainfo=dict(
                num_states=num_states,
                token=f'00/{i:06d}',
                sequence='00',
                frame_id=f'{i:06d}'))
        sample.gt_ssc = gt
        inputs = dict(prior=prior)
        if with_points:
            inputs['points'] = torch.randn(5 + i, 4, generator=g)
        frames.append(dict(inputs=inputs, data_samples=sample))
    return frames


def test_one_hot_values_dtype_and_channel_order():
    frames = _frames()
    pre = SSCDataPreprocessor(one_hot=True, num_states=21)
    out = pre(pseudo_collate(frames))
    prior = out['inputs']['prior']
    index = torch.stack([f['inputs']['prior'] for f in frames])
    assert prior.dtype == torch.float32
    assert prior.shape == (2, 21) + DIMS
    assert prior.device == pre.device
    assert out['inputs']['prior_index'].dtype == torch.uint8
    assert torch.equal(out['inputs']['prior_index'], index)
    # channel s is exactly the indicator of state s
    for s in range(21):
        assert torch.equal(prior[:, s], (index == s).float()), s
    assert torch.all(prior.sum(1) == 1)
    # an explicit voxel: state 20 (UNKNOWN) at (3, 2, 1) of frame 1
    frames[1]['inputs']['prior'][3, 2, 1] = 20
    out = pre(pseudo_collate(frames))
    assert out['inputs']['prior'][1, :, 3, 2, 1].tolist() == [0.0] * 20 + [1.0]


def test_collate_variants_agree_and_samples_kept():
    frames = _frames(with_points=False)
    pre = SSCDataPreprocessor(num_states=21)
    a = pre(pseudo_collate(frames))
    b = pre(default_collate(frames))  # prior stacked already
    c = pre(frames)  # uncollated list
    d = pre(
        dict(
            inputs=[f['inputs'] for f in frames],
            data_samples=[f['data_samples'] for f in frames]))
    for other in (b, c, d):
        assert torch.equal(a['inputs']['prior'], other['inputs']['prior'])
    samples = a['data_samples']
    assert len(samples) == 2
    assert samples[1].metainfo['token'] == '00/000001'
    assert torch.equal(samples[0].gt_ssc, frames[0]['data_samples'].gt_ssc)
    assert samples[0].gt_ssc.device == pre.device


def test_points_and_index_mode():
    frames = _frames(num_states=3)
    pre = build_in_scope(MODELS,
                         dict(type='SSCDataPreprocessor', one_hot=False))
    out = pre(pseudo_collate(frames))
    assert out['inputs']['prior'].dtype == torch.uint8
    assert out['inputs']['prior'].shape == (2, ) + DIMS
    pts = out['inputs']['points']
    assert isinstance(pts, list) and [p.shape[0] for p in pts] == [5, 6]


def test_numpy_priors_accepted():
    # the numpy path must give exactly the tensor path's one-hot and index
    frames = _frames(num_states=3, with_points=False)
    pre = SSCDataPreprocessor()
    want = pre(pseudo_collate(frames))['inputs']
    for f in frames:
        f['inputs']['prior'] = f['inputs']['prior'].numpy()
    out = pre(pseudo_collate(frames))['inputs']
    assert out['prior'].shape == (2, 3) + DIMS
    assert out['prior'].dtype == want['prior'].dtype == torch.float32
    assert torch.equal(out['prior'], want['prior'])
    assert torch.equal(out['prior_index'], want['prior_index'])
    assert torch.equal(
        out['prior_index'],
        torch.from_numpy(np.stack([f['inputs']['prior'] for f in frames])))


def test_num_states_mismatch_is_a_clear_error():
    pre = SSCDataPreprocessor(num_states=21)
    with pytest.raises(ValueError) as err:
        pre(pseudo_collate(_frames(num_states=3)))
    msg = str(err.value)
    assert 'num_states=3' in msg and 'num_states=21' in msg
    assert 'model.num_states' in msg  # suggests the config fix


def test_other_bad_inputs():
    frames = _frames(num_states=3)
    # state id beyond num_states
    frames[1]['inputs']['prior'][0, 0, 0] = 7
    with pytest.raises(ValueError, match=r"00/000001.*state id 7"):
        SSCDataPreprocessor()(pseudo_collate(frames))
    # frames disagree
    mixed = _frames(num_states=3, n=1) + _frames(num_states=21, n=1)
    with pytest.raises(ValueError, match='disagree on num_states'):
        SSCDataPreprocessor()(pseudo_collate(mixed))
    # nobody knows num_states
    frames = _frames(num_states=3)
    for f in frames:
        f['data_samples'].set_metainfo(dict(num_states=None))
    with pytest.raises(ValueError, match='cannot tell the number'):
        SSCDataPreprocessor()(pseudo_collate(frames))
    assert SSCDataPreprocessor(num_states=3)(
        pseudo_collate(frames))['inputs']['prior'].shape[1] == 3
    # missing prior, priors of different shapes (the per-frame dtype and
    # rank are PackSSCInputs' contract, tested there)
    with pytest.raises(KeyError, match="no 'prior'"):
        SSCDataPreprocessor(num_states=3)(dict(inputs=dict(points=[None])))
    with pytest.raises(KeyError, match="sample 1 has no 'prior'"):
        SSCDataPreprocessor(num_states=3)(
            dict(
                inputs=dict(
                    prior=[torch.zeros(DIMS, dtype=torch.uint8), None])))
    with pytest.raises(ValueError, match='different shapes'):
        SSCDataPreprocessor(num_states=3)(
            dict(
                inputs=dict(prior=[
                    torch.zeros(DIMS, dtype=torch.uint8),
                    torch.zeros(2, 2, 2, dtype=torch.uint8)
                ])))


def test_one_hot_prior_function():
    p = torch.tensor(np.arange(6).reshape(1, 1, 2, 3) % 3, dtype=torch.uint8)
    oh = one_hot_prior(p, 3)
    assert oh.shape == (1, 3, 1, 2, 3)
    assert oh[0, :, 0, 1, 2].tolist() == [0.0, 0.0, 1.0]  # p = 5 % 3 = 2
    with pytest.raises(ValueError, match=r'\[0, 2\].*num_states=2'):
        one_hot_prior(p, 2)


@pytest.mark.skipif(not torch.cuda.is_available(), reason='needs a GPU')
def test_moves_to_cuda():
    pre = SSCDataPreprocessor(num_states=21).cuda()
    out = pre(pseudo_collate(_frames()))
    assert out['inputs']['prior'].is_cuda
    assert out['inputs']['prior_index'].is_cuda
    assert out['data_samples'][0].gt_ssc.is_cuda
    assert all(p.is_cuda for p in out['inputs']['points'])


def test_model_builds_its_preprocessor_under_a_foreign_default_scope():
    from mmengine.registry import DefaultScope

    from sscp_plugin.models import LMSCNetSS, SSCDataPreprocessor
    with DefaultScope.overwrite_default_scope('mmengine'):
        model = LMSCNetSS(num_states=2)
    assert isinstance(model.data_preprocessor, SSCDataPreprocessor)
