"""tools/precompute_priors.py end to end (and its library,
sscp_plugin.apis.precompute_job) on a tiny private demo tree.

The tree (train 00: 2 frames, val/test 08: 1 frame, 64 x 256 rays per scan)
is generated once per module in a temp dir (~5 s); each test works on its
own copy of it, so cache files never leak between tests.
"""
import glob
import importlib.util
import os
import os.path as osp
import shutil
import sys

import numpy as np
import pytest
from mmengine.config import Config

from sscp_plugin.apis import precompute_job as api
from tests.helpers.tool_server import run_script

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOL = osp.join(REPO, 'tools', 'precompute_priors.py')
DEMO_PRIOR = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
DEMO_BASELINE = osp.join(REPO, 'configs', 'demo',
                         'lmscnet-ss_baseline_demo.py')

CFG = '''
_base_ = [{base!r}]
root = {root!r}
demo_data = None
train_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root))
val_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root))
test_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root))
'''


def _load_tool():
    spec = importlib.util.spec_from_file_location('precompute_priors', TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


tool = _load_tool()


@pytest.fixture(scope='module')
def demo_tree(tmp_path_factory):
    from sscp_plugin.demo import generate_demo_dataset
    root = str(tmp_path_factory.mktemp('demo') / 'tree')
    generate_demo_dataset(
        root, sequences={
            '00': 2,
            '08': 1
        }, azimuth_steps=256, progress=False)
    return root


@pytest.fixture
def tree(demo_tree, tmp_path):
    root = str(tmp_path / 'tree')
    shutil.copytree(demo_tree, root)
    return root


def write_cfg(tmp_path, root, base=DEMO_PRIOR, extra='', name='cfg.py'):
    path = str(tmp_path / name)
    with open(path, 'w') as f:
        f.write(CFG.format(base=base, root=root) + extra)
    return path


def entries(cache_root):
    return sorted(
        glob.glob(osp.join(cache_root, '*', 'sequences', '*', '*.npz')))


def leftovers(root):
    return [
        osp.join(d, f) for d, _, fs in os.walk(root) for f in fs
        if f.endswith('.tmp')
    ]


def uncached_priors(cfg_path, split):
    """Each frame's prior through the config's own (uncached) pipeline."""
    from sscp_plugin.datasets.prior_stage import runnable_dataset_cfg
    from sscp_plugin.registry import DATASETS, TRANSFORMS, build_in_scope
    cfg = Config.fromfile(cfg_path)
    ds_cfg = runnable_dataset_cfg(cfg[f'{split}_dataloader'].dataset.to_dict())
    pipeline = ds_cfg.pop('pipeline')
    stop = [t['type'] for t in pipeline].index('BuildPriorTensor') + 1
    ds = build_in_scope(DATASETS, dict(ds_cfg, pipeline=[]))
    steps = [build_in_scope(TRANSFORMS, t) for t in pipeline[:stop]]
    out = {}
    for i in range(len(ds)):
        r = ds.get_data_info(i)
        for t in steps:
            r = t(r)
        out[r['token']] = r['prior']
    return out


def run(argv, capsys):
    rc = tool.main(argv)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# --------------------------------------------------------------------------- #
def test_precompute_then_skip_then_read_through_the_generated_config(
        tree, tmp_path, capsys):
    from sscp_plugin.datasets.prior_stage import dataset_pipeline
    from sscp_plugin.fileio import read_cache_entry
    from sscp_plugin.registry import DATASETS, build_in_scope
    cfg = write_cfg(tmp_path, tree)
    out_cfg = str(tmp_path / 'configs' / 'cached.py')
    cache_root = osp.join(tree, 'priors_cache')  # default: beside the data
    rc, out, err = run(
        [cfg, '--workers', '2', '--no-progress', '--out-config', out_cfg],
        capsys)
    assert rc == 0, out + err
    # train 00 (2 frames) + val 08 (1); test = val: shared, computed once
    assert '3 entries: 3 written, 0 refreshed' in out, out
    assert '1 shared with an earlier split' in out, out
    assert 'KiB per frame' in out
    files = entries(cache_root)
    assert [osp.basename(osp.dirname(f)) for f in files] == ['00', '00', '08']
    assert len(glob.glob(osp.join(cache_root, '*', 'cache_meta.json'))) == 1
    assert leftovers(cache_root) == []
    expected = {**uncached_priors(cfg, 'train'), **uncached_priors(cfg, 'val')}
    got = {
        read_cache_entry(f)['meta']['token']: read_cache_entry(f)['prior']
        for f in files
    }
    assert sorted(got) == sorted(expected) == [
        '00/000000', '00/000005', '08/000000'
    ]
    for token, prior in expected.items():
        np.testing.assert_array_equal(got[token], prior)

    # second run: everything valid, nothing rewritten
    mtimes = [os.stat(f).st_mtime_ns for f in files]
    rc, out, err = run([cfg, '--workers', '2', '--no-progress'], capsys)
    assert rc == 0, out + err
    assert '0 written, 0 refreshed (stale/corrupt), 3 skipped' in out, out
    assert [os.stat(f).st_mtime_ns for f in files] == mtimes
    # the snippet to enable the cache: the prior stage's cache root
    assert f"prior=dict(cache=dict(root='{cache_root}'))" in out

    # the generated config reads the cache: every train frame is a hit
    gen = Config.fromfile(out_cfg)
    ds_cfg = gen.train_dataloader.dataset.to_dict()
    assert ds_cfg['prior']['cache'] == dict(root=cache_root)
    steps = dataset_pipeline(ds_cfg)
    assert [t['type'] for t in steps] == [
        'LoadLidarScan', 'LoadSSCTarget', 'CachedPriors', 'RandomFlipSSC',
        'RandomCropSSC', 'PackSSCInputs'
    ]
    assert steps[2]['cache_root'] == cache_root
    ds = build_in_scope(DATASETS, ds_cfg)
    crop = tuple(steps[4]['crop_size'])  # the config's crop
    for i in range(len(ds)):
        assert ds[i]['inputs']['prior'].shape == crop
    # the demo dataset keeps the head in memory: CachedPriors is inside
    head = ds.pipeline.transforms[0]
    assert type(head).__name__ == 'CacheInMemory'
    stats = head.transforms[2].stats
    assert stats['hit'] == 2 and stats['miss'] == 0, stats
    # and the tool recognises it
    rc, out, _ = run([out_cfg, '--no-progress'], capsys)
    assert rc == 0 and 'already reads this cache' in out, out


def test_changed_label_file_is_refreshed(tree, tmp_path, capsys):
    cfg = write_cfg(tmp_path, tree)
    assert run([cfg, '--split', 'train', '--workers', '1', '--no-progress'],
               capsys)[0] == 0
    pred = osp.join(tree, 'sequences', '00', 'predictions', '000005.label')
    st = os.stat(pred)
    os.utime(pred, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    rc, out, err = run(
        [cfg, '--split', 'train', '--workers', '1', '--no-progress'], capsys)
    assert rc == 0, out + err
    assert '0 written, 1 refreshed (stale/corrupt), 1 skipped' in out, out


def test_split_and_cache_dir(tree, tmp_path, capsys):
    cfg = write_cfg(tmp_path, tree)
    cache = str(tmp_path / 'elsewhere')
    rc, out, err = run(
        [cfg, '--split', 'val', '--cache-dir', cache, '--no-progress'], capsys)
    assert rc == 0, out + err
    assert [osp.basename(osp.dirname(f)) for f in entries(cache)] == ['08']
    assert not osp.exists(osp.join(tree, 'priors_cache'))
    assert f"cache=dict(root='{cache}')" in out  # the printed snippet


def test_changed_setting_gets_its_own_cache(tree, tmp_path, capsys):
    cfg = write_cfg(tmp_path, tree)
    assert run([cfg, '--split', 'val', '--no-progress'], capsys)[0] == 0
    rc, out, err = run([
        cfg, '--split', 'val', '--no-progress', '--cfg-options',
        'val_dataloader.dataset.prior.delta=0.4'
    ], capsys)
    assert rc == 0, out + err
    assert '1 written' in out
    dirs = glob.glob(osp.join(tree, 'priors_cache', '*', 'cache_meta.json'))
    assert len(dirs) == 2


def test_nothing_to_precompute_exits_non_zero(tree, tmp_path, capsys):
    cfg = write_cfg(tmp_path, tree, base=DEMO_BASELINE, name='base.py')
    cfg_none = write_cfg(
        tmp_path,
        tree,
        name='none.py',
        extra='''
__plain = dict(pipeline=[dict(type='LoadLidarScan')], prior=None,
               post_pipeline=[])
train_dataloader = dict(dataset=__plain)
val_dataloader = dict(dataset=__plain)
test_dataloader = dict(dataset=__plain)
''')
    rc, out, err = run([cfg_none, '--no-progress'], capsys)
    assert rc == 1 and 'nothing to precompute' in err, out + err
    assert not osp.exists(osp.join(tree, 'priors_cache'))
    # the baseline has BuildPriorTensor only: still cacheable
    rc, out, err = run([cfg, '--split', 'val', '--no-progress'], capsys)
    assert rc == 0, out + err


def test_uncacheable_pipeline_and_unwritable_cache_are_explained(
        tree, tmp_path, capsys):
    cfg = write_cfg(
        tmp_path,
        tree,
        extra='''
val_dataloader = dict(dataset=dict(prior=None, post_pipeline=[], pipeline=[
    dict(type='LoadLidarScan'), dict(type='RandomFlipSSC'),
    dict(type='BuildPriorTensor', semantic=False, visibility=False)]))
''')
    rc, out, err = run([cfg, '--split', 'val', '--no-progress'], capsys)
    assert rc == 2 and 'RandomFlipSSC' in err, out + err
    blocker = tmp_path / 'a_file'
    blocker.write_text('x')
    rc, out, err = run([
        write_cfg(tmp_path, tree, name='ok.py'), '--split', 'val',
        '--cache-dir',
        str(blocker / 'cache'), '--no-progress'
    ], capsys)
    assert rc == 2 and '--cache-dir' in err and str(blocker) in err, err


def test_failed_frame_is_reported_and_the_rest_written(tree, tmp_path, capsys):
    bad = osp.join(tree, 'sequences', '00', 'predictions', '000000.label')
    with open(bad, 'r+b') as f:
        f.truncate(6)
    rc, out, err = run([
        write_cfg(tmp_path, tree), '--split', 'train', '--workers', '2',
        '--no-progress'
    ], capsys)
    assert rc == 1
    assert '1 written' in out and '1 failed' in out, out
    assert '00/000000' in err and bad in err, err
    assert leftovers(osp.join(tree, 'priors_cache')) == []


def test_interrupt_removes_the_temp_files_of_the_run(tree, tmp_path,
                                                     monkeypatch):
    cache = osp.join(tree, 'priors_cache')

    def interrupted(tasks, workers, progress):
        # a worker died between creating its temp file and the rename
        seq = osp.join(glob.glob(osp.join(cache, '*'))[0], 'sequences', '00')
        os.makedirs(seq, exist_ok=True)
        open(osp.join(seq, '.000000-abcd.npz.x1.tmp'), 'wb').close()
        raise KeyboardInterrupt

    monkeypatch.setattr(api, 'run_tasks', interrupted)
    with pytest.raises(KeyboardInterrupt):
        tool.main(
            [write_cfg(tmp_path, tree), '--split', 'train', '--no-progress'])
    assert leftovers(cache) == [] and entries(cache) == []


# --------------------------------------------------------------------------- #
# pipeline surgery (find_prior_transforms / wrap_prior_transforms)
GRID = dict(min_bound=(0.0, -3.2, -0.8), voxel_size=0.2, dims=(32, 32, 8))


def _prior_cfgs():
    return [
        dict(type='LoadPseudoLabels', source='label'),
        dict(
            type='RaycastVisibility',
            delta=0.2,
            safety_margin=3,
            mode='ours',
            grid=GRID),
        dict(
            type='BuildPriorTensor', semantic=True, visibility=True, grid=GRID)
    ]


def test_crop_size_and_other_pipeline_steps_do_not_change_the_key(tmp_path):

    def pipeline(crop):
        return ([dict(type='LoadLidarScan'),
                 dict(type='LoadSSCTarget')] + _prior_cfgs() + [
                     dict(type='RandomFlipSSC', flip_ratio_y=0.5),
                     dict(type='RandomCropSSC', crop_size=crop),
                     dict(type='PackSSCInputs', keys=('prior', ))
                 ])

    from sscp_plugin.registry import TRANSFORMS, build_in_scope
    keys = set()
    for crop in ((16, 16, 8), (32, 32, 8)):
        wrapped = api.wrap_prior_transforms(pipeline(crop), str(tmp_path))
        entry = next(e for e in wrapped if e['type'] == 'CachedPriors')
        keys.add(build_in_scope(TRANSFORMS, entry).settings_key)
    assert len(keys) == 1


def test_find_and_wrap_prior_transforms():
    pipe = ([dict(type='LoadLidarScan'),
             dict(type='LoadSSCTarget')] + _prior_cfgs() + [
                 dict(
                     type='PackSSCInputs',
                     keys=('prior', 'points', 'pts_semantic_mask'))
             ])
    assert api.find_prior_transforms(pipe) == (2, 5)
    wrapped = api.wrap_prior_transforms(pipe, 'C', write=True)
    assert [e['type'] for e in wrapped] == [
        'LoadLidarScan', 'LoadSSCTarget', 'CachedPriors', 'PackSSCInputs'
    ]
    assert wrapped[2]['keys'] == ('prior', 'num_states', 'pts_semantic_mask')
    assert wrapped[2]['transforms'] == _prior_cfgs()
    assert wrapped[2]['write'] is True and wrapped[2]['cache_root'] == 'C'
    assert pipe[2]['type'] == 'LoadPseudoLabels'  # input untouched
    # already wrapped: found as one entry, cache_root replaced
    assert api.find_prior_transforms(wrapped) == (2, 3)
    assert api.wrap_prior_transforms(wrapped, 'D')[2]['cache_root'] == 'D'
    assert api.find_prior_transforms([dict(type='LoadLidarScan')]) is None
    with pytest.raises(ValueError, match='not adjacent'):
        api.find_prior_transforms(_prior_cfgs()[:1] +
                                  [dict(type='LoadSSCTarget')] +
                                  _prior_cfgs()[1:])
    with pytest.raises(ValueError, match='RandomFlipSSC'):
        api.find_prior_transforms([dict(type='RandomFlipSSC')] + _prior_cfgs())
    with pytest.raises(ValueError, match='no prior transforms'):
        api.wrap_prior_transforms([dict(type='LoadLidarScan')], 'C')


def test_child_config_text_parses_and_nests_dataset_wrappers(tmp_path):
    pipeline = [
        dict(type='LoadLidarScan'),
        dict(type='BuildPriorTensor', semantic=False, visibility=False),
        dict(type='RandomCropSSC', crop_size=(64, 64, 32)),
        dict(type='PackSSCInputs', keys=('prior', ))
    ]
    job = api.PrecomputeJob('train', None, [], None, ('dataset', 'dataset'),
                            pipeline, api.wrap_prior_transforms(pipeline, 'C'))
    text = api.format_child_config(DEMO_PRIOR, [job])
    path = tmp_path / 'child.py'
    path.write_text(text)
    cfg = Config.fromfile(str(path))
    pipe = cfg.train_dataloader.dataset.dataset.pipeline
    assert [t.type for t in pipe] == [
        'LoadLidarScan', 'CachedPriors', 'RandomCropSSC', 'PackSSCInputs'
    ]
    assert pipe[2].crop_size == (64, 64, 32)
    assert pipe[1].transforms == pipeline[1:2]


def test_command_line_help():
    r = run_script([sys.executable, TOOL, '--help'],
                   capture_output=True,
                   text=True,
                   timeout=120,
                   cwd=REPO)
    assert r.returncode == 0, r.stderr
    for opt in ('--split', '--cache-dir', '--workers', '--out-config',
                '--cfg-options'):
        assert opt in r.stdout
