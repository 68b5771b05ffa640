"""Submission writer: raw ids, uint16, path layout, round trip."""
import os

import numpy as np
import pytest
import torch

from sscp_plugin.core.label_map import LEARNING_MAP_INV, SEMANTIC_KITTI
from sscp_plugin.evaluation import (SSCMetric, SubmissionWriter,
                                    submission_path, write_ssc_prediction)
from sscp_plugin.fileio import SSCDataError, read_voxel_labels
from sscp_plugin.structures import SSCDataSample

DIMS = (256, 256, 32)  # the official layout the evaluator expects


def random_pred(seed=0, dims=DIMS):
    return np.random.default_rng(seed).integers(0, 20, dims).astype(np.uint8)


def test_round_trip_official_layout(tmp_path):
    pred = random_pred()
    path = SubmissionWriter(str(tmp_path)).write(
        dict(
            pred_ssc=torch.from_numpy(pred), sequence='08', frame_id='000005'))
    assert path == os.path.join(
        str(tmp_path), 'sequences', '08', 'predictions', '000005.label')
    # what the official evaluator does: np.fromfile(uint16), z fastest
    raw = np.fromfile(path, dtype=np.uint16)
    assert raw.size == 256 * 256 * 32
    assert os.path.getsize(path) == 2 * 256 * 256 * 32
    # raw ids via learning_map_inv (independent table lookup), never train ids
    expected_raw = np.vectorize(LEARNING_MAP_INV.get)(pred).reshape(-1)
    np.testing.assert_array_equal(raw, expected_raw)
    # read back with our reader and mapped with raw_to_ssc -> the prediction
    back = read_voxel_labels(path, DIMS)
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(SEMANTIC_KITTI.raw_to_ssc(back), pred)
    # nothing but the label file is left behind (atomic write, no temp file)
    assert os.listdir(os.path.dirname(path)) == ['000005.label']


def test_path_from_token_and_padding(tmp_path):
    writer = SubmissionWriter(str(tmp_path))
    p1 = writer.write(
        SSCDataSample(
            metainfo=dict(token='11/000010'),
            pred_ssc=torch.zeros(4, 4, 2, dtype=torch.uint8)))
    assert p1.endswith(
        os.path.join('sequences', '11', 'predictions', '000010.label'))
    assert submission_path('r', 8,
                           5) == os.path.join('r', 'sequences', '08',
                                              'predictions', '000005.label')
    assert writer.num_written == 1


def test_flipped_prediction_is_unflipped(tmp_path):
    pred = random_pred(1, (6, 5, 4))
    flipped = pred[::-1, ::-1].copy()
    path = SubmissionWriter(str(tmp_path)).write(
        dict(
            pred_ssc=flipped,
            sequence='08',
            frame_id='000000',
            flip_x=True,
            flip_y=True))
    back = SEMANTIC_KITTI.raw_to_ssc(read_voxel_labels(path, (6, 5, 4)))
    np.testing.assert_array_equal(back, pred)


def test_bad_predictions(tmp_path):
    with pytest.raises(SSCDataError, match='3-D'):
        write_ssc_prediction(str(tmp_path / 'a.label'), np.zeros((4, 4)))
    with pytest.raises(SSCDataError, match=r'a\.label.*train ids'):
        write_ssc_prediction(
            str(tmp_path / 'a.label'), np.full((2, 2, 2), 20, np.uint8))
    with pytest.raises(SSCDataError, match='expected grid'):
        write_ssc_prediction(
            str(tmp_path / 'a.label'),
            np.zeros((2, 2, 2), np.uint8),
            dims=DIMS)
    with pytest.raises(KeyError, match='sequence'):
        SubmissionWriter(str(tmp_path)).write(
            dict(pred_ssc=np.zeros((2, 2, 2), np.uint8)))
    assert not (tmp_path / 'a.label').exists()


def test_metric_option_on_test_split(tmp_path):
    """No labels (test split): the metric writes every frame and returns no
    scores instead of failing."""
    metric = SSCMetric(submission_dir=str(tmp_path), log_table=False)
    preds = [random_pred(s, (8, 8, 4)) for s in range(3)]
    metric.process(None, [
        dict(pred_ssc=p, sequence='21', frame_id=f'{5*i}')
        for i, p in enumerate(preds)
    ])
    assert metric.evaluate(3) == {}
    files = sorted(os.listdir(tmp_path / 'sequences' / '21' / 'predictions'))
    assert files == ['000000.label', '000005.label', '000010.label']
    back = read_voxel_labels(
        str(tmp_path / 'sequences/21/predictions/000010.label'), (8, 8, 4))
    np.testing.assert_array_equal(SEMANTIC_KITTI.raw_to_ssc(back), preds[2])
