"""Pointcept converter: round trips, lengths, id-space check, names."""
import os.path as osp

import numpy as np
import pytest

from sscp_plugin.fileio import SSCDataError, convert_pointcept
from tests.test_fileio.test_converters.helpers import (RAW_OF_TRAIN,
                                                       make_scans,
                                                       no_temp_files,
                                                       read_pred, sample_raw,
                                                       train_of, zero_based_of)


def test_pointcept_round_trip_with_length_check(tmp_path):
    frames = {
        ('08', '000000'): sample_raw(500, 1),
        ('08', '000005'): sample_raw(321, 2),
        ('10', '000010'): sample_raw(77, 3)
    }
    data = make_scans(str(tmp_path / 'data'), frames)
    src = tmp_path / 'result'
    src.mkdir()
    for (seq, frame), raw in frames.items():
        np.save(src / f'{seq}_{frame}_pred.npy', zero_based_of(raw))
    (src / 'submit').mkdir()  # Pointcept's other output: ignored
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
    data = make_scans(
        str(tmp_path / 'data'), {('08', '000000'): sample_raw(10, 0)})
    src = tmp_path / 'result'
    src.mkdir()
    np.save(src / '08_000000_pred.npy', np.zeros(9, np.int64))
    with pytest.raises(SSCDataError) as e:
        convert_pointcept(
            str(src), str(tmp_path / 'out'), data_root=data, progress=False)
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
        convert_pointcept(
            str(src),
            out,
            data_root=data,
            id_space='learning_map',
            progress=False)
    assert not osp.exists(osp.join(out, 'sequences'))
    # the check can be switched off (then the shifted ids are written)
    convert_pointcept(
        str(src),
        out,
        data_root=data,
        id_space='learning_map',
        check_ids=False,
        progress=False)
    got = read_pred(out, '08', '000000')
    np.testing.assert_array_equal(got,
                                  [RAW_OF_TRAIN[t - 1] for t in train_of(raw)])


def test_pointcept_duplicates_and_bad_names(tmp_path):
    src = tmp_path / 'result'
    src.mkdir()
    np.save(src / '08_000005_pred.npy', np.zeros(3, np.int64))
    np.save(src / '8_5_pred.npy', np.zeros(3, np.int64))
    with pytest.raises(SSCDataError, match='is also given by'):
        convert_pointcept(str(src), str(tmp_path / 'out'), progress=False)
    with pytest.raises(SSCDataError, match='no \\*_pred.npy files'):
        convert_pointcept(str(tmp_path), str(tmp_path / 'out'), progress=False)
    bad = tmp_path / 'scene_pred.npy'
    np.save(bad, np.zeros(3, np.int64))
    with pytest.raises(SSCDataError, match='scene_pred.npy: cannot tell'):
        convert_pointcept(str(bad), str(tmp_path / 'out'), progress=False)
    broken = tmp_path / 'b' / '08_000001_pred.npy'
    broken.parent.mkdir()
    broken.write_bytes(b'not a npy file')
    with pytest.raises(SSCDataError, match='cannot read as .npy'):
        convert_pointcept(str(broken), str(tmp_path / 'out'), progress=False)
