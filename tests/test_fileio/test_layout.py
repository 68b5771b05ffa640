"""The SemanticKITTI tree layout: hand-written expected paths and bad ids."""
import os

import pytest

from sscp_plugin.fileio import SSCDataError, layout
from sscp_plugin.fileio.layout import (SPLITS, calib_path, frame_id,
                                       list_frames, list_sequence_frames,
                                       parse_sequence_frame, point_label_path,
                                       poses_path, prediction_label_path,
                                       prediction_path, scan_path,
                                       sequence_dir, sequence_id, voxel_path)


def test_official_split():
    assert SPLITS['train'] == [
        '00', '01', '02', '03', '04', '05', '06', '07', '09', '10'
    ]
    assert SPLITS['val'] == ['08']
    assert SPLITS['test'] == [
        '11', '12', '13', '14', '15', '16', '17', '18', '19', '20', '21'
    ]
    assert SPLITS['trainval'] == [
        '00', '01', '02', '03', '04', '05', '06', '07', '08', '09', '10'
    ]


@pytest.mark.parametrize('value, expected', [
    (8, '08'),
    ('8', '08'),
    ('08', '08'),
    (0, '00'),
    (99, '99'),
    ('21', '21'),
])
def test_sequence_id(value, expected):
    assert sequence_id(value) == expected


@pytest.mark.parametrize('value, expected', [
    (5, '000005'),
    ('5', '000005'),
    ('000005', '000005'),
    (0, '000000'),
    (999999, '999999'),
    ('4540', '004540'),
])
def test_frame_id(value, expected):
    assert frame_id(value) == expected


@pytest.mark.parametrize('value, msg', [
    (-1, 'sequence -1 is negative'),
    (100, 'more than 2 digits'),
    ('123', 'more than 2 digits'),
    ('abc', "sequence 'abc' is not a number"),
    ('-1', 'is not a number'),
    ('8a', 'is not a number'),
    ('', 'is not a number'),
    (8.0, 'must be an int or a digit string, not float'),
    (True, 'not bool'),
    (None, 'not NoneType'),
])
def test_bad_sequence_ids(value, msg):
    with pytest.raises(ValueError, match=msg):
        sequence_id(value)
    with pytest.raises(ValueError, match=msg):
        scan_path('/r', value, 0)


@pytest.mark.parametrize('value, msg', [
    (-5, 'frame -5 is negative'),
    (1000000, 'more than 6 digits'),
    ('x5', "frame 'x5' is not a number"),
    ('5.bin', 'is not a number'),
])
def test_bad_frame_ids(value, msg):
    with pytest.raises(ValueError, match=msg):
        frame_id(value)
    with pytest.raises(ValueError, match=msg):
        voxel_path('/r', 8, value, 'label')


def test_paths():
    assert sequence_dir('/r', 8) == '/r/sequences/08'
    assert scan_path('/r', 8, 5) == '/r/sequences/08/velodyne/000005.bin'
    assert point_label_path('/r', '08', '000005') == \
        '/r/sequences/08/labels/000005.label'
    assert voxel_path('/r', 8, 5) == '/r/sequences/08/voxels/000005.bin'
    assert voxel_path('/r', 8, 5, 'label') == \
        '/r/sequences/08/voxels/000005.label'
    assert voxel_path('/r', 8, 5, 'invalid') == \
        '/r/sequences/08/voxels/000005.invalid'
    assert voxel_path('/r', 8, 5, 'occluded') == \
        '/r/sequences/08/voxels/000005.occluded'
    assert prediction_path('/p', 11, 10) == \
        '/p/sequences/11/predictions/000010.label'
    assert prediction_label_path('/p', '11', '000010') == \
        '/p/sequences/11/predictions/000010.label'
    assert poses_path('/r', 0) == '/r/sequences/00/poses.txt'
    assert calib_path('/r', 0) == '/r/sequences/00/calib.txt'
    assert layout.PREDICTION_PATTERN.format(seq='08', frame='000005') == \
        'sequences/08/predictions/000005.label'


def test_unknown_kinds():
    with pytest.raises(ValueError, match="unknown voxel file kind 'velodyne'"):
        voxel_path('/r', 8, 5, 'velodyne')
    with pytest.raises(ValueError, match="unknown frame file kind 'scan'"):
        layout.frame_path('/r', 8, 5, 'scan')
    with pytest.raises(ValueError, match="unknown frame file kind 'voxels'"):
        list_frames('/r/sequences/08', 'voxels')


def test_list_frames(tmp_path):
    vox = tmp_path / 'sequences' / '08' / 'voxels'
    vox.mkdir(parents=True)
    for name in [
            '000010.bin', '000000.bin', '000005.label', '.000015.bin',
            '.000020.bin.1a2b3c4d.tmp', 'notes.bin', '5.bin'
    ]:
        (vox / name).write_bytes(b'')
    root = str(tmp_path)
    # six-digit stems only: hidden, temporary and stray files are no frames
    assert list_sequence_frames(root, 8) == ['000000', '000010']
    assert list_sequence_frames(root, '08', 'label') == ['000005']
    assert list_frames(os.path.join(root, 'sequences', '08')) == \
        ['000000', '000010']
    assert list_sequence_frames(root, 8, 'velodyne') == []  # no directory
    assert list_sequence_frames(root, 9) == []


def test_parse_sequence_frame_pads_and_checks():
    assert parse_sequence_frame('sequences/8/velodyne/5.bin') == \
        ('08', '000005')
    with pytest.raises(SSCDataError, match='more than 2 digits'):
        parse_sequence_frame('000005.json', sequence='123')
