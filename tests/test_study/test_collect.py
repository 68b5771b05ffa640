"""sscp_plugin.study.collect: results from a work dir that mmengine really
wrote (a 2-epoch, 1-iteration-per-epoch toy run through tools/train.py)."""
import json
import os.path as osp
import shutil

import pytest

from sscp_plugin.study.collect import (LOG_FILE, MARKER_FILE, collect_row,
                                       find_train_runs, last_val_metrics,
                                       read_scalars)
from sscp_plugin.study.spec import StudySpecError
from tests.test_study.helpers import toy_plan


def test_collect_from_real_run(toy_run):
    runs = find_train_runs(toy_run['work_dir'])
    assert len(runs) == 1
    records = read_scalars(osp.join(runs[0], 'vis_data', 'scalars.json'))
    assert any('loss' in r for r in records)
    step, metrics = last_val_metrics(records)
    assert step == 2  # the second (last) validation
    assert metrics['mIoU'] == pytest.approx(toy_run['mious'][-1], abs=0.005)
    assert len([k for k in metrics if k.startswith('IoU_')]) == 19
    assert set(metrics) >= {'IoU', 'mIoU', 'Precision', 'Recall', 'IoU_car'}
    assert not set(metrics) & {'step', 'time', 'data_time'}

    plan = toy_plan(toy_run['config'], toy_run['work_dir'])
    assert plan.final_step == 2
    res = collect_row(plan)
    assert res.status == 'ok', res.message
    assert res.step == 2 and res.metrics == metrics
    assert res.log.endswith('.log') and osp.isfile(res.log)  # mmengine's log
    # the same work dir against other schedules
    res = collect_row(
        toy_plan(
            toy_run['config'],
            toy_run['work_dir'],
            extra={'train_cfg.max_epochs': 3}))
    assert res.status == 'unfinished' and 'final one is step 3' in \
        res.message
    res = collect_row(
        toy_plan(
            toy_run['config'],
            toy_run['work_dir'],
            extra={'train_cfg.max_epochs': 1}))
    assert res.status == 'stale'


def _copy_run(toy_run, dest):
    shutil.copytree(toy_run['work_dir'], dest)
    return find_train_runs(str(dest))[0]


def test_collect_newest_training_run(toy_run, tmp_path):
    wd = tmp_path / 'wd'
    run = _copy_run(toy_run, wd)
    plan = toy_plan(toy_run['config'], str(wd))
    # a later tools/test.py run (no scalars.json) does not count
    (wd / '29990101_000000').mkdir()
    (wd / '29990101_000000' / '29990101_000000.log').write_text('test\n')
    assert collect_row(plan).status == 'ok'
    # a later training run that has not validated yet is the newest run
    newer = wd / '29990101_000001' / 'vis_data'
    newer.mkdir(parents=True)
    with open(osp.join(run, 'vis_data', 'scalars.json')) as f:
        train_lines = [ln for ln in f if '"mIoU"' not in ln]
    (newer / 'scalars.json').write_text(''.join(train_lines))
    res = collect_row(plan)
    assert res.status == 'unfinished' and 'no validation record' in \
        res.message
    assert collect_row(toy_plan(toy_run['config'],
                                str(tmp_path / 'no'))).status == 'missing'


def test_truncated_and_corrupt_scalars(toy_run, tmp_path):
    run = _copy_run(toy_run, tmp_path / 'wd')
    path = osp.join(run, 'vis_data', 'scalars.json')
    expected = last_val_metrics(read_scalars(path))
    with open(path, 'a') as f:
        f.write('{"IoU": 1')  # killed mid-write
    assert last_val_metrics(read_scalars(path)) == expected
    with open(path) as f:
        lines = f.read().splitlines()
    lines.insert(1, 'garbage')
    with open(path, 'w') as f:
        f.write('\n'.join(lines))
    with pytest.raises(StudySpecError, match=r'scalars.json: line 2 is not'):
        read_scalars(path)


def test_prefixed_metrics():
    rec = [{
        'loss': 1.0,
        'step': 1
    }, {
        'ssc/mIoU': 10.0,
        'ssc/IoU': 50.0,
        'ssc/IoU_car': 3.0,
        'data_time': 0.1,
        'step': 4
    }]
    assert last_val_metrics(rec) == (4, dict(mIoU=10.0, IoU=50.0, IoU_car=3.0))
    assert last_val_metrics(rec[:1]) is None


def test_marker_failed_and_stale(toy_run, tmp_path):
    wd = tmp_path / 'wd'
    _copy_run(toy_run, wd)
    plan = toy_plan(toy_run['config'], str(wd))
    marker = dict(
        fingerprint=plan.fingerprint,
        returncode=1,
        log=str(wd / LOG_FILE),
        wall_s=3.0)
    (wd / MARKER_FILE).write_text(json.dumps(marker))
    res = collect_row(plan)
    assert res.status == 'failed' and 'code 1' in res.message
    assert res.log == str(wd / LOG_FILE) and res.wall_s == 3.0
    marker.update(returncode=0, fingerprint='0' * 64)
    (wd / MARKER_FILE).write_text(json.dumps(marker))
    assert collect_row(plan).status == 'stale'
    marker.update(fingerprint=plan.fingerprint)
    (wd / MARKER_FILE).write_text(json.dumps(marker))
    assert collect_row(plan).status == 'ok'
