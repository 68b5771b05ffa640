"""SSC ground-truth generator: against an independent reference, hand-worked
rules, the real sample's release files, and bad inputs."""
import os
import os.path as osp
import sys

import numpy as np
import pytest

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.fileio import (SSCDataError, layout, read_voxel_labels,
                                read_voxel_mask, write_point_labels,
                                write_scan)
from sscp_plugin.ssc_labels import (ScanSequence, VoxelizerRules, invalid_grid,
                                    make_ssc_labels, occlusion_grid, shift_v10,
                                    vote_labels, voxelize_frame)
from sscp_plugin.ssc_labels.generator import _inv_f32
from tests.helpers.tool_server import run_script
from tests.test_ssc_labels import reference_voxelizer as ref

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOL = osp.join(REPO, 'tools', 'make_ssc_labels.py')

SMALL = VoxelGrid(
    min_bound=(0.0, -3.0, -1.0), voxel_size=0.5, dims=(16, 12, 8))
F32 = np.float32


# --------------------------------------------------------------------------- #
# a small synthetic sequence on disk
def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


def _tr():
    """velodyne -> camera, KITTI-like axes and a small lever arm."""
    tr = np.eye(4)
    tr[:3, :3] = [[0, -1, 0], [0, 0, -1], [1, 0, 0]]
    tr[:3, 3] = [-0.01, -0.07, -0.27]
    return tr


def _world_points(rng):
    """Ground, a wall, a box and clutter in the world (first velodyne)
    frame, with raw labels (upper 16 bits: instance ids)."""
    parts, labels = [], []
    g = np.c_[rng.uniform(1, 9, 1500),
              rng.uniform(-3.5, 3.5, 1500),
              np.full(1500, -0.8)]
    parts.append(g)
    labels.append(rng.choice([40, 40, 40, 44, 48, 0], 1500))
    w = np.c_[np.full(600, 6.1),
              rng.uniform(-1, 2, 600),
              rng.uniform(-0.8, 2.5, 600)]
    parts.append(w)
    labels.append(rng.choice([50, 50, 52, 0, 1], 600))
    b = rng.uniform([3.5, -2.5, -0.8], [4.5, -1.5, 0.6], (500, 3))
    parts.append(b)
    labels.append(rng.choice([10, 10, 252], 500) | (7 << 16))
    c = rng.uniform([0, -3, -1], [8, 3, 3], (300, 3))
    parts.append(c)
    labels.append(rng.choice([0, 70, 71, 80, 81], 300))
    return np.concatenate(parts), np.concatenate(labels).astype(np.uint32)


def _velo_poses(n):
    out = []
    for s in range(n):
        p = _rot_z(0.04 * s)
        p[:3, 3] = [0.45 * s, 0.06 * s, 0.01 * s]
        out.append(p)
    return out


def write_sequence(root, seq='00', n=6, seed=0, label_every=1):
    """Write a labelled sequence; returns (scans, labels) as written."""
    rng = np.random.default_rng(seed)
    world, world_lab = _world_points(rng)
    tr = _tr()
    seq_dir = osp.join(root, 'sequences', seq)
    os.makedirs(seq_dir, exist_ok=True)
    scans, labels, cam_poses = [], [], []
    for s, v in enumerate(_velo_poses(n)):
        pick = rng.random(len(world)) < 0.7
        pts = (np.linalg.inv(v) @ np.c_[world[pick], np.ones(pick.sum())].T)
        xyz = pts[:3].T
        # a near point, a far one, one in the car box: all dropped
        xyz = np.r_[xyz, [[1.0, 0.5, 0.0], [75.0, 0.0, 0.0], [2.8, 0.4, -0.8]]]
        lab = np.r_[world_lab[pick], [40, 40, 40]].astype(np.uint32)
        if s % label_every:
            lab[:] = 0
        scan = np.c_[xyz, rng.random(len(xyz))].astype(F32)
        write_scan(layout.scan_path(root, seq, s), scan)
        write_point_labels(
            layout.point_label_path(root, seq, s), lab & 0xFFFF, lab >> 16)
        scans.append(scan[:, :3])
        labels.append(lab)
        cam_poses.append(tr @ v @ np.linalg.inv(tr))
    with open(osp.join(seq_dir, 'poses.txt'), 'w') as f:
        for p in cam_poses:
            f.write(' '.join(f'{x:.12e}' for x in p[:3].reshape(-1)) + '\n')
    with open(osp.join(seq_dir, 'calib.txt'), 'w') as f:
        f.write('P0: ' + ' '.join(['0'] * 12) + '\n')
        f.write('Tr: ' + ' '.join(f'{x:.12e}'
                                  for x in tr[:3].reshape(-1)) + '\n')
    return scans, labels


def _reference_poses(root, seq):
    """Velodyne-frame poses, computed by the reference from the files."""
    seq_dir = osp.join(root, 'sequences', seq)
    cam = np.loadtxt(osp.join(seq_dir, 'poses.txt')).reshape(-1, 3, 4)
    with open(osp.join(seq_dir, 'calib.txt')) as f:
        tr_line = [ln for ln in f if ln.startswith('Tr:')][0]
    tr = np.eye(4, dtype=F32)
    tr[:3] = np.array(tr_line.split()[1:], float).reshape(3, 4)
    tr_inv = _inv_f32(tr)
    out = []
    for c in cam:
        p = np.eye(4, dtype=F32)
        p[:3] = c
        out.append(ref.mat_mul(ref.mat_mul(tr_inv, p), tr))
    return out


def _read_files(root, seq, frame, grid):
    dims = grid.dims
    return dict(
        bin=read_voxel_mask(layout.voxel_path(root, seq, frame, 'bin'), dims),
        label=read_voxel_labels(
            layout.voxel_path(root, seq, frame, 'label'), dims),
        invalid=read_voxel_mask(
            layout.voxel_path(root, seq, frame, 'invalid'), dims),
        occluded=read_voxel_mask(
            layout.voxel_path(root, seq, frame, 'occluded'), dims))


# --------------------------------------------------------------------------- #
# against the reference
@pytest.mark.parametrize('seed', [0, 1])
def test_every_file_matches_the_reference(tmp_path, seed):
    root = str(tmp_path / 'data')
    scans, labels = write_sequence(root, n=6, seed=seed)
    rules = VoxelizerRules(window=3, stride=1)
    summary = make_ssc_labels(
        root, ['00'], rules=rules, grid=SMALL, progress=False)
    assert summary['written'] == [f'00/{f:06d}' for f in range(6)]
    poses = _reference_poses(root, '00')
    for frame in range(6):
        want = ref.reference_frame(scans, labels, poses, frame, 3, SMALL.dims,
                                   SMALL.min_bound, SMALL.voxel_size, _inv_f32)
        got = _read_files(root, '00', frame, SMALL)
        for kind, dtype in (('bin', bool), ('label', np.uint16),
                            ('invalid', bool), ('occluded', bool)):
            expected = ref.to_array(want[kind], SMALL.dims, dtype)
            diff = int((got[kind] != expected).sum())
            assert diff == 0, f'frame {frame} {kind}: {diff} voxels differ'
        # the scene is not trivial: every state occurs
        assert got['bin'].any() and got['invalid'].any()
        assert (got['occluded'] & ~(got['label'] > 0)).any()
        assert len(np.unique(got['label'])) >= 5


def test_v10_layout_is_the_shifted_v11(tmp_path):
    root = str(tmp_path / 'data')
    write_sequence(root, n=4, seed=2)
    rules = VoxelizerRules(window=2, stride=2)
    make_ssc_labels(
        root, ['00'],
        out_root=str(tmp_path / 'a'),
        rules=rules,
        grid=SMALL,
        progress=False)
    make_ssc_labels(
        root, ['00'],
        out_root=str(tmp_path / 'b'),
        rules=rules,
        grid=SMALL,
        layout_name='v1.0',
        progress=False)
    for frame in (0, 2):
        a = _read_files(str(tmp_path / 'a'), '00', frame, SMALL)
        b = _read_files(str(tmp_path / 'b'), '00', frame, SMALL)
        for kind in a:
            flat = a[kind].reshape(-1)
            assert np.array_equal(b[kind].reshape(-1)[1:], flat[:-1])
            assert b[kind].reshape(-1)[0] == 0


def test_shift_v10_by_hand():
    # one element up: layer k -> k + 1, a column's top layer -> the next
    # column's bottom, the first element 0 (the official off-by-one write)
    assert shift_v10(np.array([5, 6, 7, 8])).tolist() == [0, 5, 6, 7]


def test_two_workers_write_what_one_writes(tmp_path):
    root = str(tmp_path / 'data')
    write_sequence(root, n=6, seed=3)
    rules = VoxelizerRules(window=2, stride=1)
    for name, workers in (('one', 1), ('two', 2)):
        make_ssc_labels(
            root, ['00'],
            out_root=str(tmp_path / name),
            rules=rules,
            grid=SMALL,
            workers=workers,
            progress=False)
    for frame in range(6):
        for kind in layout.VOXEL_KINDS:
            a = layout.voxel_path(str(tmp_path / 'one'), '00', frame, kind)
            b = layout.voxel_path(str(tmp_path / 'two'), '00', frame, kind)
            assert open(a, 'rb').read() == open(b, 'rb').read()


def test_rerun_resumes_and_keeps_files(tmp_path):
    root = str(tmp_path / 'data')
    write_sequence(root, n=4, seed=4)
    rules = VoxelizerRules(window=2, stride=2)
    first = make_ssc_labels(
        root, ['00'], rules=rules, grid=SMALL, progress=False)
    assert first['written'] == ['00/000000', '00/000002']
    path = layout.voxel_path(root, '00', 2, 'label')
    mtime = os.stat(path).st_mtime_ns
    again = make_ssc_labels(
        root, ['00'], rules=rules, grid=SMALL, progress=False)
    assert again['written'] == [] and len(again['skipped_existing']) == 2
    assert os.stat(path).st_mtime_ns == mtime
    # a frame with some files only (release without .label, killed run)
    os.remove(path)
    with pytest.raises(
            SSCDataError,
            match=r'00/000002 \(has bin, invalid, '
            r'occluded\).*--overwrite'):
        make_ssc_labels(root, ['00'], rules=rules, grid=SMALL, progress=False)
    done = make_ssc_labels(
        root, ['00'], rules=rules, grid=SMALL, overwrite=True, progress=False)
    assert done['written'] == ['00/000000', '00/000002']


def test_unlabelled_window_is_skipped(tmp_path):
    # scans 1 and 3 carry no label: frame 0 (window [1]), frame 2 (window
    # [3]) and the last frame 3 (window: its own scan) are skipped, as the
    # official tool skips them; frame 1 (window [2]) is written
    root = str(tmp_path / 'data')
    write_sequence(root, n=4, seed=5, label_every=2)
    summary = make_ssc_labels(
        root, ['00'],
        rules=VoxelizerRules(window=1, stride=1),
        grid=SMALL,
        progress=False)
    assert summary['skipped_unlabelled'] == [
        '00/000000', '00/000002', '00/000003'
    ]
    assert summary['written'] == ['00/000001']


# --------------------------------------------------------------------------- #
# hand-worked rules
def test_vote_tie_goes_to_the_smallest_id():
    # voxel 0: 40 40 10 10 -> 10; voxel 1: 0 0 40 40 -> 0 (unlabelled wins
    # its tie); voxel 2: 44 40 44 -> 44; voxel 3: no point
    vidx = np.array([0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2])
    lab = np.array([40, 40, 10, 10, 0, 40, 0, 40, 44, 40, 44], np.uint16)
    voted, occupied = vote_labels(vidx, lab, 4)
    assert voted.tolist() == [10, 0, 44, 0]
    assert occupied.tolist() == [True, True, True, False]


def test_point_filters_by_hand(tmp_path):
    root = str(tmp_path / 'data')
    write_sequence(root, n=2, seed=6)
    pts = np.array(
        [
            [0.0, 2.5, 0.0],  # range 2.5: kept (< 2.5 is dropped)
            [0.0, 2.49, 0.0],  # dropped: too close
            [0.0, 70.0, 0.0],  # range 70: kept (> 70 is dropped)
            [0.0, 70.01, 0.0],  # dropped: too far
            [2.0, 1.99, 0.0],  # dropped: car box -2 < x < 3, |y| < 2
            [2.0, 2.0, 0.0],  # kept: |y| = 2 is outside the box
            [3.0, 0.0, -1.0],  # kept: x = 3 is outside the box
            [-2.0, 1.0, 2.0],  # kept: x = -2 is outside the box
            [2.9, -1.0, -1.0],  # dropped: in the box (range 3.2)
        ],
        F32)
    write_scan(layout.scan_path(root, '00', 0), np.c_[pts, np.zeros(9)])
    write_point_labels(layout.point_label_path(root, '00', 0), np.full(9, 40))
    xyz, lab, _ = ScanSequence(root, '00').scan(0)
    assert xyz.tolist() == pts[[0, 2, 5, 6, 7]].tolist()
    assert lab.tolist() == [40] * 5


# a 6 x 1 x 1 row of 1 m voxels, centres x = 0.5 .. 5.5 on the sensor's axis
ROW = dict(dims=(6, 1, 1), min_bound=(0.0, -0.5, -0.5), voxel_size=1.0)


def _occupied(*xs):
    occ = np.zeros(6, bool)
    occ[list(xs)] = True
    return occ


def test_occlusion_conventions_by_hand():
    # occupied x = 3: it occludes itself and x = 4, 5 behind it
    state = occlusion_grid(_occupied(3), **ROW)
    assert state.tolist() == [-1, -1, -1, 3, 3, 3]
    # occupied x = 0: the walk toward the sensor stops *before* index 0 of
    # the axis it descends (the official exit test), so x = 0 hides
    # nothing; it still occludes itself (its start voxel is tested first)
    state = occlusion_grid(_occupied(0), **ROW)
    assert state.tolist() == [0, -1, -1, -1, -1, -1]
    # the same with the sensor outside the near face (its voxel index -1,
    # so only the exit test, not "reached the sensor's voxel", stops it)
    state = occlusion_grid(_occupied(0), sensor=(-1.5, 0.0, 0.0), **ROW)
    assert state.tolist() == [0, -1, -1, -1, -1, -1]
    # ... while the sensor's voxel is found by truncation toward zero: at
    # x = -0.5 it is voxel 0, and a ray stops on reaching it
    state = occlusion_grid(_occupied(2), sensor=(-0.5, 0.0, 0.0), **ROW)
    assert state.tolist() == [-1, -1, 2, 2, 2, 2]
    # a sensor beyond the far face: rays run +x and leave the grid -> seen
    state = occlusion_grid(_occupied(3), sensor=(10.0, 0.0, 0.0), **ROW)
    assert state.tolist() == [3, 3, 3, 3, -1, -1]


def test_invalid_by_hand():
    # occupied 3 and 5; from the origin 4 hides behind 3, from x = 10 behind
    # 5: only 4 is invalid (occupied voxels never are)
    occ = _occupied(3, 5)
    own = occlusion_grid(occ, **ROW)
    inv = invalid_grid(occ, own, [[10.0, 0.0, 0.0]], **ROW)
    assert inv.tolist() == [False, False, False, False, True, False]
    # with only the own sensor's view, 4 stays invalid; a position at x = 4.5
    # (inside voxel 4: its ray ends at once) makes it valid
    inv = invalid_grid(occ, own, [[4.5, 0.0, 0.0]], **ROW)
    assert inv.tolist() == [False] * 6


def test_window_clamp_by_hand(tmp_path):
    root = str(tmp_path / 'data')
    write_sequence(root, n=6, seed=7)
    seq = ScanSequence(root, '00', VoxelizerRules(window=3))
    assert seq.window(0) == [1, 2, 3]
    assert seq.window(3) == [4, 5]
    assert seq.window(4) == [5]
    assert seq.window(5) == [5]  # the last frame: its own scan (official)
    assert ScanSequence(root, '00').window(0) == [1, 2, 3, 4, 5]


def test_frames_every_stride(tmp_path):
    root = str(tmp_path / 'data')
    write_sequence(root, n=11, seed=8)
    summary = make_ssc_labels(
        root, ['00'],
        rules=VoxelizerRules(window=1),
        grid=SMALL,
        progress=False)
    assert summary['written'] == ['00/000000', '00/000005', '00/000010']


# --------------------------------------------------------------------------- #
# the real sample: the release's files
def test_real_sample_bin_is_bit_exact_and_masks_consistent(real_root):
    """Every frame with a release .bin and its scans in the sample: our
    v1.0 .bin equals it byte for byte; every voxel our 10-scan window fills
    lies in the release's .occluded and outside its .invalid."""
    checked = 0
    for seq_id in ('00', '01', '02', '03'):
        seq = ScanSequence(real_root, seq_id)
        for frame in range(0, seq.num_scans, 5):
            release = layout.voxel_path(real_root, seq_id, frame, 'bin')
            if not osp.isfile(release):
                continue
            result = voxelize_frame(seq, frame)
            files = result.files('v1.0')
            ours = np.packbits(files['bin'].astype(bool), bitorder='big')
            assert ours.tobytes() == open(release,
                                          'rb').read(), (seq_id, frame)
            filled = files['label'] > 0
            occl = read_voxel_mask(
                layout.voxel_path(real_root, seq_id, frame, 'occluded'))
            inv = read_voxel_mask(
                layout.voxel_path(real_root, seq_id, frame, 'invalid'))
            assert occl.reshape(-1)[filled].all()
            assert not inv.reshape(-1)[filled].any()
            checked += 1
    assert checked == 8


def test_check_dataset_detects_the_layout_we_wrote(real_root, tmp_path):
    """tools/check_dataset.py on trees this tool wrote (inputs linked)."""
    check = osp.join(REPO, 'tools', 'check_dataset.py')
    for name, offset in (('v1.1', '+0'), ('v1.0', '+1')):
        out = str(tmp_path / name)
        res = _run(real_root, '--sequences', '00', '--frames', '0', '--out',
                   out, '--layout', name, '--link-inputs')
        assert res.returncode == 0, res.stderr
        res = run_script(
            [sys.executable, check, out, '--sequences', '00', '--no-progress'],
            timeout=300)
        assert res.returncode == 0, res.stdout + res.stderr
        assert f'Detected voxel z_offset: {offset}' in res.stdout, res.stdout


# --------------------------------------------------------------------------- #
# bad inputs (the reliability catalogue)
def _run(*args):
    return run_script([sys.executable, TOOL, *args, '--no-progress'],
                      timeout=300)


def _broken(tmp_path, how):
    root = str(tmp_path / 'data')
    write_sequence(root, n=3, seed=9)
    seq_dir = osp.join(root, 'sequences', '00')
    if how == 'no poses':
        os.remove(osp.join(seq_dir, 'poses.txt'))
    elif how == 'short poses':
        lines = open(osp.join(seq_dir, 'poses.txt')).readlines()
        open(osp.join(seq_dir, 'poses.txt'), 'w').writelines(lines[:2])
    elif how == 'no Tr':
        with open(osp.join(seq_dir, 'calib.txt'), 'w') as f:
            f.write('P0: ' + ' '.join(['0'] * 12) + '\n')
    elif how == 'count mismatch':
        with open(layout.point_label_path(root, '00', 1), 'r+b') as f:
            f.truncate(4 * 10)
    elif how == 'no labels':
        os.remove(layout.point_label_path(root, '00', 2))
    elif how == 'gap':
        os.remove(layout.scan_path(root, '00', 1))
        os.remove(layout.point_label_path(root, '00', 1))
    return root


@pytest.mark.parametrize('how, message', [
    ('no poses', r'sequences/00/poses.txt: file not found'),
    ('short poses', r'poses.txt: 2 poses for 3 scans'),
    ('no Tr', r'calib.txt: no Tr \(velodyne -> camera\) matrix'),
    ('count mismatch', r'labels/000001.label: 10 labels for a scan of'),
    ('no labels', r'labels: 1 of 3 scans have no point labels \(first: '
     r'000002.label\)'),
    ('gap', r'velodyne: the 2 scans must be numbered 000000 .. 000001 without '
     r'gaps .*000001.bin is missing'),
])
def test_bad_input_is_named(tmp_path, how, message):
    root = _broken(tmp_path, how)
    res = _run(root, '--sequences', '00', '--stride', '1', '--window', '1',
               '--out', str(tmp_path / 'out'))
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stderr.startswith('make_ssc_labels: ')
    import re
    assert re.search(message, res.stderr), res.stderr
    assert 'Traceback' not in res.stderr


def test_bad_window_and_frame_are_named(tmp_path):
    root = _broken(tmp_path, None)
    res = _run(root, '--sequences', '00', '--window', '0')
    assert res.returncode == 2
    assert 'window must be an int >= 1' in res.stderr
    res = _run(root, '--sequences', '00', '--frames', '7')
    assert res.returncode == 2
    assert 'frame 7 is outside the 3 scans of the sequence' in res.stderr


def test_link_inputs_makes_a_trainable_tree(tmp_path):
    root, out = str(tmp_path / 'data'), str(tmp_path / 'out')
    write_sequence(root, n=3, seed=10)
    make_ssc_labels(
        root, ['00'],
        out_root=out,
        rules=VoxelizerRules(window=1, stride=1),
        grid=SMALL,
        progress=False,
        link_inputs=True)
    seq_dir = layout.sequence_dir(out, '00')
    for name in ('velodyne', 'labels', 'poses.txt', 'calib.txt'):
        link = osp.join(seq_dir, name)
        assert osp.islink(link)
        assert osp.realpath(link) == osp.realpath(
            osp.join(layout.sequence_dir(root, '00'), name))
    # the output tree reads like the input one, plus voxels/
    assert layout.list_frames(seq_dir,
                              'velodyne') == ['000000', '000001', '000002']
    assert layout.list_frames(seq_dir,
                              'label') == ['000000', '000001', '000002']
    # the source tree is not written
    assert not osp.exists(osp.join(layout.sequence_dir(root, '00'), 'voxels'))


def test_tool_end_to_end_and_rerun(tmp_path):
    root, out = str(tmp_path / 'data'), str(tmp_path / 'out')
    write_sequence(root, n=6, seed=11)
    res = _run(root, '--sequences', '00', '--out', out, '--window', '2')
    assert res.returncode == 0, res.stderr
    assert 'written 2 frame(s) to' in res.stdout
    assert sorted(os.listdir(layout.sequence_dir(out, '00') + '/voxels')) == [
        f'{f:06d}.{k}' for f in (0, 5)
        for k in ('bin', 'invalid', 'label', 'occluded')
    ]
    res = _run(root, '--sequences', '00', '--out', out, '--window', '2')
    assert res.returncode == 0
    assert '2 frame(s) complete, skipped: 00/000000, 00/000005' in res.stdout
