"""Every config parses, follows the naming scheme, names only registered
types with accepted arguments, and is consistent (num_states, schedules)."""
import glob
import inspect
import os.path as osp
import re

import pytest
from mmengine.config import Config

import sscp_plugin  # noqa: F401
from sscp_plugin import registry as R
from sscp_plugin.utils import register_all_modules
from .config_snapshot import load_expanded

# tests/test_configs/<this file> -> the repository root
REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
CONFIG_DIR = osp.join(REPO, 'configs')
# configs/studies/ holds study specs for tools/study.py, configs/waffleiron/
# the point segmentor for tools/make_pseudo_labels.py (a `model` only, no
# dataloaders or schedule): neither are SSC training configs
SEGMENTOR_DIRS = ('waffleiron', )
CONFIGS = sorted(
    p for p in glob.glob(osp.join(CONFIG_DIR, '*', '*.py'))
    if osp.basename(osp.dirname(p)) not in ('_base_', 'studies') +
    SEGMENTOR_DIRS)
SEGMENTOR_CONFIGS = sorted(
    p for d in SEGMENTOR_DIRS
    for p in glob.glob(osp.join(CONFIG_DIR, d, '*.py')))
# CPU-budget configs: the synthetic demo and the real-data mini benchmark
CPU_DIRS = ('/demo/', '/real_mini/')
PAPER_CONFIGS = [p for p in CONFIGS if not any(d in p for d in CPU_DIRS)]
DEMO_CONFIGS = [p for p in CONFIGS if any(d in p for d in CPU_DIRS)]
NAME_RE = re.compile(r'^(?P<model>lmscnet-ss|semcity-ae|ssa-sc|js3c-net)_'
                     r'(?P<priors>[a-z0-9-]+)_'
                     r'(?P<gpus>\d+)xb(?P<batch>\d+)-(?P<epochs>\d+)e_'
                     r'semantickitti\.py$')
AUGMENTATIONS = ('RandomFlipSSC', 'RandomCropSSC')
# train-only steps besides the augmentation: the point models' GT point labels
# for the loss (LoadPseudoLabels(source='gt') under a KeyMapper)
TRAIN_ONLY = ('KeyMapper', )
# models that read the raw scan: always the full grid (no crops)
POINT_MODELS = ('SSASC', 'JS3CNet')
MODEL_TYPES = {
    'lmscnet-ss': 'LMSCNetSS',
    'semcity-ae': 'SemCityAE',
    'ssa-sc': 'SSASC',
    'js3c-net': 'JS3CNet'
}


def rel(path):
    return osp.relpath(path, CONFIG_DIR)


@pytest.fixture(scope='module', autouse=True)
def _scope():
    register_all_modules()


def test_there_are_configs_for_every_paper_row():
    names = {osp.basename(p) for p in PAPER_CONFIGS}
    for model, tag in (('lmscnet-ss', '1xb4-80e'), ('semcity-ae', '1xb4-50e')):
        for priors in ('baseline', 'sem-wi', 'sem-mink', 'sem-witta', 'sem-gt',
                       'vis', 'vis-gt', 'sem-witta-vis', 'sem-gt-vis'):
            assert f'{model}_{priors}_{tag}_semantickitti.py' in names
    assert {osp.basename(p)
            for p in DEMO_CONFIGS
            } >= {'lmscnet-ss_prior_demo.py', 'lmscnet-ss_baseline_demo.py'}


@pytest.mark.parametrize('path', CONFIGS, ids=rel)
def test_parses_with_runtime_defaults(path):
    cfg = load_expanded(path)
    assert cfg.default_scope == 'sscp'
    assert 'sscp_plugin' in cfg.custom_imports['imports']
    assert cfg.custom_imports['allow_failed_imports'] is False
    assert cfg.randomness == dict(seed=0)
    ckpt = cfg.default_hooks.checkpoint
    assert ckpt.by_epoch and ckpt.save_best == 'mIoU'
    assert cfg.val_evaluator.type == 'SSCMetric'
    for split in ('train', 'val', 'test'):
        assert cfg[f'{split}_dataloader'].dataset.type == \
            'SemanticKittiSSCDataset'


@pytest.mark.parametrize('path', PAPER_CONFIGS, ids=rel)
def test_name_matches_content(path):
    m = NAME_RE.match(osp.basename(path))
    assert m, f'{rel(path)} does not follow {{model}}_{{priors}}_NxbM-Ee_data'
    cfg = load_expanded(path)
    assert cfg.train_dataloader.batch_size == int(m['batch'])
    assert cfg.train_cfg.max_epochs == int(m['epochs'])
    assert cfg.model.type == MODEL_TYPES[m['model']]
    assert cfg.train_dataloader.dataset.data_root == \
        'data/semantickitti/dataset'
    splits = [
        cfg[f'{s}_dataloader'].dataset.split for s in ('train', 'val', 'test')
    ]
    assert splits == ['train', 'val', 'val']

    # the priors in the name are the priors of the pipeline
    pipe = {t.type: t for t in cfg.train_dataloader.dataset.pipeline}
    priors = m['priors']
    if priors.startswith('official-'):
        _check_official(cfg, pipe, priors[len('official-'):])
        return
    sem = pipe.get('LoadPseudoLabels')
    vis = pipe.get('RaycastVisibility')
    if priors == 'baseline':
        assert sem is None and vis is None
    if priors.startswith('sem-'):
        seg = priors.split('-')[1]
        assert sem is not None
        assert sem.source == ('gt' if seg == 'gt' else 'label')
        if seg != 'gt':
            expected = {
                'wi': 'waffleiron',
                'mink': 'minkunet',
                'witta': 'waffleiron-tta'
            }[seg]
            for s in ('train', 'val', 'test'):
                root = cfg[f'{s}_dataloader'].dataset.pseudo_label_root
                assert root.endswith(f'/pseudo_labels/{expected}')
    else:
        assert sem is None
    if 'vis' in priors.split('-'):
        assert vis is not None
        # vis-gt: the ICIP oracle; vis-dn: the journal's denoised oracle,
        # without the safety dilation, as the journal ran it
        mode = {
            'gt': 'oracle',
            'dn': 'denoised'
        }.get(priors.split('vis')[-1].lstrip('-'), 'ours')
        assert vis.mode == mode
        assert vis.delta == 0.2
        if mode != 'oracle':  # the ICIP oracle casts no rays
            assert vis.safety_margin == (0 if mode == 'denoised' else 5)
    else:
        assert vis is None
    prior = pipe['BuildPriorTensor']
    assert prior.semantic == (sem is not None)
    assert prior.visibility == (vis is not None)


@pytest.mark.parametrize(
    'path', [p for p in PAPER_CONFIGS if 'semcity-ae_' in p], ids=rel)
def test_semcity_configs_build_the_released_network(path):
    """Every SemCity-AE paper config trains the network, queries, loss and
    recipe of the authors' release; only the priors differ by name."""
    cfg = load_expanded(path)
    m = cfg.model
    assert (m.scene_head, m.query_coords, m.train_queries, m.class_weights,
            m.num_train_queries) == (True, 'release', 'release',
                                     'ssc_priors_release', 400000)
    assert cfg.optim_wrapper.type == 'AmpOnCudaOptimWrapper'
    assert cfg.optim_wrapper.optimizer.lr == 1e-4


def _check_official(cfg, pipe, priors):
    """``official-{vanilla,sem-wi,vis-dense,sem-wi-vis-dense}``: the SSC-Priors
    release's network, priors, pseudo-label trees and recipe."""
    assert priors in ('vanilla', 'sem-wi', 'vis-dense', 'sem-wi-vis-dense')
    model = cfg.model
    assert (model.num_states, model.scene_head, model.query_coords,
            model.train_queries, model.num_train_queries,
            model.class_weights) == (21, True, 'release', 'release', 400000,
                                     'ssc_priors_release')
    assert cfg.optim_wrapper.type == 'AmpOnCudaOptimWrapper'
    assert cfg.optim_wrapper.optimizer.lr == 1e-4
    assert cfg.optim_wrapper.clip_grad == dict(max_norm=1.0)
    assert cfg.param_scheduler[0].type == 'CosineAnnealingLR'
    sem, vis = pipe.get('LoadPseudoLabels'), pipe.get('RaycastVisibility')
    assert (sem is not None) == priors.startswith('sem-wi')
    assert (vis is not None) == priors.endswith('vis-dense')
    roots = [
        cfg[f'{s}_dataloader'].dataset.pseudo_label_root
        for s in ('train', 'val', 'test')
    ]
    if sem is None:
        assert roots == [None] * 3
    else:  # trained on WaffleIron, evaluated on WaffleIron+TTA
        assert sem.source == 'label'
        assert roots[0].endswith('/pseudo_labels/waffleiron')
        assert all(
            r.endswith('/pseudo_labels/waffleiron_tta') for r in roots[1:])
    if vis is not None:
        assert vis.mode == 'release' and vis.delta == 0.2
        assert vis.get('safety_margin') is None
    prior = pipe['BuildPriorTensor']
    assert prior.coding == 'release'
    assert prior.semantic == (sem is not None)
    assert prior.visibility == (vis is not None)


@pytest.mark.parametrize('path', CONFIGS, ids=rel)
def test_pipelines_consistent_and_num_states(path):
    from sscp_plugin.core.prior_states import (RELEASE_NUM_STATES,
                                               num_prior_states)
    cfg = load_expanded(path)
    pipes = {
        s: cfg[f'{s}_dataloader'].dataset.pipeline
        for s in ('train', 'val', 'test')
    }
    # eval pipelines = train pipeline without the augmentation
    train_wo_aug = [
        t for t in pipes['train'] if t.type not in AUGMENTATIONS + TRAIN_ONLY
    ]
    assert [t.type for t in pipes['val']] == [t.type for t in train_wo_aug]
    assert [t.type for t in pipes['test']] == [t.type for t in train_wo_aug]
    for a, b in zip(train_wo_aug, pipes['val']):
        assert a == b
    # JS3C-Net's recipe has no completion-grid flips; the others flip x and y
    # as the originals do, unless the input carries rays from the sensor
    flips = [t for t in pipes['train'] if t.type == 'RandomFlipSSC']
    rays = any(
        t.type in ('RaycastVisibility', 'RaycastVisibilityMultiFrame')
        for t in pipes['train'])
    release = any(t.get('coding') == 'release' for t in pipes['train'])
    if cfg.model.type == 'JS3CNet':
        assert flips == []
    elif release:  # the release flips x and y after the priors, rays or not
        assert flips == [dict(type='RandomFlipSSC', flip_choices='release')]
    elif rays:
        assert flips == [dict(type='RandomFlipSSC', flip_ratio_y=0.5)]
    else:
        assert flips == [
            dict(type='RandomFlipSSC', flip_ratio_y=0.5, flip_ratio_x=0.5)
        ]
    if not any(d in path
               for d in CPU_DIRS) or (cfg.model.type in POINT_MODELS):
        # paper configs and point models train on the full grid
        assert 'RandomCropSSC' not in [t.type for t in pipes['train']]
    else:  # crops come after the priors and the flip
        types = [t.type for t in pipes['train']]
        assert types[-2:] == ['RandomCropSSC', 'PackSSCInputs']
    # the oracle visibility needs the target first
    types = [t.type for t in pipes['train']]
    assert types.index('LoadSSCTarget') < types.index('BuildPriorTensor')
    if 'RaycastVisibility' in types:
        assert types.index('LoadSSCTarget') < types.index('RaycastVisibility')
    assert types[-1] == 'PackSSCInputs'
    prior = next(t for t in pipes['train'] if t.type == 'BuildPriorTensor')
    if prior.get('coding') == 'release':  # 21 release states for all inputs
        assert cfg.model.num_states == RELEASE_NUM_STATES
    else:
        assert cfg.model.num_states == num_prior_states(
            semantic=prior.semantic, visibility=prior.visibility)


# --------------------------------------------------------------------------- #
# registered types and constructor arguments
_SECTIONS = [
    # (config path to a dict or list of dicts, registry)
    ('model', R.MODELS),
    ('model.data_preprocessor', R.MODELS),
    ('optim_wrapper', R.OPTIM_WRAPPERS),
    ('optim_wrapper.optimizer', R.OPTIMIZERS),
    ('param_scheduler', R.PARAM_SCHEDULERS),
    ('train_cfg', R.LOOPS),
    ('val_cfg', R.LOOPS),
    ('test_cfg', R.LOOPS),
    ('val_evaluator', R.METRICS),
    ('test_evaluator', R.METRICS),
    ('visualizer', R.VISUALIZERS),
    ('vis_backends', R.VISBACKENDS),
    ('log_processor', R.LOG_PROCESSORS),
] + [(f'{s}_dataloader.dataset', R.DATASETS)
     for s in ('train', 'val', 'test')] + [
         (f'{s}_dataloader.sampler', R.DATA_SAMPLERS)
         for s in ('train', 'val', 'test')
     ] + [(f'{s}_dataloader.dataset.pipeline', R.TRANSFORMS)
          for s in ('train', 'val', 'test')]


def _get(cfg, dotted):
    node = cfg
    for key in dotted.split('.'):
        if node is None or key not in node:
            return None
        node = node[key]
    return node


def _entries(cfg):
    for section, registry in _SECTIONS:
        node = _get(cfg, section)
        if node is None:
            continue
        for item in node if isinstance(node, (list, tuple)) else [node]:
            if 'type' in item:
                yield section, registry, item
    for name, hook in cfg.default_hooks.items():
        yield f'default_hooks.{name}', R.HOOKS, hook
    for hook in cfg.get('custom_hooks', []):
        yield 'custom_hooks', R.HOOKS, hook


def _check_args(cls, item, where):
    target = cls.__init__ if inspect.isclass(cls) else cls
    params = inspect.signature(target).parameters
    if any(p.kind == p.VAR_KEYWORD for p in params.values()):
        return
    unknown = set(item) - {'type'} - set(params)
    assert not unknown, f'{where}: {cls.__name__} takes no {sorted(unknown)}'


@pytest.mark.parametrize('path', CONFIGS, ids=rel)
def test_only_registered_types_with_valid_arguments(path):
    # Every type must be registered: an unknown one is a config error or a
    # lost ``register_module`` (issue 18), never a skip.
    cfg = load_expanded(path)
    for section, registry, item in _entries(cfg):
        name = item['type']
        cls = registry.get(name)
        assert cls is not None, (
            f'{rel(path)}: {section} type {name!r} is not registered in '
            f'the sscp {registry.name} registry (nor its parents)')
        _check_args(cls, item, f'{rel(path)} {section}')
    # the values are accepted too: build every transform and the model
    for split in ('train', 'val', 'test'):
        for t in cfg[f'{split}_dataloader'].dataset.pipeline:
            R.TRANSFORMS.build(t)
    model = R.MODELS.build(cfg.model)
    assert model.num_states == cfg.model.num_states


def test_demo_configs_share_the_schedule():
    prior = load_expanded(
        osp.join(CONFIG_DIR, 'demo', 'lmscnet-ss_prior_demo.py'))
    base = load_expanded(
        osp.join(CONFIG_DIR, 'demo', 'lmscnet-ss_baseline_demo.py'))
    for key in ('train_cfg', 'val_cfg', 'test_cfg', 'optim_wrapper',
                'param_scheduler', 'default_hooks', 'randomness', 'demo_data',
                'log_processor'):
        assert prior[key] == base[key], key
    for split in ('train', 'val', 'test'):
        a, b = prior[f'{split}_dataloader'], base[f'{split}_dataloader']
        assert a.batch_size == b.batch_size
        assert a.dataset.data_root == b.dataset.data_root == 'data/sscp_demo'
        assert a.dataset.sequences == b.dataset.sequences
    assert prior.train_dataloader.dataset.sequences == ['00']
    assert prior.val_dataloader.dataset.sequences == ['08']
    assert prior.demo_data.root == 'data/sscp_demo'
    # the prior config reads the demo's emulated segmentor predictions
    pipe = {t.type: t for t in prior.train_dataloader.dataset.pipeline}
    assert pipe['LoadPseudoLabels'].source == 'label'
    assert prior.train_dataloader.dataset.pseudo_label_root == 'data/sscp_demo'
    assert 'LoadPseudoLabels' not in [
        t.type for t in base.train_dataloader.dataset.pipeline
    ]
    assert 'RaycastVisibility' not in [
        t.type for t in base.train_dataloader.dataset.pipeline
    ]
    crops = [[
        t for t in c.train_dataloader.dataset.pipeline
        if t.type == 'RandomCropSSC'
    ] for c in (prior, base)]
    assert crops[0] == crops[1] and len(crops[0]) == 1


@pytest.mark.parametrize('path', SEGMENTOR_CONFIGS, ids=rel)
def test_segmentor_configs(path):
    """The segmentor configs: the shared runtime and a WaffleIronSegmentor
    with accepted arguments; the 48-256 one is the official model."""
    from sscp_plugin.models import WaffleIronSegmentor
    cfg = load_expanded(path)
    assert cfg.default_scope == 'sscp'
    assert 'sscp_plugin' in cfg.custom_imports['imports']
    assert cfg.model.type == 'WaffleIronSegmentor'
    _check_args(R.MODELS.get('WaffleIronSegmentor'), cfg.model, rel(path))
    model = R.build_in_scope(R.MODELS, cfg.model)
    assert isinstance(model, WaffleIronSegmentor)
    n = sum(p.numel() for p in model.parameters())
    if '48-256' in path:  # valeoai/WaffleIron WaffleIron-48-256__kitti.yaml
        assert model.depth == 48 and model.nb_channels == 256
        assert model.num_classes == 19
        assert model.grids_size == [(250, 250), (250, 12), (250, 12)]
        assert model.fov_xyz == [[-50, -50, -3], [50, 50, 2]]
        assert n == 6840615
    elif 'small' in path:
        assert n == 27719  # the size docs/pseudo_labels.md states
        assert (model.depth, model.nb_channels) == (8, 32)
    else:
        assert n == 4215  # the size its comment states


def test_readme_maps_every_config():
    with open(osp.join(CONFIG_DIR, 'README.md'), encoding='utf-8') as f:
        readme = f.read()
    for path in CONFIGS + SEGMENTOR_CONFIGS:
        assert rel(path) in readme, f'{rel(path)} missing in configs/README.md'
    for link in re.findall(r'\]\(([^)]+\.py)\)', readme):
        assert osp.isfile(osp.join(CONFIG_DIR, link)), link


def test_study_specs_live_in_studies():
    """Study specs sit in configs/studies/ and name training configs."""
    specs = glob.glob(osp.join(CONFIG_DIR, '**', 'study_*.py'), recursive=True)
    assert specs
    for path in specs:
        assert osp.dirname(path) == osp.join(CONFIG_DIR, 'studies'), path
    for path in glob.glob(osp.join(CONFIG_DIR, 'studies', '*.py')):
        study = load_expanded(path).study
        for row in study.rows:
            assert osp.join(REPO, row.config) in CONFIGS, (rel(path), row)


def test_prior_steps_are_written_once():
    """One home for the priors: no config names a prior transform (the prior
    stage, sscp_plugin/datasets/prior_stage.py, expands them); their delta /
    safety margin are written in semantickitti_ssc.py (the paper's text) and,
    for the ``official-*`` configs, semantickitti_ssc-release.py (the
    authors' release; one home of its own, no safety margin)."""
    base = '_base_/datasets/semantickitti_ssc.py'
    release = '_base_/datasets/semantickitti_ssc-release.py'
    text = {}
    for path in glob.glob(osp.join(CONFIG_DIR, '**', '*.py'), recursive=True):
        with open(path, encoding='utf-8') as f:
            text[rel(path)] = f.read()
    for step in ("type='LoadPseudoLabels'", "type='RaycastVisibility'",
                 "type='RaycastVisibilityMultiFrame'",
                 "type='BuildPriorTensor'", 'safety_margin=',
                 "type='RandomFlipSSC'"):
        assert [name for name, src in text.items() if step in src] == [], step
    # the point models' GT point labels for a loss are not a prior
    assert "type='sscp.LoadPseudoLabels'" in text['_base_/point_inputs.py']
    for step in ('delta=', 'margin='):
        homes = [name for name, src in text.items() if step in src]
        if step == 'margin=':
            # the journal's denoised oracle runs without the dilation: the
            # vis-dn leaves set exactly that, and nothing else
            dn = [h for h in homes if '_vis-dn_' in h]
            assert len(dn) == 2 and all(text[h].count(
                step) == 1 and "visibility='denoised', margin=0)" in text[h]
                                        for h in dn), dn
            homes = [h for h in homes if h not in dn]
        assert sorted(homes) == sorted([base, release]), (step, homes)
        assert text[base].count(step) == text[release].count(step) == 1


@pytest.mark.parametrize(
    'path', [p for p in CONFIGS if 'lmscnet-ss' in osp.basename(p)], ids=rel)
def test_lmscnet_initialisation_per_config_family(path):
    """The paper and real-data configs start from the original LMSCNet init
    (the wrapper's default, ``init_cfg`` None); only the synthetic demo takes
    PyTorch's default (``init_cfg={}``), its documented, measured deviation
    (configs/demo/lmscnet-ss_prior_demo.py, docs/demo_results.md)."""
    cfg = load_expanded(path)
    init_cfg = cfg.model.get('init_cfg')
    if '/demo/' in path:
        assert init_cfg == {}
    else:
        assert init_cfg is None


MULTI_FRAME_PAIRS = [
    ('demo/lmscnet-ss_prior-mf4_demo.py', 'demo/lmscnet-ss_prior_demo.py'),
    ('real_mini/lmscnet-ss_sem-gt-vis-mf4_real-mini.py',
     'real_mini/lmscnet-ss_sem-gt-vis_real-mini.py'),
]


@pytest.mark.parametrize('mf, single', MULTI_FRAME_PAIRS)
def test_multi_frame_configs_change_only_the_visibility_step(mf, single):
    """A ``-mf4`` config is its single-frame config with the ray cast made
    multi-frame (K = 4, stride 1, ``moving='semantic'``, the same δ and
    safety margin) and nothing else, except the demo's all-scans tree; only
    those configs are refused for a test-server submission."""
    from sscp_plugin.cli.test import multi_frame_steps
    a = load_expanded(osp.join(CONFIG_DIR, mf))
    b = load_expanded(osp.join(CONFIG_DIR, single))
    assert a.model == b.model and a.optim_wrapper == b.optim_wrapper
    assert a.train_cfg == b.train_cfg
    for s in ('train', 'val', 'test'):
        pa = a[f'{s}_dataloader'].dataset.pipeline
        pb = b[f'{s}_dataloader'].dataset.pipeline
        assert len(pa) == len(pb)
        for ta, tb in zip(pa, pb):
            if tb.type != 'RaycastVisibility':
                assert ta == tb
                continue
            assert tb.mode == 'ours'
            assert ta == dict(
                type='RaycastVisibilityMultiFrame',
                delta=tb.delta,
                safety_margin=tb.safety_margin,
                num_past=4,
                stride=1,
                moving='semantic')
        da = a[f'{s}_dataloader'].dataset
        db = b[f'{s}_dataloader'].dataset
        if 'demo' in mf:  # every scan on disk: the past scans exist
            assert da.data_root == da.pseudo_label_root == a.demo_data.root
            assert a.demo_data == dict(
                root='data/sscp_demo_all-scans', write_all_scans=True)
        else:
            assert da.data_root == db.data_root
    assert multi_frame_steps(a) == ['RaycastVisibilityMultiFrame(num_past=4)']
    assert multi_frame_steps(b) == []


def test_only_the_mf_configs_read_past_scans():
    from sscp_plugin.cli.test import multi_frame_steps
    found = sorted(
        rel(p) for p in CONFIGS if multi_frame_steps(Config.fromfile(p)))
    assert found == sorted(m for m, _ in MULTI_FRAME_PAIRS)
