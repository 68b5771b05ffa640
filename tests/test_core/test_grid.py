import numpy as np
import pytest

from sscp_plugin.core.grid import (SEMANTIC_KITTI_GRID, VoxelGrid,
                                   detect_z_offset, occupancy_iou)
from sscp_plugin.fileio import read_scan, read_voxel_mask


def test_semantic_kitti_geometry():
    g = SEMANTIC_KITTI_GRID
    assert g.dims == (256, 256, 32)
    assert g.num_voxels == 2_097_152
    np.testing.assert_allclose(g.max_bound, (51.2, 25.6, 4.4))
    np.testing.assert_allclose(g.sensor_voxel(), (0, 128, 10))
    np.testing.assert_allclose(g.with_z_offset(1).sensor_voxel(), (0, 128, 11))


def test_points_to_voxels_bounds_and_offset():
    pts = np.array([
        [0.0, -25.6, -2.0],  # lower corner, inside
        [51.19, 25.59, 4.39],  # upper corner, inside
        [51.2, 0, 0],  # x at max: outside
        [-0.01, 0, 0],  # behind the sensor
        [10, 0, 4.3],  # top layer: inside at offset 0
        [np.nan, 0, 0],
        [np.inf, 0, 0]
    ])
    idx, keep = SEMANTIC_KITTI_GRID.points_to_voxels(pts)
    assert keep.tolist() == [True, True, False, False, True, False, False]
    assert idx[0].tolist() == [0, 0, 0]
    assert idx[1].tolist() == [255, 255, 31]
    assert idx[4].tolist() == [50, 128, 31]
    idx1, keep1 = SEMANTIC_KITTI_GRID.with_z_offset(1).points_to_voxels(pts)
    # v1.0 shift: one layer up, so the top layer falls out of the grid.
    assert idx1[0].tolist() == [0, 0, 1]
    assert not keep1[4]
    # ... and points just below the extent do not enter layer 0.
    _, keep_low = SEMANTIC_KITTI_GRID.with_z_offset(1).points_to_voxels(
        np.array([[5.0, 0.0, -2.1]]))
    assert not keep_low[0]


def test_flat_index_matches_numpy_ravel():
    g = VoxelGrid(dims=(5, 6, 7))
    idx = np.stack(
        np.meshgrid(range(5), range(6), range(7), indexing='ij'),
        -1).reshape(-1, 3)
    np.testing.assert_array_equal(
        g.flat_index(idx), np.ravel_multi_index(idx.T, (5, 6, 7)))


def test_voxel_centers_invert_points_to_voxels():
    g = SEMANTIC_KITTI_GRID.with_z_offset(1)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 31, (100, 3)) + [0, 0, 1]
    back, keep = g.points_to_voxels(g.voxel_centers(idx))
    assert keep.all()
    np.testing.assert_array_equal(back, idx)


def test_invalid_grid_arguments():
    with pytest.raises(ValueError):
        VoxelGrid(voxel_size=0)
    with pytest.raises(ValueError):
        VoxelGrid(dims=(4, 4))


def test_occupancy_iou():
    a = np.zeros((4, 4, 4), bool)
    b = a.copy()
    assert occupancy_iou(a, b) == 1.0
    a[0, 0, :2] = True
    b[0, 0, 1:3] = True
    assert occupancy_iou(a, b) == pytest.approx(1 / 3)


def test_detect_z_offset_on_real_sample(real_root):
    seq = f'{real_root}/sequences/00'
    for frame in ('000000', '000005'):
        ious = detect_z_offset(
            read_scan(f'{seq}/velodyne/{frame}.bin'),
            read_voxel_mask(f'{seq}/voxels/{frame}.bin'))
        assert ious[1] > 0.99 > 0.5 > ious[0]


def test_coerce_accepts_grid_dict_none_and_names_the_owner():
    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
    g = VoxelGrid(dims=(8, 8, 4))
    assert VoxelGrid.coerce(g) is g
    assert VoxelGrid.coerce(None) is SEMANTIC_KITTI_GRID
    assert VoxelGrid.coerce({'dims': (8, 8, 4)}) == g
    with pytest.raises(TypeError, match='MyModel: grid must be'):
        VoxelGrid.coerce([8, 8, 4], 'MyModel')


def test_batch_grid_allows_only_a_z_offset_difference():
    from sscp_plugin.core.grid import VoxelGrid
    g = VoxelGrid(dims=(8, 8, 4))
    assert g.batch_grid(None, 'M') is g
    assert g.batch_grid({'dims': (8, 8, 4), 'z_offset': 1}, 'M').z_offset == 1
    assert g.same_geometry(g.with_z_offset(1))
    assert not g.same_geometry(VoxelGrid(dims=(8, 8, 8)))
    with pytest.raises(ValueError, match='M: built for .* only z_offset'):
        g.batch_grid(VoxelGrid(dims=(8, 8, 8)), 'M')


def test_for_results_prefers_the_results_z_offset():
    from sscp_plugin.core.grid import VoxelGrid
    g = VoxelGrid()
    assert g.for_results({'z_offset': 1}).z_offset == 1
    assert g.for_results({'z_offset': None}, 1).z_offset == 1
    assert g.for_results({}, 0).z_offset == 0


def test_inside_masks_rows_outside_any_face():
    from sscp_plugin.core.grid import VoxelGrid
    g = VoxelGrid(dims=(4, 5, 6))
    idx = np.array([[0, 0, 0], [3, 4, 5], [-1, 0, 0], [4, 0, 0], [0, 5, 0],
                    [0, 0, 6], [0, 0, -1]])
    assert g.inside(idx).tolist() == [True, True] + [False] * 5
