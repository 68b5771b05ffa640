"""tools/study.py end to end on a toy study: two toy rows that really train
(tools/train.py subprocesses, 1 epoch each) plus one row that fails, then
collect-only, a stale row after a changed option, a dry run and an invalid
study file."""
import csv
import importlib.util
import os
import os.path as osp
import re
import sys

import pytest

from tests.helpers.tool_server import run_script
from tests.helpers.toy_plugin import TOOLS, write_toy_files

STUDY = '''
study = dict(
    name='toy',
    title='Toy study',
    work_root={root!r},
    cfg_options={{'train_dataloader.dataset.num': 2}},
    rows=[
        dict(backbone='Toy', variant='baseline', baseline=True,
             config={config!r}),
        dict(backbone='Toy', variant='+lr', name='toy_lr', config={config!r},
             cfg_options={{'optim_wrapper.optimizer.lr': 0.1}}),
        dict(backbone='Toy2', variant='baseline', baseline=True,
             name='toy_broken', config={config!r},
             cfg_options={{'model.type': 'NoSuchSSCModel'}}),
    ])
'''


def _study(args, cwd, toy_dir, timeout=300):
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(
        [toy_dir] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    env.pop('LOCAL_RANK', None)
    proc = run_script(
        [sys.executable, osp.join(TOOLS, 'study.py')] + list(args),
        cwd=str(cwd),
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout)
    return proc.returncode, proc.stdout + proc.stderr


def _logged_miou(log_path):
    """The last mIoU of SSCMetric's table in a training log."""
    with open(log_path) as f:
        values = re.findall(
            r'^\| mIoU\s+\|\s+([0-9.]+) \|', f.read(), flags=re.M)
    assert values, log_path
    return float(values[-1])


@pytest.fixture(scope='module')
def toy_study(tmp_path_factory):
    base = tmp_path_factory.mktemp('study_tool')
    toy_dir = str(base)
    config = write_toy_files(toy_dir)
    root = base / 'runs'
    study = base / 'study_toy.py'
    study.write_text(STUDY.format(root=str(root), config=config))
    cwd = base / 'elsewhere'
    cwd.mkdir()
    rc, out = _study([
        str(study), '--out-dir',
        str(base / 'out'), '--heartbeat', '0', '--jobs', '2'
    ], cwd, toy_dir)
    return dict(
        base=base,
        toy_dir=toy_dir,
        root=root,
        study=str(study),
        cwd=cwd,
        rc=rc,
        out=out)


def test_study_runs_and_writes_table(toy_study):
    rc, out, root = toy_study['rc'], toy_study['out'], toy_study['root']
    assert rc == 1, out[-4000:]  # one row failed
    assert '[1/3] Toy / baseline: done in' in out
    assert '[3/3] Toy2 / baseline: FAILED in' in out
    out_dir = toy_study['base'] / 'out'
    assert sorted(
        os.listdir(out_dir)) == ['study.csv', 'study.md', 'teaser.png']
    assert os.path.getsize(out_dir / 'teaser.png') > 10_000

    with open(out_dir / 'study.csv') as f:
        rows = list(csv.DictReader(f))
    assert [(r['backbone'], r['variant'], r['status'])
            for r in rows] == [('Toy', 'baseline', 'ok'), ('Toy', '+lr', 'ok'),
                               ('Toy2', 'baseline', 'failed')]
    # the numbers are those SSCMetric printed in each run's log (2 decimals)
    logs = [
        root / 'toy_ssc_1xb2-1e_toy' / 'study_train.log',
        root / 'toy_lr' / 'study_train.log'
    ]
    mious = [_logged_miou(p) for p in logs]
    for r, miou in zip(rows, mious):
        assert float(r['mIoU']) == pytest.approx(miou, abs=0.005)
        assert r['step'] == '1'
    assert float(rows[1]['delta_mIoU']) == pytest.approx(
        float(rows[1]['mIoU']) - float(rows[0]['mIoU']))
    # the second row really ran with its option
    dumped = open(root / 'toy_lr' / 'toy_lr.py').read()
    assert 'lr=0.1' in dumped

    md = open(out_dir / 'study.md').read()
    assert md.startswith('# Toy study\n')
    shown = [f'{float(r["mIoU"]):.1f}' for r in rows[:2]]
    delta = round(float(shown[1]) - float(shown[0]), 1)
    delta = '+0.0' if delta == 0 else f'{delta:+.1f}'
    assert re.search(
        rf'^\| Toy \| baseline \| [0-9.]+ \| – \| '
        rf'{re.escape(shown[0])} \| – \|$',
        md,
        flags=re.M), md
    assert re.search(
        rf'^\| Toy \| \+lr \| [0-9.]+ \| [+-][0-9.]+ \| '
        rf'{re.escape(shown[1])} \| {re.escape(delta)} \|$',
        md,
        flags=re.M), md
    assert '| Toy2 | baseline | failed |  | failed |  |' in md
    broken_log = root / 'toy_broken' / 'study_train.log'
    assert 'NoSuchSSCModel is not in the' in broken_log.read_text()
    assert 'study_train.log' in md.split('Rows without a result')[1]
    assert str(broken_log) in out  # the failing row's log is reported


@pytest.fixture(scope='module')
def study_tool():
    """tools/study.py as a module (its main() in this process: collecting
    needs no subprocess)."""
    spec = importlib.util.spec_from_file_location('sscp_tools_study',
                                                  osp.join(TOOLS, 'study.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_collect_only_stale_and_dry_run(toy_study, study_tool, monkeypatch):
    monkeypatch.chdir(toy_study['cwd'])
    out_dir = toy_study['base'] / 'c'
    args = [toy_study['study'], '--out-dir', str(out_dir)]
    before = sorted(os.listdir(toy_study['root'] / 'toy_lr'))
    assert study_tool.main(args + ['--collect-only']) == 1
    assert sorted(os.listdir(toy_study['root'] / 'toy_lr')) == before
    rows = _csv(out_dir / 'study.csv')
    assert [r['status'] for r in rows] == ['ok', 'ok', 'failed']
    first = _csv(toy_study['base'] / 'out' / 'study.csv')
    assert [r['mIoU'] for r in rows] == [r['mIoU'] for r in first]
    # other command-line options: every row is stale (never ran with them)
    assert study_tool.main(args + [
        '--collect-only', '--cfg-options', 'train_cfg.max_epochs=1',
        'randomness.seed=5'
    ]) == 1
    rows = _csv(out_dir / 'study.csv')
    assert [r['status'] for r in rows] == ['stale'] * 3
    assert 'another merged config' in rows[1]['message']
    assert 'randomness.seed' in open(out_dir / 'study.md').read()
    # a dry run writes and runs nothing
    os.remove(out_dir / 'study.csv')
    assert study_tool.main(args + ['--dry-run']) == 0
    assert not osp.exists(out_dir / 'study.csv')
    assert sorted(os.listdir(toy_study['root'] / 'toy_lr')) == before
    with pytest.raises(SystemExit):
        study_tool.main(args + ['--collect-only', '--rerun'])


def test_invalid_study_exits_2(tmp_path, study_tool, monkeypatch):
    logged = []
    monkeypatch.setattr(study_tool, 'print_log',
                        lambda msg, **kw: logged.append(msg))
    study = tmp_path / 'study_bad.py'
    study.write_text("study = dict(name='b', rows=[dict(backbone='B', "
                     "variant='+x', config='missing_cfg.py')])\n")
    assert study_tool.main([str(study)]) == 2
    out = '\n'.join(logged)
    assert 'invalid study' in out and "'missing_cfg.py' not found" in out
    assert study_tool.main([str(study), '--jobs', '0']) == 2
