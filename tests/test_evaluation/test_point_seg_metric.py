"""PointSegMetric: the segmentor's point mIoU inside the Runner."""
import numpy as np
import pytest
import torch
from mmengine.structures import BaseDataElement

from sscp_plugin.evaluation import PointSegMetric


def _sample(pred, gt, path='a.bin'):
    s = BaseDataElement(metainfo=dict(lidar_path=path))
    s.point_labels = torch.as_tensor(pred)
    if gt is not None:
        s.gt_labels = np.asarray(gt)
    return s


def test_hand_worked_scores():
    # targets: 0 = car, 8 = road, 255 ignored. Scan 1: car, car, road,
    # ignored; predicted car, road, road, car (the ignored point is not
    # scored). Scan 2: road predicted car.
    m = PointSegMetric(log_table=False)
    m.process({}, [
        _sample([0, 8, 8, 0], [0, 0, 8, 255]),
        _sample([0], [8]),
        _sample([3], None)
    ])
    out = m.compute_metrics(m.results)
    # car: tp 1, fp 1 (scan 2), fn 1 -> 1/3; road: tp 1, fp 1, fn 1 -> 1/3
    assert out['IoU_car'] == pytest.approx(100 / 3)
    assert out['IoU_road'] == pytest.approx(100 / 3)
    assert out['mIoU_present'] == pytest.approx(100 / 3)
    assert out['mIoU'] == pytest.approx(2 * 100 / 3 / 19)  # official: /19
    assert out['Acc'] == pytest.approx(50.0)  # 2 of 4 scored points


def test_no_ground_truth_gives_no_scores():
    m = PointSegMetric(log_table=False)
    m.process({}, [_sample([1, 2], None)])
    assert m.compute_metrics(m.results) == {}


def test_length_mismatch_names_the_scan():
    m = PointSegMetric()
    with pytest.raises(ValueError, match='b.bin'):
        m.process({}, [_sample([1, 2], [1], path='b.bin')])
