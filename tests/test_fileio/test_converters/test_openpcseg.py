"""OpenPCSeg converter: running index order, frame lists, named files."""
import numpy as np
import pytest

from sscp_plugin.fileio import SSCDataError, convert_openpcseg
from sscp_plugin.fileio.converters import read_frame_list
from tests.test_fileio.test_converters.helpers import (make_scans, read_pred,
                                                       sample_raw, train_of)


def test_openpcseg_running_index_follows_sorted_scans(tmp_path):
    # index order: 08/000000, 08/000001, 10/000000 (sorted seq, then frame)
    frames = {
        ('10', '000000'): sample_raw(40, 5),
        ('08', '000001'): sample_raw(30, 6),
        ('08', '000000'): sample_raw(20, 7)
    }
    data = make_scans(str(tmp_path / 'data'), frames)
    src = tmp_path / 'infer'
    src.mkdir()
    order = [('08', '000000'), ('08', '000001'), ('10', '000000')]
    for i, key in enumerate(order):
        np.save(src / f'{i:010d}.npy', train_of(frames[key]))
    out = str(tmp_path / 'out')
    rep = convert_openpcseg(
        str(src), out, data_root=data, sequences=['08', '10'], progress=False)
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
    convert_openpcseg(
        str(src), out, sequence='08', id_space='raw', progress=False)
    np.testing.assert_array_equal(read_pred(out, '08', '000007'), raw)
