"""Point-level pseudo-label metric: hand-computed IoUs on tiny scans/trees.

Every expected value below was worked out by hand from the semantic-kitti-api
rules (GT train id 0 not scored, rows = prediction, IoU = tp/(tp+fp+fn),
mIoU over the 19 classes with absent ones at 0, acc = Σtp / points predicted
as a non-ignored class); see the comments next to each number.
"""
import json
import os.path as osp

import numpy as np
import pytest

from sscp_plugin.evaluation import (evaluate_point_predictions,
                                    format_point_table, point_confusion_matrix,
                                    point_metrics, point_scores)
from sscp_plugin.evaluation.point_metric import list_point_frames
from sscp_plugin.fileio import (SSCDataError, write_point_labels,
                                write_voxel_mask)

NAMES = [
    'unlabeled', 'car', 'bicycle', 'motorcycle', 'truck', 'other-vehicle',
    'person', 'bicyclist', 'motorcyclist', 'road', 'parking', 'sidewalk',
    'other-ground', 'building', 'fence', 'vegetation', 'trunk', 'terrain',
    'pole', 'traffic-sign'
]


# --------------------------------------------------------------------------- #
# the per-scan matrix and the scores
def test_confusion_rows_are_predictions_and_ignored_gt_is_skipped():
    gt = np.array([1, 1, 2, 0, 0])
    pred = np.array([1, 2, 2, 1, 2])
    conf = point_confusion_matrix(pred, gt, num_classes=3)
    # points 3, 4 have GT 0 -> not counted; (pred 2, gt 1) is one point
    assert conf.tolist() == [[0, 0, 0], [0, 1, 0], [0, 1, 1]]


def test_scores_hand_computed_with_absent_class():
    # gt   = car car car   road road
    # pred = car car truck road car
    gt = np.array([1, 1, 1, 9, 9])
    pred = np.array([1, 1, 4, 9, 1])
    s = point_scores(point_confusion_matrix(pred, gt))
    # car: tp 2, fp 1 (road point), fn 1 (truck) -> 2/4
    assert s['class_iou'][1] == pytest.approx(0.5)
    # truck: tp 0, fp 1, no GT -> 0 ; road: tp 1, fn 1 -> 1/2
    assert s['class_iou'][4] == 0.0
    assert s['class_iou'][9] == pytest.approx(0.5)
    assert np.isnan(s['class_iou'][0])
    # official mIoU: (0.5 + 0.5) / 19 ; present (car, road): 0.5
    assert s['miou'] == pytest.approx(1.0 / 19)
    assert s['miou_present'] == pytest.approx(0.5)
    assert s['acc'] == pytest.approx(3 / 5)
    assert s['gt_counts'][1] == 3 and s['gt_counts'][9] == 2
    assert s['num_points'] == 5
    assert s['present'][[1, 9]].all() and not s['present'][4]


def test_prediction_of_unlabeled_is_a_miss_but_not_in_acc_denominator():
    gt = np.array([1, 1, 9])
    pred = np.array([1, 0, 9])
    s = point_scores(point_confusion_matrix(pred, gt))
    assert s['class_iou'][1] == pytest.approx(0.5)  # tp 1, fn 1
    assert s['class_iou'][9] == pytest.approx(1.0)
    assert s['acc'] == pytest.approx(1.0)  # 2 / (2 + 0)


def test_point_metrics_are_percent_and_named():
    conf = np.zeros((20, 20), np.int64)
    conf[1, 1] = 3
    conf[9, 1] = 1
    m = point_metrics(conf, NAMES)
    assert m['IoU_car'] == pytest.approx(75.0)
    assert m['IoU_road'] == 0.0
    assert m['mIoU'] == pytest.approx(75.0 / 19)
    assert m['mIoU_present'] == pytest.approx(75.0)
    assert 'IoU_unlabeled' not in m and len(m) == 3 + 19


def test_table_lists_classes_and_marks_absent():
    conf = np.zeros((20, 20), np.int64)
    conf[1, 1] = 1200
    text = format_point_table(
        point_metrics(conf, NAMES), NAMES, conf.sum(axis=0))
    lines = text.splitlines()
    car = next(ln for ln in lines if ln.startswith('| car '))
    assert '100.00' in car and '1,200' in car
    road = next(ln for ln in lines if ln.startswith('| road '))
    assert '(absent)' in road
    assert any(
        ln.startswith('| mIoU (present)') and '100.00' in ln for ln in lines)
    assert not any(ln.startswith('| unlabeled') for ln in lines)


@pytest.mark.parametrize('pred, gt, msg', [
    (np.array([1, 2]), np.array([1]), '2 predicted labels for 1 ground'),
    (np.array([1.0]), np.array([1]), 'integer train ids'),
    (np.array([25]), np.array([1]), 'range [25, 25]'),
    (np.zeros((2, 2), int), np.zeros((2, 2), int), 'must be 1-D'),
])
def test_confusion_errors(pred, gt, msg):
    with pytest.raises(
            ValueError, match=msg.replace('[', r'\[').replace(']', r'\]')):
        point_confusion_matrix(pred, gt, where='f.label')


# --------------------------------------------------------------------------- #
# over a tree
INST = 3 << 16  # an instance id in the upper 16 bits must be ignored

# frame 000000: GT raw / pred raw -> train ids (see module docstring rules)
GT0 = [10, 10 | INST, 252, 40, 40, 0, 52, 48]  # car x3, road x2, -, -, sw
PRED0 = [10, 18, 10, 40, 44, 10, 40, 48]  # car truck car road park ...
GT5 = [40, 48, 48, 50]  # road sw sw building
PRED5 = [40, 48, 0, 50]  # road sw unlabeled building


def make_tree(root, with_pred5=True, extra_frame=False, pred_root=None):
    """sequences/08 with frames 000000 and 000005 (+ 000001 without voxels)."""
    pred_root = pred_root or root
    seq = osp.join(root, 'sequences', '08')
    frames = {'000000': (GT0, PRED0), '000005': (GT5, PRED5)}
    if extra_frame:
        frames['000001'] = ([10], [10])
    for frame, (gt, pred) in frames.items():
        gt = np.asarray(gt, np.uint32)
        write_point_labels(
            f'{seq}/labels/{frame}.label', gt & 0xFFFF, instance=gt >> 16)
        if frame != '000001':
            write_voxel_mask(f'{seq}/voxels/{frame}.bin', np.zeros(64, bool))
        if frame != '000005' or with_pred5:
            write_point_labels(
                osp.join(pred_root, 'sequences', '08', 'predictions',
                         f'{frame}.label'), np.asarray(pred, np.uint16))
    return root


def test_tree_two_frames_hand_computed(tmp_path):
    root = make_tree(str(tmp_path))
    res = evaluate_point_predictions(root, root, ['08'], progress=False)
    m = res.metrics
    # car: GT 3 (moving-car 252 -> car, instance bits dropped), tp 2, fn 1
    assert m['IoU_car'] == pytest.approx(100 * 2 / 3)
    # truck / parking: one false positive each, no GT
    assert m['IoU_truck'] == 0.0 and m['IoU_parking'] == 0.0
    # road: GT 3 (2 + 1), tp 2, fn 1 (predicted parking); the road
    # prediction on other-structure (52 -> ignored GT) is not a false positive
    assert m['IoU_road'] == pytest.approx(100 * 2 / 3)
    # sidewalk: GT 3, tp 2, one predicted unlabeled
    assert m['IoU_sidewalk'] == pytest.approx(100 * 2 / 3)
    assert m['IoU_building'] == pytest.approx(100.0)
    assert m['mIoU'] == pytest.approx(100 * 3 / 19)  # (3 * 2/3 + 1) / 19
    assert m['mIoU_present'] == pytest.approx(75.0)  # (3 * 2/3 + 1) / 4
    assert m['Acc'] == pytest.approx(100 * 7 / 9)  # 7 right of 9
    assert res.num_frames == 2 and res.sequences == ['08']
    d = res.to_dict()
    assert d['num_points'] == 10
    assert d['gt_points']['car'] == 3 and d['gt_points']['building'] == 1
    assert 'truck' in d['absent_classes'] and 'car' not in d['absent_classes']
    json.dumps(d)  # serialisable


def test_separate_pred_root_and_pattern(tmp_path):
    root = make_tree(str(tmp_path / 'data'), pred_root=str(tmp_path / 'preds'))
    res = evaluate_point_predictions(
        root, str(tmp_path / 'preds'), ['8'], progress=False)
    assert res.metrics['mIoU_present'] == pytest.approx(75.0)
    with pytest.raises(FileNotFoundError, match='2 of 2 frames'):
        evaluate_point_predictions(
            root,
            str(tmp_path / 'preds'), ['08'],
            pred_pattern='{seq}/{frame}.label',
            progress=False)


def test_missing_prediction_is_an_error_naming_it(tmp_path):
    root = make_tree(str(tmp_path), with_pred5=False)
    with pytest.raises(FileNotFoundError) as e:
        evaluate_point_predictions(root, root, ['08'], progress=False)
    assert 'predictions/000005.label' in str(e.value)
    assert '1 of 2 frames' in str(e.value)


def test_allow_missing_scores_the_rest_and_reports(tmp_path):
    root = make_tree(str(tmp_path), with_pred5=False)
    res = evaluate_point_predictions(
        root, root, ['08'], allow_missing=True, progress=False)
    assert res.num_frames == 1
    assert len(res.missing) == 1 and res.missing[0].endswith('000005.label')
    m = res.metrics
    assert m['IoU_car'] == pytest.approx(100 * 2 / 3)
    assert m['IoU_road'] == pytest.approx(50.0)  # GT 2, tp 1
    assert m['IoU_sidewalk'] == pytest.approx(100.0)
    assert m['mIoU_present'] == pytest.approx(100 * 13 / 18)  # (2/3+1/2+1)/3
    assert res.to_dict()['missing_predictions'] == res.missing


def test_frames_all_vs_ssc(tmp_path):
    root = make_tree(str(tmp_path), extra_frame=True)
    listed, _ = list_point_frames(root, ['08'], 'all')
    assert [f for _, f, _ in listed] == ['000000', '000001', '000005']
    all_ = evaluate_point_predictions(
        root, root, ['08'], frames='all', progress=False)
    ssc = evaluate_point_predictions(
        root, root, ['08'], frames='ssc', progress=False)
    assert all_.num_frames == 3 and ssc.num_frames == 2
    assert all_.metrics['IoU_car'] == pytest.approx(75.0)  # GT 4, tp 3
    assert ssc.metrics['IoU_car'] == pytest.approx(100 * 2 / 3)


def test_point_count_mismatch_names_file_and_counts(tmp_path):
    root = make_tree(str(tmp_path))
    bad = osp.join(root, 'sequences', '08', 'predictions', '000005.label')
    write_point_labels(bad, np.array([40, 48, 48], np.uint16))
    with pytest.raises(SSCDataError) as e:
        evaluate_point_predictions(root, root, ['08'], progress=False)
    msg = str(e.value)
    assert msg.startswith(bad) and '3 predicted labels' in msg
    assert 'has 4 points' in msg


def test_unknown_raw_id_names_file(tmp_path):
    root = make_tree(str(tmp_path))
    bad = osp.join(root, 'sequences', '08', 'predictions', '000005.label')
    write_point_labels(bad, np.array([40, 48, 77, 50], np.uint16))
    with pytest.raises(ValueError, match=r'000005\.label.*\[77\]'):
        evaluate_point_predictions(root, root, ['08'], progress=False)


def test_no_labelled_frames(tmp_path):
    root = make_tree(str(tmp_path))
    with pytest.raises(FileNotFoundError, match='no frame with ground-truth'):
        evaluate_point_predictions(root, root, ['11'], progress=False)


def test_two_workers_give_the_same_matrix(tmp_path):
    root = make_tree(str(tmp_path), extra_frame=True)
    one = evaluate_point_predictions(root, root, ['08'], progress=False)
    two = evaluate_point_predictions(
        root, root, ['08'], nproc=2, progress=False)
    np.testing.assert_array_equal(one.conf, two.conf)


def test_real_sample_gt_against_itself(real_root):
    """The real sample has no segmentor output: GT vs GT must be perfect."""
    res = evaluate_point_predictions(
        real_root,
        real_root, ['00'],
        pred_pattern='sequences/{seq}/labels/{frame}.label',
        progress=False)
    assert res.num_frames == 10
    assert res.metrics['mIoU_present'] == pytest.approx(100.0)
    assert res.metrics['Acc'] == pytest.approx(100.0)
    off = res.conf - np.diag(np.diag(res.conf))
    assert off.sum() == 0 and res.conf.sum() > 1_000_000
