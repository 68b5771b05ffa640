"""RaycastVisibilityMultiFrame: hand-worked scenes, causality, cache key.

Scenes live on a 20 x 20 x 2 grid of 0.2 m voxels (x 0..4 m, y -2..2 m,
z -0.2..0.2 m); every point has z = 0.05 and every sensor z = 0, so all
markers fall in layer 1 and a voxel is ``(floor(x / 0.2), floor((y + 2) /
0.2), 1)``. Trees are written with the fileio writers; ``Tr`` is KITTI's
axis swap (velodyne -> camera) so the pose chain is exercised.
"""
import functools
import os
import os.path as osp

import numpy as np
import pytest

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.datasets.transforms import (BuildPriorTensor, CachedPriors,
                                             LoadPseudoLabels,
                                             RaycastVisibility,
                                             RaycastVisibilityMultiFrame)
from sscp_plugin.datasets.transforms import multi_frame as mf_mod
from sscp_plugin.fileio import (atomic_write_bytes, layout, read_calib,
                                read_point_labels, read_poses, read_scan,
                                write_point_labels, write_scan)
from sscp_plugin.ops import multi_frame_raycast as mfr
from sscp_plugin.ops.multi_frame_raycast import (past_free_space,
                                                 past_free_space_reference,
                                                 velo_past_to_current)
from sscp_plugin.ops.raycast import occupancy_from_points, raycast_visibility
from sscp_plugin.registry import TRANSFORMS

GRID = dict(min_bound=(0.0, -2.0, -0.2), voxel_size=0.2, dims=(20, 20, 2))
VGRID = VoxelGrid(**GRID)
# velodyne -> camera 0: x_cam = -y, y_cam = -z, z_cam = x, plus an offset
TR = np.array(
    [[0, -1, 0, 0.1], [0, 0, -1, -0.2], [1, 0, 0, 0.3], [0, 0, 0, 1]],
    np.float64)
CAR, MOVING_CAR, BUILDING = 10, 252, 50


def cam_pose(origin):
    """Camera-0 pose of a sensor at ``origin`` (frame t's velodyne frame,
    frame t's pose = identity): ``Tr · T_velo · Tr^-1``."""
    tv = np.eye(4)
    tv[:3, 3] = origin
    return TR @ tv @ np.linalg.inv(TR)


def pts(*xy, z=0.05):
    return np.array([[x, y, z, 0.5] for x, y in xy], np.float32)


def write_tree(root, scans, t, labels=None):
    """Frames ``0..len(scans)-1`` of sequence 00; ``scans[j] = (origin in
    frame t, points in frame t)``; each stored in its own sensor frame."""
    seq = osp.join(root, 'sequences', '00')
    os.makedirs(seq, exist_ok=True)
    lines = []
    for j, (origin, p) in enumerate(scans):
        own = p.copy()
        own[:, :3] -= np.asarray(origin, np.float32)
        write_scan(layout.scan_path(root, '00', j), own)
        raw = (
            labels[j] if labels is not None else np.full(
                len(p), BUILDING, np.uint32))
        inst = np.where(np.isin(raw, [CAR, MOVING_CAR]), 1, 0)
        write_point_labels(
            layout.point_label_path(root, '00', j), raw, instance=inst)
        lines.append(' '.join(f'{v:.9g}'
                              for v in cam_pose(origin)[:3].ravel()))
    atomic_write_bytes(
        osp.join(seq, 'poses.txt'), ('\n'.join(lines) + '\n').encode())
    tr = ' '.join(f'{v:.9g}' for v in TR[:3].ravel())
    atomic_write_bytes(osp.join(seq, 'calib.txt'), f'Tr: {tr}\n'.encode())
    return frame_results(root, t, scans[t][1])


def frame_results(root, t, points):
    return dict(
        points=points,
        sequence='00',
        frame_id=f'{t:06d}',
        token=f'00/{t:06d}',
        lidar_path=layout.scan_path(root, '00', t),
        pts_semantic_mask_path=layout.point_label_path(root, '00', t),
        z_offset=0)


def mf(**kw):
    kw.setdefault('safety_margin', 0)
    kw.setdefault('moving', 'none')
    return RaycastVisibilityMultiFrame(grid=GRID, **kw)


def added(out, results, margin=0):
    base = RaycastVisibility(
        grid=GRID, safety_margin=margin)(dict(results))['visibility']
    vis = out['visibility']
    assert ((base == 2) == (vis == 2)).all()  # the current OCCUPIED wins
    assert (vis[base == 1] == 1).all()  # current EMPTY kept
    return {
        tuple(int(i) for i in v)
        for v in np.argwhere((vis == 1)
                             & (base != 1))
    }


# --------------------------------------------------------------------------- #
def test_pose_chain():
    o = (1.0, -0.5, 0.2)
    T = velo_past_to_current(np.eye(4), cam_pose(o), TR)
    np.testing.assert_allclose(T[:3, 3], o, atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_registered():
    assert TRANSFORMS.get('RaycastVisibilityMultiFrame') is \
        RaycastVisibilityMultiFrame


def test_wall_seen_from_two_positions(tmp_path):
    """The current sensor sees the wall's front; a past position beside it
    sees the strip behind the wall (x = 3.05 m), which the current rays
    never reach: exactly voxels (15, 11..16, 1) become EMPTY."""
    wall = pts((2.05, 0.05), (2.05, -0.15), (2.05, 0.25))
    past = pts((3.05, 0.05))  # seen from (3.05, 1.55): along -y
    res = write_tree(
        str(tmp_path), [((3.05, 1.55, 0.0), past), ((0.0, 0.0, 0.0), wall)],
        t=1)
    out = mf(num_past=1)(dict(res))
    assert out['num_past_scans'] == 1
    assert out['past_frame_ids'] == ['000000']
    assert added(out, res) == {(15, y, 1) for y in range(11, 17)}
    # the past return is no occupancy evidence at t
    assert out['visibility'][15, 10, 1] == 0


def test_current_safety_volume_and_occupied_win(tmp_path):
    """Past free space never enters the current safety volume (margin 5:
    within 2 voxels of a current return) nor a current OCCUPIED voxel."""
    cur = pts((2.05, 0.05))
    past = pts((3.85, 0.05))  # from the current origin, straight through
    res = write_tree(
        str(tmp_path), [((0.0, 0.0, 0.0), past), ((0.0, 0.0, 0.0), cur)], t=1)
    out = mf(num_past=1, safety_margin=5)(dict(res))
    # past markers along y idx 10; safety of the return at x idx 10 is
    # 8..12; past scan's own safety around x idx 19 is 17..19
    assert added(out, res, margin=5) == {(x, 10, 1) for x in (13, 14, 15, 16)}
    assert out['visibility'][10, 10, 1] == 2


def test_past_origin_outside_grid(tmp_path):
    past = pts((3.05, 0.05))
    cur = pts((1.05, -1.55))
    res = write_tree(
        str(tmp_path), [((-1.1, 0.05, 0.0), past), ((0.0, 0.0, 0.0), cur)],
        t=1)
    out = mf(num_past=1)(dict(res))
    got = added(out, res)
    assert {(x, 10, 1) for x in range(0, 15)} <= got
    assert (15, 10, 1) not in got
    p = read_scan(layout.scan_path(str(tmp_path), '00', 0))
    ref = past_free_space_reference([p[:, :3] + [-1.1, 0.05, 0.0]],
                                    [(-1.1, 0.05, 0.0)], VGRID, 0.2, 0)
    assert got == {tuple(v)
                   for v in np.argwhere(ref)} - {
                       tuple(v)
                       for v in np.argwhere(
                           RaycastVisibility(grid=GRID, safety_margin=0)
                           (dict(res))['visibility'] == 1)
                   }


@pytest.mark.parametrize('policy', ['none', 'semantic', 'labels'])
def test_object_moved_into_past_free_space(tmp_path, policy):
    """A car stopped at x = 1.55 m (voxel 7) where the past ray (same
    sensor position, to a wall at x = 3.05 m) saw free space: behind the car
    (voxels 8..14) the past ray must not carve with 'labels'/'semantic'."""
    past = pts((3.05, 0.05))
    cur = pts((1.55, 0.05), (1.05, -1.55))
    labels = [
        np.array([BUILDING], np.uint32),
        np.array([CAR, BUILDING], np.uint32)
    ]
    res = write_tree(
        str(tmp_path), [((0.0, 0.0, 0.0), past), ((0.0, 0.0, 0.0), cur)],
        t=1,
        labels=labels)
    res['pts_semantic_mask'] = np.array([1, 13], np.int64)  # car, building
    out = mf(num_past=1, moving=policy, moving_radius=10)(dict(res))
    behind = {(x, 10, 1) for x in range(8, 15)}
    if policy == 'none':
        assert behind <= added(out, res)
    else:
        assert not behind & added(out, res)


@pytest.mark.parametrize('policy, carved', [('none', True), ('labels', False),
                                            ('semantic', True)])
def test_past_moving_points_cast_no_ray_with_labels(tmp_path, policy, carved):
    """An oncoming car: its past return (raw 252, moving-car) is dropped
    under 'labels'; 'semantic' has no past labels and keeps it."""
    past = pts((3.05, 0.05))
    cur = pts((1.05, -1.55))
    labels = [
        np.array([MOVING_CAR], np.uint32),
        np.array([BUILDING], np.uint32)
    ]
    res = write_tree(
        str(tmp_path), [((0.0, 0.0, 0.0), past), ((0.0, 0.0, 0.0), cur)],
        t=1,
        labels=labels)
    res['pts_semantic_mask'] = np.array([13], np.int64)
    got = added(out=mf(num_past=1, moving=policy)(dict(res)), results=res)
    assert bool({(x, 10, 1) for x in range(1, 15)} <= got) is carved
    if not carved:
        assert not got


def test_causal_and_fewer_scans_at_sequence_start(tmp_path, monkeypatch):
    """t = 3, K = 9: only scans 2, 1, 0 are read (later ones are corrupt)."""
    scans = [((-0.2 * (3 - j), 0.0, 0.0), pts((3.05, 0.05 * j)))
             for j in range(6)]
    res = write_tree(str(tmp_path), scans, t=3)
    for j in (4, 5):  # later scans: unreadable (not a multiple of 16 bytes)
        atomic_write_bytes(layout.scan_path(str(tmp_path), '00', j), b'x' * 7)
    seen = []

    def spy(path, *a, **kw):
        seen.append(path)
        return read_scan(path, *a, **kw)

    monkeypatch.setattr(mf_mod, 'read_scan', spy)
    t = mf(num_past=9)
    out = t(dict(res))
    assert out['num_past_scans'] == 3
    assert out['past_frame_ids'] == ['000002', '000001', '000000']
    assert sorted(int(osp.basename(p)[:6]) for p in seen) == [0, 1, 2]
    # stride 2: scans 1 only (3 - 2); 3 - 4 < 0
    seen.clear()
    out = mf(num_past=9, stride=2)(dict(res))
    assert out['past_frame_ids'] == ['000001'] and len(seen) == 1
    # frame 0: nothing in the past, exactly the single-frame grid
    res0 = frame_results(str(tmp_path), 0, scans[0][1])
    out0 = t(dict(res0))
    assert out0['num_past_scans'] == 0
    np.testing.assert_array_equal(
        out0['visibility'],
        RaycastVisibility(grid=GRID,
                          safety_margin=0)(dict(res0))['visibility'])


def test_missing_past_scan(tmp_path):
    scans = [((0.0, 0.0, 0.0), pts((3.05, 0.05))) for _ in range(3)]
    res = write_tree(str(tmp_path), scans, t=2)
    os.remove(layout.scan_path(str(tmp_path), '00', 1))
    with pytest.raises(Exception, match='000001.bin'):
        mf(num_past=2)(dict(res))
    out = mf(num_past=2, missing_past='skip')(dict(res))
    assert out['past_frame_ids'] == ['000000']


def test_poses_read_once_per_sequence(tmp_path, monkeypatch):
    scans = [((0.0, 0.0, 0.0), pts((3.05, 0.05))) for _ in range(3)]
    res = write_tree(str(tmp_path), scans, t=2)
    calls = []
    monkeypatch.setattr(mf_mod, 'read_poses',
                        lambda p: calls.append(p) or read_poses(p))
    t = mf(num_past=2)
    t(dict(res))
    t(dict(frame_results(str(tmp_path), 1, scans[1][1])))
    assert len(calls) == 1


def test_bad_args():
    for kw in (dict(num_past=-1), dict(stride=0), dict(moving='x'),
               dict(moving_radius=-1), dict(max_past_points=0),
               dict(missing_past='x')):
        with pytest.raises(ValueError):
            RaycastVisibilityMultiFrame(**kw)


def test_semantic_needs_labels(tmp_path):
    scans = [((0.0, 0.0, 0.0), pts((3.05, 0.05))) for _ in range(2)]
    res = write_tree(str(tmp_path), scans, t=1)
    with pytest.raises(KeyError, match='pts_semantic_mask'):
        mf(num_past=1, moving='semantic')(dict(res))


# --------------------------------------------------------------------------- #
# the real sample
def real_frame(root, t, z_offset=1):
    return dict(
        points=read_scan(layout.scan_path(root, '00', t)),
        sequence='00',
        frame_id=f'{t:06d}',
        token=f'00/{t:06d}',
        lidar_path=layout.scan_path(root, '00', t),
        z_offset=z_offset)


def test_k0_equals_single_frame_on_real_scan(real_root):
    res = real_frame(real_root, 5)
    ref = RaycastVisibility(mode='ours')(dict(res))['visibility']
    out = RaycastVisibilityMultiFrame(num_past=0)(dict(res))
    assert out['num_past_scans'] == 0
    np.testing.assert_array_equal(out['visibility'], ref)
    out4 = RaycastVisibilityMultiFrame(num_past=2, moving='none')(dict(res))
    v = out4['visibility']
    assert ((v == 2) == (ref == 2)).all() and (v[ref == 1] == 1).all()
    assert (v == 1).sum() > (ref == 1).sum()


def test_one_pass_equals_per_scan_reference_on_real_scans(real_root):
    seq = '00'
    poses = read_poses(layout.poses_path(real_root, seq))
    tr = read_calib(layout.calib_path(real_root, seq))['Tr']
    grid = VoxelGrid().with_z_offset(1)
    pp, oo = [], []
    for j in (4, 3):
        T = velo_past_to_current(poses[5], poses[j], tr)
        p = read_scan(layout.scan_path(real_root, seq, j))[::3, :3]
        pp.append(p.astype(np.float64) @ T[:3, :3].T + T[:3, 3])
        oo.append(T[:3, 3])
    for margin in (0, 5):
        np.testing.assert_array_equal(
            past_free_space(pp, oo, grid, 0.2, margin),
            past_free_space_reference(pp, oo, grid, 0.2, margin))


def old_past_scans(root,
                   seq,
                   t,
                   frames,
                   moving,
                   max_past_points=None,
                   cell=None):
    """The pre-fusion reading and moving of the past scans (the oracle's
    input): read, filter, ``xyz.astype(float64) @ R.T + T``; with ``cell``
    also the ray-casting subset: the first return of every ``cell`` cube of
    the scan's own frame (:func:`_own_frame_scan`)."""
    poses, tr = _poses_and_tr(root, seq)
    pp, rr, oo = [], [], []
    for fid in frames:
        xyz, first = _own_frame_scan(root, seq, fid, moving, max_past_points,
                                     cell)
        T = velo_past_to_current(poses[t], poses[int(fid)], tr)
        moved = xyz @ T[:3, :3].T + T[:3, 3]
        pp.append(moved)
        if cell is not None:
            rr.append(moved[first])
        oo.append(T[:3, 3].copy())
    if cell is not None:
        return pp, oo, rr
    return pp, oo


@functools.lru_cache(maxsize=4)
def _poses_and_tr(root, seq):
    return (read_poses(layout.poses_path(root, seq)),
            read_calib(layout.calib_path(root, seq))['Tr'])


# a past scan serves the next K frames: read, filter and subset it once
@functools.lru_cache(maxsize=16)
def _own_frame_scan(root, seq, fid, moving, max_past_points, cell):
    """A past scan in its own frame, filtered (float64 xyz), and with
    ``cell`` the sorted indices of the first return of every ``cell`` cube
    (``np.unique`` of the floored coordinates, packed into one int64 key:
    the same first rows as ``np.unique(axis=0)``, without its slow row
    sort)."""
    scan = read_scan(layout.scan_path(root, seq, fid))
    if moving == 'labels':
        raw = read_point_labels(layout.point_label_path(root, seq, fid))
        scan = scan[~np.isin(raw, mf_mod.MOVING_RAW)]
    if max_past_points is not None and len(scan) > max_past_points:
        scan = scan[np.linspace(0,
                                len(scan) - 1,
                                max_past_points).astype(np.int64)]
    xyz = scan[:, :3].astype(np.float64)
    first = None
    if cell is not None:
        q = np.floor(xyz / cell).astype(np.int64)
        q -= q.min(axis=0)
        assert (q < 1 << 21).all()  # the packing below is one-to-one
        key = (q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2]
        first = np.sort(np.unique(key, return_index=True)[1])
    return xyz, first


def past_free_with_ray_subset(pp, oo, rr, grid, margin):
    """Per scan: the EMPTY voxels of ``raycast_visibility`` of its ray
    subset (no safety volume), minus the returns and safety volume of all
    its points."""
    half = margin // 2 if margin > 1 else 0
    out = np.zeros(grid.dims, dtype=bool)
    for p, o, r in zip(pp, oo, rr):
        free = raycast_visibility(r, grid, 0.2, 0, origin=o) == 1
        own = occupancy_from_points(p, grid).astype(bool)
        out |= free & ~own & ~mfr.dilate_mask(own, half, half)
    return out


def sample_frames(root):
    out = []
    for seq in sorted(os.listdir(osp.join(root, 'sequences'))):
        vdir = osp.join(root, 'sequences', seq, 'velodyne')
        if not osp.isdir(vdir):
            continue
        for name in sorted(os.listdir(vdir)):
            t = int(name[:6])
            res = dict(
                points=read_scan(layout.scan_path(root, seq, t)),
                sequence=seq,
                frame_id=f'{t:06d}',
                token=f'{seq}/{t:06d}',
                lidar_path=layout.scan_path(root, seq, t),
                pts_semantic_mask_path=layout.point_label_path(root, seq, t),
                z_offset=1)
            out.append(LoadPseudoLabels(source='gt')(res))
    return out


@pytest.mark.parametrize('moving, margin, max_pts, cell',
                         [('semantic', 5, None, None),
                          ('semantic', 5, None, 0.2), ('labels', 5, None, 0.2),
                          ('none', 0, 30000, None)])
def test_fused_equals_per_scan_oracle_on_every_sample_frame(
        real_root, moving, margin, max_pts, cell):
    """Every frame of the real sample, K = 4, in stream order (the scan
    cache hits): the transform equals the single-frame grid merged with the
    per-scan oracle (one ``raycast_visibility`` per past scan; with
    ``past_ray_cell`` one of its ray subset, own returns from all points)."""
    t = RaycastVisibilityMultiFrame(
        num_past=4,
        moving=moving,
        safety_margin=margin,
        max_past_points=max_pts,
        past_ray_cell=cell)
    single = RaycastVisibility(safety_margin=margin)
    grid = VoxelGrid().with_z_offset(1)
    n_past = 0
    n_rays = [0, 0]
    for res in sample_frames(real_root):
        out = t(dict(res))
        frames = out['past_frame_ids']
        base = single(dict(res))['visibility']
        if not frames:
            np.testing.assert_array_equal(out['visibility'], base)
            continue
        n_past += len(frames)
        seq, ti = res['sequence'], int(res['frame_id'])
        if cell is None:
            pp, oo = old_past_scans(real_root, seq, ti, frames, moving,
                                    max_pts)
            free = past_free_space_reference(pp, oo, grid, 0.2, margin)
        else:
            pp, oo, rr = old_past_scans(real_root, seq, ti, frames, moving,
                                        max_pts, cell)
            free = past_free_with_ray_subset(pp, oo, rr, grid, margin)
            # fewer rays, never more free space than every ray gives
            all_rays = past_free_space_reference(pp, oo, grid, 0.2, margin)
            assert not (free & ~all_rays).any()
            n_rays[0] += sum(len(r) for r in rr)
            n_rays[1] += sum(len(p) for p in pp)
        sup = None
        if moving == 'semantic':
            sem = np.asarray(res['pts_semantic_mask']).reshape(-1)
            sel = np.isin(sem, mf_mod.MOVABLE_TRAIN)
            sup = mfr.dilate_mask(
                occupancy_from_points(res['points'][sel], grid), 5, 2)
        elif moving == 'labels':  # the box masks: unchanged code
            sup = mfr._cols_to_grid(
                t._suppress(res, res['points'], grid), grid.dims[2])
        ref = mfr.merge_past_free(base, free, margin, sup)
        np.testing.assert_array_equal(out['visibility'], ref)
    assert n_past > 100
    if cell is not None:  # the subset is a real reduction
        assert n_rays[0] < 0.4 * n_rays[1]


def test_merge_past_scans_equals_two_step(real_root):
    seq, ti = '01', 7
    frames = ['000006', '000005', '000003']
    pp, oo = old_past_scans(real_root, seq, ti, frames, 'none')
    grid = VoxelGrid().with_z_offset(1)
    pts = read_scan(layout.scan_path(real_root, seq, ti))
    rng = np.random.default_rng(0)
    sup = rng.random(grid.dims) < 0.3
    for margin in (0, 3, 5):
        cur = RaycastVisibility(
            safety_margin=margin, z_offset=1)(dict(points=pts))['visibility']
        for s in (None, sup):
            ref = mfr.merge_past_free(
                cur, past_free_space(pp, oo, grid, 0.2, margin), margin, s)
            for parallel in (True, False):
                np.testing.assert_array_equal(
                    mfr.merge_past_scans(cur, pp, oo, grid, 0.2, margin, s,
                                         parallel), ref)
        np.testing.assert_array_equal(
            mfr.merge_past_scans(cur, [], [], grid, 0.2, margin), cur)
    with pytest.raises(ValueError, match='suppress'):
        mfr.merge_past_scans(
            cur, pp, oo, grid, suppress=np.zeros((3, 3), bool))
    with pytest.raises(ValueError, match='origins'):
        mfr.merge_past_scans(cur, pp, oo[:1], grid)


def test_merge_past_scans_moves_and_indexes(real_root):
    """``transforms`` + index ``ray_points`` (own-frame scans, as the
    transform passes them) equal points moved first and point subsets;
    ``prepare_past_scan`` + ``merge_prepared`` are its two halves."""
    seq, ti = '02', 8
    frames = ['000007', '000005']
    poses = read_poses(layout.poses_path(real_root, seq))
    tr = read_calib(layout.calib_path(real_root, seq))['Tr']
    grid = VoxelGrid().with_z_offset(1)
    cur = RaycastVisibility(z_offset=1)(dict(
        points=read_scan(layout.scan_path(real_root, seq, ti))))['visibility']
    own, idx, moves, moved, origins = [], [], [], [], []
    for fid in frames:
        scan = read_scan(layout.scan_path(real_root, seq, fid))
        T = velo_past_to_current(poses[ti], poses[int(fid)], tr)
        own.append(scan)
        idx.append(mfr.first_per_cell(scan, 0.3))
        moves.append(T)
        moved.append(mfr.rigid_transform(scan[:, :3], T[:3, :3], T[:3, 3]))
        origins.append(T[:3, 3])
    ref = mfr.merge_past_scans(
        cur,
        moved,
        origins,
        grid,
        ray_points=[m[i] for m, i in zip(moved, idx)])
    assert (ref == 1).sum() > (cur == 1).sum() + 1000
    for parallel in (True, False):
        np.testing.assert_array_equal(
            mfr.merge_past_scans(
                cur,
                own,
                origins,
                grid,
                parallel=parallel,
                ray_points=idx,
                transforms=moves), ref)
    for parallel in (False, True):  # the marker pass serial / on threads
        scans = [
            mfr.prepare_past_scan(p, o, grid, 5, i, T, parallel=parallel)
            for p, o, i, T in zip(own, origins, idx, moves)
        ]
        np.testing.assert_array_equal(
            mfr.merge_prepared(cur, scans, grid), ref)
    # every return casting its ray: index-free, moved by the transforms
    np.testing.assert_array_equal(
        mfr.merge_past_scans(cur, own, origins, grid, transforms=moves),
        mfr.merge_past_scans(cur, moved, origins, grid))
    with pytest.raises(ValueError, match='out of range'):
        mfr.merge_past_scans(
            cur, own[:1], origins[:1], grid, ray_points=[np.array([10**7])])
    with pytest.raises(ValueError, match='transform'):
        mfr.merge_past_scans(
            cur, own[:1], origins[:1], grid, transforms=[np.eye(3)])
    with pytest.raises(ValueError, match='2 past scans but 1 transforms'):
        mfr.merge_past_scans(cur, own, origins, grid, transforms=moves[:1])
    bad = cur.copy()
    bad[0, 0, 0] = 3
    with pytest.raises(ValueError, match='state 3'):
        mfr.merge_prepared(bad, scans, grid)


def test_first_per_cell_equals_numpy_unique():
    """The first point (scan order) of every cube, as ``np.unique`` finds
    it; non-finite points dropped; cubes near and far from the sensor
    (the dense bit map and the hash set), negative coordinates."""
    rng = np.random.default_rng(0)
    for n, spread in ((0, 1.0), (1, 1.0), (50, 0.3), (20000, 8.0), (20000,
                                                                    90.0)):
        p = rng.normal(0.0, spread, (n, 3))
        if n > 10:
            p[::7] = np.nan
            p[3] = [np.inf, 0.0, 0.0]
            p[5] = [1e9, 0.0, 0.0]  # beyond the hash key range: kept
            p[6] = [-51.2, 51.19, -6.4]  # dense map corners
            p[8] = [-51.21, 0.0, 6.4]
        for cell in (0.2, 0.5):
            fin = np.isfinite(p).all(axis=1)
            _, first = np.unique(
                np.floor(p[fin] / cell), axis=0, return_index=True)
            np.testing.assert_array_equal(
                mfr.first_per_cell(p, cell),
                np.sort(np.nonzero(fin)[0][first]))
    with pytest.raises(ValueError, match='cell'):
        mfr.first_per_cell(np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError, match='past_ray_cell'):
        mf(past_ray_cell=-0.2)


def test_ray_subset_in_merge_past_scans():
    """``ray_points``: rays from the subset, own returns from all points:
    a return that casts no ray still keeps its safety volume free of the
    other rays' markers."""
    grid = VoxelGrid((0.0, -1.6, -0.8), 0.2, (32, 16, 8))
    cur = np.zeros(grid.dims, np.uint8)
    o = (0.05, 0.05, 0.05)
    far = np.array([[5.05, 0.05, 0.05]])
    near = np.array([[2.05, 0.05, 0.05]])  # on the far point's ray
    both = np.vstack([far, near])
    alone = mfr.merge_past_scans(cur, [far], [o], grid, 0.2, 5)
    # markers from voxel 1 on; the return (voxel 25) and its safety 23..27
    assert (alone[1:23, 8, 4] == 1).all() and (alone[23:, 8, 4] == 0).all()
    sub = mfr.merge_past_scans(
        cur, [both], [o], grid, 0.2, 5, ray_points=[far])
    # the near return (voxel 10) and its 5^3 safety volume stay unknown
    assert (sub[8:13, 8, 4] == 0).all() and (sub[1:8, 8, 4] == 1).all()
    assert (sub[13:23, 8, 4] == 1).all()
    with pytest.raises(ValueError, match='ray point sets'):
        mfr.merge_past_scans(cur, [both], [o], grid, ray_points=[])


def test_past_scan_cache(tmp_path, monkeypatch):
    """LRU of read scans: bounded, keyed by path + size + mtime_ns, never
    changes a result."""
    scans = [((-0.2 * (5 - j), 0.0, 0.0), pts((3.05, 0.05 * j)))
             for j in range(6)]
    root = str(tmp_path)
    write_tree(root, scans, t=5)
    seen = []

    def spy(path, *a, **kw):
        seen.append(int(osp.basename(path)[:6]))
        return read_scan(path, *a, **kw)

    monkeypatch.setattr(mf_mod, 'read_scan', spy)
    t = mf(num_past=2)  # cache of 3
    nocache = mf(num_past=2, past_cache=0)
    for ti in (2, 3, 4, 5):
        res = frame_results(root, ti, scans[ti][1])
        np.testing.assert_array_equal(
            t(dict(res))['visibility'],
            nocache(dict(res))['visibility'])
    # cached: 1, 0 | 2 | 3 | 4 read once each; uncached: all 8
    assert sorted(seen) == sorted([1, 0, 2, 3, 4] + [1, 0, 2, 1, 3, 2, 4, 3])
    assert len(t._scan_cache) == 3
    # a rewritten scan (new mtime) is read again
    path = layout.scan_path(root, '00', 4)
    p = read_scan(path)
    p[:, 1] += 0.4
    write_scan(path, p)
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    seen.clear()
    res = frame_results(root, 5, scans[5][1])
    out = t(dict(res))
    assert seen == [4]
    np.testing.assert_array_equal(out['visibility'],
                                  nocache(dict(res))['visibility'])
    t.clear_cache()
    assert not t._scan_cache
    with pytest.raises(ValueError):
        mf(past_cache=-1)


# --------------------------------------------------------------------------- #
# priors cache key
def cached(tmp_path, **kw):
    return CachedPriors(
        cache_root=str(tmp_path / 'cache'),
        write=True,
        keys=('prior', 'num_states', 'visibility'),
        transforms=[mf(**kw),
                    BuildPriorTensor(semantic=False, grid=GRID)])


def test_cache_key_covers_the_past_scans(tmp_path):
    scans = [((-0.2 * (3 - j), 0.0, 0.0), pts((3.05, 0.05 * j)))
             for j in range(4)]
    res = write_tree(str(tmp_path / 'tree'), scans, t=3)
    keys = {
        cached(tmp_path, **kw).settings_key
        for kw in (dict(num_past=2), dict(num_past=3),
                   dict(num_past=2, stride=2),
                   dict(num_past=2, moving='labels'),
                   dict(num_past=2, max_past_points=10),
                   dict(num_past=2, past_ray_cell=None),
                   dict(num_past=2, past_ray_cell=0.4))
    }
    assert len(keys) == 7
    c = cached(tmp_path, num_past=2)
    spec = c.settings['transforms'][0]
    assert (spec['num_past'], spec['stride'], spec['moving']) == (2, 1, 'none')
    assert c.source_spec(res)['past_frames'] == ['000002', '000001']
    # frames with different past sets get different entry files
    res1 = frame_results(str(tmp_path / 'tree'), 1, scans[1][1])
    assert c.source_spec(res1)['past_frames'] == ['000000']
    first = c(dict(res))
    assert c.stats['miss'] == 1
    again = c(dict(res))
    assert c.stats['hit'] == 1
    np.testing.assert_array_equal(first['visibility'], again['visibility'])
    # a changed past scan makes the entry stale
    path = layout.scan_path(str(tmp_path / 'tree'), '00', 1)
    p = read_scan(path)
    p[:, 1] += 0.4
    write_scan(path, p)
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    c(dict(res))
    assert c.stats['stale'] == 1
