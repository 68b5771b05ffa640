"""sscp_plugin.engine.study: spec validation, the table / CSV / chart
builders on hand-made results (Δ worked out by hand), result collection
from a work dir that mmengine really wrote (a 2-epoch, 1-iteration-per-epoch
toy run through tools/train.py), and the run loop with a stand-in training
script that reuses that real work dir."""
import json
import os
import os.path as osp
import re
import shutil
import time

import pytest

from sscp_plugin.engine.study import (LOG_FILE, MARKER_FILE, StudyResult,
                                      StudySpecError, build_study_table,
                                      collect_row, config_fingerprint,
                                      expected_final_step, find_train_runs,
                                      format_delta, format_study_markdown,
                                      format_value, last_val_metrics,
                                      load_study, parse_study, plan_row,
                                      plot_teaser, read_scalars,
                                      read_study_csv, run_study,
                                      teaser_groups, write_study_csv,
                                      write_study_outputs)
from tests.test_tools.toy_plugin import run_tool, write_toy_files

TOY_OPTS = {'train_cfg.max_epochs': 2, 'train_dataloader.dataset.num': 2}


def R(backbone, variant, baseline=False, iou=None, miou=None, **kw):
    metrics = kw.pop('metrics', {})
    if iou is not None:
        metrics['IoU'] = iou
    if miou is not None:
        metrics['mIoU'] = miou
    kw.setdefault('status', 'ok' if metrics else 'failed')
    return StudyResult(backbone, variant, baseline, metrics=metrics, **kw)


# --------------------------------------------------------------------------- #
# spec
@pytest.fixture
def cfg_file(tmp_path):
    """Any existing file works as a config for parse_study."""
    path = tmp_path / 'cfgs' / 'a_cfg.py'
    path.parent.mkdir()
    path.write_text('x = 1\n')
    return str(path)


def _study(cfg_file, **over):
    study = dict(name='s', rows=[
        dict(backbone='B', variant='baseline', baseline=True,
             config=cfg_file),
        dict(backbone='B', variant='+sem', config=cfg_file, name='b_sem')])
    study.update(over)
    return study


def test_parse_study_defaults(cfg_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    spec = parse_study(_study(cfg_file))
    assert spec.work_root == str(tmp_path / 'work_dirs' / 'study_s')
    assert spec.out_dir == spec.work_root
    assert spec.title == 'Study: s'
    assert [r.name for r in spec.rows] == ['a_cfg', 'b_sem']
    assert spec.rows[0].work_dir == osp.join(spec.work_root, 'a_cfg')
    assert spec.rows[0].baseline and not spec.rows[1].baseline
    assert (spec.teaser_metric, spec.teaser_variants) == ('mIoU', 'each')
    # a baseline row may omit its variant name
    study = _study(cfg_file)
    del study['rows'][0]['variant']
    assert parse_study(study).rows[0].variant == 'baseline'


@pytest.mark.parametrize('change, match', [
    (lambda s: s.update(rowz=[]), r"unknown key\(s\) \['rowz'\]"),
    (lambda s: s['rows'][1].update(cfg_option={}),
     r"rows\[1\] \(B / \+sem\): unknown key\(s\) \['cfg_option'\]"),
    (lambda s: s['rows'][1].update(config='nope/missing.py'),
     r"config file 'nope/missing.py' not found"),
    (lambda s: s['rows'][0].update(baseline=False),
     r"backbone 'B' has no baseline row"),
    (lambda s: s['rows'][1].update(baseline=True),
     r"backbone 'B' has 2 baseline rows"),
    (lambda s: s['rows'][1].pop('name'), r'same work dir'),
    (lambda s: s['rows'][1].update(variant='baseline'),
     r'same backbone/variant'),
    (lambda s: s.update(teaser=dict(metric='PQ')), r"'mIoU' or 'IoU'"),
    (lambda s: s.update(train_args=['--work-dir=x']), r'set by the study'),
    (lambda s: s['rows'][1].update(cfg_options=[1]), r'must be a dict'),
    (lambda s: s.update(rows=[]), r'non-empty list'),
    (lambda s: s.pop('name'), r'missing key `name`'),
    (lambda s: s['rows'][1].pop('variant'), r'missing key `variant`'),
    (lambda s: s['rows'][1].update(name='configs'), r"'configs' is taken"),
    (lambda s: s['rows'][1].update(name='a/b'), r'plain directory name'),
])
def test_parse_study_errors(cfg_file, change, match):
    study = _study(cfg_file)
    change(study)
    with pytest.raises(StudySpecError, match=match):
        parse_study(study)


def test_load_study_file(tmp_path, cfg_file, monkeypatch):
    monkeypatch.chdir(tmp_path)
    study = tmp_path / 'cfgs' / 'study_x.py'
    # configs relative to the study file are found too
    study.write_text("study = dict(name='x', work_root='wr', rows=[dict("
                     "backbone='B', baseline=True, config='a_cfg.py')])\n")
    spec = load_study(str(study))
    assert spec.rows[0].config == cfg_file
    assert spec.work_root == str(tmp_path / 'wr')
    assert spec.source == str(study)
    assert load_study(str(study), work_root='o', out_dir='p').out_dir == \
        str(tmp_path / 'p')
    with pytest.raises(StudySpecError, match='not found'):
        load_study(str(tmp_path / 'nope.py'))
    (tmp_path / 'empty.py').write_text('x = 1\n')
    with pytest.raises(StudySpecError, match='no top-level `study'):
        load_study(str(tmp_path / 'empty.py'))
    (tmp_path / 'bad.py').write_text('study = dict(\n')
    with pytest.raises(StudySpecError, match='cannot be read'):
        load_study(str(tmp_path / 'bad.py'))


def test_expected_final_step_and_fingerprint():
    assert expected_final_step(dict(train_cfg=dict(max_epochs=40))) == 40
    assert expected_final_step(dict(train_cfg=dict(
        type='IterBasedTrainLoop', max_iters=500), default_hooks=dict(
            logger=dict(log_metric_by_epoch=False)))) == 500
    # iteration loop, metrics logged by epoch: not derivable
    assert expected_final_step(dict(train_cfg=dict(max_iters=500))) is None
    a = config_fingerprint(dict(a=1, b=dict(c=(1, 2))))
    assert a == config_fingerprint(dict(b=dict(c=[1, 2]), a=1))
    assert a != config_fingerprint(dict(a=1, b=dict(c=[1, 3])))


# --------------------------------------------------------------------------- #
# table builder (hand-made results; Δ of the shown one-decimal values)
HAND = [
    # given out of order: grouping puts each baseline first
    R('LMSCNet-SS', '+sem (WI)', iou=56.86, miou=21.71),
    R('SemCity-AE', 'baseline', True, iou=53.94, miou=16.42),
    R('LMSCNet-SS', 'baseline', True, iou=55.64, miou=16.62),
    R('LMSCNet-SS', '+sem (Mink)', iou=55.12, miou=22.34),
    R('SemCity-AE', '+sem+vis', iou=53.9, miou=25.71),
    R('LMSCNet-SS', '+vis', status='failed', log='wd/x/study_train.log',
      message='tools/train.py exited with code 1'),
]


def test_format_value_and_delta():
    # shown 56.9 and 55.6 -> +1.3, although 56.86 - 55.64 = 1.22
    assert format_delta(56.86, 55.64) == '+1.3'
    assert format_delta(55.12, 55.64) == '-0.5'
    assert format_delta(53.9, 53.94) == '+0.0'  # never '-0.0'
    assert format_delta(1.0, None) == 'n/a'
    assert format_value(float('nan')) == 'n/a' and format_value(9.96) == \
        '10.0'


def test_build_study_table_by_hand():
    table = build_study_table(HAND).splitlines()
    assert table[0] == '| Backbone | Variant | IoU | Δ | mIoU | Δ |'
    assert table[1] == '|:---|:---|---:|---:|---:|---:|'
    assert table[2:] == [
        '| LMSCNet-SS | baseline | 55.6 | – | 16.6 | – |',
        '| LMSCNet-SS | +sem (WI) | 56.9 | +1.3 | 21.7 | +5.1 |',
        '| LMSCNet-SS | +sem (Mink) | 55.1 | -0.5 | 22.3 | +5.7 |',
        '| LMSCNet-SS | +vis | failed |  | failed |  |',
        '| SemCity-AE | baseline | 53.9 | – | 16.4 | – |',
        '| SemCity-AE | +sem+vis | 53.9 | +0.0 | 25.7 | +9.3 |',
    ]


def test_table_failed_baseline_and_missing_baseline():
    rows = [R('B', 'baseline', True, status='unfinished'),
            R('B', '+sem', iou=50.0, miou=12.0)]
    assert build_study_table(rows).splitlines()[2:] == [
        '| B | baseline | unfinished |  | unfinished |  |',
        '| B | +sem | 50.0 | n/a | 12.0 | n/a |']
    with pytest.raises(StudySpecError, match="backbone 'C' has no baseline"):
        build_study_table(rows + [R('C', '+sem', iou=1.0, miou=1.0)])
    with pytest.raises(StudySpecError, match='2 baseline rows'):
        build_study_table(rows + [R('B', 'again', True, iou=1.0, miou=1.0)])


def test_markdown_document_lists_failures_and_classes():
    rows = [R('B', 'baseline', True, metrics=dict(
                IoU=50.0, mIoU=10.0, IoU_car=20.04, IoU_road=80.0)),
            R('B', '+sem', metrics=dict(IoU=51.0, mIoU=12.0, IoU_car=30.0,
                                        IoU_road=81.26)),
            R('B', '+vis', status='failed', log='/tmp/wd/study_train.log',
              message='tools/train.py exited with code 1')]
    md = format_study_markdown(rows, 'My study', notes=['A note.'])
    assert md.startswith('# My study\n\n| Backbone |')
    assert 'A note.' in md
    assert ('- B / +vis: **failed** — tools/train.py exited with code 1; '
            'log: `/tmp/wd/study_train.log`') in md
    assert '| Backbone | Variant | car | road |' in md
    assert '| B | +sem | 30.0 | 81.3 |' in md
    assert '| B | baseline | 20.0 | 80.0 |' in md


def test_csv_round_trip(tmp_path):
    rows = [R('B', 'baseline', True, metrics=dict(
                IoU=55.64, mIoU=16.62, Precision=70.5, Recall=80.25,
                IoU_car=1 / 3), step=40, wall_s=12.5, work_dir='/w/b',
              log='/w/b/study_train.log', config='/c/b.py'),
            R('B', '+sem, "quoted"', metrics=dict(
                IoU=56.86, mIoU=21.71, IoU_car=0.1 + 0.2), step=40),
            R('B', '+vis', status='failed', message='exit 1, see log')]
    path = write_study_csv(rows, str(tmp_path / 'out' / 'study.csv'))
    back = read_study_csv(path)
    assert back == rows  # exact floats, strings with commas/quotes
    with open(path) as f:
        head = f.readline().strip().split(',')
        lines = f.read().splitlines()
    assert head[:10] == ['backbone', 'variant', 'baseline', 'status', 'IoU',
                         'delta_IoU', 'mIoU', 'delta_mIoU', 'Precision',
                         'Recall']
    assert head[10] == 'IoU_car'
    import csv
    recs = list(csv.DictReader([','.join(head)] + lines))
    # Δ of the unrounded values, by hand: 56.86 - 55.64, 21.71 - 16.62
    assert float(recs[1]['delta_IoU']) == pytest.approx(1.22, abs=1e-12)
    assert float(recs[1]['delta_mIoU']) == pytest.approx(5.09, abs=1e-12)
    assert recs[0]['delta_IoU'] == '' and recs[2]['IoU'] == ''
    (tmp_path / 'other.csv').write_text('a,b\n1,2\n')
    with pytest.raises(StudySpecError, match='not a study CSV'):
        read_study_csv(str(tmp_path / 'other.csv'))


def test_teaser_png_and_groups(tmp_path):
    from matplotlib.image import imread
    path = plot_teaser(HAND, str(tmp_path / 'teaser.png'), title='t')
    with open(path, 'rb') as f:
        assert f.read(8) == b'\x89PNG\r\n\x1a\n'
    assert os.path.getsize(path) > 20_000
    img = imread(path)
    assert img.shape[0] >= 500 and img.shape[1] >= 600
    assert img[..., :3].std() > 0.05  # not a blank canvas
    groups = dict(teaser_groups(HAND, 'best', 'mIoU'))
    assert [lab for lab, _ in groups['LMSCNet-SS']] == ['baseline',
                                                        '+sem (Mink)']
    groups = dict(teaser_groups(HAND, 'best', 'IoU'))
    assert [lab for lab, _ in groups['LMSCNet-SS']] == ['baseline',
                                                        '+sem (WI)']
    groups = dict(teaser_groups(HAND, ['+vis'], 'mIoU'))
    assert [lab for lab, _ in groups['LMSCNet-SS']] == ['baseline', '+vis']
    assert [lab for lab, _ in groups['SemCity-AE']] == ['baseline']
    plot_teaser(HAND, str(tmp_path / 'b.png'), 'IoU', 'best')
    assert os.path.getsize(tmp_path / 'b.png') > 10_000


def test_write_study_outputs(tmp_path):
    paths = write_study_outputs(HAND, str(tmp_path / 'o'), title='T')
    assert sorted(os.listdir(tmp_path / 'o')) == ['study.csv', 'study.md',
                                                   'teaser.png']
    assert open(paths['md']).read().startswith('# T\n')
    assert len(read_study_csv(paths['csv'])) == len(HAND)


# --------------------------------------------------------------------------- #
# collection from a work dir mmengine wrote
@pytest.fixture(scope='module')
def toy_run(tmp_path_factory):
    """tools/train.py on the toy config: 2 epochs of 1 iteration, a
    validation after each (what the Runner really writes)."""
    toy_dir = str(tmp_path_factory.mktemp('toy'))
    config = write_toy_files(toy_dir)
    work_dir = osp.join(toy_dir, 'wd')
    out = run_tool(['train.py', config, '--work-dir', work_dir,
                    '--cfg-options'] + [f'{k}={v}' for k, v in
                                        TOY_OPTS.items()], toy_dir, toy_dir)
    # the metric's own log table (another channel than scalars.json)
    mious = [float(m) for m in re.findall(
        r'^\| mIoU\s+\|\s+([0-9.]+) \|', out, flags=re.M)]
    assert len(mious) == 2, out[-3000:]
    return dict(config=config, work_dir=work_dir, out=out, mious=mious,
                toy_dir=toy_dir)


def _plan(config, work_dir, options=TOY_OPTS, extra=None):
    spec = parse_study(dict(name='t', cfg_options=options, rows=[dict(
        backbone='Toy', variant='baseline', baseline=True, config=config,
        work_dir=work_dir)]))
    return plan_row(spec, spec.rows[0], extra)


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

    plan = _plan(toy_run['config'], toy_run['work_dir'])
    assert plan.final_step == 2
    res = collect_row(plan)
    assert res.status == 'ok', res.message
    assert res.step == 2 and res.metrics == metrics
    assert res.log.endswith('.log') and osp.isfile(res.log)  # mmengine's log
    # the same work dir against other schedules
    res = collect_row(_plan(toy_run['config'], toy_run['work_dir'],
                            extra={'train_cfg.max_epochs': 3}))
    assert res.status == 'unfinished' and 'final one is step 3' in \
        res.message
    res = collect_row(_plan(toy_run['config'], toy_run['work_dir'],
                            extra={'train_cfg.max_epochs': 1}))
    assert res.status == 'stale'


def _copy_run(toy_run, dest):
    shutil.copytree(toy_run['work_dir'], dest)
    return find_train_runs(str(dest))[0]


def test_collect_newest_training_run(toy_run, tmp_path):
    wd = tmp_path / 'wd'
    run = _copy_run(toy_run, wd)
    plan = _plan(toy_run['config'], str(wd))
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
    assert collect_row(_plan(toy_run['config'], str(tmp_path / 'no'))
                       ).status == 'missing'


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
    rec = [{'loss': 1.0, 'step': 1},
           {'ssc/mIoU': 10.0, 'ssc/IoU': 50.0, 'ssc/IoU_car': 3.0,
            'data_time': 0.1, 'step': 4}]
    assert last_val_metrics(rec) == (4, dict(mIoU=10.0, IoU=50.0,
                                             IoU_car=3.0))
    assert last_val_metrics(rec[:1]) is None


def test_marker_failed_and_stale(toy_run, tmp_path):
    wd = tmp_path / 'wd'
    _copy_run(toy_run, wd)
    plan = _plan(toy_run['config'], str(wd))
    marker = dict(fingerprint=plan.fingerprint, returncode=1,
                  log=str(wd / LOG_FILE), wall_s=3.0)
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


# --------------------------------------------------------------------------- #
# the run loop, with a stand-in for tools/train.py that copies the real run
FAKE_TRAIN = r'''
import os, shutil, sys, time
config, work_dir = sys.argv[1], sys.argv[sys.argv.index('--work-dir') + 1]
with open(os.environ['FAKE_CALLS'], 'a') as f:
    f.write(os.path.basename(work_dir) + '\n')
print('threads', os.environ.get('OMP_NUM_THREADS'), flush=True)
print('fake train', config, flush=True)
time.sleep(float(os.environ.get('FAKE_SLEEP', '0')))
if 'BROKEN' in open(config).read():
    print('boom', flush=True)
    sys.exit(3)
src = os.environ['FAKE_RUN_SRC']
shutil.copytree(src, os.path.join(work_dir, os.path.basename(src)))
'''


@pytest.fixture
def fake_study(toy_run, tmp_path):
    script = tmp_path / 'fake_train.py'
    script.write_text(FAKE_TRAIN)
    calls = tmp_path / 'calls.txt'
    calls.write_text('')
    env = dict(os.environ, FAKE_CALLS=str(calls),
               FAKE_RUN_SRC=find_train_runs(toy_run['work_dir'])[0])
    spec = parse_study(dict(
        name='fake', work_root=str(tmp_path / 'wr'), cfg_options=TOY_OPTS,
        rows=[dict(backbone='Toy', variant='baseline', baseline=True,
                   config=toy_run['config']),
              dict(backbone='Toy', variant='broken', name='broken',
                   config=toy_run['config'],
                   cfg_options={'model.type': 'BROKEN'})]))
    messages = []

    def run(**kw):
        kw.setdefault('heartbeat', 0)
        messages.clear()
        return run_study(spec, str(script), env=env, log=messages.append,
                         **kw)

    def called():
        names = calls.read_text().split()
        calls.write_text('')
        return names

    return dict(spec=spec, run=run, called=called, messages=messages,
                env=env, root=tmp_path / 'wr')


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
    assert any(d.startswith('toy_ssc_1xb2-1e_toy.prev-')
               for d in os.listdir(root))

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
        run_study(spec, str(fake_study['root'].parent / 'fake_train.py'),
                  env=fake_study['env'], log=interrupt, heartbeat=0)
    assert time.time() - t0 < 30  # the child was stopped
    marker = json.load(open(spec.rows[0].work_dir + '/' + MARKER_FILE))
    assert marker['status'] == 'failed' and marker['returncode'] != 0
    plan = plan_row(spec, spec.rows[0])
    assert collect_row(plan).status == 'failed'


def test_run_study_rejects_bad_jobs(fake_study):
    with pytest.raises(StudySpecError, match='jobs must be >= 1'):
        fake_study['run'](jobs=0)


def test_plan_row_errors(toy_run, tmp_path):
    bad = tmp_path / 'noval.py'
    bad.write_text(f"_base_ = [{toy_run['config']!r}]\nval_cfg = None\n")
    with pytest.raises(StudySpecError, match=r"no \['val_cfg'\]"):
        _plan(str(bad), str(tmp_path / 'wd'))
    broken = tmp_path / 'broken.py'
    broken.write_text("_base_ = ['does_not_exist.py']\n")
    with pytest.raises(StudySpecError, match='cannot load the config'):
        _plan(str(broken), str(tmp_path / 'wd'))


def test_demo_study_file_is_valid(monkeypatch):
    repo = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
    monkeypatch.chdir(repo)
    spec = load_study(osp.join('configs', 'demo', 'study_demo.py'))
    assert spec.work_root == osp.join(repo, 'work_dirs', 'study_demo')
    backbones = {r.backbone for r in spec.rows}
    assert all(sum(r.baseline for r in spec.rows if r.backbone == b) == 1
               for b in backbones)
    for row in spec.rows:
        plan = plan_row(spec, row)
        assert plan.final_step == plan.cfg.train_cfg.max_epochs
        assert (plan.cfg.model.num_states == 2) == row.baseline
        if row.variant == '+vis':  # the prior config, semantics switched off
            assert plan.cfg.model.num_states == 3
            for split in ('train', 'val', 'test'):
                steps = plan.cfg[f'{split}_dataloader'].dataset.pipeline
                build = [t for t in steps if t.type == 'BuildPriorTensor']
                assert len(build) == 1 and build[0].semantic is False
                assert build[0].visibility is True
        else:
            assert plan.options == {}  # the configs run as they are


# --------------------------------------------------------------------------- #
# seed sweeps
def test_parse_seed_sweep_expands_rows(cfg_file, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    study = _study(cfg_file, seeds=[3, 0])
    study['rows'][1]['cfg_options'] = {'model.x': 1}
    study['rows'].append(dict(backbone='B', variant='+vis', config=cfg_file,
                              work_dir='elsewhere/vis'))
    spec = parse_study(study)
    assert spec.seeds == [3, 0]
    # seed-major: the runs of one seed together
    assert [(r.variant, r.seed) for r in spec.rows] == [
        ('baseline', 3), ('+sem', 3), ('+vis', 3), ('baseline', 0),
        ('+sem', 0), ('+vis', 0)]
    assert [r.name for r in spec.rows[:2]] == ['a_cfg_seed3', 'b_sem_seed3']
    assert spec.rows[1].work_dir == osp.join(spec.work_root, 'b_sem_seed3')
    assert spec.rows[2].work_dir == str(tmp_path / 'elsewhere' / 'vis' /
                                        'seed3')
    assert spec.rows[4].cfg_options == {'model.x': 1, 'randomness.seed': 0}
    assert spec.rows[4].label == 'B / +sem / seed 0'
    # without seeds nothing changes
    assert parse_study(_study(cfg_file)).rows[0].seed is None


@pytest.mark.parametrize('change, match', [
    (lambda s: s.update(seeds=[]), r'seeds must be a non-empty list'),
    (lambda s: s.update(seeds=5), r'seeds must be a non-empty list'),
    (lambda s: s.update(seeds=[0, -1]), r'non-negative ints'),
    (lambda s: s.update(seeds=[True]), r'non-negative ints'),
    (lambda s: s.update(seeds=[1, 2, 1]), r'repeated seeds'),
    (lambda s: s.update(seeds=[0], cfg_options={'randomness.seed': 2}),
     r'both set the seed'),
    (lambda s: (s.update(seeds=[0]),
                s['rows'][1].update(cfg_options={'randomness.seed': 2})),
     r"rows\[1\] \(B / \+sem\): cfg_options set 'randomness.seed'"),
])
def test_parse_seed_sweep_errors(cfg_file, change, match):
    study = _study(cfg_file)
    change(study)
    with pytest.raises(StudySpecError, match=match):
        parse_study(study)


def _sweep():
    """Two seeds of a baseline and a variant; numbers chosen by hand."""
    return [
        R('B', 'baseline', True, seed=0, metrics=dict(
            IoU=70.0, mIoU=14.0, IoU_car=50.0)),
        R('B', '+sem', seed=0, metrics=dict(IoU=72.0, mIoU=21.0,
                                            IoU_car=60.0)),
        R('B', 'baseline', True, seed=1, metrics=dict(
            IoU=74.0, mIoU=16.0, IoU_car=54.0)),
        R('B', '+sem', seed=1, metrics=dict(IoU=73.0, mIoU=20.0,
                                            IoU_car=40.0)),
    ]


def test_aggregate_seeds_by_hand():
    from sscp_plugin.engine.study import aggregate_seeds
    base, sem = aggregate_seeds(_sweep())
    assert (base.variant, base.baseline, base.seed) == ('baseline', True,
                                                        None)
    assert base.metrics == dict(IoU=72.0, mIoU=15.0, IoU_car=52.0)
    assert sem.metrics == dict(IoU=72.5, mIoU=20.5, IoU_car=50.0)
    assert sem.seed_values == dict(seeds=[0, 1], IoU=[72.0, 73.0],
                                   mIoU=[21.0, 20.0], IoU_car=[60.0, 40.0])
    # a seed without result: the group has no mean, and says which seed
    runs = _sweep()
    runs[3] = R('B', '+sem', seed=1, status='failed')
    _, sem = aggregate_seeds(runs)
    assert sem.status == 'failed' and not sem.metrics
    assert sem.message == '1 of 2 seeds without a result: seed 1 failed'


def test_seed_table_and_markdown_by_hand():
    from sscp_plugin.engine.study import build_seed_table
    table = build_seed_table(_sweep()).splitlines()
    assert table[0] == ('| Backbone | Variant | seeds | IoU | Δ | mIoU | Δ | '
                        'Δ mIoU per seed |')
    # sample std: IoU 70/74 -> 2.83; 72/73 -> 0.71; mIoU 14/16 -> 1.41,
    # 21/20 -> 0.71; paired Δ mIoU: 21 - 14 = +7, 20 - 16 = +4
    assert table[2:] == [
        '| B | baseline | 2 | 72.0 ± 2.8 | – | 15.0 ± 1.4 | – | – |',
        '| B | +sem | 2 | 72.5 ± 0.7 | +0.5 | 20.5 ± 0.7 | +5.5 | +7.0, '
        '+4.0 |']
    md = format_study_markdown(_sweep(), 'Sweep')
    assert md.startswith('# Sweep\n\n| Backbone | Variant | seeds |')
    assert 'over seeds [0, 1]' in md
    single = md.split('## Single runs')[1]
    # the single runs: Δ to the baseline run of the same seed
    assert '| B | +sem (seed 0) | 72.0 | +2.0 | 21.0 | +7.0 |' in single
    assert '| B | +sem (seed 1) | 73.0 | -1.0 | 20.0 | +4.0 |' in single
    assert '| B | baseline (seed 1) | 74.0 | – | 16.0 | – |' in single
    # per-class table of the means
    assert '(means over the seeds)' in md
    assert '| B | +sem | 50.0 |' in md and '| B | baseline | 52.0 |' in md
    runs = _sweep()
    runs[3] = R('B', '+sem', seed=1, status='unfinished')
    table = build_seed_table(runs).splitlines()
    assert table[3] == ('| B | +sem | 2 | unfinished |  | unfinished |  | '
                        '+7.0, n/a (seed 1) |')


def test_seed_sweep_csv_and_teaser(tmp_path):
    from matplotlib.image import imread
    runs = _sweep()
    path = write_study_csv(runs, str(tmp_path / 'study.csv'))
    back = read_study_csv(path)
    assert back == order_by_seed(runs)
    import csv
    recs = list(csv.DictReader(open(path)))
    assert [r['seed'] for r in recs] == ['0', '0', '1', '1']
    # Δ to the same seed's baseline: seed 1: 20 - 16
    assert float(recs[3]['delta_mIoU']) == pytest.approx(4.0)
    png = plot_teaser(runs, str(tmp_path / 't.png'))
    img = imread(png)
    assert img[..., :3].std() > 0.05
    groups = dict(teaser_groups(
        __import__('sscp_plugin.engine.study', fromlist=['x'])
        .aggregate_seeds(runs), 'each', 'mIoU'))
    assert [r.metrics['mIoU'] for _, r in groups['B']] == [15.0, 20.5]


def order_by_seed(runs):
    return sorted(runs, key=lambda r: (r.seed, not r.baseline))


def test_run_study_seed_sweep(fake_study, tmp_path):
    spec = parse_study(dict(
        name='fake', work_root=str(tmp_path / 'sw'), seeds=[0, 5],
        cfg_options=TOY_OPTS,
        rows=[dict(backbone='Toy', variant='baseline', baseline=True,
                   config=fake_study['spec'].rows[0].config, name='base')]))
    env = {k: v for k, v in fake_study['env'].items()
           if k != 'OMP_NUM_THREADS'}
    messages = []
    results = run_study(spec, str(tmp_path / 'fake_train.py'), env=env,
                        log=messages.append, heartbeat=0, jobs=2)
    threads = max(1, (os.cpu_count() or 1) // 2)
    assert f'OMP_NUM_THREADS={threads} for each' in messages[0]
    assert sorted(fake_study['called']()) == ['base_seed0', 'base_seed5']
    assert [(r.seed, r.status) for r in results] == [(0, 'ok'), (5, 'ok')]
    for seed in (0, 5):
        marker = json.load(open(tmp_path / 'sw' / f'base_seed{seed}' /
                                MARKER_FILE))
        assert marker['cfg_options']['randomness.seed'] == seed
        assert f'seed={seed}' in open(marker['run_config']).read()
        assert f'threads {threads}\n' in open(marker['log']).read()


def test_demo_seed_study_file_is_valid(monkeypatch):
    repo = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
    monkeypatch.chdir(repo)
    spec = load_study(osp.join('configs', 'demo', 'study_demo_seeds.py'))
    assert spec.seeds == [0, 1, 2] and len(spec.rows) == 6
    for row in spec.rows:
        plan = plan_row(spec, row)
        # exactly the main job / its baseline, with only the seed changed
        assert plan.options == {'randomness.seed': row.seed}
        assert plan.cfg.randomness.seed == row.seed
        assert (plan.cfg.model.num_states == 2) == row.baseline
        assert row.config.endswith('lmscnet-ss_baseline_demo.py' if
                                   row.baseline else
                                   'lmscnet-ss_prior_demo.py')
