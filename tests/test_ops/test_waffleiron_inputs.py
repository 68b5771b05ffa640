"""WaffleIron preprocessing on small hand-worked inputs.

The expected values are derived by hand in the comments, following the
rules of the official data path (``datasets/pc_dataset.py``,
``utils/transforms.py`` of valeoai/WaffleIron).
"""
import numpy as np
import pytest
import torch

from sscp_plugin.models.waffleiron import plane_projections
from sscp_plugin.ops import waffleiron_inputs as wi


def f32(rows):
    return np.asarray(rows, dtype=np.float32)


def test_point_features_kitti_order():
    # [x, y, z] then intensity, xyz, radius; radius of (3, 4, 0) is 5
    out = wi.point_features(f32([[3, 4, 0, 0.5]]))
    np.testing.assert_allclose(out, [[3, 4, 0, 0.5, 3, 4, 0, 5]])
    assert out.dtype == np.float32
    out = wi.point_features(f32([[1, 2, 2, 0.25]]), ('height', 'radius'))
    np.testing.assert_allclose(out, [[1, 2, 2, 2, 3]])
    with pytest.raises(ValueError, match='unknown feature'):
        wi.point_features(f32([[0, 0, 0, 0]]), ('colour', ))


def test_voxel_pick_first_point_sorted_by_voxel():
    pts = f32([
        [0.2, 0.0, 0.0],  # 0
        [1.7, 0.3, 0.0],  # 1
        [0.4, 0.1, 0.0],  # 2
        [1.6, 0.4, 0.0],  # 3
        [0.1, 1.2, 0.0],  # 4
    ])
    # voxel 1 m from the minimum (0.1, 0, 0): shifted x = .1, 1.6, .3, 1.5,
    # 0 -> voxels 0:(0,0,0) 1:(1,0,0) 2:(0,0,0) 3:(1,0,0) 4:(0,1,0).
    # First point of each voxel: (0,0,0)->0, (1,0,0)->1, (0,1,0)->4; the
    # result is sorted by voxel, x first: (0,0,0) < (0,1,0) < (1,0,0).
    np.testing.assert_array_equal(wi.voxel_downsample(pts, 1.0), [0, 4, 1])
    # with the (training) shuffle order 2, 3, 0, 1, 4 the first points of
    # the voxels become 2 (for (0,0,0)), 3 (for (1,0,0)) and 4
    np.testing.assert_array_equal(
        wi.voxel_downsample(pts, 1.0, order=[2, 3, 0, 1, 4]), [2, 4, 3])
    # voxel_size <= 0 keeps everything in order
    np.testing.assert_array_equal(wi.voxel_downsample(pts, 0.0), range(5))


def test_voxel_index_is_computed_in_float32():
    # x = 0, 0.65, 0.7 (float32), min 0, voxel 0.1. float32(0.7) =
    # 0.69999999 and float32(0.1) = 0.10000000149: their float32 quotient
    # rounds to exactly 7.0 -> voxel 7, while float64 would give 6.99999988
    # -> 6, the voxel of 0.65 (6.5 -> 6). The official divides in the
    # scan's float32, so all three points are kept.
    pts = f32([[0, 0, 0], [0.65, 0, 0], [0.7, 0, 0]])
    np.testing.assert_array_equal(wi.voxel_downsample(pts, 0.1), [0, 1, 2])
    np.testing.assert_array_equal(
        wi.voxel_downsample(pts.astype(np.float64), 0.1), [0, 1])


def test_fov_mask_is_strict_with_margin():
    fov = ((-1, -1, -1), (1, 1, 1))
    pts = f32([
        [0, 0, 0],  # inside
        [1.0, 0, 0],  # on the bound: not < 1 - 1e-4
        [0.99995, 0, 0],  # within the 1e-4 margin: out
        [0.9998, 0, 0],  # inside the margin: in
        [-0.9998, 0, 0],  # in
        [0, 0, -1.0],  # on the lower z bound: out
    ])
    np.testing.assert_array_equal(
        wi.fov_mask(pts, fov), [True, False, False, True, True, False])


def test_projection_cell_indices_hand_worked():
    fov = ((0, 0, 0), (4, 4, 2))
    dim_proj = (2, 1, 0)
    grids = ((2, 8), (4, 2), (4, 2))
    pts = f32([[2.5, 1.2, 0.5], [0.1, 3.9, 1.9]])
    # plane 0 drops z, keeps (x, y), grid 2 x 8 -> res (2, 0.5):
    #   p0: q = (int(1.25), int(2.4)) = (1, 2) -> 1 * 8 + 2 = 10
    #   p1: q = (int(0.05), int(7.8)) = (0, 7) -> 7
    # plane 1 drops y, keeps (x, z), grid 4 x 2 -> res (1, 1):
    #   p0: (2, 0) -> 2 * 2 + 0 = 4;  p1: (0, 1) -> 1
    # plane 2 drops x, keeps (y, z), grid 4 x 2 -> res (1, 1):
    #   p0: (1, 0) -> 2;  p1: (3, 1) -> 7
    got = wi.projection_cell_indices(pts, fov, dim_proj, grids)
    np.testing.assert_array_equal(got, [[10, 7], [4, 1], [2, 7]])
    assert got.dtype == np.int64
    with pytest.raises(ValueError, match='outside the field of view'):
        wi.projection_cell_indices(f32([[4.5, 1, 1]]), fov, dim_proj, grids)
    with pytest.raises(ValueError, match='planes'):
        wi.projection_cell_indices(pts, fov, (2, 1), grids)


def test_neighbor_indices_hand_worked():
    # points on the x axis at 0, 1, 3, 7, 15 (gaps 1, 2, 4, 8: no ties)
    pts = f32([[0, 0, 0], [1, 0, 0], [3, 0, 0], [7, 0, 0], [15, 0, 0]])
    # K = 2, each point first, then by distance:
    #   0: 1 (d 1), 2 (d 3)        -> 0, 1, 2
    #   1: 0 (d 1), 2 (d 2)        -> 1, 0, 2
    #   2: 1 (d 2), 0 (d 3), 3 (4) -> 2, 1, 0
    #   3: 2 (d 4), 1 (d 6)        -> 3, 2, 1
    #   4: 3 (d 8), 2 (d 12)       -> 4, 3, 2
    # laid out [K + 1, N]: one column per point
    got = wi.neighbor_indices(pts, num_neighbors=2)
    np.testing.assert_array_equal(
        got, [[0, 1, 2, 3, 4], [1, 0, 1, 2, 3], [2, 2, 0, 1, 2]])
    with pytest.raises(ValueError, match='need more than'):
        wi.neighbor_indices(pts, num_neighbors=5)


def test_upsample_indices_hand_worked():
    kept = f32([[0, 0, 0], [10, 0, 0]])
    full = f32([[1, 0, 0], [9, 0, 0], [4.9, 0, 0], [20, 0, 0], [-3, 0, 0]])
    # nearest kept point: 1 -> 0; 9 -> 10; 4.9 -> 0 (4.9 < 5.1);
    # 20 -> 10 (outside anything, still the nearest); -3 -> 0
    np.testing.assert_array_equal(
        wi.upsample_indices(kept, full), [0, 1, 0, 1, 0])


# a, b share a voxel (b dropped), e lies beyond x = 50 (cropped)
SCAN = f32([
    [0.10, 0.10, 0.10, 0.1],  # a
    [0.15, 0.15, 0.15, 0.2],  # b
    [1.15, 0.15, 0.15, 0.3],  # c
    [0.15, 2.15, 0.15, 0.4],  # d
    [60.15, 0.15, 0.15, 0.5],  # e
    [0.15, 0.15, 1.65, 0.6],  # f
])


def test_preprocess_chain_hand_worked():
    out = wi.preprocess_points(wi.point_features(SCAN), num_neighbors=2)
    # Voxels (0.1 m) from the minimum a: a (0,0,0), b (.05/.1 = .5 -> 0:
    # same voxel, a first), c (10,0,0), d (0,20,0), e (600,0,0),
    # f (0,0,15). Sorted by voxel: a, f, d, c, e; e has x > 50 - 1e-4 and
    # is cropped. Kept: a, f, d, c = scan indices 0, 5, 3, 2.
    np.testing.assert_array_equal(out['kept'], [0, 5, 3, 2])
    # features [intensity, x, y, z, radius] of a, f, d, c (channels first)
    np.testing.assert_allclose(out['feat'][0], [0.1, 0.6, 0.4, 0.3])
    np.testing.assert_allclose(out['feat'][3], [0.1, 1.65, 0.15, 0.15])
    np.testing.assert_allclose(out['feat'][4, 0], np.sqrt(3 * 0.01), rtol=1e-6)
    # KITTI cells. Plane x-y, 250 x 250 over [-50, 50]^2 -> 0.4 m:
    #   a: x (50.1 / .4 = 125.25) 125, y 125 -> 125 * 250 + 125 = 31375
    #   f: x 125.375 -> 125, y 125 -> 31375
    #   d: x 125, y 52.15 / .4 = 130.375 -> 130 -> 31380
    #   c: x 51.15 / .4 = 127.875 -> 127, y 125 -> 127 * 250 + 125 = 31875
    # Plane x-z, 250 x 12, z over [-3, 2] -> 5 / 12 m:
    #   a: z 3.1 / (5/12) = 7.44 -> 7 -> 125 * 12 + 7 = 1507
    #   f: z 4.65 * 12 / 5 = 11.16 -> 11 -> 1511;  d: z 7.56 -> 7 -> 1507
    #   c: x 127 -> 127 * 12 + 7 = 1531
    # Plane y-z, 250 x 12:
    #   a: y 125 -> 1507;  f: 1511;  d: y 130 -> 130 * 12 + 7 = 1567;
    #   c: y 125 -> 1507
    np.testing.assert_array_equal(
        out['cell_ind'], [[31375, 31375, 31380, 31875],
                          [1507, 1511, 1507, 1531], [1507, 1511, 1567, 1507]])
    # Neighbours among a, f, d, c (positions 0..3), distances:
    # a-c 1.052, a-f 1.552, a-d 2.051, f-c 1.803, d-c 2.236, f-d 2.5.
    #   a: c, f -> 0, 3, 1;   f: a, c -> 1, 0, 3
    #   d: a, c -> 2, 0, 3;   c: a, f -> 3, 0, 1
    np.testing.assert_array_equal(out['neighbors_emb'],
                                  [[0, 1, 2, 3], [3, 0, 0, 0], [1, 3, 3, 1]])
    # Every scan point to its nearest kept position: a 0, b 0 (0.087 m
    # from a), c 3, d 2, e 3 (c is the nearest, 59 m), f 1.
    np.testing.assert_array_equal(out['upsample'], [0, 0, 3, 2, 3, 1])


def test_collate_pads_like_the_official():
    one = wi.preprocess_points(wi.point_features(SCAN), num_neighbors=2)
    two = {k: v[..., :3] if k != 'upsample' else v for k, v in one.items()}
    two['neighbors_emb'] = np.array([[0, 1, 2], [1, 0, 0], [2, 2, 1]])
    batch = wi.collate([one, two])
    assert batch['feat'].shape == (2, 5, 4)
    assert batch['num_points'] == [4, 3]
    # padded point (scan 1, position 3): zero features, cell 0 on every
    # plane, itself (N - 1 = 3) as every neighbour, not occupied
    assert torch.equal(batch['feat'][1, :, 3], torch.zeros(5))
    assert batch['cell_ind'][1, :, 3].tolist() == [0, 0, 0]
    assert batch['neighbors_emb'][1, :, 3].tolist() == [3, 3, 3]
    assert batch['occupied_cells'].tolist() == [[1, 1, 1, 1], [1, 1, 1, 0]]
    assert batch['feat'].dtype == torch.float32
    assert batch['cell_ind'].dtype == torch.long
    with pytest.raises(ValueError, match='num_points=3'):
        wi.collate([one], num_points=3)


def test_plane_projection_weights_average_occupied_points():
    # cells 0, 0, 1 and the third point is padding: cell 0 holds two
    # occupied points -> weight 1 / (2 + 1e-6) each; the padding point
    # gets weight 0 (cell 1 has count 0)
    cells = torch.tensor([[[0, 0, 1]]])
    occ = torch.tensor([[1.0, 1.0, 0.0]])
    ((c, w), ) = plane_projections(cells, occ, [(1, 2)], torch.float32)
    assert torch.equal(c, cells)
    torch.testing.assert_close(
        w, torch.tensor([[[1 / (2 + 1e-6), 1 / (2 + 1e-6), 0.0]]]))
