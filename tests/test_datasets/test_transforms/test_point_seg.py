"""The point segmentor's transforms (WaffleIron training data path).

Hand-worked small inputs for each step, the official augmentation
formulas written out from reading valeoai/WaffleIron (utils/transforms.py),
and the evaluation pipeline on a real scan against the model's own
preprocessing (the path checked equal to the official evaluation).
"""
import numpy as np
import pytest
from mmcv.transforms import Compose

from sscp_plugin.datasets.transforms import point_seg as ps
from sscp_plugin.fileio import SSCDataError
from sscp_plugin.models.waffleiron import WaffleIronSegmentor
from sscp_plugin.ops.waffleiron_inputs import projection_cell_indices


def _write_labels(path, raw):
    np.asarray(raw, dtype=np.uint32).tofile(path)
    return str(path)


# ---------------------------------------------------------------- labels
def test_load_labels_maps_raw_ids_to_official_targets(tmp_path):
    # raw 10 car -> learning 1 -> target 0; 40 road -> 9 -> 8;
    # 0 unlabeled and 1 outlier -> learning 0 -> ignored (255);
    # 252 moving-car -> learning 1 -> 0; instance bits are dropped
    raw = [10, 40, 0, 1, 252, (7 << 16) | 40]
    path = _write_labels(tmp_path / 'a.label', raw)
    out = ps.LoadPointSegLabels()(
        dict(points=np.zeros((6, 4), np.float32), pts_semantic_mask_path=path))
    assert out['pts_semantic_mask'].tolist() == [0, 8, 255, 255, 0, 8]
    assert out['pts_semantic_mask'].dtype == np.int64


def test_load_labels_without_file_adds_nothing():
    out = ps.LoadPointSegLabels()(
        dict(points=np.zeros((3, 4), np.float32), pts_semantic_mask_path=None))
    assert 'pts_semantic_mask' not in out


@pytest.mark.parametrize('raw, what', [([10, 40], '2'), ([10, 40, 7], '7')])
def test_load_labels_errors_name_the_file(tmp_path, raw, what):
    path = _write_labels(tmp_path / 'bad.label', raw)
    with pytest.raises(SSCDataError, match='bad.label') as e:
        ps.LoadPointSegLabels()(
            dict(
                points=np.zeros((3, 4), np.float32),
                pts_semantic_mask_path=path))
    assert what in str(e.value)


# -------------------------------------------------------------- features
def test_features_columns_and_nonfinite_rows_dropped():
    pts = np.array([[3, 4, 0, 0.5], [np.nan, 0, 0, 0.1], [1, 2, 2, 0.2]],
                   np.float32)
    out = ps.PointSegFeatures()(
        dict(points=pts, pts_semantic_mask=np.array([1, 2, 3])))
    p = out['points']
    assert p.shape == (2, 8)
    # x y z | intensity | x y z | radius
    np.testing.assert_allclose(p[0], [3, 4, 0, 0.5, 3, 4, 0, 5], rtol=1e-6)
    np.testing.assert_allclose(p[1], [1, 2, 2, 0.2, 1, 2, 2, 3], rtol=1e-6)
    assert out['pts_semantic_mask'].tolist() == [1, 3]


def test_features_reject_unknown_name():
    with pytest.raises(ValueError, match='unknown feature'):
        ps.PointSegFeatures(input_feat=['colour'])


# ---------------------------------------------------------- downsample
def _cloud():
    # voxels of 1 m counted from the minimum (0, 0, 0): points 0, 1 share
    # voxel (0, 0, 0); point 2 is alone in (2, 0, 0); 3, 4 share (0, 1, 0)
    pts = np.array([[0.2, 0.1, 0.0], [0.9, 0.5, 0.3], [2.5, 0.0, 0.0],
                    [0.1, 1.5, 0.0], [0.0, 1.2, 0.9]], np.float32)
    return np.concatenate([pts, np.zeros((5, 5), np.float32)], axis=1)


def test_downsample_keeps_first_point_per_voxel():
    out = ps.PointVoxelDownsample(voxel_size=1.0)(
        dict(points=_cloud(), pts_semantic_mask=np.arange(5)))
    # voxel order (lexicographic x, y, z): (0,0,0) -> 0, (0,1,0) -> 3,
    # (2,0,0) -> 2
    assert out['pts_semantic_mask'].tolist() == [0, 3, 2]
    assert out['full_coords'].shape == (5, 3)
    assert out['full_pts_semantic_mask'].tolist() == [0, 1, 2, 3, 4]


def test_downsample_shuffle_picks_per_seed_and_keeps_one_per_voxel():
    seen = set()
    for seed in range(20):
        np.random.seed(seed)
        out = ps.PointVoxelDownsample(
            voxel_size=1.0, shuffle=True, keep_full=False)(
                dict(points=_cloud(), pts_semantic_mask=np.arange(5)))
        kept = out['pts_semantic_mask'].tolist()
        assert kept[0] in (0, 1) and kept[1] in (3, 4) and kept[2] == 2
        assert 'full_coords' not in out
        seen.add(tuple(kept))
    assert len(seen) == 4  # every combination of picks occurs


# ------------------------------------------------------------ limit
def test_limit_origin_centre_keeps_nearest_in_distance_order():
    pts = np.zeros((5, 8), np.float32)
    pts[:, 0] = [5, 1, 4, 2, 3]
    out = ps.LimitNumPoints(
        max_points=3, random_centre=False)(
            dict(points=pts, pts_semantic_mask=np.arange(5)))
    assert out['pts_semantic_mask'].tolist() == [1, 3, 4]


def test_limit_random_centre_is_a_scan_point():
    pts = np.zeros((6, 8), np.float32)
    pts[:, 0] = [0, 1, 2, 10, 11, 12]
    for seed in range(10):
        np.random.seed(seed)
        centre = np.random.randint(6)
        np.random.seed(seed)
        out = ps.LimitNumPoints(max_points=3)(
            dict(points=pts.copy(), pts_semantic_mask=np.arange(6)))
        kept = sorted(out['pts_semantic_mask'].tolist())
        assert centre in kept
        assert kept in ([0, 1, 2], [3, 4, 5])


def test_limit_leaves_small_scans_alone():
    pts = np.random.default_rng(0).normal(size=(4, 8)).astype(np.float32)
    out = ps.LimitNumPoints(max_points=4)(dict(points=pts))
    assert out['points'] is pts


# ---------------------------------------------------- augmentations
def test_rotation_is_the_official_formula():
    pts = np.random.default_rng(1).normal(size=(50, 8)).astype(np.float32)
    np.random.seed(3)
    theta = (2 * np.random.rand() - 1) * np.pi
    np.random.seed(3)
    out = ps.RandomRotatePoints(columns=(4,
                                         5))(dict(points=pts.copy()))['points']
    c, s = np.cos(theta), np.sin(theta)
    # official: pc[:, dims] @ [[cos, sin], [-sin, cos]]
    np.testing.assert_allclose(
        out[:, 4], pts[:, 4] * c - pts[:, 5] * s, atol=1e-5)
    np.testing.assert_allclose(
        out[:, 5], pts[:, 4] * s + pts[:, 5] * c, atol=1e-5)
    untouched = [0, 1, 2, 3, 6, 7]
    np.testing.assert_array_equal(out[:, untouched], pts[:, untouched])


def test_two_rotations_draw_independent_angles():
    pts = np.zeros((1, 8), np.float32)
    pts[0, [0, 4]] = 1.0
    np.random.seed(0)
    pipe = Compose([
        ps.RandomRotatePoints(columns=(0, 1)),
        ps.RandomRotatePoints(columns=(4, 5))
    ])
    out = pipe(dict(points=pts))['points'][0]
    assert not np.allclose(out[[0, 1]], out[[4, 5]])


def test_flip_negates_x_or_y_of_the_coordinates_only():
    pts = np.random.default_rng(2).normal(size=(10, 8)).astype(np.float32)
    axes = set()
    for seed in range(20):
        np.random.seed(seed)
        out = ps.RandomFlipPoints(prob=1.0)(dict(points=pts.copy()))['points']
        flipped = [
            a for a in range(8) if not np.array_equal(out[:, a], pts[:, a])
        ]
        assert len(flipped) == 1 and flipped[0] in (0, 1)
        np.testing.assert_array_equal(out[:, flipped[0]], -pts[:, flipped[0]])
        axes.add(flipped[0])
    assert axes == {0, 1}
    out = ps.RandomFlipPoints(prob=0.0)(dict(points=pts.copy()))['points']
    np.testing.assert_array_equal(out, pts)


def test_flip_probability_is_about_two_thirds():
    pts = np.ones((1, 8), np.float32)
    np.random.seed(0)
    t = ps.RandomFlipPoints()
    flips = sum(
        bool((t(dict(points=pts.copy()))['points'] < 0).any())
        for _ in range(3000))
    assert abs(flips / 3000 - 2 / 3) < 0.03


def test_scale_multiplies_the_listed_columns_by_one_factor():
    pts = np.random.default_rng(4).uniform(1, 2, (20, 8)).astype(np.float32)
    np.random.seed(5)
    scale = 1 + (2 * np.random.rand() - 1) * 0.1
    np.random.seed(5)
    out = ps.RandomScalePoints()(dict(points=pts.copy()))['points']
    np.testing.assert_allclose(out[:, 4:], pts[:, 4:] * scale, rtol=1e-6)
    np.testing.assert_array_equal(out[:, :4], pts[:, :4])
    assert 0.9 <= scale <= 1.1


# ------------------------------------------------------------- pack
def _scene(n=60, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-8, 8, (n, 4)).astype(np.float32)
    pts[:, 2] = rng.uniform(-2, 1, n)
    pts[:, 3] = rng.uniform(0, 1, n)
    pts[0] = [60, 0, 0, 0.5]  # outside the field of view
    return pts


def test_pack_train_crops_and_packs_own_labels():
    pts = ps.PointSegFeatures()(dict(points=_scene()))['points']
    labels = np.arange(len(pts))
    out = ps.PackPointSegInputs(num_neighbors=4)(
        dict(points=pts, pts_semantic_mask=labels, token='00/000000'))
    inp = out['inputs']
    assert inp['labels'].tolist() == list(range(1, len(pts)))  # 0 cropped
    assert inp['feat'].shape == (5, len(pts) - 1)
    np.testing.assert_array_equal(inp['feat'], pts[1:, 3:].T)
    np.testing.assert_array_equal(
        inp['cell_ind'],
        projection_cell_indices(pts[1:], [[-50, -50, -3], [50, 50, 2]],
                                [2, 1, 0], [[250, 250], [250, 12], [250, 12]]))
    nb = inp['neighbors_emb']
    assert nb.shape == (5, len(pts) - 1)
    assert (nb[0] == np.arange(len(pts) - 1)).all()  # itself first
    assert 'upsample' not in inp
    assert out['data_samples'].metainfo['token'] == '00/000000'


def test_pack_eval_upsamples_to_every_point():
    pipe = Compose([
        ps.PointSegFeatures(),
        ps.PointVoxelDownsample(voxel_size=0.1),
        ps.PackPointSegInputs(num_neighbors=4, upsample=True)
    ])
    scan = _scene()
    labels = np.arange(len(scan))
    out = pipe(dict(points=scan, pts_semantic_mask=labels))
    up = out['inputs']['upsample']
    assert up.shape == (len(scan), )
    # every in-view point is its own nearest kept point (no duplicates);
    # the out-of-view point 0 maps to its nearest kept point
    assert out['data_samples'].gt_labels.tolist() == labels.tolist()
    m = out['inputs']['feat'].shape[1]
    assert m == len(scan) - 1 and up.max() < m
    assert 'labels' not in out['inputs']


def test_pack_too_few_points_names_the_scan():
    pts = ps.PointSegFeatures()(dict(points=_scene(n=6)))['points']
    with pytest.raises(SSCDataError, match='x.bin.*num_neighbors'):
        ps.PackPointSegInputs(num_neighbors=16)(
            dict(points=pts, lidar_path='x.bin'))


def test_eval_pipeline_equals_the_model_preprocessing_on_a_real_scan(
        real_root):
    """The registered eval path gives the inputs of ``preprocess_scan``
    (proven equal to the official evaluation's in
    tests/test_ops/test_waffleiron_inputs.py)."""
    from sscp_plugin.datasets.transforms import LoadLidarScan
    path = f'{real_root}/sequences/00/velodyne/000000.bin'
    pipe = Compose([
        LoadLidarScan(nonfinite='keep'),
        ps.PointSegFeatures(),
        ps.PointVoxelDownsample(voxel_size=0.1),
        ps.PackPointSegInputs(upsample=True)
    ])
    out = pipe(dict(lidar_path=path))['inputs']
    from sscp_plugin.fileio import read_scan
    ref = WaffleIronSegmentor(
        nb_channels=8, depth=1).preprocess_scan(read_scan(path))
    for key in ('feat', 'cell_ind', 'neighbors_emb', 'upsample'):
        np.testing.assert_array_equal(out[key], ref[key], err_msg=key)
