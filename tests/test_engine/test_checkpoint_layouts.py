"""What a checkpoint holds, told by content; the release's priors read from
a config's pipeline; the strict key/shape check."""
import pytest
import torch

from sscp_plugin.engine import checkpoint_layouts as cl
from sscp_plugin.models.semcity_ae import SemCityAE
from sscp_plugin.models.semcity_ae.release import RELEASE_MODEL_OPTIONS
from tests.release_checkpoints import release_checkpoint, rule_weights


def test_layouts():
    sd = rule_weights()
    assert cl.checkpoint_layout(release_checkpoint()) == 'release'
    assert cl.checkpoint_layout({'model': sd, 'epoch': 1}) == 'release'
    assert cl.checkpoint_layout({'state_dict': {}, 'meta': {}}) == 'mmengine'
    assert cl.checkpoint_layout({'net': {}, 'optim': {}}) == 'waffleiron'
    assert cl.checkpoint_layout(dict(sd)) == 'state_dict'
    for obj in ({}, [], {'a': 1}, None):
        assert cl.checkpoint_layout(obj) == 'unknown'


def _cfg(*steps, split='test'):
    return {
        f'{split}_dataloader':
        dict(
            dataset=dict(
                type='RepeatDataset',
                dataset=dict(pipeline=[dict(type='LoadLidarScan'), *steps])))
    }


def test_pipeline_priors_through_wrappers_and_scopes():
    cached = dict(
        type='sscp.CachedPriors',
        cache_root='/tmp/x',
        transforms=[
            dict(type='sscp.LoadPseudoLabels', source='gt'),
            dict(type='sscp.RaycastVisibility', mode='release'),
            dict(type='sscp.BuildPriorTensor', coding='release')
        ])
    got = cl.pipeline_priors(_cfg(cached), 'test')
    assert got == cl.PipelinePriors('test', True, 'gt', True, 'release',
                                    'release')
    got = cl.pipeline_priors(
        _cfg(dict(type='BuildPriorTensor', semantic=False, visibility=False)),
        'test')
    assert (got.semantic, got.visibility, got.visibility_mode,
            got.coding) == (False, False, None, 'states')
    assert cl.pipeline_priors(_cfg(), 'test') is None  # no prior built
    assert cl.pipeline_priors(_cfg(split='val'), 'test') is None


def test_compatible_semantics_and_visibility():
    dense = cl.PipelinePriors('test', True, 'label', True, 'release',
                              'release')
    for semantics in ('waffleiron', 'waffleiron_tta'):
        cl.check_release_priors(semantics, 'dense', dense, 'c.pt')
    vanilla = cl.PipelinePriors('test', False, None, False, None, 'release')
    cl.check_release_priors('none', 'none', vanilla, 'c.pt')
    # a ray cast in the pipeline that the prior does not use is fine
    cl.check_release_priors(
        'none', 'none',
        cl.PipelinePriors('val', False, None, False, 'ours', 'release'),
        'c.pt')
    with pytest.raises(
            cl.CheckpointMismatchError, match='no visibility prior'):
        cl.check_release_priors(
            'none', 'dense',
            cl.PipelinePriors('val', False, None, False, 'release', 'release'),
            'c.pt')


def test_strict_check_names_shapes():
    model = SemCityAE(**RELEASE_MODEL_OPTIONS)
    sd = dict(model.state_dict())
    cl.check_state_dict_fits(model, sd, 'a.pth')
    cl.check_state_dict_fits(model, {
        'module.' + k: v
        for k, v in sd.items()
    }, 'a.pth')
    sd['backbone.encoder.embedding.weight'] = torch.zeros(3, 16)
    with pytest.raises(cl.CheckpointMismatchError) as err:
        cl.check_state_dict_fits(model, sd, 'a.pth')
    assert str(err.value).startswith(
        'a.pth: does not fit SemCityAE: 1 of other shape '
        '(backbone.encoder.embedding.weight (3, 16) vs (21, 16))')


def test_conversion_meta_and_partial_rename():
    model = SemCityAE(**RELEASE_MODEL_OPTIONS)
    out = cl.release_to_mmengine(
        release_checkpoint(epoch=50), model, '/d/r.pt', 'abc')
    assert out['meta'][cl.RELEASE_META_KEY] == dict(
        epoch=50,
        semantics='waffleiron',
        visibility='dense',
        model_config=release_checkpoint()['config']['model'],
        source='r.pt',
        source_sha256='abc')
    # non-strict: what is known is renamed, the rest left to mmengine
    sd = {k: v for k, v in rule_weights().items() if 'scene_head' not in k}
    sd['geo_encoder.extra.weight'] = torch.zeros(1)
    small = SemCityAE(num_states=21, query_coords='release')
    out = cl.release_to_mmengine(
        release_checkpoint(state_dict=sd), small, 'r.pt', strict=False)
    assert len(out['state_dict']) == 37
    assert set(out['state_dict']) == set(small.state_dict())
