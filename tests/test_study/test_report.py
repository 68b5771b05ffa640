"""sscp_plugin.study.report: the Markdown / CSV tables on hand-made
results (Δ worked out by hand), single runs and seed sweeps."""
import pytest

from sscp_plugin.study.report import (aggregate_seeds, build_seed_table,
                                      build_study_table, format_delta,
                                      format_study_markdown, format_value,
                                      read_study_csv, write_study_csv)
from sscp_plugin.study.spec import StudySpecError
from tests.test_study.helpers import HAND, R, sweep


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
    rows = [
        R('B', 'baseline', True, status='unfinished'),
        R('B', '+sem', iou=50.0, miou=12.0)
    ]
    assert build_study_table(rows).splitlines()[2:] == [
        '| B | baseline | unfinished |  | unfinished |  |',
        '| B | +sem | 50.0 | n/a | 12.0 | n/a |'
    ]
    with pytest.raises(StudySpecError, match="backbone 'C' has no baseline"):
        build_study_table(rows + [R('C', '+sem', iou=1.0, miou=1.0)])
    with pytest.raises(StudySpecError, match='2 baseline rows'):
        build_study_table(rows + [R('B', 'again', True, iou=1.0, miou=1.0)])


def test_markdown_document_lists_failures_and_classes():
    rows = [
        R('B',
          'baseline',
          True,
          metrics=dict(IoU=50.0, mIoU=10.0, IoU_car=20.04, IoU_road=80.0)),
        R('B',
          '+sem',
          metrics=dict(IoU=51.0, mIoU=12.0, IoU_car=30.0, IoU_road=81.26)),
        R('B',
          '+vis',
          status='failed',
          log='/tmp/wd/study_train.log',
          message='tools/train.py exited with code 1')
    ]
    md = format_study_markdown(rows, 'My study', notes=['A note.'])
    assert md.startswith('# My study\n\n| Backbone |')
    assert 'A note.' in md
    assert ('- B / +vis: **failed** — tools/train.py exited with code 1; '
            'log: `/tmp/wd/study_train.log`') in md
    assert '| Backbone | Variant | car | road |' in md
    assert '| B | +sem | 30.0 | 81.3 |' in md
    assert '| B | baseline | 20.0 | 80.0 |' in md


def test_csv_round_trip(tmp_path):
    rows = [
        R('B',
          'baseline',
          True,
          metrics=dict(
              IoU=55.64,
              mIoU=16.62,
              Precision=70.5,
              Recall=80.25,
              IoU_car=1 / 3),
          step=40,
          wall_s=12.5,
          work_dir='/w/b',
          log='/w/b/study_train.log',
          config='/c/b.py'),
        R('B',
          '+sem, "quoted"',
          metrics=dict(IoU=56.86, mIoU=21.71, IoU_car=0.1 + 0.2),
          step=40),
        R('B', '+vis', status='failed', message='exit 1, see log')
    ]
    path = write_study_csv(rows, str(tmp_path / 'out' / 'study.csv'))
    back = read_study_csv(path)
    assert back == rows  # exact floats, strings with commas/quotes
    with open(path) as f:
        head = f.readline().strip().split(',')
        lines = f.read().splitlines()
    assert head[:10] == [
        'backbone', 'variant', 'baseline', 'status', 'IoU', 'delta_IoU',
        'mIoU', 'delta_mIoU', 'Precision', 'Recall'
    ]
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


def test_aggregate_seeds_by_hand():
    base, sem = aggregate_seeds(sweep())
    assert (base.variant, base.baseline, base.seed) == ('baseline', True, None)
    assert base.metrics == dict(IoU=72.0, mIoU=15.0, IoU_car=52.0)
    assert sem.metrics == dict(IoU=72.5, mIoU=20.5, IoU_car=50.0)
    assert sem.seed_values == dict(
        seeds=[0, 1],
        IoU=[72.0, 73.0],
        mIoU=[21.0, 20.0],
        IoU_car=[60.0, 40.0])
    # a seed without result: the group has no mean, and says which seed
    runs = sweep()
    runs[3] = R('B', '+sem', seed=1, status='failed')
    _, sem = aggregate_seeds(runs)
    assert sem.status == 'failed' and not sem.metrics
    assert sem.message == '1 of 2 seeds without a result: seed 1 failed'


def test_seed_table_and_markdown_by_hand():
    table = build_seed_table(sweep()).splitlines()
    assert table[0] == ('| Backbone | Variant | seeds | IoU | Δ | mIoU | Δ | '
                        'Δ mIoU per seed |')
    # sample std: IoU 70/74 -> 2.83; 72/73 -> 0.71; mIoU 14/16 -> 1.41,
    # 21/20 -> 0.71; paired Δ mIoU: 21 - 14 = +7, 20 - 16 = +4
    assert table[2:] == [
        '| B | baseline | 2 | 72.0 ± 2.8 | – | 15.0 ± 1.4 | – | – |',
        '| B | +sem | 2 | 72.5 ± 0.7 | +0.5 | 20.5 ± 0.7 | +5.5 | +7.0, '
        '+4.0 |'
    ]
    md = format_study_markdown(sweep(), 'Sweep')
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
    runs = sweep()
    runs[3] = R('B', '+sem', seed=1, status='unfinished')
    table = build_seed_table(runs).splitlines()
    assert table[3] == ('| B | +sem | 2 | unfinished |  | unfinished |  | '
                        '+7.0, n/a (seed 1) |')
