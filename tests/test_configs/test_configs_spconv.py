"""The SSA-SC and JS3C-Net configs (issue 5): recipes, inputs, data, a run.

* every paper row has a config, ``configs/ssasc_prior.py`` is the paper's
  SSA-SC recipe, the schedules give the recipes' learning rates epoch by
  epoch;
* every new config builds its model with the input widths its priors imply
  (SSA-SC: S * 32 + 32 BEV U-Net inputs, 64 for the baseline; JS3C-Net:
  1 + 19 segmentation inputs with semantics, 35 + 1 completion inputs with
  visibility) and all its pipelines;
* on a tiny generated demo tree, every prior variant's pipelines pack what
  the model reads (GT point labels under their own key via mmcv's KeyMapper,
  never overwriting the pseudo-labels), and a batch of them trains one step
  of the config's model (on a cut-out of the grid, to stay fast);
* a missing ``data_root`` names the config keys to override, and those keys
  work;
* ``python tools/train.py configs/ssasc_prior.py --cfg-options ...`` runs
  exactly 2 iterations + validation on 1 frame of the demo tree (full
  256 x 256 x 32 resolution; ~60 s on 2 shared CPU cores, so opt-in on CPU:
  ``-m slow`` or ``SSCP_RUN_SLOW=1``; by default on a CUDA machine).
"""
import glob
import os
import os.path as osp
import sys

import numpy as np
import pytest
import torch

pytest.importorskip('spconv.pytorch')

from sscp_plugin import registry as R  # noqa: E402
from sscp_plugin.utils import register_all_modules  # noqa: E402
from tests._switches import slow_requested  # noqa: E402
from tests.helpers.tool_server import run_script  # noqa: E402
from .config_snapshot import load_expanded  # noqa: E402

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
CONFIG_DIR = osp.join(REPO, 'configs')
TOOLS = osp.join(REPO, 'tools')
PRODUCT = osp.join(CONFIG_DIR, 'ssasc_prior.py')
TAGS = {'ssa-sc': '1xb2-80e', 'js3c-net': '1xb2-100e'}
MODEL_TYPE = {'ssa-sc': 'SSASC', 'js3c-net': 'JS3CNet'}
PRIORS = ('baseline', 'sem-wi', 'sem-mink', 'sem-witta', 'sem-gt', 'vis',
          'vis-gt', 'sem-witta-vis', 'sem-wi-vis', 'sem-mink-vis',
          'sem-gt-vis', 'sem-gt-vis-gt')
# one config per distinct dataset base (the segmentors only differ in
# pseudo_label_root)
DISTINCT = ('baseline', 'sem-witta', 'sem-gt', 'vis', 'vis-gt',
            'sem-witta-vis', 'sem-gt-vis', 'sem-gt-vis-gt')
DEMOS = ('ssa-sc_prior_demo.py', 'ssa-sc_baseline_demo.py',
         'js3c-net_prior_demo.py')


def leaf(model, priors):
    return osp.join(CONFIG_DIR, model,
                    f'{model}_{priors}_{TAGS[model]}_semantickitti.py')


NEW_CONFIGS = sorted(
    glob.glob(osp.join(CONFIG_DIR, 'ssa-sc', '*.py')) +
    glob.glob(osp.join(CONFIG_DIR, 'js3c-net', '*.py')) +
    [osp.join(CONFIG_DIR, 'demo', d) for d in DEMOS] + [PRODUCT])


def rel(path):
    return osp.relpath(path, CONFIG_DIR)


def model_of(path):
    return 'js3c-net' if 'js3c-net' in osp.basename(path) else 'ssa-sc'


def priors_of(path):
    """Prior tag from the file name; demo / product configs map to theirs."""
    name = osp.basename(path)
    if name in ('ssasc_prior.py', 'ssa-sc_prior_demo.py',
                'js3c-net_prior_demo.py'):
        return 'sem-witta-vis'
    if name == 'ssa-sc_baseline_demo.py':
        return 'baseline'
    return name.split('_')[1]


@pytest.fixture(scope='module', autouse=True)
def _scope_and_threads():
    register_all_modules()
    old = torch.get_num_threads()
    torch.set_num_threads(1)  # the machine is shared
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope='module')
def tiny_demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    root = str(tmp_path_factory.mktemp('demo') / 'sscp_demo')
    return ensure_demo_data(
        root, sequences={
            '00': 1,
            '08': 1
        }, azimuth_steps=256, progress=False)


def on_tree(cfg, root, splits=('train', 'val', 'test')):
    """Point the datasets of ``cfg`` at ``root`` (the keys DEMO_HINT names)."""
    for s in splits:
        ds = cfg[f'{s}_dataloader'].dataset
        ds.data_root = root
        if ds.get('pseudo_label_root'):
            ds.pseudo_label_root = root
        ds.z_offset = 0
    return cfg


# --------------------------------------------------------------------------- #
# the set of configs and the recipes
def test_every_paper_row_has_a_config():
    for model in TAGS:
        for priors in PRIORS:
            assert osp.isfile(leaf(model, priors)), leaf(model, priors)
        assert len(glob.glob(osp.join(CONFIG_DIR, model, '*.py'))) == \
            len(PRIORS)
    for demo in DEMOS:
        assert osp.isfile(osp.join(CONFIG_DIR, 'demo', demo))
    with open(osp.join(CONFIG_DIR, 'README.md'), encoding='utf-8') as f:
        readme = f.read()
    for path in NEW_CONFIGS:
        assert f'({rel(path)})' in readme, rel(path)
    # the paper's numbers next to the configs of its Tab. 3
    for row in ('58.3 / 24.5', '59.1 / **28.8**', '59.8 / 40.1', '57.0 / 24.0',
                '56.7 / 24.7', '57.8 / 33.7'):
        assert row in readme


def test_ssasc_prior_is_the_paper_recipe():
    cfg = load_expanded(PRODUCT)
    ref = load_expanded(leaf('ssa-sc', 'sem-witta-vis'))
    assert cfg.to_dict() == ref.to_dict()
    assert cfg.model.type == 'SSASC' and cfg.model.num_states == 21
    assert cfg.model.point_seg_loss_weight == 0  # the paper: no seg loss
    pipe = {t.type: t for t in cfg.train_dataloader.dataset.pipeline}
    assert pipe['LoadPseudoLabels'].source == 'label'
    assert (pipe['RaycastVisibility'].mode, pipe['RaycastVisibility'].delta,
            pipe['RaycastVisibility'].safety_margin) == ('ours', 0.2, 5)
    assert pipe['BuildPriorTensor'].semantic and \
        pipe['BuildPriorTensor'].visibility
    assert 'points' in pipe['PackSSCInputs']['keys']
    for s in ('train', 'val', 'test'):
        assert cfg[f'{s}_dataloader'].dataset.pseudo_label_root == \
            'data/semantickitti/pseudo_labels/waffleiron-tta'
    assert cfg.train_dataloader.batch_size == 2
    opt = cfg.optim_wrapper.optimizer
    assert (opt.type, opt.lr, opt.weight_decay) == ('Adam', 1e-3, 0)
    assert cfg.train_cfg.max_epochs == 80


def _lrs(cfg, epochs):
    """The lr of every epoch under ``cfg``'s optimizer and schedulers."""
    from mmengine.optim import build_optim_wrapper
    model = torch.nn.Linear(1, 1)
    wrapper = build_optim_wrapper(model, cfg.optim_wrapper)
    scheds = [
        R.PARAM_SCHEDULERS.build(dict(s, optimizer=wrapper))
        for s in cfg.param_scheduler
    ]
    out = []
    for _ in range(epochs):
        out.append(wrapper.get_lr()['lr'][0])
        for s in scheds:
            s.step()
    return out, wrapper.optimizer


@pytest.mark.parametrize('model', list(TAGS))
def test_schedules_give_the_recipes_lr(model):
    cfg = load_expanded(leaf(model, 'baseline'))
    epochs = cfg.train_cfg.max_epochs
    lrs, optim = _lrs(cfg, epochs)
    if model == 'ssa-sc':  # Adam 1e-3, lr * 0.98^epoch, 80 epochs
        assert epochs == 80
        expected = [1e-3 * 0.98**e for e in range(epochs)]
        assert optim.defaults['weight_decay'] == 0
    else:  # Adam 1e-3 wd 1e-4, lr = 1e-3 * 0.7^(epoch // 10), 100 epochs
        assert epochs == 100
        expected = [1e-3 * 0.7**(e // 10) for e in range(epochs)]
        assert optim.defaults['weight_decay'] == 1e-4
    assert isinstance(optim, torch.optim.Adam)
    np.testing.assert_allclose(lrs, expected, rtol=1e-9)


def test_ssasc_demo_configs_share_the_schedule():
    prior = load_expanded(osp.join(CONFIG_DIR, 'demo', DEMOS[0]))
    base = load_expanded(osp.join(CONFIG_DIR, 'demo', DEMOS[1]))
    for key in ('train_cfg', 'optim_wrapper', 'param_scheduler',
                'default_hooks', 'demo_data'):
        assert prior[key] == base[key], key
    assert (prior.model.num_states, base.model.num_states) == (21, 2)
    for s in ('train', 'val'):
        a, b = prior[f'{s}_dataloader'], base[f'{s}_dataloader']
        assert a.batch_size == b.batch_size
        assert a.dataset.max_frames == b.dataset.max_frames
    for demo in DEMOS:
        cfg = load_expanded(osp.join(CONFIG_DIR, 'demo', demo))
        assert cfg.demo_data.root == 'data/sscp_demo'
        for s in ('train', 'val', 'test'):
            ds = cfg[f'{s}_dataloader'].dataset
            assert ds.data_root == 'data/sscp_demo'
            types = [t.type for t in ds.pipeline]
            assert 'RandomCropSSC' not in types  # points need the full grid


# --------------------------------------------------------------------------- #
# models and pipelines of every new config
@pytest.mark.parametrize('path', NEW_CONFIGS, ids=rel)
def test_builds_model_with_the_prior_widths(path):
    cfg = load_expanded(path)
    model, priors = model_of(path), priors_of(path)
    tags = priors.split('-')
    sem, vis = tags[0] == 'sem', 'vis' in tags
    assert cfg.model.type == MODEL_TYPE[model]
    assert cfg.model.num_states == (21 if sem else 3 if vis else 2)
    for split in ('train', 'val', 'test'):
        for t in cfg[f'{split}_dataloader'].dataset.pipeline:
            R.TRANSFORMS.build(t)
    net = R.MODELS.build(cfg.model)
    if model == 'ssa-sc':
        # (C + 2) * 32 + 32 = 704 with semantics, 3 * 32 + 32 with
        # visibility only, the original 32 + 32 for the baseline
        assert net.backbone.unet.in_channels == \
            {21: 704, 3: 128, 2: 64}[cfg.model.num_states]
    else:
        # remission (+ 19 one-hot pseudo-labels); 19 logits + 16 features
        # (+ the EMPTY channel)
        assert net.backbone.seg_net.in_channels == (20 if sem else 1)
        assert net.backbone.decoder.stem[0].in_channels == \
            (36 if vis else 35)


def test_product_config_parameter_count():
    net = R.MODELS.build(load_expanded(PRODUCT).model)
    unet = sum(p.numel() for p in net.backbone.unet.parameters())
    assert abs(unet / 1e6 - 27.23) <= 0.02 * 27.23  # issue 5: BEV U-Net


def _expected_labels(path, label_map):
    from sscp_plugin.fileio import read_point_labels
    return label_map.raw_to_train(read_point_labels(path)).astype(np.int64)


@pytest.mark.parametrize('model', list(TAGS))
@pytest.mark.parametrize('priors', DISTINCT)
def test_pipelines_pack_what_the_model_reads(tiny_demo, model, priors):
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.core.prior_states import num_prior_states
    cfg = on_tree(load_expanded(leaf(model, priors)), tiny_demo)
    sem, vis = priors.startswith('sem'), 'vis' in priors.split('-')
    for split in ('train', 'val'):
        dataset = R.DATASETS.build(cfg[f'{split}_dataloader'].dataset)
        info = dataset.get_data_info(0)
        out = dataset[0]
        inputs = out['inputs']
        keys = {'prior', 'points'}
        if split == 'train':
            keys.add('gt_pts_semantic_mask')
        if model == 'js3c-net' and sem:
            keys.add('pts_semantic_mask')
        assert set(inputs) == keys
        n = inputs['points'].shape[0]
        assert inputs['points'].shape == (n, 4) and n > 1000
        prior = inputs['prior']
        assert prior.dtype == torch.uint8 and prior.shape == (256, 256, 32)
        assert out['data_samples'].num_states == cfg.model.num_states == \
            num_prior_states(sem, vis)
        assert int(prior.max()) < cfg.model.num_states
        if split == 'train':
            gt = _expected_labels(info['pts_semantic_mask_path'],
                                  SEMANTIC_KITTI)
            np.testing.assert_array_equal(
                inputs['gt_pts_semantic_mask'].numpy(), gt)
        if 'pts_semantic_mask' in inputs:
            # the pseudo-labels survive the GT loader (KeyMapper)
            src = (
                info['pts_semantic_mask_path']
                if priors.startswith('sem-gt') else info['pseudo_label_path'])
            np.testing.assert_array_equal(
                inputs['pts_semantic_mask'].numpy(),
                _expected_labels(src, SEMANTIC_KITTI))
            if split == 'train' and not priors.startswith('sem-gt'):
                assert (inputs['pts_semantic_mask']
                        != inputs['gt_pts_semantic_mask']).any()


@pytest.mark.parametrize('scope', [None, 'sscp', 'mmengine'])
def test_gt_label_keymapper_builds_under_any_scope(tiny_demo, scope):
    """``KeyMapper`` builds its inner transforms from mmengine's root
    registry: the ``sscp.`` prefix makes them resolve whatever the scope."""
    from contextlib import nullcontext

    from mmengine.registry import DefaultScope

    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    cfg = on_tree(load_expanded(PRODUCT), tiny_demo)
    mapper = next(t for t in cfg.train_dataloader.dataset.pipeline
                  if t.type == 'KeyMapper')
    dataset = R.DATASETS.build(dict(cfg.val_dataloader.dataset, pipeline=[]))
    info = dataset.get_data_info(0)
    ctx = (
        DefaultScope.overwrite_default_scope(scope)
        if scope else nullcontext())
    with ctx:
        t = R.TRANSFORMS.build(mapper)
    sentinel = np.full(3, 7, np.int64)
    results = t(
        dict(
            info,
            points=np.zeros((len(
                _expected_labels(info['pts_semantic_mask_path'],
                                 SEMANTIC_KITTI)), 4), np.float32),
            pts_semantic_mask=sentinel))
    assert results['pts_semantic_mask'] is sentinel
    np.testing.assert_array_equal(
        results['gt_pts_semantic_mask'],
        _expected_labels(info['pts_semantic_mask_path'], SEMANTIC_KITTI))


def _cut_out(sample, lo=(0, 112, 0), size=(32, 32, 32)):
    """A pipeline sample restricted to a sub-box of the grid (points and
    their labels filtered to the box), for a fast model step."""
    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID as G
    box = tuple(slice(a, a + s) for a, s in zip(lo, size))
    inputs = dict(sample['inputs'])
    inputs['prior'] = inputs['prior'][box].contiguous()
    mn = torch.tensor(G.min_bound) + torch.tensor(lo) * G.voxel_size
    mx = mn + torch.tensor(size) * G.voxel_size
    xyz = inputs['points'][:, :3]
    keep = ((xyz >= mn) & (xyz < mx)).all(1)
    for k in ('points', 'pts_semantic_mask', 'gt_pts_semantic_mask'):
        if k in inputs:
            inputs[k] = inputs[k][keep]
    ds = sample['data_samples'].clone()
    ds.gt_ssc = ds.gt_ssc[box].contiguous()
    grid = dict(min_bound=tuple(float(v) for v in mn), dims=size)
    return dict(inputs=inputs, data_samples=ds), grid, int(keep.sum())


@pytest.mark.parametrize(
    'model, priors, options',
    [
        ('ssa-sc', 'baseline', {}),
        ('ssa-sc', 'vis', {}),
        ('ssa-sc', 'sem-witta-vis', {}),
        # the documented one-flag switch of SSA-SC's per-point seg loss
        ('ssa-sc', 'sem-witta-vis', {
            'point_seg_loss_weight': 1.0
        }),
        ('js3c-net', 'baseline', {}),
        ('js3c-net', 'vis', {}),
        ('js3c-net', 'sem-witta', {}),
        ('js3c-net', 'sem-witta-vis', {})
    ])
def test_config_model_trains_on_its_pipeline_output(tiny_demo, model, priors,
                                                    options):
    from mmengine.dataset import pseudo_collate
    from mmengine.optim import build_optim_wrapper
    cfg = on_tree(
        load_expanded(leaf(model, priors)), tiny_demo, splits=('train', ))
    # no random flip: the cut-out box near the sensor must hold the points
    cfg.train_dataloader.dataset.pipeline = [
        t for t in cfg.train_dataloader.dataset.pipeline
        if t.type != 'RandomFlipSSC'
    ]
    dataset = R.DATASETS.build(cfg.train_dataloader.dataset)
    sample, grid, n = _cut_out(dataset[0])
    assert n > 200
    net = R.MODELS.build(dict(cfg.model, grid=grid, **options)).train()
    wrapper = build_optim_wrapper(net, cfg.optim_wrapper)
    before = [p.detach().clone() for p in net.parameters()]
    losses = net.train_step(pseudo_collate([sample, sample]), wrapper)
    assert all(torch.isfinite(v).all() for v in losses.values())
    assert float(losses['loss']) > 0
    changed = sum(not torch.equal(a, p)
                  for a, p in zip(before, net.parameters()))
    assert changed > 0.9 * len(before)
    if model == 'js3c-net':  # the segmentation loss got the GT labels
        assert float(losses['seg_ce']) > 0
    assert ('loss_point_seg' in losses) == bool(options)


@pytest.mark.parametrize('path', NEW_CONFIGS, ids=rel)
def test_eval_pipelines_need_no_gt_point_labels(path):
    """GT point labels are a training input (losses): val/test, and so
    the test split, run without them unless the priors are an oracle's."""
    cfg = load_expanded(path)
    oracle = priors_of(path).startswith('sem-gt')
    for split in ('val', 'test'):
        pipe = cfg[f'{split}_dataloader'].dataset.pipeline
        assert 'KeyMapper' not in [t.type for t in pipe]
        gt = [
            t for t in pipe
            if t.type == 'LoadPseudoLabels' and t.source == 'gt'
        ]
        assert bool(gt) == oracle
    train = [t.type for t in cfg.train_dataloader.dataset.pipeline]
    assert train.count('KeyMapper') == 1


# --------------------------------------------------------------------------- #
# data_root missing
@pytest.mark.parametrize(
    'path',
    [PRODUCT,
     leaf('js3c-net', 'sem-witta-vis'),
     leaf('ssa-sc', 'baseline')],
    ids=rel)
def test_missing_data_root_names_the_keys_that_fix_it(path, tiny_demo,
                                                      tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no data/ here
    cfg = load_expanded(path)
    with pytest.raises(FileNotFoundError) as err:
        R.DATASETS.build(cfg.train_dataloader.dataset)
    msg = str(err.value)
    assert 'data/semantickitti/dataset/sequences' in msg
    keys = [
        f'{s}_dataloader.dataset.data_root' for s in ('train', 'val', 'test')
    ]
    for key in keys:
        assert '--cfg-options' in msg and key in msg, key
    assert 'configs/demo/' in msg and 'make_demo_data.py' in msg
    # a top-level override does not reach the datasets (as the hint says)
    top = load_expanded(path)
    top.merge_from_dict({'data_root': tiny_demo})
    assert top.train_dataloader.dataset.data_root != tiny_demo
    # ... the keys of the hint do
    opts = {k: tiny_demo for k in keys}
    opts.update(
        {k.replace('data_root', 'pseudo_label_root'): tiny_demo
         for k in keys})
    cfg.merge_from_dict(opts)
    for s in ('train', 'val', 'test'):
        assert len(R.DATASETS.build(cfg[f'{s}_dataloader'].dataset)) == 1


def _run(args, cwd, check=True):
    """``tools/train.py ARGS`` as a separate run (forked from the tests'
    pre-imported tool server: the ~5 s of imports once per worker)."""
    env = dict(os.environ)
    env.pop('LOCAL_RANK', None)
    proc = run_script(
        [sys.executable, osp.join(TOOLS, 'train.py')] + args,
        cwd=cwd,
        env=env,
        timeout=1200)
    out = proc.stdout + proc.stderr
    if check:
        assert proc.returncode == 0, out[-6000:]
    return proc.returncode, out


def test_train_without_data_says_how_to_point_at_it(tmp_path):
    rc, out = _run(
        [PRODUCT, '--work-dir', str(tmp_path / 'w')],
        str(tmp_path),
        check=False)
    assert rc != 0
    assert 'FileNotFoundError' in out
    assert 'train_dataloader.dataset.data_root=' in out
    assert 'configs/demo/' in out


# --------------------------------------------------------------------------- #
# the 2-iteration run of the product config
def _skip_unless_slow_enabled(config):
    if slow_requested(config) or torch.cuda.is_available():
        return
    pytest.skip('slow on CPU (SSA-SC at full 256x256x32: 2 train iterations '
                '+ 1 val frame, ~60 s); run with -m slow or '
                'SSCP_RUN_SLOW=1')


def two_iteration_options(root, generate=True):
    """The --cfg-options of the README's 2-iteration demo run
    (``demo_data.root``: tools/train.py generates the default demo tree
    there when it is missing)."""
    opts = [f'demo_data.root={root}'] if generate else []
    for s in ('train', 'val'):
        opts += [
            f'{s}_dataloader.dataset.data_root={root}',
            f'{s}_dataloader.dataset.pseudo_label_root={root}'
        ]
    return opts + [
        'train_dataloader.dataset.max_frames=2',
        'train_dataloader.batch_size=1', 'val_dataloader.dataset.max_frames=1',
        'train_cfg.max_epochs=1', 'default_hooks.logger.interval=1'
    ]


@pytest.mark.slow
def test_ssasc_prior_two_iterations(tmp_path, request):
    _skip_unless_slow_enabled(request.config)
    from sscp_plugin.demo import ensure_demo_data
    root = ensure_demo_data(
        str(tmp_path / 'sscp_demo'),
        sequences={
            '00': 2,
            '08': 1
        },
        azimuth_steps=256,
        progress=False)
    work = tmp_path / 'work'
    _, out = _run([PRODUCT, '--work-dir',
                   str(work), '--cfg-options'] +
                  two_iteration_options(root, generate=False), str(tmp_path))
    assert 'Epoch(train) [1][2/2]' in out  # exactly 2 iterations
    assert '[1][3/' not in out
    assert 'SSC results over 1 samples' in out
    assert 'generating the demo' not in out  # the tiny tree was used
    # z_offset='auto' recognises the demo's v1.1 layout
    assert '-> 0' in out and 'z_offset=auto' in out
    ckpt = work / 'epoch_1.pth'
    assert ckpt.is_file()
    state = torch.load(
        str(ckpt), map_location='cpu', weights_only=False, mmap=True)
    assert (state['meta']['epoch'], state['meta']['iter']) == (1, 2)
    # the prior-widened BEV U-Net: 21 states x 32 heights + 32 features
    assert state['state_dict']['backbone.unet.inc.0.weight'].shape[1] == 704
