"""The prior stage (sscp_plugin.datasets.prior_stage): the rules stated once,
the expansion the dataset runs, and a plain pipeline still working."""
import pytest

from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.datasets import prior_stage as ps

PAPER = [
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, safety_margin=5, mode='ours'),
    dict(type='BuildPriorTensor', semantic=True, visibility=True),
]


def test_the_defaults_are_the_paper_recipe():
    assert ps.prior_transforms({}) == PAPER
    assert ps.flip_transforms({}) == []
    assert set(ps.check_prior({})) == set(ps.PRIOR_DEFAULTS)


@pytest.mark.parametrize('semantic, visibility', [(None, None), (None, 'ours'),
                                                  ('gt', None),
                                                  ('label', 'oracle'),
                                                  ('gt', 'denoised')])
def test_semantic_follows_the_source_and_flips_follow_the_rays(
        semantic, visibility):
    prior = dict(semantic=semantic, visibility=visibility, flip=0.5)
    steps = ps.prior_transforms(prior)
    types = [t['type'] for t in steps]
    assert ('LoadPseudoLabels' in types) == (semantic is not None)
    assert ('RaycastVisibility' in types) == (visibility is not None)
    assert steps[-1] == dict(
        type='BuildPriorTensor',
        semantic=semantic is not None,
        visibility=visibility is not None)
    flip = dict(type='RandomFlipSSC', flip_ratio_y=0.5)
    if visibility is None:  # no rays: x-flips too
        flip['flip_ratio_x'] = 0.5
    assert ps.flip_transforms(prior) == [flip]
    assert ps.reads_pseudo_labels(prior) == (semantic == 'label')


def test_release_multi_frame_and_the_cache():
    release = dict(visibility='release', margin=None, coding='release')
    steps = ps.prior_transforms(release)
    assert steps[1] == dict(
        type='RaycastVisibility', delta=0.2, mode='release')
    assert steps[2]['coding'] == 'release'
    assert ps.flip_transforms(dict(release, visibility=None,
                                   flip='release')) == [
                                       dict(
                                           type='RandomFlipSSC',
                                           flip_choices='release')
                                   ]
    mf = ps.prior_transforms(dict(multi_frame=dict(num_past=4, stride=1)))
    assert mf[1] == dict(
        type='RaycastVisibilityMultiFrame',
        delta=0.2,
        safety_margin=5,
        num_past=4,
        stride=1)
    cached = ps.prior_transforms(dict(cache=dict(root='C', write=True)))
    assert cached == [
        dict(
            type='CachedPriors',
            cache_root='C',
            transforms=PAPER,
            keys=('prior', 'num_states', 'pts_semantic_mask'),
            write=True)
    ]
    keys = ps.prior_transforms(
        dict(semantic=None, cache=dict(root='C', keys=('visibility', ))))
    assert keys[0]['keys'] == ('prior', 'num_states', 'visibility')


@pytest.mark.parametrize('prior, match', [
    (dict(sematic=None), 'unknown key'),
    (dict(visibility='gt'), 'visibility must be'),
    (dict(visibility='oracle', multi_frame=dict(num_past=2)), 'multi_frame'),
    (dict(flip=2), 'flip'),
    (dict(cache='dir'), 'cache'),
])
def test_bad_priors_are_refused(prior, match):
    with pytest.raises(ValueError, match=match):
        ps.prior_transforms(prior)


def test_the_dataset_runs_the_expanded_pipeline(tmp_path):
    """``pipeline`` + stage + ``post_pipeline`` equals the same steps given
    as one plain ``pipeline`` (mmengine's convention, still accepted)."""
    from sscp_plugin.demo import generate_demo_dataset
    root = str(tmp_path / 'demo')
    generate_demo_dataset(
        root, sequences={'08': 1}, azimuth_steps=64, progress=False)
    cfg = dict(
        data_root=root,
        split='val',
        pseudo_label_root=root,
        pipeline=[dict(type='LoadLidarScan'),
                  dict(type='LoadSSCTarget')],
        prior=dict(semantic=None, flip=0.5),
        post_pipeline=[dict(type='PackSSCInputs', keys=('prior', ))])
    staged = SemanticKittiSSCDataset(**cfg)
    plain_cfg = ps.runnable_dataset_cfg(cfg)
    assert 'prior' not in plain_cfg and plain_cfg['pseudo_label_root'] is None
    assert plain_cfg['pipeline'] == ps.dataset_pipeline(cfg)
    plain = SemanticKittiSSCDataset(**plain_cfg)
    assert [type(t).__name__ for t in staged.pipeline.transforms
            ] == [type(t).__name__ for t in plain.pipeline.transforms] == [
                'LoadLidarScan', 'LoadSSCTarget', 'RaycastVisibility',
                'BuildPriorTensor', 'RandomFlipSSC', 'PackSSCInputs'
            ]
    assert staged.pseudo_label_root is None  # no segmentor files read
    assert staged.get_data_info(0)['pseudo_label_path'] is None
    a, b = staged[0]['inputs']['prior'], plain[0]['inputs']['prior']
    assert a.shape == b.shape and a.dtype == b.dtype


def test_the_stage_builds_under_a_foreign_default_scope(tmp_path):
    """From another scope (``sscp.`` dataset type, mmengine's default scope
    left global): the stage's transforms are built in ``sscp``."""
    from mmengine.registry import DATASETS as ROOT
    from mmengine.registry import DefaultScope

    import sscp_plugin  # noqa: F401  (registers the sscp scope)
    from sscp_plugin.demo import generate_demo_dataset
    root = str(tmp_path / 'demo')
    generate_demo_dataset(
        root, sequences={'08': 1}, azimuth_steps=64, progress=False)
    with DefaultScope.overwrite_default_scope('mmengine'):
        ds = ROOT.build(
            dict(
                type='sscp.SemanticKittiSSCDataset',
                data_root=root,
                split='val',
                pseudo_label_root=root,
                pipeline=[dict(type='LoadLidarScan')],
                prior=dict(visibility=None)))
        assert [type(t).__name__ for t in ds.pipeline.transforms
                ] == ['LoadLidarScan', 'LoadPseudoLabels', 'BuildPriorTensor']
        assert ds[0]['num_states'] == 21
