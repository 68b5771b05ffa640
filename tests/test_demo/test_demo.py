"""Tests of the synthetic demo dataset (scene, lidar, segmentor, generator).

One tiny tree (2 + 1 frames with voxels, 64 x 256 rays per scan) is generated
once per module; the rest uses hand-built worlds or even tinier trees.
"""
import importlib.util
import json
import os
import os.path as osp

import numpy as np
import pytest

from sscp_plugin.core.grid import (SEMANTIC_KITTI_GRID, VoxelGrid,
                                   detect_z_offset)
from sscp_plugin.core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.datasets.transforms import LoadLidarScan, LoadSSCTarget
from sscp_plugin.demo import (DEMO_VERSION, META_FILE, demo_params,
                              ensure_demo_data)
from sscp_plugin.demo import generate as demo_generate
from sscp_plugin.demo import generate_demo_dataset, read_demo_meta
from sscp_plugin.demo.city import RAW, StreetWorld
from sscp_plugin.demo.lidar import cast_rays, hdl64_elevations, ray_directions
from sscp_plugin.demo.segmentor import calibrate_alpha, draw_segments, predict
from sscp_plugin.fileio import (read_calib, read_point_labels, read_poses,
                                read_scan, read_voxel_labels, read_voxel_mask)

TINY = dict(
    seed=0,
    sequences={
        '00': 2,
        '08': 1
    },
    frame_stride=2,
    azimuth_steps=256,
    progress=False)
TINY_FRAMES = [('00', '000000'), ('00', '000002'), ('08', '000000')]
G = SEMANTIC_KITTI_GRID
LM = SEMANTIC_KITTI


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    root = str(tmp_path_factory.mktemp('demo') / 'tree')
    stats = generate_demo_dataset(root, **TINY)
    return root, stats


def _frame(root, seq, fid):
    d = osp.join(root, 'sequences', seq)
    pts = read_scan(osp.join(d, 'velodyne', fid + '.bin'))
    return dict(
        points=pts,
        labels=read_point_labels(
            osp.join(d, 'labels', fid + '.label'), len(pts)),
        pred=np.fromfile(
            osp.join(d, 'predictions', fid + '.label'), dtype=np.uint32),
        bin=read_voxel_mask(osp.join(d, 'voxels', fid + '.bin')),
        label=read_voxel_labels(osp.join(d, 'voxels', fid + '.label')),
        invalid=read_voxel_mask(osp.join(d, 'voxels', fid + '.invalid')),
        occluded=read_voxel_mask(osp.join(d, 'voxels', fid + '.occluded')))


def _tree_bytes(root):
    out = {}
    for dirpath, _, files in os.walk(root):
        for f in files:
            p = osp.join(dirpath, f)
            with open(p, 'rb') as fh:
                out[osp.relpath(p, root)] = fh.read()
    return out


# --------------------------------------------------------------------------- #
# the lidar against hand-built worlds (expected values from geometry)
def _flat_world(ground=-1.73):
    w = StreetWorld((-4.0, 30.0), (-6.0, 6.0), G)
    w.ground_height[:] = ground
    w.ground_raw[:] = RAW['road']
    return w


def _ray(elev_deg, az_deg=0.0):
    e, a = np.deg2rad(elev_deg), np.deg2rad(az_deg)
    return np.array([[np.cos(e) * np.cos(a),
                      np.cos(e) * np.sin(a),
                      np.sin(e)]])


def test_ray_hits_ground_plane_at_analytic_point():
    w = _flat_world()
    origin = (w.ci(0.0), w.cj(0.0))
    res = cast_rays(w, origin, _ray(-10.0, 3.0), np.zeros(1))
    x = 1.73 / np.tan(np.deg2rad(10.0))
    expect = np.array(
        [x * np.cos(np.deg2rad(3.0)), x * np.sin(np.deg2rad(3.0)), -1.73])
    assert res['raw'].tolist() == [RAW['road']]
    np.testing.assert_allclose(res['points'][0], expect, atol=2e-3)


def test_ray_hits_wall_face_noise_stays_in_voxel_and_range_limit():
    w = _flat_world()
    i = w.ci(10.0)
    w.labels[i, :, :] = RAW['building']
    origin = (w.ci(0.0), w.cj(0.0))
    seen = np.zeros(w.shape, np.uint8)
    res = cast_rays(w, origin, _ray(0.5, 1.0), np.zeros(1), seen=seen)
    assert res['raw'].tolist() == [RAW['building']]
    assert 10.0 <= res['points'][0, 0] < 10.01
    # the cells in front of the wall along the ray are seen, behind are not
    assert seen[w.ci(5.0), w.cj(5.0 * np.tan(np.deg2rad(1.0))), 10] == 1
    assert seen[i + 1:].sum() == 0
    # +5 m of range noise cannot push the return out of the wall's voxel
    noisy = cast_rays(w, origin, _ray(0.5, 1.0), np.full(1, 5.0))
    assert 10.0 <= noisy['points'][0, 0] < 10.2
    # beyond the maximum range: no return
    far = cast_rays(w, origin, _ray(0.5, 1.0), np.zeros(1), max_range=8.0)
    assert far['points'].shape == (0, 3)


def test_curb_face_is_hit_from_the_side():
    w = _flat_world()
    w.set_ground(12.0, 30.0, -6.0, 6.0, -1.55, 'sidewalk')
    origin = (w.ci(0.0), w.cj(0.0))
    # aims at z = -1.6 at x = 12: above the road, below the sidewalk surface
    elev = np.rad2deg(np.arctan2(-1.6, 12.0))
    res = cast_rays(w, origin, _ray(elev), np.zeros(1))
    assert res['raw'].tolist() == [RAW['sidewalk']]
    assert 12.0 <= res['points'][0, 0] < 12.01


def test_hdl64_beams_and_directions():
    elev = hdl64_elevations()
    assert elev.shape == (64, ) and elev[0] == 2.0 and elev[-1] == -24.8
    assert np.all(np.diff(elev) < 0)
    d = ray_directions(elev, 360, 0.5)
    assert d.shape == (64 * 360, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    with pytest.raises(ValueError, match='beams'):
        hdl64_elevations(1)


# --------------------------------------------------------------------------- #
# emulated segmentor on synthetic draws
def _own_miou(gt, pred):
    ious = []
    for c in range(1, 20):
        g, p = gt == c, pred == c
        if g.any():
            ious.append((g & p).sum() / (g | p).sum())
    return float(np.mean(ious))


def test_segmentor_calibrates_and_never_predicts_zero():
    rng = np.random.default_rng(0)
    n = 60000
    gt = rng.integers(0, 20, n)
    pts = rng.uniform(-40, 40, (n, 3))
    inst = rng.integers(0, 50, n)
    draws = draw_segments(gt, pts, inst, np.random.default_rng(1))
    alpha, miou = calibrate_alpha([draws], 0.6)
    pred = predict(draws, alpha)
    assert pred.min() >= 1 and pred.max() <= 19
    valid = gt > 0
    assert abs(_own_miou(gt[valid], pred[valid]) - 0.6) < 0.01
    assert abs(miou - 0.6) < 0.01
    # alpha = 0 keeps every labelled point
    assert np.array_equal(predict(draws, 0.0)[valid], gt[valid])
    with pytest.raises(ValueError, match='mIoU'):
        calibrate_alpha([draws], 1.5)


# --------------------------------------------------------------------------- #
# the generated tree
def test_tree_layout_and_meta(demo):
    root, stats = demo
    for seq, n_frames in (('00', 4), ('08', 2)):
        d = osp.join(root, 'sequences', seq)
        assert len(read_poses(osp.join(d, 'poses.txt'))) == n_frames
        with open(osp.join(d, 'times.txt')) as f:
            assert len(f.read().split()) == n_frames
        calib = read_calib(osp.join(d, 'calib.txt'))
        assert calib['Tr'].shape == (4, 4)
        np.testing.assert_allclose(
            calib['Tr'][:3, :3] @ calib['Tr'][:3, :3].T, np.eye(3), atol=1e-9)
        # only every frame_stride-th frame is written by default
        assert not osp.exists(osp.join(d, 'velodyne', '000001.bin'))
    for seq, fid in TINY_FRAMES:
        for sub, ext in (('velodyne', '.bin'), ('labels', '.label'),
                         ('predictions',
                          '.label'), ('voxels', '.bin'), ('voxels', '.label'),
                         ('voxels', '.invalid'), ('voxels', '.occluded')):
            assert osp.isfile(
                osp.join(root, 'sequences', seq, sub,
                         fid + ext)), (seq, sub, fid, ext)
    meta = read_demo_meta(root)
    assert meta['version'] == DEMO_VERSION and meta['z_offset'] == 0
    assert meta['params']['sequences'] == {'00': 2, '08': 1}
    assert meta['stats']['num_gt_classes'] == stats['num_gt_classes']
    assert not osp.exists(osp.join(root, '.sscp_demo_incomplete'))


def test_velodyne_poses_follow_the_street(demo):
    root, _ = demo
    d = osp.join(root, 'sequences', '00')
    tr = read_calib(osp.join(d, 'calib.txt'))['Tr']
    cam = read_poses(osp.join(d, 'poses.txt'))
    velo = np.linalg.inv(tr) @ cam @ tr
    np.testing.assert_allclose(velo[0], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(
        velo[:, :3, :3], np.tile(np.eye(3), (4, 1, 1)), atol=1e-9)
    step = np.diff(velo[:, 0, 3])
    assert np.all(step > 0.5) and np.all(step < 1.5)  # ~1 m per frame
    np.testing.assert_allclose(velo[:, 1:3, 3], 0.0, atol=1e-6)


def test_dataset_and_loaders_read_the_tree(demo):
    root, _ = demo
    ds = SemanticKittiSSCDataset(
        data_root=root,
        sequences=['00', '08'],
        pseudo_label_root=root,
        pipeline=[LoadLidarScan(), LoadSSCTarget()])
    assert len(ds) == 3
    assert [ds.get_data_info(i)['token'] for i in range(len(ds))] == \
        [f'{s}/{f}' for s, f in TINY_FRAMES]
    out = ds[0]
    assert out['points'].dtype == np.float32 and out['points'].shape[1] == 4
    assert out['points'].shape[0] > 10000
    gt = out['gt_ssc']
    assert gt.dtype == np.uint8 and gt.shape == (256, 256, 32)
    assert set(np.unique(gt).tolist()) <= set(range(20)) | {IGNORE_INDEX}
    assert osp.isfile(ds.get_data_info(0)['pseudo_label_path'])
    assert ds.get_data_info(0)['pose'] is not None
    val = SemanticKittiSSCDataset(data_root=root, split='val')
    assert len(val) == 1 and val.get_data_info(0)['token'] == '08/000000'
    auto = SemanticKittiSSCDataset(
        data_root=root, split='val', z_offset='auto')
    assert auto.get_data_info(0)['z_offset'] == 0


def test_stats_sanity_bounds(demo):
    _, s = demo
    rays = 64 * 256
    pps = s['points_per_scan']
    assert 0.6 * rays < pps['min'] <= pps['mean'] <= pps['max'] <= rays
    assert 0.02 < s['valid_voxels_occupied_fraction'] < 0.3
    assert 0.0005 < s['input_voxels_occupied_fraction'] < 0.02
    assert 0.1 < s['invalid_fraction'] < s['occluded_fraction'] < 1.0
    assert s['return_voxel_agreement'] > 0.98
    assert s['num_gt_classes'] >= 12
    assert sum(s['point_class_hist'].values()) == \
        pytest.approx(pps['mean'] * s['scans_written'])


def test_gt_has_many_classes_and_exercises_the_ignore_rule(demo):
    root, _ = demo
    classes, ignored_raw = set(), 0
    for seq, fid in TINY_FRAMES:
        fr = _frame(root, seq, fid)
        target = LM.raw_to_ssc(fr['label'])
        valid = ~fr['invalid']
        classes |= set(np.unique(target[valid]).tolist())
        # raw other-structure / other-object voxels in the GT -> 255
        ignored_raw += int(np.isin(fr['label'], [52, 99]).sum())
        assert np.all(target[np.isin(fr['label'], [52, 99])] == IGNORE_INDEX)
    assert len(classes - {0, IGNORE_INDEX}) >= 12
    assert ignored_raw > 0
    # scenes differ between sequences and along a sequence
    a = _frame(root, '00', '000000')['label']
    assert not np.array_equal(a, _frame(root, '08', '000000')['label'])
    assert not np.array_equal(a, _frame(root, '00', '000002')['label'])


def test_returns_agree_with_voxel_labels(demo):
    root, _ = demo
    for seq, fid in TINY_FRAMES:
        fr = _frame(root, seq, fid)
        idx, keep = G.points_to_voxels(fr['points'])
        vox_raw = fr['label'].reshape(-1)[G.flat_index(idx[keep])]
        agree = np.mean(vox_raw == fr['labels'][keep])
        assert keep.sum() > 3000 and agree > 0.98, (seq, fid, agree)


def test_voxel_masks_are_consistent(demo):
    root, _ = demo
    for seq, fid in TINY_FRAMES:
        fr = _frame(root, seq, fid)
        # .bin is the frame's own scan voxelized with the v1.1 rule
        np.testing.assert_array_equal(fr['bin'], G.voxelize(fr['points']))
        ious = detect_z_offset(fr['points'], fr['bin'])
        assert ious[0] == 1.0 and ious[1] < 0.9
        assert not (fr['bin'] & fr['invalid']).any()
        assert not (fr['bin'] & fr['occluded']).any()
        # seen from its own pose => seen from some pose of the sequence
        assert not (fr['invalid'] & ~fr['occluded']).any()
        assert fr['invalid'].any() and (~fr['invalid']).any()
        # the sky right above the sensor is never traversed (beams <= +2 deg)
        assert fr['invalid'][0:10, 120:136, 25:].all()


def test_emulated_segmentor_predictions(demo):
    root, stats = demo
    gts, preds = [], []
    for seq, fid in TINY_FRAMES:
        fr = _frame(root, seq, fid)
        assert fr['pred'].shape == fr['labels'].shape
        assert fr['pred'].min() > 0  # never 0, like WaffleIron
        gts.append(LM.raw_to_train(fr['labels']))
        preds.append(LM.raw_to_train(fr['pred']))
        # errors come in spatially coherent chunks, not salt and pepper
        wrong = preds[-1] != gts[-1]
        same = fr['labels'][1:] == fr['labels'][:-1]
        pair_wrong = wrong[1:] & same
        p_wrong = wrong.mean()
        p_next = pair_wrong.sum() / max((wrong[:-1] & same).sum(), 1)
        assert 0.02 < p_wrong < 0.6 and p_next > 2 * p_wrong
    gt, pred = np.concatenate(gts), np.concatenate(preds)
    miou = _own_miou(gt[gt > 0], pred[gt > 0])
    assert abs(miou - TINY.get('segmentor_miou', 0.70)) <= 0.03
    assert stats['segmentor']['miou'] == pytest.approx(miou, abs=1e-5)


# --------------------------------------------------------------------------- #
# determinism, ensure_demo_data, errors, CLI
MINI = dict(
    sequences={'01': 1}, frame_stride=2, azimuth_steps=64, progress=False)


def test_same_seed_gives_identical_bytes(tmp_path):
    a, b, c = (str(tmp_path / n) for n in 'abc')
    generate_demo_dataset(a, seed=3, write_all_scans=True, **MINI)
    generate_demo_dataset(b, seed=3, write_all_scans=True, **MINI)
    generate_demo_dataset(c, seed=4, write_all_scans=True, **MINI)
    ta, tb, tc = _tree_bytes(a), _tree_bytes(b), _tree_bytes(c)
    assert ta == tb
    assert set(ta) == set(tc) and ta != tc
    # write_all_scans: every frame has a scan, only frame 0 has voxels
    assert 'sequences/01/velodyne/000001.bin' in ta
    assert 'sequences/01/voxels/000001.bin' not in ta


def test_all_scans_tree_extends_the_default_tree(tmp_path):
    """``write_all_scans`` (the multi-frame demo config's tree) only adds
    the in-between frames' scans, labels and predictions: the scans, point
    labels and voxel files of the default tree are in it byte for byte, so
    both configs train on the same data. The emulated segmentor's noise
    scale is calibrated on every written scan, so its predictions agree
    only where the calibration lands on the same ``alpha`` (it does for the
    default demo: 0.24585 in both trees, every file equal by ``cmp``)."""
    a, b = str(tmp_path / 'a'), str(tmp_path / 'b')
    generate_demo_dataset(a, seed=3, **MINI)
    generate_demo_dataset(b, seed=3, write_all_scans=True, **MINI)
    ta, tb = _tree_bytes(a), _tree_bytes(b)
    extra = set(tb) - set(ta)
    assert extra and all('/000001.' in f for f in extra)
    assert any(f.endswith('velodyne/000001.bin') for f in extra)
    assert not any('/voxels/' in f for f in extra)
    assert set(ta) <= set(tb)
    diff = [f for f in ta if ta[f] != tb[f]]
    alphas = [
        json.loads(t[META_FILE])['stats']['segmentor']['alpha']
        for t in (ta, tb)
    ]
    same_alpha = alphas[0] == alphas[1]
    assert sorted(diff) == ([META_FILE] if same_alpha else
                            sorted([META_FILE] +
                                   [f for f in ta if '/predictions/' in f]))


def test_ensure_demo_data_regenerates_only_on_change(tmp_path, monkeypatch):
    root = str(tmp_path / 'demo')
    assert ensure_demo_data(root, **MINI) == root
    meta = osp.join(root, META_FILE)
    assert read_demo_meta(root)['params'] == json.loads(
        json.dumps(
            demo_params(**{
                k: v
                for k, v in MINI.items() if k != 'progress'
            })))

    def boom(*args, **kwargs):
        raise AssertionError('must not regenerate')

    with monkeypatch.context() as m:
        m.setattr(demo_generate, 'generate_demo_dataset', boom)
        ensure_demo_data(root, **MINI)
    # a parameter change regenerates, and stale sequences disappear
    ensure_demo_data(root, **dict(MINI, sequences={'02': 1}))
    assert read_demo_meta(root)['params']['sequences'] == {'02': 1}
    assert not osp.exists(osp.join(root, 'sequences', '01'))
    assert osp.isfile(
        osp.join(root, 'sequences', '02', 'voxels', '000000.label'))

    # a generation interrupted half-way leaves no meta; the next call redoes it

    def crash(*args, **kwargs):
        raise RuntimeError('killed')

    with monkeypatch.context() as m:
        m.setattr(demo_generate, 'calibrate_alpha', crash)
        with pytest.raises(RuntimeError, match='killed'):
            ensure_demo_data(root, **dict(MINI, seed=7))
    assert not osp.exists(meta)
    ensure_demo_data(root, **dict(MINI, seed=7))
    assert read_demo_meta(root)['params']['seed'] == 7


def test_refuses_foreign_directories_and_bad_parameters(tmp_path):
    foreign = tmp_path / 'mine'
    foreign.mkdir()
    (foreign / 'notes.txt').write_text('keep me')
    with pytest.raises(FileExistsError, match='not a demo tree'):
        generate_demo_dataset(str(foreign), **MINI)
    assert (foreign / 'notes.txt').read_text() == 'keep me'
    with pytest.raises(ValueError, match='frame_stride'):
        demo_params(frame_stride=0)
    with pytest.raises(ValueError, match='segmentor_miou'):
        demo_params(segmentor_miou=1.5)
    with pytest.raises(ValueError, match='sequence 00'):
        demo_params(sequences={'00': 0})
    with pytest.raises(ValueError, match='z_offset'):
        demo_params(grid=VoxelGrid(z_offset=1))


def test_cli(tmp_path, capsys):
    path = osp.join(
        osp.dirname(__file__), '..', '..', 'tools', 'make_demo_data.py')
    spec = importlib.util.spec_from_file_location('make_demo_data', path)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    out = str(tmp_path / 'cli')
    rc = tool.main([
        out, '--frames-train', '1', '--frames-val', '1', '--frame-stride', '1',
        '--azimuth-steps', '64', '--no-progress', '--seed', '5'
    ])
    assert rc == 0
    text = capsys.readouterr().out
    assert 'segmentor point mIoU' in text and 'voxels invalid' in text
    assert read_demo_meta(out)['params']['sequences'] == {'00': 1, '08': 1}
    (tmp_path / 'other').mkdir()
    (tmp_path / 'other' / 'x').write_text('x')
    assert tool.main([str(tmp_path / 'other'), '--no-progress']) == 2
