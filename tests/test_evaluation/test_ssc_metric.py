"""SSCMetric against an independent re-derivation of evaluate_completion.py."""
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from sscp_plugin.core.label_map import (LEARNING_MAP, LEARNING_MAP_INV,
                                        SEMANTIC_KITTI)
from sscp_plugin.evaluation import (SSCMetric, format_ssc_table,
                                    ssc_confusion_matrix)
from sscp_plugin.evaluation.ssc_metric import _confusion_torch
from sscp_plugin.registry import METRICS

C = 20
DIMS = (16, 12, 8)  # reduced grid: the rules do not depend on the size


# --------------------------------------------------------------------------- #
# Reference: the official evaluate_completion.py rules, written out plainly
# (raw-id remap with 0 -> 255 except raw 0, mask gt != 255 & invalid != 1,
# iouEval confusion rows = pred / cols = gt filled with np.add.at, IoU with
# +1e-15, mIoU over classes 1..19, completion/precision/recall with float32
# eps where the official script has it).
def official_remap_lut(learning_map):
    maxkey = max(learning_map)
    lut = np.zeros(maxkey + 100, dtype=np.int32)
    lut[list(learning_map.keys())] = list(learning_map.values())
    lut[lut == 0] = 255
    lut[0] = 0
    return lut


def official_scores(pairs):
    """``pairs``: (pred train ids, target train ids with 255, invalid)."""
    conf = np.zeros((C, C), dtype=np.int64)
    for pred, target, invalid in pairs:
        mask = np.ones_like(target, dtype=bool)
        mask[target == 255] = False
        mask[invalid == 1] = False
        np.add.at(conf, (pred[mask].astype(int), target[mask].astype(int)), 1)
    tp = np.diag(conf).astype(np.float64)
    fp = conf.sum(axis=1) - tp
    fn = conf.sum(axis=0) - tp
    iou = tp / (tp + fp + fn + 1e-15)
    eps = np.finfo(np.float32).eps
    out = {
        'mIoU': iou[1:].mean() * 100,
        'IoU': conf[1:, 1:].sum() / (conf.sum() - conf[0, 0]) * 100,
        'Precision': conf[1:, 1:].sum() / (conf[1:, :].sum() + eps) * 100,
        'Recall': conf[1:, 1:].sum() / (conf[:, 1:].sum() + eps) * 100,
    }
    names = SEMANTIC_KITTI.class_names
    for i in range(1, C):
        out[f'IoU_{names[i]}'] = iou[i] * 100
    return out, conf


def random_frame(rng, dims=DIMS, p_empty=0.6, p_ignore=0.1, p_invalid=0.1):
    """Train-id target with empty majority, some 255 and an invalid mask;
    a prediction that is right ~60 % of the time."""
    n = int(np.prod(dims))
    target = rng.integers(1, C, n)
    target[rng.random(n) < p_empty] = 0
    target[rng.random(n) < p_ignore] = 255
    invalid = (rng.random(n) < p_invalid).astype(np.uint8)
    pred = np.where(
        rng.random(n) < 0.6, np.where(target == 255, 0, target),
        rng.integers(0, C, n))
    return (pred.reshape(dims).astype(np.uint8),
            target.reshape(dims).astype(np.uint8), invalid.reshape(dims))


def fold_invalid(target, invalid):
    """What LoadSSCTarget hands the metric: invalid voxels become 255."""
    gt = target.copy()
    gt[invalid == 1] = 255
    return gt


def assert_metrics_equal(ours, ref, tol=1e-9):
    assert set(ours) == set(ref)
    for k in ref:
        assert ours[k] == pytest.approx(ref[k], abs=tol), k


# --------------------------------------------------------------------------- #
def test_registered_and_plain_names():
    metric = METRICS.build(dict(type='SSCMetric'))
    assert isinstance(metric, SSCMetric)
    assert metric.prefix == ''  # plain names for save_best='mIoU'


@pytest.mark.parametrize('use_torch', [False, True])
def test_matches_official_rules_on_random_volumes(use_torch):
    rng = np.random.default_rng(0)
    frames = [random_frame(rng) for _ in range(5)]
    ref, _ = official_scores(frames)
    metric = SSCMetric(log_table=False)
    for i, (pred, target, invalid) in enumerate(frames):
        gt = fold_invalid(target, invalid)
        if use_torch:
            pred, gt = torch.from_numpy(pred), torch.from_numpy(gt)
        # mmengine hands metrics one dict per sample; two per batch here
        metric.process({},
                       [dict(pred_ssc=pred, gt_ssc=gt, token=f'08/{i:06d}')])
    assert len(metric.results) == 5  # one small entry per sample
    assert all(r['conf'].shape == (C, C) and r['conf'].dtype == np.int64
               for r in metric.results)
    ours = metric.evaluate(size=5)
    assert_metrics_equal(ours, ref)
    assert metric.results == []  # reset by evaluate


@pytest.fixture
def official_maps():
    """learning_map / learning_map_inv of the real semantic-kitti.yaml when
    the shared sample is present, else the tables of the label-map module."""
    from tests.conftest import REAL_ROOT
    path = os.path.join(REAL_ROOT, 'config', 'semantic-kitti.yaml')
    if not os.path.isfile(path):
        return dict(LEARNING_MAP), dict(LEARNING_MAP_INV)
    import yaml
    with open(path) as f:
        cfg = yaml.safe_load(f)
    return ({
        int(k): int(v)
        for k, v in cfg['learning_map'].items()
    }, {
        int(k): int(v)
        for k, v in cfg['learning_map_inv'].items()
    })


def test_official_raw_id_path(official_maps):
    """End to end from raw ids as the official script sees them (its own
    remap of raw ids, 0 -> 255 except raw 0) vs our label map + metric."""
    learning_map, inv = official_maps
    lut = official_remap_lut(learning_map)
    raw_ids = np.array(sorted(learning_map))
    rng = np.random.default_rng(1)
    pairs, metric = [], SSCMetric(log_table=False)
    for _ in range(3):
        raw_gt = rng.choice(raw_ids, size=DIMS)
        raw_gt[rng.random(DIMS) < 0.5] = 0
        invalid = (rng.random(DIMS) < 0.1).astype(np.uint8)
        pred_train = rng.integers(0, C, DIMS)
        raw_pred = np.vectorize(inv.get)(pred_train)
        pairs.append((lut[raw_pred], lut[raw_gt], invalid))
        gt = SEMANTIC_KITTI.raw_to_ssc(raw_gt)  # as LoadSSCTarget does
        gt[invalid == 1] = 255
        metric.process(None, [dict(pred_ssc=pred_train, gt_ssc=gt)])
    ref, _ = official_scores(pairs)
    assert_metrics_equal(metric.evaluate(3), ref)


def test_confusion_orientation_and_ignore():
    pred = np.array([[[1, 1, 0, 2]]], np.uint8)
    gt = np.array([[[1, 0, 255, 1]]], np.uint8)
    conf = ssc_confusion_matrix(pred, gt)
    # rows = prediction, columns = ground truth; the 255 voxel is skipped
    assert conf[1, 1] == 1 and conf[1, 0] == 1 and conf[2, 1] == 1
    assert conf.sum() == 3
    torch_conf = ssc_confusion_matrix(
        torch.from_numpy(pred), torch.from_numpy(gt))
    np.testing.assert_array_equal(conf, torch_conf)


def test_device_path_equals_numpy_path():
    """The torch.bincount path (taken for CUDA tensors) counts the same."""
    rng = np.random.default_rng(5)
    pred, target, invalid = random_frame(rng)
    gt = fold_invalid(target, invalid)
    ref = ssc_confusion_matrix(pred, gt)
    devices = ['cpu'] + (['cuda'] if torch.cuda.is_available() else [])
    for device in devices:
        p = torch.from_numpy(pred).to(device)
        g = torch.from_numpy(gt).to(device)
        np.testing.assert_array_equal(
            _confusion_torch(p, g, C, 255, None), ref)
        np.testing.assert_array_equal(ssc_confusion_matrix(p, g), ref)
    with pytest.raises(ValueError, match='x/1.*pred_ssc values'):
        _confusion_torch(
            torch.full((2, 2), 30), torch.zeros(2, 2, dtype=torch.long), C,
            255, 'x/1')


def test_hand_computed_scores():
    # 4 voxels: TP car, FP car on empty, FN car predicted empty, TN empty.
    gt = np.array([1, 0, 1, 0], np.uint8).reshape(1, 1, 4)
    pred = np.array([1, 1, 0, 0], np.uint8).reshape(1, 1, 4)
    metric = SSCMetric(log_table=False)
    metric.process(None, [dict(pred_ssc=pred, gt_ssc=gt)])
    res = metric.evaluate(1)
    assert res['IoU'] == pytest.approx(100 / 3)
    assert res['Precision'] == pytest.approx(50.0, abs=1e-4)
    assert res['Recall'] == pytest.approx(50.0, abs=1e-4)
    assert res['IoU_car'] == pytest.approx(100 / 3)
    # the 18 absent classes score 0 (official +1e-15 rule), printed 0.00,
    # not -0.00
    assert res['mIoU'] == pytest.approx(100 / 3 / 19)
    assert f"{res['IoU_bicycle']:.2f}" == '0.00'
    assert len([k for k in res if k.startswith('IoU_')]) == 19


def test_padded_duplicates_are_truncated():
    """evaluate(size) keeps the first `size` per-sample entries only, also
    when the padded sample comes in the same batch."""
    rng = np.random.default_rng(2)
    frames = [random_frame(rng) for _ in range(3)]
    metric = SSCMetric(log_table=False)
    metric.process(None, [
        dict(pred_ssc=p, gt_ssc=fold_invalid(t, inv))
        for p, t, inv in frames + frames[:1]
    ])  # padding
    assert len(metric.results) == 4
    ref, _ = official_scores(frames)
    assert_metrics_equal(metric.evaluate(3), ref)


def test_bad_inputs_are_clear():
    metric = SSCMetric(log_table=False)
    good = np.zeros(DIMS, np.uint8)
    with pytest.raises(ValueError, match='08/000007.*shape'):
        metric.process(
            None, [dict(pred_ssc=good, gt_ssc=good[:-1], token='08/000007')])
    with pytest.raises(ValueError, match=r'pred_ssc values.*\[0, 20\)'):
        metric.process(None, [dict(pred_ssc=good + 40, gt_ssc=good)])
    with pytest.raises(ValueError, match=r'gt_ssc values.*\[77\]'):
        metric.process(None, [dict(pred_ssc=good, gt_ssc=good + 77)])
    with pytest.raises(
            ValueError,
            match='pred_ssc must be an integer label grid, got dtype float32'):
        metric.process(None,
                       [dict(pred_ssc=good.astype(np.float32), gt_ssc=good)])
    with pytest.raises(ValueError, match='gt_ssc must be an integer label'):
        metric.process(None,
                       [dict(pred_ssc=good, gt_ssc=good.astype(np.float64))])
    # CPU tensors take the zero-copy numpy path (and its messages)
    with pytest.raises(
            ValueError,
            match='pred_ssc must be an integer label '
            'grid, got dtype float32'):
        ssc_confusion_matrix(torch.zeros(DIMS), torch.from_numpy(good))
    with pytest.raises(KeyError, match='no `pred_ssc`'):
        metric.process(None, [dict(gt_ssc=good, token='08/000001')])
    with pytest.raises(ValueError, match=r'pred_ssc values'):
        metric.process(None, [
            dict(
                pred_ssc=torch.full(DIMS, 255),
                gt_ssc=torch.zeros(DIMS, dtype=torch.long))
        ])


@pytest.mark.parametrize('path', ['numpy', 'torch'])
def test_value_range_is_exact(path):
    """0..C-1 (and 255 in the target) are counted, C and -1 are refused, on
    the numpy path and on the torch.bincount one (CUDA tensors)."""

    def conf(p, g):
        if path == 'numpy':
            return ssc_confusion_matrix(
                np.array(p, np.int64), np.array(g, np.int64), C, 255, 'x/2')
        return _confusion_torch(
            torch.tensor(p, dtype=torch.long),
            torch.tensor(g, dtype=torch.long), C, 255, 'x/2')

    counted = conf([0, C - 1, C - 1], [C - 1, 0, 255])
    assert counted[0, C - 1] == 1 and counted[C - 1, 0] == 1
    assert counted.sum() == 2
    for pred, gt, what in (([C], [0], r'pred_ssc values must lie in \[0, 20\)'
                            r' \(0 empty, 1\.\.19 classes\), got range '
                            r'\[20, 20\]'),
                           ([-1], [0], r'pred_ssc.*got range \[-1, -1\]'),
                           ([0], [C], r'gt_ssc values.*found \[20\]'),
                           ([0], [-1], r'gt_ssc values.*found \[-1\]'),
                           ([0], [254], r'gt_ssc.*found \[254\]')):
        with pytest.raises(ValueError, match=f'^x/2: {what}'):
            conf(pred, gt)
    # the message lists the first 10 offending values, sorted
    first_ten = r'found \[21, 22, 23, 24, 25, 26, 27, 28, 29, 30\]$'
    with pytest.raises(ValueError, match=first_ten):
        conf([0] * 12, list(range(32, 20, -1)))
    with pytest.raises(ValueError, match=r'found \[-4, 25\]$'):  # only bad
        conf([0] * 5, [0, 3, 255, 25, -4])
    # a one-voxel volume is checked too, an empty one counts nothing
    with pytest.raises(ValueError, match=r'got range \[40, 40\]'):
        conf([40], [0])
    assert conf([], []).shape == (C, C) and not conf([], []).any()


def test_torch_path_refuses_float_grids_on_either_side():
    ids = torch.zeros(4, dtype=torch.long)
    for pred, gt in ((ids.double(), ids), (ids, ids.float())):
        with pytest.raises(ValueError, match='x/3: .*integer label grids'):
            _confusion_torch(pred, gt, C, 255, 'x/3')


def test_table_layout_written_out():
    """The logged table, character for character: columns as wide as their
    longest cell, names left, numbers right (2 decimals), thousands
    separators, the occupied total beside IoU, missing scores as nan."""
    metrics = {
        'IoU_a': 12.25,
        'IoU_bb': 100.0,
        'mIoU': 56.171,
        'IoU': 70.0,
        'Precision': 80.5
    }
    expected = '\n'.join([
        '+-----------+--------+------------+',
        '| class     |  IoU % |  GT voxels |',
        '+-----------+--------+------------+',
        '| a         |  12.25 |          2 |',
        '| bb        | 100.00 |      1,234 |',
        '+-----------+--------+------------+',
        '| mIoU      |  56.17 |            |',
        '| IoU       |  70.00 | 1,236 occ. |',
        '| Precision |  80.50 |            |',
        '| Recall    |    nan |            |',
        '+-----------+--------+------------+',
    ])
    assert format_ssc_table(metrics, ['empty', 'a', 'bb'],
                            [10, 2, 1234]) == expected
    plain = format_ssc_table(metrics, ['empty', 'a']).splitlines()
    assert plain[1] == '| class     | IoU % | GT voxels |'
    assert plain[3] == '| a         | 12.25 |           |'
    assert plain[5] == '| mIoU      | 56.17 |           |'


@pytest.fixture
def logged(monkeypatch):
    """Messages the metric sends to the mmengine logger."""
    from sscp_plugin.evaluation import ssc_metric
    messages = []
    monkeypatch.setattr(ssc_metric, 'print_log',
                        lambda msg, **kw: messages.append(msg))
    return messages


def test_no_labels_reports_instead_of_crashing(tmp_path, logged):
    metric = SSCMetric(submission_dir=str(tmp_path), log_table=False)
    pred = np.ones(DIMS, np.uint8)
    metric.process(None,
                   [dict(pred_ssc=pred, sequence='11', frame_id='000000')])
    res = metric.evaluate(1)
    assert res == {}
    assert any('no ground-truth labels' in m for m in logged)
    assert (tmp_path / 'sequences/11/predictions/000000.label').is_file()


def test_table_is_logged_and_lists_every_class(logged):
    rng = np.random.default_rng(3)
    pred, target, invalid = random_frame(rng)
    metric = SSCMetric()
    metric.process(None,
                   [dict(pred_ssc=pred, gt_ssc=fold_invalid(target, invalid))])
    res = metric.evaluate(1)
    assert len(logged) == 1 and 'SSC results over 1 samples' in logged[0]
    assert f'{res["mIoU"]:.2f}' in logged[0]
    table = format_ssc_table(res, SEMANTIC_KITTI.class_names)
    for name in SEMANTIC_KITTI.class_names[1:]:
        assert name in table
    # the logged counts are the scored GT voxels per class (columns of the
    # confusion matrix), not the predictions
    gt = fold_invalid(target, invalid)
    for i in (1, 10):
        row = next(r for r in logged[0].splitlines()
                   if r.startswith(f'| {SEMANTIC_KITTI.class_names[i]} '))
        assert row.split('|')[3].strip() == f'{int((gt == i).sum()):,}'
    assert f'{res["mIoU"]:.2f}' in table
    assert 'empty' not in table.split('mIoU')[0]


def test_dataset_meta_class_names():
    metric = SSCMetric(log_table=False)
    metric.dataset_meta = dict(classes=('empty', 'a', 'b'))
    assert metric.num_classes == 3
    gt = np.array([0, 1, 2, 2], np.uint8).reshape(1, 1, 4)
    metric.process(None, [dict(pred_ssc=gt, gt_ssc=gt)])
    res = metric.evaluate(1)
    assert set(k for k in res if k.startswith('IoU_')) == {'IoU_a', 'IoU_b'}


# --------------------------------------------------------------------------- #
# Real distributed run (2 CPU processes, gloo): DefaultSampler-style padding
# gives rank 1 a duplicate of sample 0; the result must equal one pass over
# the 5 samples.
def _free_port():
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _ddp_worker(rank, world_size, port, frames, out_dir):
    import torch.distributed as dist
    os.chdir(out_dir)  # mmengine's collect tmpdir goes to ./.dist_test
    dist.init_process_group(
        'gloo',
        init_method=f'tcp://127.0.0.1:{port}',
        rank=rank,
        world_size=world_size)
    try:
        n = len(frames)
        total = -(-n // world_size) * world_size
        indices = list(range(n)) + list(range(total - n))  # sampler padding
        metric = SSCMetric(log_table=False)
        for i in indices[rank::world_size]:
            pred, gt = frames[i]
            metric.process(None, [dict(pred_ssc=pred, gt_ssc=gt)])
        res = metric.evaluate(n)
        np.save(
            os.path.join(out_dir, f'rank{rank}.npy'),
            np.array([res['mIoU'], res['IoU'], res['Precision']]))
    finally:
        dist.destroy_process_group()


def test_ddp_collect_sums_each_sample_once(tmp_path):
    """2 ranks, 5 frames: the sampler pads rank 1 with frame 0 again.

    Catches any sample counted twice (or dropped): the padded copy of frame
    0 surviving mmengine's truncation to the dataset size, an entry gathered
    from both ranks, or a metric that counts one sample twice — with one
    frame doubled the scores move by far more than the tolerance (checked
    below, and shown with a doubled entry in ``compute_metrics``:
    docs/testing.md).
    """
    rng = np.random.default_rng(4)
    raw = [random_frame(rng) for _ in range(5)]
    frames = [(p, fold_invalid(t, inv)) for p, t, inv in raw]
    ref, _ = official_scores(raw)
    keys = ('mIoU', 'IoU', 'Precision')
    for twice in (0, 4):  # the padded frame, and another one
        doubled, _ = official_scores(raw + raw[twice:twice + 1])
        assert max(abs(doubled[k] - ref[k]) for k in keys) > 1e-3
    mp.spawn(
        _ddp_worker,
        args=(2, _free_port(), frames, str(tmp_path)),
        nprocs=2,
        join=True)
    for rank in (0, 1):  # broadcast: every rank gets the same metrics
        got = np.load(tmp_path / f'rank{rank}.npy')
        np.testing.assert_allclose(
            got, [ref['mIoU'], ref['IoU'], ref['Precision']], atol=1e-9)
