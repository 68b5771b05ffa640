"""Tests of RandomFlipSSC: points, priors and targets flip together."""
import numpy as np
import pytest
import torch

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from sscp_plugin.datasets.transforms import (BuildPriorTensor, RandomFlipSSC,
                                             RaycastVisibility)

SMALL = dict(min_bound=(0.0, -1.6, -0.8), voxel_size=0.2, dims=(16, 16, 8))
SMALL_GRID = VoxelGrid(**SMALL)
KEYS = ('prior', 'visibility', 'gt_ssc', 'voxel_occupancy')


def grids(rng, dims=SMALL_GRID.dims):
    return dict(
        prior=rng.integers(0, 21, dims).astype(np.uint8),
        visibility=rng.integers(0, 3, dims).astype(np.uint8),
        gt_ssc=rng.choice(np.array([0, 1, 9, 255], np.uint8), dims),
        voxel_occupancy=rng.random(dims) < 0.3)


def points_in(grid, n, rng, dtype=np.float32):
    xyz = rng.uniform(grid.min_bound, grid.max_bound, (n, 3))
    return np.hstack([xyz, rng.random((n, 1))]).astype(dtype)


def test_y_flip_flips_everything_together():
    rng = np.random.default_rng(0)
    g = grids(rng)
    pts = points_in(SMALL_GRID, 50, rng)
    mask = rng.integers(0, 20, 50)
    res = dict(
        points=pts.copy(),
        pts_semantic_mask=mask.copy(),
        **{
            k: v.copy()
            for k, v in g.items()
        })
    out = RandomFlipSSC(flip_ratio_y=1.0, grid=SMALL)(res)
    assert out['flip_y'] is True and out['flip_x'] is False
    for k in KEYS:
        np.testing.assert_array_equal(out[k], g[k][:, ::-1, :])
        assert out[k].flags['C_CONTIGUOUS']
    # SemanticKITTI-style grid symmetric in y: the mirror is exactly y -> -y
    assert SMALL_GRID.min_bound[1] == -(SMALL_GRID.min_bound[1] + 16 * 0.2)
    np.testing.assert_array_equal(out['points'][:, 1], -pts[:, 1])
    np.testing.assert_array_equal(out['points'][:, [0, 2, 3]], pts[:,
                                                                   [0, 2, 3]])
    np.testing.assert_array_equal(out['pts_semantic_mask'], mask)
    # the prior/target pair stays aligned voxel for voxel
    np.testing.assert_array_equal(out['prior'][3, 15 - 4, 2], g['prior'][3, 4,
                                                                         2])
    np.testing.assert_array_equal(out['gt_ssc'][3, 15 - 4, 2],
                                  g['gt_ssc'][3, 4, 2])


def test_flipping_twice_is_identity():
    rng = np.random.default_rng(1)
    g = grids(rng)
    pts = points_in(SMALL_GRID, 50, rng)
    t = RandomFlipSSC(flip_ratio_y=1.0, flip_ratio_x=1.0, grid=SMALL)
    res = t(t(dict(points=pts.copy(), **{k: v.copy() for k, v in g.items()})))
    for k in KEYS:
        np.testing.assert_array_equal(res[k], g[k])
    np.testing.assert_array_equal(res['points'][:, 1], pts[:, 1])
    np.testing.assert_allclose(res['points'][:, 0], pts[:, 0], atol=1e-5)
    assert res['flip_y'] is False and res['flip_x'] is False


@pytest.mark.parametrize('grid', [
    SEMANTIC_KITTI_GRID, SMALL_GRID,
    VoxelGrid((0.0, -1.0, -0.8), 0.2, (16, 16, 8))
])
def test_flipped_scan_revoxelized_equals_flipped_grid(grid):
    rng = np.random.default_rng(2)
    gd = dict(
        min_bound=grid.min_bound, voxel_size=grid.voxel_size, dims=grid.dims)
    pts = points_in(grid, 4000, rng)
    occ = grid.voxelize(pts)
    out = RandomFlipSSC(
        flip_ratio_y=1.0, grid=gd)(
            dict(points=pts, voxel_occupancy=occ))
    np.testing.assert_array_equal(
        grid.voxelize(out['points']), out['voxel_occupancy'])
    # x flips: float64 points keep the mirror exact
    pts64 = points_in(grid, 4000, rng, np.float64)
    out = RandomFlipSSC(
        flip_ratio_y=0.0, flip_ratio_x=1.0, grid=gd)(
            dict(points=pts64, voxel_occupancy=grid.voxelize(pts64)))
    np.testing.assert_array_equal(
        grid.voxelize(out['points']), out['voxel_occupancy'])


def test_mirror_plane_comes_from_the_grid_bounds():
    shifted = VoxelGrid((0.0, -1.0, -0.8), 0.2, (16, 16, 8))  # y centre 0.6
    assert RandomFlipSSC.centre(shifted, 1) == pytest.approx(0.6)
    assert RandomFlipSSC.centre(SEMANTIC_KITTI_GRID, 1) == 0.0
    assert RandomFlipSSC.centre(SEMANTIC_KITTI_GRID, 0) == pytest.approx(25.6)
    out = RandomFlipSSC(
        flip_ratio_y=1.0,
        grid=dict(
            min_bound=shifted.min_bound, voxel_size=0.2, dims=shifted.dims))(
                dict(points=np.array([[1.0, 0.7, 0.0, 0.0]])))
    np.testing.assert_allclose(out['points'][0, :3], [1.0, 0.5, 0.0])


def test_y_flip_keeps_visibility_and_prior_exact():
    # the sensor sits on the mirror plane: ray casting the flipped scan
    # gives the flipped visibility, and the prior follows
    rng = np.random.default_rng(3)
    lo = np.array([-0.5, -2.0, -1.0])
    hi = np.array([4.0, 2.0, 1.0])
    pts = np.hstack([rng.uniform(lo, hi, (400, 3)),
                     rng.random((400, 1))]).astype(np.float32)
    lab = rng.integers(0, 20, 400)
    pipe = [RaycastVisibility(grid=SMALL), BuildPriorTensor(grid=SMALL)]

    def run(res):
        for t in pipe:
            res = t(res)
        return res

    base = run(dict(points=pts, pts_semantic_mask=lab, z_offset=1))
    flipped = RandomFlipSSC(flip_ratio_y=1.0, grid=SMALL)(dict(base))
    again = run(
        dict(points=flipped['points'], pts_semantic_mask=lab, z_offset=1))
    np.testing.assert_array_equal(again['visibility'], flipped['visibility'])
    np.testing.assert_array_equal(again['prior'], flipped['prior'])


def test_torch_and_onehot_grids():
    rng = np.random.default_rng(4)
    prior = rng.random((21, ) + SMALL_GRID.dims).astype(np.float32)
    gt = torch.from_numpy(
        rng.integers(0, 20, SMALL_GRID.dims).astype(np.uint8))
    pts = torch.from_numpy(points_in(SMALL_GRID, 20, rng))
    out = RandomFlipSSC(
        flip_ratio_y=1.0, flip_ratio_x=1.0, grid=SMALL)(
            dict(prior=prior.copy(), gt_ssc=gt.clone(), points=pts.clone()))
    np.testing.assert_array_equal(out['prior'], prior[:, ::-1, ::-1, :])
    assert isinstance(out['gt_ssc'], torch.Tensor)
    assert torch.equal(out['gt_ssc'], torch.flip(gt, (0, 1)))
    assert isinstance(out['points'], torch.Tensor)
    assert torch.equal(out['points'][:, 1], -pts[:, 1])
    torch.testing.assert_close(out['points'][:, 0], 3.2 - pts[:, 0])


def test_no_flip_and_randomness():
    rng = np.random.default_rng(5)
    g = grids(rng)
    res = RandomFlipSSC(flip_ratio_y=0.0, grid=SMALL)(dict(g))
    assert res['flip_y'] is False
    for k in KEYS:
        np.testing.assert_array_equal(res[k], g[k])
    np.random.seed(0)
    t = RandomFlipSSC(flip_ratio_y=0.5, grid=SMALL)
    seen = {t(dict(prior=g['prior']))['flip_y'] for _ in range(40)}
    assert seen == {True, False}


def test_bad_inputs():
    with pytest.raises(ValueError, match='flip_ratio_y'):
        RandomFlipSSC(flip_ratio_y=1.5)
    with pytest.raises(ValueError, match="'gt_ssc'.*grid"):
        RandomFlipSSC(
            flip_ratio_y=1.0, grid=SMALL)(
                dict(gt_ssc=np.zeros((4, 4, 4), np.uint8)))
