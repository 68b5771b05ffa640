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
import sys
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from mmengine.config import Config
from mmengine.registry import init_default_scope

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.demo import ensure_demo_data
from sscp_plugin.evaluation.submission import check_submission
from sscp_plugin.fileio import read_voxel_labels
from sscp_plugin.registry import MODELS
from tests.helpers.tiny_demo import (TOOL_ENV, skip_unless_slow,
                                     write_tiny_config)
from tests.helpers.tool_server import run_script
from tests.helpers.toy_plugin import (TOOLS, load_tool, run_tool,
                                      write_toy_files)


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


# --------------------------------------------------------------------------- #
# --submission-zip: check the written folder, then zip it for the server
def test_submission_zip_needs_submission_dir(test_tool, toy_cfg, capsys):
    with pytest.raises(SystemExit) as info:
        test_tool.parse_args([toy_cfg, 'ck.pth', '--submission-zip'])
    assert info.value.code == 2
    assert '--submission-zip needs --submission-dir' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        test_tool.parse_args([
            toy_cfg, 'ck.pth', '--submission-dir', 's', '--submission-zip',
            's.tar'
        ])
    assert 'must end with .zip' in capsys.readouterr().err

    def zip_arg(*extra):
        return test_tool.parse_args([toy_cfg, 'ck.pth', *extra]).submission_zip

    assert zip_arg() is None
    assert zip_arg('--submission-dir', 's') is None
    assert zip_arg('--submission-dir', 'out/sub/',
                   '--submission-zip') == 'out/sub.zip'
    assert zip_arg('--submission-dir', 'sub', '--submission-zip',
                   'up/load.zip') == 'up/load.zip'


def _fake_tree(tmp_path):
    """A dataset tree with frames 11/000000 and 11/000005, and a complete
    submission folder for it (zeros are raw id 0, valid)."""
    root, sub = tmp_path / 'kitti', tmp_path / 'sub'
    for frame in ('000000', '000005'):
        vox = root / 'sequences' / '11' / 'voxels'
        vox.mkdir(parents=True, exist_ok=True)
        (vox / f'{frame}.bin').write_bytes(bytes(256 * 256 * 4))
        pred = sub / 'sequences' / '11' / 'predictions'
        pred.mkdir(parents=True, exist_ok=True)
        (pred / f'{frame}.label').write_bytes(bytes(256 * 256 * 32 * 2))
    return str(root), sub


def test_finish_submission_zips_a_checked_folder(test_tool, tmp_path,
                                                 monkeypatch):
    logged = []
    monkeypatch.setattr(test_tool, 'print_log',
                        lambda msg, **kw: logged.append(msg))
    root, sub = _fake_tree(tmp_path)
    zip_path = str(tmp_path / 'up' / 'sub.zip')
    out = test_tool.finish_submission(
        str(sub), zip_path, data_root=root, split='test', sequences=['11'])
    assert out == zip_path
    with zipfile.ZipFile(zip_path) as zf:
        assert sorted(n for n in zf.namelist() if n.endswith('.label')) == [
            'sequences/11/predictions/000000.label',
            'sequences/11/predictions/000005.label'
        ]
    assert logged[0].splitlines()[0].endswith(': OK')
    size = os.path.getsize(zip_path)
    assert logged[1] == (f'submission zip: {zip_path} ({size:,} bytes, '
                         f'{size / 2**20:.1f} MiB)')

    # a frame missing: the report is logged, nothing is written
    os.remove(sub / 'sequences' / '11' / 'predictions' / '000005.label')
    logged.clear()
    refused = str(tmp_path / 'refused.zip')
    with pytest.raises(test_tool.SubmissionError) as info:
        test_tool.finish_submission(
            str(sub), refused, data_root=root, sequences=['11'])
    assert str(info.value).startswith('submission check failed (1 missing)')
    assert '\n' not in str(info.value)
    assert not os.path.exists(refused)
    assert len(logged) == 1 and 'NOT ACCEPTED' in logged[0]
    assert 'missing: sequences/11/predictions/000005.label' in logged[0]


def test_submission_target_of_the_test_dataset(test_tool):
    NS = SimpleNamespace
    inner = NS(data_root='/d', split='test', sequences=['11', '12'])
    runner = NS(test_dataloader=NS(dataset=NS(dataset=inner, times=2)))
    assert test_tool.submission_target(runner) == dict(
        data_root='/d', split='test', sequences=['11', '12'])
    # a dataset without a tree (the toy one): format-only check
    runner = NS(test_dataloader=NS(dataset=NS(num=4)))
    assert test_tool.submission_target(runner) == dict(
        data_root=None, split=None, sequences=None)


def test_refused_submission_exits_1_in_one_line(test_tool, monkeypatch,
                                                capsys):

    def refuse(argv=None):
        raise test_tool.SubmissionError('submission check failed (2 bad)')

    monkeypatch.setattr(test_tool, 'main', refuse)
    assert test_tool.console_main() == 1
    assert capsys.readouterr().err == (
        'error: submission check failed (2 bad)\n')


def test_submission_zip_end_to_end_on_demo_data(tmp_path, request):
    """tools/test.py on a 1-frame demo val split: the folder is checked
    against the tree and zipped; a stale extra file refuses the zip."""
    skip_unless_slow(request.config)
    root = str(tmp_path / 'demo')
    params = dict(sequences={'08': 1}, azimuth_steps=256)
    ensure_demo_data(root, progress=False, **params)
    cfg_path = write_tiny_config(
        tmp_path / 'tiny.py',
        root,
        extra=f'demo_data = dict(root={root!r}, sequences={{"08": 1}}, '
        'azimuth_steps=256, progress=False)\n')
    init_default_scope('sscp')
    torch.manual_seed(0)
    model = MODELS.build(Config.fromfile(cfg_path).model)
    ckpt = str(tmp_path / 'ck.pth')
    torch.save({'state_dict': model.state_dict(), 'meta': {}}, ckpt)

    def test_py(sub):
        env = dict(os.environ, **TOOL_ENV)
        env.pop('LOCAL_RANK', None)
        return run_script([
            sys.executable,
            osp.join(TOOLS, 'test.py'), cfg_path, ckpt, '--work-dir',
            str(tmp_path / 'wd'), '--submission-dir',
            str(sub), '--submission-zip'
        ],
                          cwd=str(tmp_path),
                          env=env,
                          timeout=600)

    sub = tmp_path / 'sub'
    proc = test_py(sub)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert 'submission zip: ' + str(sub) + '.zip (' in out
    report = check_submission(str(sub) + '.zip', data_root=root, split='val')
    assert report.ok, report.summary()
    assert report.found == report.expected == 1

    stale = tmp_path / 'stale'
    pred = stale / 'sequences' / '08' / 'predictions'
    pred.mkdir(parents=True)
    (pred / '000099.label').write_bytes(bytes(256 * 256 * 32 * 2))
    proc = test_py(stale)
    assert proc.returncode == 1, proc.stdout[-3000:]
    assert proc.stderr.strip().splitlines()[-1].startswith(
        'error: submission check failed (1 extra)')
    assert 'extra: sequences/08/predictions/000099.label' in proc.stdout
    assert not (tmp_path / 'stale.zip').exists()
