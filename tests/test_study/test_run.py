"""sscp_plugin.study.run: the run loop (with a stand-in training script
that reuses a real work dir) and the study outputs."""
import json
import os
import time

import pytest

from sscp_plugin.study.collect import LOG_FILE, MARKER_FILE, collect_row
from sscp_plugin.study.report import read_study_csv
from sscp_plugin.study.run import run_study, write_study_outputs
from sscp_plugin.study.spec import StudySpecError, parse_study, plan_row
from tests.test_study.helpers import HAND, TOY_OPTS


def test_write_study_outputs(tmp_path):
    paths = write_study_outputs(HAND, str(tmp_path / 'o'), title='T')
    assert sorted(os.listdir(tmp_path /
                             'o')) == ['study.csv', 'study.md', 'teaser.png']
    assert open(paths['md']).read().startswith('# T\n')
    assert len(read_study_csv(paths['csv'])) == len(HAND)


def test_run_study_runs_records_and_skips(fake_study):
    run, called, root = fake_study['run'], fake_study['called'], \
        fake_study['root']
    results = run()
    assert called() == ['toy_ssc_1xb2-1e_toy', 'broken']
    assert [r.status for r in results] == ['ok', 'failed']
    ok, bad = results
    assert ok.step == 2 and ok.wall_s > 0
    assert bad.log == str(root / 'broken' / LOG_FILE)
    assert 'boom' in open(bad.log).read()
    marker = json.load(open(root / 'broken' / MARKER_FILE))
    assert marker['returncode'] == 3 and marker['status'] == 'failed'
    assert marker['cfg_options']['model.type'] == 'BROKEN'
    # rows with options run from the merged config written into the work root
    assert marker['run_config'] == str(root / 'configs' / 'broken.py')
    assert "type='BROKEN'" in open(marker['run_config']).read()
    first = json.load(open(root / 'toy_ssc_1xb2-1e_toy' / MARKER_FILE))
    assert first['returncode'] == 0 and first['wall_s'] > 0
    msgs = '\n'.join(fake_study['messages'])
    assert '[2/2] Toy / broken: FAILED in' in msgs and 'log:' in msgs

    # again: the finished row is skipped, the failed one runs again and its
    # old work dir is kept aside
    results = run()
    assert called() == ['broken']
    assert [r.status for r in results] == ['ok', 'failed']
    assert 'finished earlier' in fake_study['messages'][0]
    assert len([d for d in os.listdir(root)
                if d.startswith('broken.prev-')]) == 1

    # collect-only runs nothing; --rerun runs the finished row too
    assert [r.status for r in run(collect_only=True)] == ['ok', 'failed']
    assert [r.status for r in run(dry_run=True)] == ['ok', 'failed']
    assert called() == []
    results = run(rerun=True, jobs=2)
    assert sorted(called()) == ['broken', 'toy_ssc_1xb2-1e_toy']
    assert [r.status for r in results] == ['ok', 'failed']
    assert any(
        d.startswith('toy_ssc_1xb2-1e_toy.prev-') for d in os.listdir(root))

    # other command-line options: the finished row is stale -> runs again
    extra = {'train_cfg.max_epochs': 2, 'optim_wrapper.optimizer.lr': 0.5}
    res = run(collect_only=True, extra_options=extra)
    assert res[0].status == 'stale'
    results = run(extra_options=extra)
    assert called() == ['toy_ssc_1xb2-1e_toy', 'broken']
    assert results[0].status == 'ok'


def test_run_study_heartbeat(fake_study):
    fake_study['env']['FAKE_SLEEP'] = '1.5'
    fake_study['run'](heartbeat=0.5)
    beats = [m for m in fake_study['messages'] if ': running ' in m]
    assert beats and 'fake train' in beats[-1]


def test_run_study_interrupted_stops_and_records(fake_study, toy_run):
    fake_study['env']['FAKE_SLEEP'] = '60'

    def interrupt(msg):
        if 'started' in msg:
            raise KeyboardInterrupt

    spec = fake_study['spec']
    t0 = time.time()
    with pytest.raises(KeyboardInterrupt):
        run_study(
            spec,
            str(fake_study['root'].parent / 'fake_train.py'),
            env=fake_study['env'],
            log=interrupt,
            heartbeat=0)
    assert time.time() - t0 < 30  # the child was stopped
    marker = json.load(open(spec.rows[0].work_dir + '/' + MARKER_FILE))
    assert marker['status'] == 'failed' and marker['returncode'] != 0
    plan = plan_row(spec, spec.rows[0])
    assert collect_row(plan).status == 'failed'


def test_run_study_rejects_bad_jobs(fake_study):
    with pytest.raises(StudySpecError, match='jobs must be >= 1'):
        fake_study['run'](jobs=0)


def test_run_study_seed_sweep(fake_study, tmp_path):
    spec = parse_study(
        dict(
            name='fake',
            work_root=str(tmp_path / 'sw'),
            seeds=[0, 5],
            cfg_options=TOY_OPTS,
            rows=[
                dict(
                    backbone='Toy',
                    variant='baseline',
                    baseline=True,
                    config=fake_study['spec'].rows[0].config,
                    name='base')
            ]))
    env = {
        k: v
        for k, v in fake_study['env'].items() if k != 'OMP_NUM_THREADS'
    }
    messages = []
    results = run_study(
        spec,
        str(tmp_path / 'fake_train.py'),
        env=env,
        log=messages.append,
        heartbeat=0,
        jobs=2)
    threads = max(1, (os.cpu_count() or 1) // 2)
    assert f'OMP_NUM_THREADS={threads} for each' in messages[0]
    assert sorted(fake_study['called']()) == ['base_seed0', 'base_seed5']
    assert [(r.seed, r.status) for r in results] == [(0, 'ok'), (5, 'ok')]
    for seed in (0, 5):
        marker = json.load(
            open(tmp_path / 'sw' / f'base_seed{seed}' / MARKER_FILE))
        assert marker['cfg_options']['randomness.seed'] == seed
        assert f'seed={seed}' in open(marker['run_config']).read()
        assert f'threads {threads}\n' in open(marker['log']).read()
