"""WaffleIron-48-256: the official state-dict layout and checkpoint loading.

The expected table below is written from the official code
(valeoai/WaffleIron ``waffleiron/{segmenter,embedding,backbone}.py`` and
``configs/WaffleIron-48-256__kitti.yaml``), not generated from ours:

* ``Segmenter`` builds ``embed`` (``Embedding(5, 256)``), then
  ``waffleiron`` (``WaffleIron(256, 48, grids, 0.2)``), then ``classif``
  (``Conv1d(256, 19, 1)``);
* ``Embedding``: ``norm`` BatchNorm1d(5); ``conv1`` Conv1d(5, 256, 1);
  ``conv2`` = Sequential(BatchNorm2d(5), Conv2d(5, 256, 1, bias=False),
  BatchNorm2d(256), ReLU, Conv2d(256, 256, 1, bias=False)) -- indices 0, 1,
  2, 4 carry state; ``final`` Conv1d(512, 256, 1);
* ``WaffleIron`` builds the ModuleList ``channel_mix`` (48 x ``ChannelMix``)
  before ``spatial_mix`` (48 x ``SpatialMix``), so all channel-mix keys come
  first;
* ``ChannelMix``: ``norm`` BatchNorm1d(256), ``mlp`` = (Conv1d(256, 256, 1),
  ReLU, Conv1d(256, 256, 1)), ``scale`` Conv1d(256, 256, 1, bias=False,
  groups=256) -> weight [256, 1, 1];
* ``SpatialMix``: ``norm`` BatchNorm1d(256), ``ffn`` = (Conv2d(256, 256, 3,
  padding=1, groups=256), ReLU, Conv2d(same)) -> weights [256, 1, 3, 3],
  ``scale`` as above. DropPath has no state.
"""
import os.path as osp

import numpy as np
import pytest
import torch

from sscp_plugin.models import WaffleIronSegmentor, load_official_checkpoint
from sscp_plugin.registry import MODELS, build_in_scope


def _bn(prefix, c):
    """The five entries of a BatchNorm of ``c`` channels."""
    return [
        (f'{prefix}.weight', (c, )),
        (f'{prefix}.bias', (c, )),
        (f'{prefix}.running_mean', (c, )),
        (f'{prefix}.running_var', (c, )),
        (f'{prefix}.num_batches_tracked', ()),
    ]


EMBED = [
    ('embed.norm.weight', (5, )),
    ('embed.norm.bias', (5, )),
    ('embed.norm.running_mean', (5, )),
    ('embed.norm.running_var', (5, )),
    ('embed.norm.num_batches_tracked', ()),
    ('embed.conv1.weight', (256, 5, 1)),
    ('embed.conv1.bias', (256, )),
    ('embed.conv2.0.weight', (5, )),
    ('embed.conv2.0.bias', (5, )),
    ('embed.conv2.0.running_mean', (5, )),
    ('embed.conv2.0.running_var', (5, )),
    ('embed.conv2.0.num_batches_tracked', ()),
    ('embed.conv2.1.weight', (256, 5, 1, 1)),
    ('embed.conv2.2.weight', (256, )),
    ('embed.conv2.2.bias', (256, )),
    ('embed.conv2.2.running_mean', (256, )),
    ('embed.conv2.2.running_var', (256, )),
    ('embed.conv2.2.num_batches_tracked', ()),
    ('embed.conv2.4.weight', (256, 256, 1, 1)),
    ('embed.final.weight', (256, 512, 1)),
    ('embed.final.bias', (256, )),
]


def channel_mix_keys(layer):
    p = f'waffleiron.channel_mix.{layer}'
    return [
        (f'{p}.norm.weight', (256, )),
        (f'{p}.norm.bias', (256, )),
        (f'{p}.norm.running_mean', (256, )),
        (f'{p}.norm.running_var', (256, )),
        (f'{p}.norm.num_batches_tracked', ()),
        (f'{p}.mlp.0.weight', (256, 256, 1)),
        (f'{p}.mlp.0.bias', (256, )),
        (f'{p}.mlp.2.weight', (256, 256, 1)),
        (f'{p}.mlp.2.bias', (256, )),
        (f'{p}.scale.weight', (256, 1, 1)),
    ]


def spatial_mix_keys(layer):
    p = f'waffleiron.spatial_mix.{layer}'
    return [
        (f'{p}.norm.weight', (256, )),
        (f'{p}.norm.bias', (256, )),
        (f'{p}.norm.running_mean', (256, )),
        (f'{p}.norm.running_var', (256, )),
        (f'{p}.norm.num_batches_tracked', ()),
        (f'{p}.ffn.0.weight', (256, 1, 3, 3)),
        (f'{p}.ffn.0.bias', (256, )),
        (f'{p}.ffn.2.weight', (256, 1, 3, 3)),
        (f'{p}.ffn.2.bias', (256, )),
        (f'{p}.scale.weight', (256, 1, 1)),
    ]


CLASSIF = [
    ('classif.weight', (19, 256, 1)),
    ('classif.bias', (19, )),
]

EXPECTED_48_256 = (
    EMBED + [kv for layer in range(48) for kv in channel_mix_keys(layer)] +
    [kv for layer in range(48) for kv in spatial_mix_keys(layer)] + CLASSIF)


@pytest.fixture(scope='module')
def kitti_model():
    return WaffleIronSegmentor()  # the defaults are the 48-256 KITTI config


def test_48_256_state_dict_matches_official_table(kitti_model):
    got = [(k, tuple(v.shape)) for k, v in kitti_model.state_dict().items()]
    assert len(got) == len(EXPECTED_48_256) == 21 + 48 * 10 * 2 + 2
    assert got == EXPECTED_48_256  # names, shapes and order


def test_48_256_parameter_count(kitti_model):
    # from the table: embedding 200,212; per layer 132,352 (channel mix) +
    # 5,888 (spatial mix); head 4,883 -> 6,840,615 (the paper's 6.8 M)
    per_layer = (512 + 2 * (256 * 256 + 256) + 256) + \
        (512 + 2 * (256 * 9 + 256) + 256)
    embed = 10 + (256 * 5 + 256) + 10 + 256 * 5 + 512 + 256 * 256 + \
        (256 * 512 + 256)
    assert embed == 200_212 and per_layer == 138_240
    expected = embed + 48 * per_layer + (19 * 256 + 19)
    assert expected == 6_840_615
    assert sum(p.numel() for p in kitti_model.parameters()) == expected


def test_kitti_defaults_and_registry():
    m = build_in_scope(MODELS, dict(type='WaffleIronSegmentor', depth=2))
    assert isinstance(m, WaffleIronSegmentor)
    assert m.grids_size == [(250, 250), (250, 12), (250, 12)]
    assert m.dim_proj == [2, 1, 0]
    assert m.fov_xyz == [[-50, -50, -3], [50, 50, 2]]
    assert m.input_feat == ('intensity', 'xyz', 'radius')
    assert (m.num_neighbors, m.voxel_size, m.num_classes) == (16, 0.1, 19)
    assert m.waffleiron.channel_mix[0].drop_path.drop_prob == 0.2
    # plane of layer l is l mod 3
    assert [s.grid_shape for s in m.waffleiron.spatial_mix] == \
        [(250, 250), (250, 12)]


def _random_state(model, seed):
    g = torch.Generator().manual_seed(seed)
    return {
        k: (torch.randn(v.shape, generator=g)
            if v.is_floating_point() else torch.full_like(v, 7))
        for k, v in model.state_dict().items()
    }


def _small(**kw):
    return WaffleIronSegmentor(nb_channels=8, depth=2, **kw)


@pytest.mark.parametrize('prefix', ['', 'module.'])
@pytest.mark.parametrize('as_file', [False, True])
def test_strict_load_official_layout(tmp_path, prefix, as_file):
    src = _small()
    state = _random_state(src, 0)
    ckpt = {
        'epoch': 44,
        'net': {
            prefix + k: v
            for k, v in state.items()
        },
        'optim': None,
        'best_miou': np.float64(61.3),  # numpy scalar, as the trainer's
    }
    if as_file:
        path = osp.join(tmp_path, 'ckpt_last.pth')
        torch.save(ckpt, path)
        ckpt = path
    dst = _small()
    out = load_official_checkpoint(dst, ckpt, strict=True)
    assert out == dict(missing_keys=[], unexpected_keys=[])
    for k, v in dst.state_dict().items():
        assert torch.equal(v, state[k]), k


def test_48_256_module_prefixed_checkpoint_loads(kitti_model):
    state = _random_state(kitti_model, 1)
    other = WaffleIronSegmentor()
    load_official_checkpoint(
        other, {'net': {
            'module.' + k: v
            for k, v in state.items()
        }})
    assert torch.equal(other.state_dict()['classif.weight'],
                       state['classif.weight'])
    assert torch.equal(
        other.state_dict()['waffleiron.spatial_mix.47.ffn.2.weight'],
        state['waffleiron.spatial_mix.47.ffn.2.weight'])


def test_bare_state_dict_loads():
    src = _small()
    state = _random_state(src, 2)
    dst = _small()
    load_official_checkpoint(dst, state)
    assert torch.equal(dst.classif.bias, state['classif.bias'])


def test_depth_mismatch_names_file_and_keys(tmp_path):
    path = osp.join(tmp_path, 'deeper.pth')
    deeper = WaffleIronSegmentor(nb_channels=8, depth=3)
    torch.save({'net': deeper.state_dict()}, path)
    with pytest.raises(ValueError) as err:
        load_official_checkpoint(_small(), path)
    msg = str(err.value)
    assert path in msg
    assert 'depth=2' in msg
    assert 'unexpected keys' in msg
    assert 'waffleiron.channel_mix.2.norm.weight' in msg
    # non-strict: the extra layer is reported, the rest loads
    dst = _small()
    out = load_official_checkpoint(dst, path, strict=False)
    assert 'waffleiron.spatial_mix.2.scale.weight' in out['unexpected_keys']
    assert out['missing_keys'] == []
    assert torch.equal(dst.classif.weight, deeper.classif.weight)


def test_width_mismatch_names_shapes(tmp_path):
    path = osp.join(tmp_path, 'wider.pth')
    torch.save(
        {'net': WaffleIronSegmentor(nb_channels=16, depth=2).state_dict()},
        path)
    for strict in (True, False):  # shapes must match in any case
        with pytest.raises(ValueError) as err:
            load_official_checkpoint(_small(), path, strict=strict)
        msg = str(err.value)
        assert path in msg and 'shape mismatches' in msg
        assert 'embed.conv1.weight: checkpoint (16, 5, 1) vs model ' \
            '(8, 5, 1)' in msg


def test_missing_keys_and_not_a_checkpoint(tmp_path):
    state = _small().state_dict()
    del state['classif.bias']
    with pytest.raises(ValueError, match='missing keys: classif.bias'):
        load_official_checkpoint(_small(), {'net': state})
    path = osp.join(tmp_path, 'meta.pth')
    torch.save({'epoch': 3}, path)
    with pytest.raises(ValueError, match='meta.pth.*no \'net\''):
        load_official_checkpoint(_small(), path)
