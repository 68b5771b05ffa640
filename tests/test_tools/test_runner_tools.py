"""tools/train.py and tools/test.py: arguments, config handling, and a real
run (train -> resume -> test with submission) from another working directory
on a toy model/dataset, so it needs none of the heavy components.

The scripts are thin wrappers of :mod:`sscp_plugin.cli.train` and
:mod:`sscp_plugin.cli.test`; the in-process tests use those modules (their
globals are what ``monkeypatch`` must replace), the real runs the scripts.
"""
import importlib
import os
import os.path as osp

import numpy as np
import pytest
from mmengine.config import Config

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.fileio import read_voxel_labels
from tests.test_tools.toy_plugin import load_tool, run_tool, write_toy_files


@pytest.fixture(scope='module')
def train_tool():
    return importlib.import_module('sscp_plugin.cli.train')


@pytest.fixture(scope='module')
def test_tool():
    return importlib.import_module('sscp_plugin.cli.test')


@pytest.mark.parametrize('name', ['train', 'test'])
def test_scripts_wrap_the_package_tools(name):
    script = load_tool(name)
    impl = importlib.import_module(f'sscp_plugin.cli.{name}')
    for attr in ('main', 'parse_args', 'setup_cfg', 'build_runner'):
        assert getattr(script, attr) is getattr(impl, attr)


@pytest.fixture(autouse=True)
def _keep_env(monkeypatch):
    monkeypatch.setenv('LOCAL_RANK', os.environ.get('LOCAL_RANK', '0'))


@pytest.fixture
def toy_cfg(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))  # Config.fromfile imports it
    return write_toy_files(tmp_path)


# --------------------------------------------------------------------------- #
# argument handling
def test_train_work_dir_default_and_override(train_tool, toy_cfg):
    cfg = train_tool.setup_cfg(train_tool.parse_args([toy_cfg]))
    assert cfg.work_dir == osp.join('./work_dirs', 'toy_ssc_1xb2-1e_toy')
    assert cfg.launcher == 'none'
    assert cfg.resume is False and cfg.load_from is None
    cfg = train_tool.setup_cfg(
        train_tool.parse_args([
            toy_cfg, '--work-dir', '/tmp/wd', '--cfg-options',
            'train_cfg.max_epochs=7', 'model.type=Other',
            'train_dataloader.dataset.num=9'
        ]))
    assert cfg.work_dir == '/tmp/wd'
    assert cfg.train_cfg.max_epochs == 7
    assert cfg.model.type == 'Other'
    assert cfg.train_dataloader.dataset.num == 9


def test_train_config_work_dir_wins_over_default(train_tool, toy_cfg):
    cfg = train_tool.setup_cfg(
        train_tool.parse_args(
            [toy_cfg, '--cfg-options', 'work_dir=/tmp/from_cfg']))
    assert cfg.work_dir == '/tmp/from_cfg'


def test_train_amp_resume_launcher(train_tool, toy_cfg, monkeypatch):
    args = train_tool.parse_args([
        toy_cfg, '--amp', '--resume', '--launcher', 'pytorch', '--local-rank',
        '3'
    ])
    monkeypatch.setattr(train_tool, 'get_device', lambda: 'cpu')
    with pytest.raises(ValueError, match='--amp needs an accelerator'):
        train_tool.setup_cfg(args)
    monkeypatch.setattr(train_tool, 'get_device', lambda: 'cuda')
    cfg = train_tool.setup_cfg(args)
    assert cfg.optim_wrapper.type == 'AmpOptimWrapper'
    assert cfg.optim_wrapper.loss_scale == 'dynamic'
    assert cfg.resume is True and cfg.load_from is None  # latest in work dir
    assert cfg.launcher == 'pytorch'
    assert args.local_rank == 3
    cfg = train_tool.setup_cfg(
        train_tool.parse_args([toy_cfg, '--resume', 'some/epoch_3.pth']))
    assert cfg.resume is True and cfg.load_from == 'some/epoch_3.pth'
    with pytest.raises(SystemExit):
        train_tool.parse_args([toy_cfg, '--launcher', 'nope'])


def test_train_auto_scale_lr(train_tool, toy_cfg):
    with pytest.raises(RuntimeError, match='auto_scale_lr'):
        train_tool.setup_cfg(
            train_tool.parse_args([toy_cfg, '--auto-scale-lr']))
    cfg = train_tool.setup_cfg(
        train_tool.parse_args([
            toy_cfg, '--auto-scale-lr', '--cfg-options',
            'auto_scale_lr.base_batch_size=4', 'auto_scale_lr.enable=False'
        ]))
    assert cfg.auto_scale_lr.enable is True


def test_test_tool_checkpoint_submission_show_dir(test_tool, toy_cfg,
                                                  monkeypatch):
    logged = []
    monkeypatch.setattr(test_tool, 'print_log',
                        lambda msg, **kw: logged.append(msg))
    cfg = test_tool.setup_cfg(
        test_tool.parse_args([
            toy_cfg, 'ck.pth', '--submission-dir', 'sub', '--show-dir', 'vis'
        ]))
    assert cfg.load_from == 'ck.pth' and cfg.resume is False
    assert cfg.work_dir == osp.join('./work_dirs', 'toy_ssc_1xb2-1e_toy')
    assert cfg.test_evaluator.submission_dir == 'sub'
    assert cfg.custom_hooks[-1] == dict(
        type='SSCVisualizationHook', out_dir='vis', interval=1)


@pytest.mark.parametrize('evaluator', [
    None,
    dict(type='SSCMetric'),
    [dict(type='Other'), dict(type='sscp.SSCMetric')],
    dict(type='Evaluator', metrics=[dict(type='SSCMetric')]),
    [dict(type='Other')],
])
def test_submission_dir_reaches_the_metric(test_tool, evaluator):
    cfg = Config(dict(test_evaluator=evaluator))
    test_tool._set_submission_dir(cfg, 'out')
    ev = cfg.test_evaluator
    metrics = ev if isinstance(ev, list) else ev.get('metrics', [ev])
    metrics = metrics if isinstance(metrics, list) else [metrics]
    ssc = [m for m in metrics if m['type'] in ('SSCMetric', 'sscp.SSCMetric')]
    assert len(ssc) == 1 and ssc[0]['submission_dir'] == 'out'


def test_unregistered_type_gives_custom_imports_hint(train_tool, toy_cfg,
                                                     tmp_path):
    cfg = train_tool.setup_cfg(
        train_tool.parse_args([
            toy_cfg, '--work-dir',
            str(tmp_path / 'wd'), '--cfg-options', 'model.type=NoSuchSSCModel'
        ]))
    with pytest.raises(KeyError) as info:
        train_tool.build_runner(cfg)
    assert 'NoSuchSSCModel is not in the' in str(info.value)
    assert "custom_imports=dict(imports=['sscp_plugin']" in str(info.value)


# --------------------------------------------------------------------------- #
# real runs through the scripts, from an unrelated working directory
def test_train_resume_test_end_to_end(toy_cfg, tmp_path):
    toy_dir = osp.dirname(toy_cfg)
    cwd = tmp_path / 'elsewhere'
    cwd.mkdir()
    out = run_tool(['train.py', toy_cfg], cwd, toy_dir)
    work_dir = cwd / 'work_dirs' / 'toy_ssc_1xb2-1e_toy'
    assert (work_dir / 'epoch_1.pth').is_file()
    assert 'SSC results over 3 samples' in out  # the metric table, val
    assert 'mIoU' in out
    assert list(work_dir.glob('best_mIoU_epoch_1.pth'))  # save_best='mIoU'

    out = run_tool([
        'train.py', toy_cfg, '--resume', '--cfg-options',
        'train_cfg.max_epochs=2'
    ], cwd, toy_dir)
    assert 'resumed epoch: 1' in out  # needs the torch>=2.6 loader fix
    assert (work_dir / 'epoch_2.pth').is_file()

    # test split (no labels) with a submission
    sub = tmp_path / 'submission'
    out = run_tool([
        'test.py', toy_cfg,
        str(work_dir / 'epoch_2.pth'), '--submission-dir',
        str(sub), '--cfg-options', 'test_dataloader.dataset.with_gt=False',
        'test_dataloader.dataset.sequence=11'
    ], cwd, toy_dir)
    assert 'no ground-truth labels' in out
    files = sorted(os.listdir(sub / 'sequences' / '11' / 'predictions'))
    assert files == ['000000.label', '000005.label', '000010.label']
    raw = read_voxel_labels(
        str(sub / 'sequences/11/predictions/000005.label'), (8, 8, 4))
    assert set(np.unique(SEMANTIC_KITTI.raw_to_ssc(raw))) <= set(range(20))
