"""Voxel cube meshes (visible faces only) and the .ply export."""
import numpy as np
import pytest

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.core.prior_states import prior_states
from sscp_plugin.visualization.colors import EMPTY_COLOR
from sscp_plugin.visualization.geometry import voxel_surface_mesh
from sscp_plugin.visualization.ply import export_panels_ply, write_ply
from sscp_plugin.visualization.scene import (labels_panel, prior_panel,
                                             scan_panel)
from tests._switches import import_open3d

RED = np.array([200, 40, 20], np.uint8)


def _colors(shape):
    return np.broadcast_to(RED, tuple(shape) + (3, )).copy()


def _mesh(mask, grid=None, **kw):
    grid = grid or VoxelGrid(dims=mask.shape)
    return voxel_surface_mesh(mask, _colors(mask.shape), grid, **kw)


def test_face_counts_are_the_exposed_faces():
    one = np.zeros((3, 3, 3), bool)
    one[1, 1, 1] = True
    v, t, c = _mesh(one, cull_bottom=False)
    assert (len(v), len(t), len(c)) == (24, 12, 24)  # 6 faces
    v, t, _ = _mesh(one)  # bottom face culled
    assert (len(v), len(t)) == (20, 10)
    two = np.zeros((3, 3, 3), bool)
    two[0, 1, 1] = two[1, 1, 1] = True  # neighbours along x
    _, t, _ = _mesh(two, cull_bottom=False)
    assert len(t) == 2 * 10  # 12 faces minus the 2 shared ones
    block = np.ones((2, 2, 2), bool)  # faces on the grid border count too
    _, t, _ = _mesh(block, cull_bottom=False)
    assert len(t) == 2 * 24  # 6 sides x 4 faces
    _, t, _ = _mesh(np.zeros((2, 2, 2), bool))
    assert t.shape == (0, 3)


def test_vertices_are_metric_and_undo_z_offset():
    mask = np.zeros((2, 2, 3), bool)
    mask[1, 0, 1] = True
    for z_offset, expect_z in ((0, (-1.8, -1.6)), (1, (-2.0, -1.8))):
        grid = VoxelGrid(dims=(2, 2, 3), z_offset=z_offset)
        v, _, _ = _mesh(mask, grid, cull_bottom=False)
        # voxel i=1 spans x 0.2..0.4, j=0 spans y -25.6..-25.4
        np.testing.assert_allclose(
            v.min(0), [0.2, -25.6, expect_z[0]], atol=1e-9)
        np.testing.assert_allclose(
            v.max(0), [0.4, -25.4, expect_z[1]], atol=1e-9)


def test_triangles_face_outwards():
    mask = np.zeros((3, 3, 3), bool)
    mask[1, 1, 1] = True
    v, t, _ = _mesh(mask, cull_bottom=False)
    centre = v.mean(0)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    normal = np.cross(b - a, c - a)
    outward = (a + b + c) / 3 - centre
    assert (np.einsum('ij,ij->i', normal, outward) > 0).all()


def test_shading_is_baked_per_face_direction():
    mask = np.zeros((1, 1, 1), bool)
    mask[0, 0, 0] = True
    v, t, c = _mesh(mask, cull_bottom=False)
    top = c[np.isclose(v[:, 2], -1.8).nonzero()[0]]
    quads = c.reshape(-1, 4, 3)
    assert (quads == quads[:, :1]).all()  # one colour per face
    face_z = v.reshape(-1, 4, 3)[:, :, 2]
    top_face = np.isclose(face_z, -1.8).all(1)
    bottom_face = np.isclose(face_z, -2.0).all(1)
    assert quads[top_face, 0].tolist() == [RED.tolist()]  # factor 1
    assert quads[bottom_face, 0].tolist() == [[100, 20, 10]]  # factor 0.5
    assert len(top)
    _, _, flat = _mesh(mask, shading=False)
    assert (flat == RED).all()


def test_mesh_accepts_per_voxel_colours():
    mask = np.zeros((2, 1, 1), bool)
    mask[:, 0, 0] = True
    cols = np.array([[10, 20, 30], [40, 50, 60]], np.uint8)
    v, _, c = voxel_surface_mesh(
        mask, cols, VoxelGrid(dims=(2, 1, 1)), shading=False)
    x = v.reshape(-1, 4, 3)[:, :, 0].mean(1)
    quads = c.reshape(-1, 4, 3)[:, 0]
    assert {tuple(q) for q in quads[x < 0.2]} == {(10, 20, 30)}
    assert {tuple(q) for q in quads[x > 0.2]} == {(40, 50, 60)}
    with pytest.raises(ValueError, match=r'\(2, 3\)'):
        voxel_surface_mesh(mask, cols[:1], VoxelGrid(dims=(2, 1, 1)))


def test_write_ply_header_and_errors(tmp_path):
    path = tmp_path / 'a.ply'
    write_ply(
        str(path), np.zeros((2, 3)), np.zeros((2, 3), np.uint8),
        np.array([[0, 1, 1]]))
    data = path.read_bytes()
    head = data[:data.index(b'end_header\n')].decode().splitlines()
    assert head[1] == 'format binary_little_endian 1.0'
    assert 'element vertex 2' in head and 'element face 1' in head
    # body: 2 vertices x (3 float32 + 3 uchar) + 1 face x (uchar + 3 int32)
    body = data[data.index(b'end_header\n') + len(b'end_header\n'):]
    assert len(body) == 2 * 15 + 13
    with pytest.raises(ValueError, match='0..1'):
        write_ply(str(path), np.zeros((2, 3)), triangles=np.array([[0, 1, 2]]))
    with pytest.raises(ValueError, match='uint8'):
        write_ply(str(path), np.zeros((2, 3)), np.zeros((2, 3)))
    assert not [p for p in tmp_path.iterdir() if p.name.endswith('.tmp')]


@pytest.fixture
def scene():
    grid = VoxelGrid(dims=(6, 5, 4))
    gt = np.zeros(grid.dims, np.uint8)
    gt[:, :, 0] = 9  # 30 road voxels
    gt[2, 2, 1] = 1  # a car voxel
    gt[5, 4, 3] = 255  # ignored: not exported
    prior = np.full(grid.dims, 20, np.uint8)  # UNKNOWN
    prior[0, 0, 0] = 8  # road state (class 9 - 1)
    prior[1, :, 2] = 19  # 5 EMPTY voxels
    pts = np.array([[0.1, -25.5, -1.9, 0.0], [0.5, -25.3, -1.5, 0.0],
                    [30.0, 0.0, 0.0, 0.0]], np.float32)  # last: outside
    return [
        scan_panel(pts, grid),
        prior_panel(prior, prior_states(True, True), grid),
        labels_panel(gt, grid, 'GT', name='gt')
    ]


def test_ply_round_trip_with_open3d_points(scene, tmp_path):
    o3d = import_open3d()
    paths = export_panels_ply(scene, str(tmp_path), '08_000000')
    assert [p.split('/')[-1] for p in paths] == [
        '08_000000_scan.ply', '08_000000_prior.ply', '08_000000_gt.ply'
    ]
    scan = o3d.io.read_point_cloud(paths[0])
    assert len(scan.points) == 2  # the point outside the grid is dropped
    np.testing.assert_allclose(
        np.asarray(scan.points), [[0.1, -25.5, -1.9], [0.5, -25.3, -1.5]],
        atol=1e-6)
    prior = o3d.io.read_point_cloud(paths[1])
    cols = np.round(np.asarray(prior.colors) * 255).astype(int)
    assert len(prior.points) == 1 + 5  # road + EMPTY, no UNKNOWN
    assert sorted(map(tuple,
                      cols)) == sorted([(255, 0, 255)] + [EMPTY_COLOR] * 5)
    # the road voxel [0, 0, 0] at its centre
    road = np.asarray(prior.points)[(cols == (255, 0, 255)).all(1)][0]
    np.testing.assert_allclose(road, [0.1, -25.5, -1.9], atol=1e-6)
    gt = o3d.io.read_point_cloud(paths[2])
    cols = np.round(np.asarray(gt.colors) * 255).astype(int)
    assert len(gt.points) == 31
    assert (cols == (255, 0, 255)).all(1).sum() == 30
    assert (cols == (100, 150, 245)).all(1).sum() == 1


def test_ply_round_trip_with_open3d_cubes(scene, tmp_path):
    o3d = import_open3d()
    paths = export_panels_ply(scene[2:], str(tmp_path), 's', mode='cubes')
    mesh = o3d.io.read_triangle_mesh(paths[0])
    # road slab 6 x 5 x 1 with a car voxel on top: slab surface 2*30 + 2*6
    # + 2*5 = 82 faces, the car adds 5 (its bottom face is shared) and hides
    # one slab top face: 86 faces
    assert len(mesh.triangles) == 2 * 86
    assert len(mesh.vertices) == 4 * 86
    cols = np.round(np.asarray(mesh.vertex_colors) * 255).astype(int)
    assert (cols == (100, 150, 245)).all(1).sum() == 4 * 5
    with pytest.raises(ValueError, match='ply mode'):
        export_panels_ply(scene, str(tmp_path), 's', mode='voxels')
