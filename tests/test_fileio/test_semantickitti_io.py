import os

import numpy as np
import pytest

from sscp_plugin.fileio import (SSCDataError, atomic_write_bytes, pack_bits,
                                read_calib, read_point_labels, read_poses,
                                read_scan, read_voxel_labels, read_voxel_mask,
                                unpack_bits, write_point_labels, write_scan,
                                write_voxel_labels, write_voxel_mask)

DIMS = (256, 256, 32)


def test_scan_roundtrip(tmp_path):
    pts = np.random.default_rng(0).normal(size=(1000, 4)).astype(np.float32)
    path = tmp_path / 'a' / '000000.bin'
    write_scan(str(path), pts)
    out = read_scan(str(path))
    assert out.dtype == np.float32 and out.shape == (1000, 4)
    np.testing.assert_array_equal(out, pts)
    assert os.path.getsize(path) == 16000


def test_scan_bad_size_names_file(tmp_path):
    path = tmp_path / 'bad.bin'
    path.write_bytes(b'\0' * 17)
    with pytest.raises(SSCDataError, match=r'bad\.bin.*multiple of 16'):
        read_scan(str(path))
    with pytest.raises(SSCDataError, match='not found'):
        read_scan(str(tmp_path / 'missing.bin'))
    with pytest.raises(SSCDataError, match=r'\(N, 4\)'):
        write_scan(str(tmp_path / 'x.bin'), np.zeros((3, 3)))


def test_point_labels_roundtrip_and_instance_bits(tmp_path):
    raw = np.array([10, 40, 252, 0], np.uint16)
    inst = np.array([1, 0, 5, 0])
    path = str(tmp_path / '000000.label')
    write_point_labels(path, raw, inst)
    full = read_point_labels(path, semantic_only=False)
    assert full.dtype == np.uint32
    assert full.tolist() == [10 | 1 << 16, 40, 252 | 5 << 16, 0]
    sem = read_point_labels(path, num_points=4)
    assert sem.dtype == np.uint16 and sem.tolist() == raw.tolist()


def test_point_labels_bad_inputs(tmp_path):
    path = tmp_path / 'l.label'
    path.write_bytes(b'\0' * 6)
    with pytest.raises(SSCDataError, match='multiple of 4'):
        read_point_labels(str(path))
    path.write_bytes(b'\0' * 8)
    with pytest.raises(
            SSCDataError, match=r'l\.label: 2 labels for a scan of 3'):
        read_point_labels(str(path), num_points=3)


def test_pack_bits_msb_first():
    mask = np.zeros(16, bool)
    mask[0] = True  # first voxel -> most significant bit of byte 0
    mask[15] = True  # last voxel -> least significant bit of byte 1
    assert pack_bits(mask).tolist() == [0b10000000, 0b00000001]
    np.testing.assert_array_equal(
        unpack_bits(pack_bits(mask), (2, 2, 4)), mask.reshape(2, 2, 4))


def test_voxel_mask_roundtrip_and_layout(tmp_path):
    mask = np.zeros(DIMS, bool)
    mask[1, 2, 3] = True
    path = str(tmp_path / '000000.invalid')
    write_voxel_mask(path, mask)
    assert os.path.getsize(path) == 256 * 256 * 32 // 8
    # z fastest: flat index of [1, 2, 3] is (1*256 + 2)*32 + 3
    flat = np.unpackbits(np.fromfile(path, np.uint8))
    assert np.flatnonzero(flat).tolist() == [(1 * 256 + 2) * 32 + 3]
    np.testing.assert_array_equal(read_voxel_mask(path), mask)


def test_voxel_mask_wrong_size(tmp_path):
    path = tmp_path / 'v.bin'
    path.write_bytes(b'\0' * 100)
    with pytest.raises(
            SSCDataError, match=r'v\.bin.*100 bytes, expected 262144'):
        read_voxel_mask(str(path))


def test_voxel_labels_roundtrip(tmp_path):
    lab = np.random.default_rng(1).choice([0, 10, 40, 252],
                                          DIMS).astype(np.uint16)
    path = str(tmp_path / '000000.label')
    write_voxel_labels(path, lab)
    out = read_voxel_labels(path)
    assert out.dtype == np.uint16 and out.shape == DIMS
    np.testing.assert_array_equal(out, lab)
    with open(path, 'r+b') as f:
        f.truncate(10)
    with pytest.raises(SSCDataError, match='expected 4194304'):
        read_voxel_labels(path)
    with pytest.raises(SSCDataError, match='uint16'):
        write_voxel_labels(path, np.full(DIMS, -1))


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    path = tmp_path / 'out.bin'
    path.write_bytes(b'old')

    with pytest.raises(TypeError):
        atomic_write_bytes(str(path), object())  # not bytes: write fails
    assert path.read_bytes() == b'old'
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.bin']
    atomic_write_bytes(str(path), b'new')
    assert path.read_bytes() == b'new'


def test_poses_and_calib(tmp_path, real_root):
    poses = read_poses(f'{real_root}/sequences/00/poses.txt')
    assert poses.shape[1:] == (4, 4) and len(poses) > 10
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-6)
    calib = read_calib(f'{real_root}/sequences/00/calib.txt')
    assert calib['Tr'].shape == (4, 4) and calib['P2'].shape == (3, 4)
    bad = tmp_path / 'poses.txt'
    bad.write_text('1 2 3\n')
    with pytest.raises(SSCDataError, match='poses.txt:1'):
        read_poses(str(bad))


@pytest.mark.parametrize('text, msg', [
    ('1 0 0 0 0 1 0 0 0 0 1 x\n', r'poses\.txt:1: could not convert'),
    ('1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 nan\n',
     r'poses\.txt:2: non-finite value'),
    ('1 0 0 0 0 1 0 0 0 0 1\n', r'poses\.txt:1: expected 12 numbers, got 11'),
])
def test_poses_bad_lines_name_file_and_line(tmp_path, text, msg):
    bad = tmp_path / 'poses.txt'
    bad.write_text(text)
    with pytest.raises(SSCDataError, match=msg):
        read_poses(str(bad))


def test_poses_and_calib_missing_or_bad(tmp_path):
    with pytest.raises(SSCDataError, match=r'none\.txt: file not found'):
        read_poses(str(tmp_path / 'none.txt'))
    with pytest.raises(SSCDataError, match=r'none\.txt: file not found'):
        read_calib(str(tmp_path / 'none.txt'))
    bad = tmp_path / 'calib.txt'
    bad.write_text('P0: 1 2 3\n')
    with pytest.raises(SSCDataError, match=r'calib\.txt:1: P0 has 3 values'):
        read_calib(str(bad))
    bad.write_text('Tr: 1 0 0 0 0 1 0 0 0 0 1 inf\n')
    with pytest.raises(SSCDataError, match=r'calib\.txt:1: Tr: non-finite'):
        read_calib(str(bad))
    bad.write_bytes(b'\xff\xfe\x00')
    with pytest.raises(SSCDataError, match=r'calib\.txt: not a text file'):
        read_calib(str(bad))


def test_check_file_size_matches_the_readers(tmp_path):
    from sscp_plugin.fileio.semantickitti import (check_file_size,
                                                  scan_num_points)
    scan = tmp_path / 's.bin'
    scan.write_bytes(b'\0' * 48)
    assert check_file_size(str(scan), 'scan') == 48
    assert scan_num_points(str(scan)) == 3
    lab = tmp_path / 's.label'
    lab.write_bytes(b'\0' * 8)
    cases = [
        (str(scan), dict(fmt='point_labels', num_points=5), read_point_labels,
         dict(num_points=5), '12 labels for a scan of 5 points'),
        (str(lab), dict(fmt='voxel_mask'), read_voxel_mask, {},
         'packed voxel file has 8 bytes, expected 262144'),
        (str(lab), dict(fmt='voxel_labels', dims=(2, 2, 2)), read_voxel_labels,
         dict(dims=(2, 2, 2)), 'voxel label file has 8 bytes, expected 16'),
    ]
    for path, kw, reader, rkw, msg in cases:
        with pytest.raises(SSCDataError, match=msg):
            check_file_size(path, **kw)
        with pytest.raises(SSCDataError, match=msg):
            reader(path, **rkw)
    scan.write_bytes(b'\0' * 17)
    with pytest.raises(SSCDataError, match='not a multiple of 16'):
        scan_num_points(str(scan))
    with pytest.raises(SSCDataError, match='file not found'):
        check_file_size(str(tmp_path / 'none.bin'), 'scan')
    with pytest.raises(ValueError, match="unknown file format 'velodyne'"):
        check_file_size(str(lab), 'velodyne')
