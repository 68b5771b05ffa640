"""Converters of segmentor outputs: id spaces and names (common.py).

The per-toolbox modules have their own test files here.

Round trips: raw ids -> the source format's ids (by the hand-written table
below, i.e. semantic-kitti.yaml's ``learning_map_inv``) -> converter ->
``.label`` read back -> the same raw ids.
"""
import numpy as np
import pytest

from sscp_plugin.fileio import SSCDataError, parse_sequence_frame, to_raw_ids
from sscp_plugin.fileio.converters import id_space_agreement
from tests.test_fileio.test_converters.helpers import (RAW_OF_TRAIN,
                                                       sample_raw,
                                                       zero_based_of)


def test_id_spaces_against_the_yaml_table():
    assert to_raw_ids(np.arange(20), 'learning_map').tolist() == RAW_OF_TRAIN
    # zero-based: 0..18 = car..traffic-sign; -1 and 19 = unlabeled
    assert to_raw_ids(np.arange(-1, 20), 'zero_based').tolist() == \
        [0] + RAW_OF_TRAIN[1:] + [0]
    assert to_raw_ids(np.array([252, 40 | (7 << 16)]), 'raw').tolist() == \
        [252, 40]


@pytest.mark.parametrize('values, space, msg', [
    (np.array([0, 20]), 'learning_map', r'span \[0, 20\], outside \[0, 19\]'),
    (np.array([-2, 3]), 'zero_based', r'span \[-2, 3\], outside \[-1, 19\]'),
    (np.array([77]), 'raw', r'\[77\] are not in the learning_map'),
    (np.array([1.5]), 'learning_map', 'must be integers'),
    (np.zeros((4, 19), np.int64), 'zero_based', 'take the argmax'),
])
def test_bad_ids_name_the_file(values, space, msg):
    with pytest.raises(SSCDataError, match=msg) as e:
        to_raw_ids(values, space, source='x/08_000000_pred.npy')
    assert 'x/08_000000_pred.npy' in str(e.value)


@pytest.mark.parametrize('name, seq, expected', [
    ('08_000005_pred.npy', None, ('08', '000005')),
    ('result/8_5_pred.npy', None, ('08', '000005')),
    ('08_000005.json', None, ('08', '000005')),
    ('/d/sequences/10/velodyne/000123.bin', None, ('10', '000123')),
    ('preds/000005.json', '08', ('08', '000005')),
    ('/x/sequences/03/preds/000005.json', '08', ('08', '000005')),
    ('08 000005', None, ('08', '000005')),
    ('08/000005', None, ('08', '000005')),
])
def test_parse_sequence_frame(name, seq, expected):
    assert parse_sequence_frame(name, seq) == expected


@pytest.mark.parametrize('name, seq, msg', [
    ('preds/000005.json', None, r'give the sequence \(--sequence XX\)'),
    ('scene_a.npy', None, 'cannot tell the sequence and frame'),
    ('08_000005_pred.npy', '10', 'says sequence 08'),
])
def test_parse_errors(name, seq, msg):
    with pytest.raises(SSCDataError, match=msg):
        parse_sequence_frame(name, seq)


def test_agreement_detects_an_off_by_one_space():
    raw = sample_raw(200, 0, with_unlabeled=False)
    ag = id_space_agreement(zero_based_of(raw), raw)
    assert ag['zero_based'] == 1.0 and ag['learning_map'] < 0.2
    assert 'raw' not in ag  # small ints are not valid raw ids here
