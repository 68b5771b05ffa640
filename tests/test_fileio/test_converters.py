"""Converters of segmentor outputs into sequences/XX/predictions/*.label.

Round trips: raw ids -> the source format's ids (by the hand-written table
below, i.e. semantic-kitti.yaml's ``learning_map_inv``) -> converter ->
``.label`` read back -> the same raw ids.
"""
import json
import os
import os.path as osp

import numpy as np
import pytest

from sscp_plugin.fileio import (SSCDataError, convert_mmdet3d,
                                convert_openpcseg, convert_pointcept,
                                parse_sequence_frame, read_point_labels,
                                to_raw_ids, write_point_labels, write_scan)
from sscp_plugin.fileio.converters import id_space_agreement, read_frame_list

#: Raw id of train ids 0..19 (semantic-kitti.yaml learning_map_inv).
RAW_OF_TRAIN = [0, 10, 11, 15, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51,
                70, 71, 72, 80, 81]


def sample_raw(n, seed, with_unlabeled=True):
    rng = np.random.default_rng(seed)
    pool = RAW_OF_TRAIN if with_unlabeled else RAW_OF_TRAIN[1:]
    return rng.choice(np.asarray(pool, np.uint16), n)


def train_of(raw):
    return np.array([RAW_OF_TRAIN.index(int(r)) for r in raw])


def zero_based_of(raw, unlabeled=-1):
    t = train_of(raw) - 1
    t[t == -1] = unlabeled
    return t


def make_scans(root, frames):
    """velodyne scans (and GT labels = the given raw ids) per frame."""
    for (seq, frame), raw in frames.items():
        d = osp.join(root, 'sequences', seq)
        write_scan(f'{d}/velodyne/{frame}.bin',
                   np.zeros((len(raw), 4), np.float32))
        write_point_labels(f'{d}/labels/{frame}.label', raw)
    return root


def read_pred(out, seq, frame):
    path = osp.join(out, 'sequences', seq, 'predictions', f'{frame}.label')
    full = read_point_labels(path, semantic_only=False)
    assert full.dtype == np.uint32
    return full


def no_temp_files(out):
    for dirpath, _, files in os.walk(out):
        assert not [f for f in files if f.endswith('.tmp')], dirpath


# --------------------------------------------------------------------------- #
# ids and names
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
    assert 'raw' not in ag   # small ints are not valid raw ids here


# --------------------------------------------------------------------------- #
# Pointcept
def test_pointcept_round_trip_with_length_check(tmp_path):
    frames = {('08', '000000'): sample_raw(500, 1),
              ('08', '000005'): sample_raw(321, 2),
              ('10', '000010'): sample_raw(77, 3)}
    data = make_scans(str(tmp_path / 'data'), frames)
    src = tmp_path / 'result'
    src.mkdir()
    for (seq, frame), raw in frames.items():
        np.save(src / f'{seq}_{frame}_pred.npy', zero_based_of(raw))
    (src / 'submit').mkdir()              # Pointcept's other output: ignored
    out = str(tmp_path / 'out')
    rep = convert_pointcept(str(src), out, data_root=data, progress=False)
    for (seq, frame), raw in frames.items():
        np.testing.assert_array_equal(read_pred(out, seq, frame), raw)
    assert rep.per_sequence() == {'08': 2, '10': 1}
    assert rep.lengths_checked and rep.id_check['zero_based'] == 1.0
    assert 'wrote 3 prediction files' in rep.summary()
    no_temp_files(out)
    # converting again replaces (atomically) and says so
    rep2 = convert_pointcept(str(src), out, progress=False)
    assert rep2.replaced == 3 and not rep2.lengths_checked


def test_pointcept_length_mismatch(tmp_path):
    data = make_scans(str(tmp_path / 'data'),
                      {('08', '000000'): sample_raw(10, 0)})
    src = tmp_path / 'result'
    src.mkdir()
    np.save(src / '08_000000_pred.npy', np.zeros(9, np.int64))
    with pytest.raises(SSCDataError) as e:
        convert_pointcept(str(src), str(tmp_path / 'out'), data_root=data,
                          progress=False)
    msg = str(e.value)
    assert '08_000000_pred.npy: 9 labels' in msg and 'has 10 points' in msg


def test_pointcept_wrong_id_space_is_refused(tmp_path):
    raw = sample_raw(400, 4, with_unlabeled=False)
    data = make_scans(str(tmp_path / 'data'), {('08', '000000'): raw})
    src = tmp_path / 'result'
    src.mkdir()
    np.save(src / '08_000000_pred.npy', zero_based_of(raw))
    out = str(tmp_path / 'out')
    with pytest.raises(SSCDataError, match="most likely writes 'zero_based'"):
        convert_pointcept(str(src), out, data_root=data,
                          id_space='learning_map', progress=False)
    assert not osp.exists(osp.join(out, 'sequences'))
    # the check can be switched off (then the shifted ids are written)
    convert_pointcept(str(src), out, data_root=data, id_space='learning_map',
                      check_ids=False, progress=False)
    got = read_pred(out, '08', '000000')
    np.testing.assert_array_equal(got, [RAW_OF_TRAIN[t - 1]
                                        for t in train_of(raw)])


def test_pointcept_duplicates_and_bad_names(tmp_path):
    src = tmp_path / 'result'
    src.mkdir()
    np.save(src / '08_000005_pred.npy', np.zeros(3, np.int64))
    np.save(src / '8_5_pred.npy', np.zeros(3, np.int64))
    with pytest.raises(SSCDataError, match='is also given by'):
        convert_pointcept(str(src), str(tmp_path / 'out'), progress=False)
    with pytest.raises(SSCDataError, match='no \\*_pred.npy files'):
        convert_pointcept(str(tmp_path), str(tmp_path / 'out'),
                          progress=False)
    bad = tmp_path / 'scene_pred.npy'
    np.save(bad, np.zeros(3, np.int64))
    with pytest.raises(SSCDataError, match='scene_pred.npy: cannot tell'):
        convert_pointcept(str(bad), str(tmp_path / 'out'), progress=False)
    broken = tmp_path / 'b' / '08_000001_pred.npy'
    broken.parent.mkdir()
    broken.write_bytes(b'not a npy file')
    with pytest.raises(SSCDataError, match='cannot read as .npy'):
        convert_pointcept(str(broken), str(tmp_path / 'out'), progress=False)


# --------------------------------------------------------------------------- #
# OpenPCSeg
def test_openpcseg_running_index_follows_sorted_scans(tmp_path):
    # index order: 08/000000, 08/000001, 10/000000 (sorted seq, then frame)
    frames = {('10', '000000'): sample_raw(40, 5),
              ('08', '000001'): sample_raw(30, 6),
              ('08', '000000'): sample_raw(20, 7)}
    data = make_scans(str(tmp_path / 'data'), frames)
    src = tmp_path / 'infer'
    src.mkdir()
    order = [('08', '000000'), ('08', '000001'), ('10', '000000')]
    for i, key in enumerate(order):
        np.save(src / f'{i:010d}.npy', train_of(frames[key]))
    out = str(tmp_path / 'out')
    rep = convert_openpcseg(str(src), out, data_root=data,
                            sequences=['08', '10'], progress=False)
    for key in order:
        np.testing.assert_array_equal(read_pred(out, *key), frames[key])
    assert rep.id_space == 'learning_map' and len(rep.written) == 3


def test_openpcseg_frame_list_and_errors(tmp_path):
    src = tmp_path / 'infer'
    src.mkdir()
    raw = sample_raw(25, 8)
    np.save(src / '0000000001.npy', train_of(raw).reshape(-1, 1))
    lst = tmp_path / 'frames.txt'
    lst.write_text('# seq frame\n08 000000\n\n08 000010\n')
    assert read_frame_list(str(lst)) == [('08', '000000'), ('08', '000010')]
    out = str(tmp_path / 'out')
    convert_openpcseg(str(src), out, frame_list=str(lst), progress=False)
    np.testing.assert_array_equal(read_pred(out, '08', '000010'), raw)
    # index beyond the list
    np.save(src / '0000000002.npy', train_of(raw))
    with pytest.raises(SSCDataError, match='running index 2 but'):
        convert_openpcseg(str(src), out, frame_list=str(lst), progress=False)
    # no order at all
    with pytest.raises(SSCDataError, match='--frame-list FILE'):
        convert_openpcseg(str(src), out, progress=False)
    # a bad frame-list line names file and line
    lst.write_text('08 000000\nscene\n')
    with pytest.raises(SSCDataError, match='frames.txt:2'):
        read_frame_list(str(lst))
    # mixing naming styles
    np.save(src / '08_000003.npy', train_of(raw))
    with pytest.raises(SSCDataError, match='mixes running-index names'):
        convert_openpcseg(str(src), out, frame_list=str(lst), progress=False)


def test_openpcseg_named_files_in_raw_space(tmp_path):
    src = tmp_path / 'named'
    src.mkdir()
    raw = sample_raw(50, 9)
    np.save(src / '000007.npy', raw.astype(np.int32))
    out = str(tmp_path / 'out')
    convert_openpcseg(str(src), out, sequence='08', id_space='raw',
                      progress=False)
    np.testing.assert_array_equal(read_pred(out, '08', '000007'), raw)


# --------------------------------------------------------------------------- #
# mmdet3d
def test_mmdet3d_inferencer_preds_dir(tmp_path):
    frames = {('08', '000000'): sample_raw(60, 10),
              ('08', '000005'): sample_raw(45, 11)}
    data = make_scans(str(tmp_path / 'data'), frames)
    preds = tmp_path / 'outputs' / 'preds'
    preds.mkdir(parents=True)
    for (_, frame), raw in frames.items():
        # mmdet3d: 19 classes from car = 0, 19 = unlabeled
        mask = zero_based_of(raw, unlabeled=19).tolist()
        (preds / f'{frame}.json').write_text(
            json.dumps({'pts_semantic_mask': mask}))
    out = str(tmp_path / 'out')
    with pytest.raises(SSCDataError, match='--sequence XX'):
        convert_mmdet3d(str(tmp_path / 'outputs'), out, progress=False)
    rep = convert_mmdet3d(str(tmp_path / 'outputs'), out, sequence='08',
                          data_root=data, progress=False)
    for key, raw in frames.items():
        np.testing.assert_array_equal(read_pred(out, *key), raw)
    assert rep.per_sequence() == {'08': 2}
    no_temp_files(out)


def test_mmdet3d_list_with_lidar_paths(tmp_path):
    a, b = sample_raw(30, 12), sample_raw(20, 13)
    entries = [
        {'lidar_path': 'data/sequences/08/velodyne/000000.bin',
         'pts_semantic_mask': zero_based_of(a, 19).tolist()},
        {'lidar_points': {'lidar_path': 'sequences/10/velodyne/000015.bin'},
         'pts_semantic_mask': zero_based_of(b, 19).tolist()},
    ]
    src = tmp_path / 'results.json'
    src.write_text(json.dumps({'predictions': entries}))
    out = str(tmp_path / 'out')
    convert_mmdet3d(str(src), out, progress=False)
    np.testing.assert_array_equal(read_pred(out, '08', '000000'), a)
    np.testing.assert_array_equal(read_pred(out, '10', '000015'), b)
    # duplicates inside one list
    src.write_text(json.dumps(entries + [entries[0]]))
    with pytest.raises(SSCDataError, match=r'results.json\[2\]: frame '
                       r'08/000000 is also given by .*results.json\[0\]'):
        convert_mmdet3d(str(src), out, progress=False)


def test_mmdet3d_errors(tmp_path):
    out = str(tmp_path / 'out')
    bad = tmp_path / 'a' / 'all.json'
    bad.parent.mkdir()
    bad.write_text(json.dumps([{'pts_semantic_mask': [1, 2]},
                               {'pts_semantic_mask': [3]}]))
    with pytest.raises(SSCDataError, match='entry 0 of 2 has no "lidar_path"'):
        convert_mmdet3d(str(bad), out, progress=False)
    bad.write_text(json.dumps({'labels': [1, 2]}))
    with pytest.raises(SSCDataError, match='no "pts_semantic_mask"'):
        convert_mmdet3d(str(bad), out, progress=False)
    bad.write_text('{oops')
    with pytest.raises(SSCDataError, match='cannot read as JSON'):
        convert_mmdet3d(str(bad), out, progress=False)
    named = tmp_path / 'b' / '08_000001.json'
    named.parent.mkdir()
    named.write_text(json.dumps(
        {'lidar_path': 'sequences/08/velodyne/000002.bin',
         'pts_semantic_mask': [0, 1]}))
    with pytest.raises(SSCDataError, match='says 08/000002'):
        convert_mmdet3d(str(named), out, progress=False)
