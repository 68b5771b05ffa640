"""The SSC-Priors release's input grid: hand-worked rules, our second
implementation, and the official code's grids of the real sample.

``tests/data/ssc_priors_release/release_priors.json`` holds the sha256 and
value counts of the grids the official ``priors.build_input``
(astra-vision/SSC-Priors @a6690b3, run outside this repository on CPU) made
for every scan of the real sample, the GT point labels standing in for the
pseudo-labels.
"""
import hashlib
import json
import os.path as osp

import numpy as np
import pytest
import torch
from mmengine.registry import init_default_scope

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from sscp_plugin.core.prior_states import RELEASE_EMPTY, RELEASE_UNKNOWN
from sscp_plugin.datasets.transforms import (BuildPriorTensor, RandomFlipSSC,
                                             RaycastVisibility)
from sscp_plugin.ops.release_priors import (release_free_space,
                                            release_point_voxels,
                                            release_prior, release_values)
from sscp_plugin.registry import TRANSFORMS
from tests.reference_release_priors import reference_release_grid

FIXTURE = osp.join(
    osp.dirname(osp.dirname(osp.abspath(__file__))), 'data',
    'ssc_priors_release', 'release_priors.json')
G = SEMANTIC_KITTI_GRID
SENSOR = (0, 128, 10)  # voxel of the velodyne origin
# SemanticKITTI's grid moved back half a voxel in x: the samples at
# t = 0.2 k of a ray along +x lie at the centre of voxel k, not on a face
SH = VoxelGrid((-0.1, -25.6, -2.0), 0.2, (256, 256, 32))


def _flat(i, j, k):
    return (i * 256 + j) * 32 + k


def _pts(*xyz):
    return np.array([list(p) + [0.0] for p in xyz], np.float32)


# --------------------------------------------------------------------------- #
# hand-worked rules
def test_max_faces_dropped_min_faces_kept():
    pts = _pts((51.2, 0.1, 0.1), (51.19, 0.1, 0.1), (0.0, -25.6, -2.0),
               (0.1, 25.6, 0.1), (0.1, 0.1, 4.4), (0.1, 0.1, 4.39))
    flat, keep = release_point_voxels(pts, G)
    assert keep.tolist() == [False, True, True, False, False, True]
    assert flat.tolist() == [
        _flat(255, 128, 10),
        _flat(0, 0, 0), _flat(0, 128, 31)
    ]


def test_float32_index_not_float64():
    # 1.8 m: in float32 1.8f / 0.2f rounds to exactly 9.0 (voxel 9); in
    # float64 (our own grid rule) the same point lies in voxel 8
    x = np.float32(1.8)
    assert np.floor(np.float64(x) / 0.2) == 8
    assert G.points_to_voxels(_pts((x, 0.1, 0.1)))[0][0, 0] == 8
    flat, _ = release_point_voxels(_pts((x, 0.1, 0.1)), G)
    assert flat.tolist() == [_flat(9, 128, 10)]


def test_samples_start_at_sensor_and_stop_before_point():
    # a ray along +x to 1.05 m: samples at 0, 0.2, ..., while t < 0.85
    pts = _pts((1.05, 0.0, 0.0))
    free = release_free_space(pts, SH)
    xs = np.nonzero(free[:, 128, 10])[0].tolist()
    assert xs == [0, 1, 2, 3, 4]  # t = 0.0 .. 0.8
    assert free.sum() == 5
    prior = release_prior(SH, pts, None, free)
    assert prior[0, 128, 10] == RELEASE_EMPTY  # the sensor's own voxel
    assert prior[5, 128, 10] == 1  # the return, class 1 without semantics
    assert (prior == RELEASE_UNKNOWN).sum() == G.num_voxels - 6


def test_no_safety_volume():
    # the voxel in front of a return is EMPTY (the paper's 5x5x5 volume
    # would leave it UNKNOWN)
    pts = _pts((3.05, 0.0, 0.0))
    prior = release_prior(SH, pts, None, release_free_space(pts, SH))
    assert prior[14, 128, 10] == RELEASE_EMPTY
    assert prior[15, 128, 10] == 1


def test_class_beats_free_space_classless_does_not():
    # two rays through voxel x=5: one ends there with class 9, one passes on
    # to 3.05 m; a third ray ends in voxel 10 with an unlabelled point and
    # a fourth passes through voxel 10 to 4.05 m
    pts = _pts((1.05, 0.0, 0.0), (3.05, 0.0, 0.0), (2.05, 0.0, 0.0),
               (4.05, 0.0, 0.0))
    labels = np.array([9, 0, 0, 0])
    free = release_free_space(pts, SH)
    dense = release_prior(SH, pts, labels, free)
    assert dense[5, 128, 10] == 9  # class + free samples -> class
    assert dense[10, 128, 10] == RELEASE_EMPTY  # unlabelled + free -> empty
    assert dense[15, 128, 10] == RELEASE_EMPTY  # unlabelled + free
    assert dense[20, 128, 10] == RELEASE_UNKNOWN  # unlabelled, no sample
    vanilla = release_prior(SH, pts, labels, None)
    assert vanilla[5, 128, 10] == 9
    assert vanilla[10, 128, 10] == RELEASE_UNKNOWN  # occupied, no class
    assert vanilla[20, 128, 10] == RELEASE_UNKNOWN
    assert vanilla[0, 128, 10] == RELEASE_EMPTY  # not occupied
    assert (vanilla == RELEASE_EMPTY).sum() == G.num_voxels - 4


def test_majority_ties_to_smallest_class_unlabelled_does_not_vote():
    pts = _pts(*[(0.1, 0.1, 0.1)] * 6)
    labels = np.array([7, 3, 7, 3, 0, 0])
    assert release_prior(G, pts, labels, None)[SENSOR] == 3
    labels = np.array([7, 3, 7, 0, 0, 0])
    assert release_prior(G, pts, labels, None)[SENSOR] == 7


def test_release_values_and_z_offset():
    prior = np.array([0, 5, 20], np.uint8)
    assert release_values(prior).tolist() == [0, 5, 255]
    # our v1.0 layer shift moves points and samples one layer up
    pts = _pts((1.05, 0.0, 0.0))
    shifted = SH.with_z_offset(1)
    free = release_free_space(pts, shifted)
    assert free[:, 128, 11].sum() == 5 and free[:, 128, 10].sum() == 0
    top = release_point_voxels(_pts((0.1, 0.1, 4.3)), shifted)[1]
    assert top.tolist() == [False]


def test_degenerate_points_cast_nothing():
    pts = _pts((0.0, 0.0, 0.0), (np.nan, 1.0, 1.0), (0.1, 0.0, 0.0))
    free = release_free_space(pts, G)
    assert free.sum() == 0  # the 0.1 m ray stops before t = 0
    assert release_free_space(np.zeros((0, 4), np.float32), G).sum() == 0


def test_other_grid():
    grid = VoxelGrid((0.0, -1.0, -1.0), 0.5, (8, 4, 4))
    pts = _pts((2.25, 0.25, 0.25))
    prior = release_prior(grid, pts, None, release_free_space(pts, grid))
    # samples at 0, 0.2, ..., 2.0 (t < 2.25 - 0.2): voxels x = 0..4
    assert prior[:, 2, 2].tolist() == [0, 0, 0, 0, 1, 20, 20, 20]


def test_labels_checked():
    with pytest.raises(ValueError, match='2 labels for 1 points'):
        release_prior(G, _pts((1.0, 0.0, 0.0)), np.array([1, 2]))
    with pytest.raises(ValueError, match=r'0\.\.19'):
        release_prior(G, _pts((1.0, 0.0, 0.0)), np.array([20]))


# --------------------------------------------------------------------------- #
# the transforms
def _pipeline(semantic, dense, grid=None):
    steps = []
    if dense:
        steps.append(
            dict(type='sscp.RaycastVisibility', mode='release', grid=grid))
    steps.append(
        dict(
            type='sscp.BuildPriorTensor',
            semantic=semantic,
            visibility=dense,
            coding='release',
            grid=grid))
    return [TRANSFORMS.build(s) for s in steps]


def _run(steps, results):
    for t in steps:
        results = t(results)
    return results


def test_transforms_build_the_release_grid():
    pts = _pts((1.05, 0.0, 0.0), (2.05, 0.0, 0.0))
    res = _run(
        _pipeline(True, True, SH),
        dict(points=pts, pts_semantic_mask=np.array([0, 4])))
    assert res['num_states'] == 21
    assert res['prior'][5, 128, 10] == RELEASE_EMPTY
    assert res['prior'][10, 128, 10] == 4
    assert res['visibility'][5, 128, 10] == 2  # a return is OCCUPIED
    assert res['visibility'][0, 128, 10] == 1
    assert res['free_space'].sum() == 10
    vanilla = _run(_pipeline(False, False, SH), dict(points=pts))
    assert vanilla['prior'][5, 128, 10] == 1 and vanilla['num_states'] == 21
    assert np.count_nonzero(vanilla['prior']) == 2


def test_release_mode_arguments_refused():
    with pytest.raises(ValueError, match='no safety volume'):
        RaycastVisibility(mode='release', safety_margin=5)
    with pytest.raises(ValueError, match='origin'):
        RaycastVisibility(mode='release', origin=(0.0, 0.0, 1.7))
    with pytest.raises(ValueError, match='coding'):
        BuildPriorTensor(coding='official')
    t = BuildPriorTensor(coding='release', semantic=False, visibility=True)
    vis = RaycastVisibility(safety_margin=0)(dict(points=_pts((1., 0., 0.))))
    with pytest.raises(KeyError, match=r"RaycastVisibility\(mode='release'"):
        t(vis)
    assert RaycastVisibility(mode='release').safety_margin == 0


def test_torch_points_give_tensors():
    pts = torch.from_numpy(_pts((1.05, 0.0, 0.0)))
    res = RaycastVisibility(mode='release', grid=SH)(dict(points=pts))
    assert isinstance(res['visibility'], torch.Tensor)
    assert int(res['free_space'].sum()) == 5


def test_release_flip_draw():
    init_default_scope('sscp')
    flip = RandomFlipSSC(flip_choices='release', grid=G)
    np.random.seed(0)
    seen = {}
    for _ in range(3000):
        r = flip(dict())
        key = (r['flip_x'], r['flip_y'])
        seen[key] = seen.get(key, 0) + 1
    # x, y, both 1/6 each, none 1/2
    assert set(seen) == {(True, False), (False, True), (True, True),
                         (False, False)}
    assert abs(seen[(False, False)] / 3000 - 0.5) < 0.04
    for key in ((True, False), (False, True), (True, True)):
        assert abs(seen[key] / 3000 - 1 / 6) < 0.03
    grid = np.zeros(G.dims, np.uint8)
    grid[0, 0, 0] = 1
    r = RandomFlipSSC(flip_choices=[(True, True)])(dict(free_space=grid))
    assert r['free_space'][255, 255, 0] == 1
    with pytest.raises(ValueError, match='flip_choices'):
        RandomFlipSSC(flip_choices='paper')
    with pytest.raises(ValueError, match='pairs'):
        RandomFlipSSC(flip_choices=[(True, )])


# --------------------------------------------------------------------------- #
# real scans
def _scan(real_root, seq, frame):
    base = osp.join(real_root, 'sequences', seq)
    pts = np.fromfile(osp.join(base, 'velodyne', f'{frame}.bin'),
                      np.float32).reshape(-1, 4)
    return pts, osp.join(base, 'labels', f'{frame}.label')


def _load_labels(path):
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    raw = np.fromfile(path, np.uint32) & 0xFFFF
    return SEMANTIC_KITTI.raw_to_train(raw).astype(np.int64)


@pytest.mark.parametrize('seq,frame', [('00', '000000'), ('03', '000009')])
def test_real_scan_equals_second_implementation(real_root, seq, frame):
    pts, label_path = _scan(real_root, seq, frame)
    labels = _load_labels(label_path)
    free = release_free_space(pts, G)
    for lab in (None, labels):
        for dense in (False, True):
            ours = release_values(
                release_prior(G, pts, lab, free if dense else None))
            ref = reference_release_grid(pts, lab, dense)
            assert np.array_equal(ours, ref), (seq, frame, lab is None, dense)


def _official_digests():
    with open(FIXTURE) as f:
        return json.load(f)['grids']


def test_every_real_scan_equals_the_official_code(real_root):
    """All 40 scans x 4 inputs through the registered transforms, as a
    config would run them; 0 differing voxels = equal sha256."""
    from sscp_plugin.datasets.transforms import LoadLidarScan, LoadPseudoLabels
    init_default_scope('sscp')
    digests = _official_digests()
    assert len(digests) == 160
    load = LoadLidarScan()
    labels = LoadPseudoLabels(source='gt')
    wrong = []
    for key, want in sorted(digests.items()):
        sem, vis, seq, frame = key.split('/')
        pts_path, label_path = (osp.join(real_root, 'sequences', seq, d,
                                         f'{frame}.{e}')
                                for d, e in (('velodyne', 'bin'), ('labels',
                                                                   'label')))
        res = load(
            dict(
                lidar_path=pts_path,
                pts_semantic_mask_path=label_path,
                token=f'{seq}/{frame}'))
        if sem != 'none':
            res = labels(res)
        res = _run(_pipeline(sem != 'none', vis == 'dense'), res)
        grid = release_values(res['prior'])
        got = hashlib.sha256(np.ascontiguousarray(grid).tobytes()).hexdigest()
        if got != want['sha256']:
            values, counts = np.unique(grid, return_counts=True)
            wrong.append(
                f'{key}: counts {dict(zip(values.tolist(), counts.tolist()))}'
                f' vs official {want["counts"]}')
    assert not wrong, '\n'.join(wrong)
