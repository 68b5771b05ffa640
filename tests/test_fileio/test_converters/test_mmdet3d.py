"""mmdet3d converter: inferencer preds/ dirs, JSON lists, errors."""
import json

import numpy as np
import pytest

from sscp_plugin.fileio import SSCDataError, convert_mmdet3d
from tests.test_fileio.test_converters.helpers import (make_scans,
                                                       no_temp_files,
                                                       read_pred, sample_raw,
                                                       zero_based_of)


def test_mmdet3d_inferencer_preds_dir(tmp_path):
    frames = {
        ('08', '000000'): sample_raw(60, 10),
        ('08', '000005'): sample_raw(45, 11)
    }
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
    rep = convert_mmdet3d(
        str(tmp_path / 'outputs'),
        out,
        sequence='08',
        data_root=data,
        progress=False)
    for key, raw in frames.items():
        np.testing.assert_array_equal(read_pred(out, *key), raw)
    assert rep.per_sequence() == {'08': 2}
    no_temp_files(out)


def test_mmdet3d_list_with_lidar_paths(tmp_path):
    a, b = sample_raw(30, 12), sample_raw(20, 13)
    entries = [
        {
            'lidar_path': 'data/sequences/08/velodyne/000000.bin',
            'pts_semantic_mask': zero_based_of(a, 19).tolist()
        },
        {
            'lidar_points': {
                'lidar_path': 'sequences/10/velodyne/000015.bin'
            },
            'pts_semantic_mask': zero_based_of(b, 19).tolist()
        },
    ]
    src = tmp_path / 'results.json'
    src.write_text(json.dumps({'predictions': entries}))
    out = str(tmp_path / 'out')
    convert_mmdet3d(str(src), out, progress=False)
    np.testing.assert_array_equal(read_pred(out, '08', '000000'), a)
    np.testing.assert_array_equal(read_pred(out, '10', '000015'), b)
    # duplicates inside one list
    src.write_text(json.dumps(entries + [entries[0]]))
    with pytest.raises(
            SSCDataError,
            match=r'results.json\[2\]: frame '
            r'08/000000 is also given by .*results.json\[0\]'):
        convert_mmdet3d(str(src), out, progress=False)


def test_mmdet3d_errors(tmp_path):
    out = str(tmp_path / 'out')
    bad = tmp_path / 'a' / 'all.json'
    bad.parent.mkdir()
    bad.write_text(
        json.dumps([{
            'pts_semantic_mask': [1, 2]
        }, {
            'pts_semantic_mask': [3]
        }]))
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
    named.write_text(
        json.dumps({
            'lidar_path': 'sequences/08/velodyne/000002.bin',
            'pts_semantic_mask': [0, 1]
        }))
    with pytest.raises(SSCDataError, match='says 08/000002'):
        convert_mmdet3d(str(named), out, progress=False)
