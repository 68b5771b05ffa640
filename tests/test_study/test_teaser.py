"""sscp_plugin.study.teaser: the chart and its bar groups."""
import os

import pytest

from sscp_plugin.study.report import (aggregate_seeds, read_study_csv,
                                      write_study_csv)
from sscp_plugin.study.teaser import plot_teaser, teaser_groups
from tests.test_study.helpers import HAND, order_by_seed, sweep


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
    assert [lab
            for lab, _ in groups['LMSCNet-SS']] == ['baseline', '+sem (Mink)']
    groups = dict(teaser_groups(HAND, 'best', 'IoU'))
    assert [lab
            for lab, _ in groups['LMSCNet-SS']] == ['baseline', '+sem (WI)']
    groups = dict(teaser_groups(HAND, ['+vis'], 'mIoU'))
    assert [lab for lab, _ in groups['LMSCNet-SS']] == ['baseline', '+vis']
    assert [lab for lab, _ in groups['SemCity-AE']] == ['baseline']
    plot_teaser(HAND, str(tmp_path / 'b.png'), 'IoU', 'best')
    assert os.path.getsize(tmp_path / 'b.png') > 10_000


def test_seed_sweep_csv_and_teaser(tmp_path):
    from matplotlib.image import imread
    runs = sweep()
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
    groups = dict(teaser_groups(aggregate_seeds(runs), 'each', 'mIoU'))
    assert [r.metrics['mIoU'] for _, r in groups['B']] == [15.0, 20.5]
