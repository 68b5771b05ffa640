"""Tests of ``sscp_plugin.ops.raycast`` (visibility ray casting).

Hand-made scenes use a reduced grid: 0.2 m voxels, 16 x 16 x 8, spanning
x in [0, 3.2), y in [-1.6, 1.6), z in [-0.8, 0.8); the sensor at the origin
sits on the x = 0 face, at the corner of voxels y 7/8 and z 3/4.
"""
import os
import os.path as osp
import subprocess
import sys

import numpy as np
import pytest
import torch

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from sscp_plugin.ops import raycast as rc
from sscp_plugin.ops.raycast import (occupancy_from_points, raycast_visibility,
                                     raycast_visibility_torch,
                                     valid_point_mask)
from tests.reference_priors import reference_visibility

SMALL = VoxelGrid((0.0, -1.6, -0.8), 0.2, (16, 16, 8))
U, E, O = 0, 1, 2  # noqa: E741 (the state letters)


def pts(*rows):
    return np.array([list(r) + [0.0] for r in rows], dtype=np.float32)


def random_scene(rng, n=300, grid=SMALL, spread=1.5):
    """Points in and around ``grid`` (some behind the sensor, some far)."""
    lo = np.asarray(grid.min_bound) - spread
    hi = np.asarray(grid.max_bound) + spread
    xyz = rng.uniform(lo, hi, size=(n, 3))
    return np.hstack([xyz, rng.uniform(0, 1, (n, 1))]).astype(np.float32)


# --------------------------------------------------------------------------- #
# hand-made scenes
def test_single_ray_marks_known_voxels():
    # ray to (2.1, 0.1, 0.1): r = 2.1048; markers at t = 0.2 .. 2.0 have
    # x = 0.998 t -> voxels 0..9, y, z stay in voxel 8, 4; return in 10.
    vis = raycast_visibility(
        pts((2.1, 0.1, 0.1)), SMALL, delta=0.2, safety_margin=0)
    assert vis.dtype == np.uint8 and vis.shape == (16, 16, 8)
    assert vis[:, 8, 4].tolist() == [E] * 10 + [O] + [U] * 5
    assert (vis != U).sum() == 11  # nothing else touched


def test_marker_spacing_delta():
    # delta 0.4: markers at 0.4, 0.8, ..., 2.0 -> x voxels 1, 3, 5, 7, 9
    vis = raycast_visibility(
        pts((2.1, 0.1, 0.1)), SMALL, delta=0.4, safety_margin=0)
    assert np.flatnonzero(vis[:, 8, 4] == E).tolist() == [1, 3, 5, 7, 9]


def test_marker_strictly_before_return():
    # r = 1.0 exactly along an axis-aligned ray through voxel centres:
    # markers at t = 0.2, 0.4, 0.6, 0.8 (t = 1.0 is not < r)
    p = np.array([[1.0, 0.1, 0.1, 0]], np.float64)
    origin = (0.0, 0.1, 0.1)
    vis = raycast_visibility(
        p, SMALL, delta=0.2, safety_margin=0, origin=origin)
    assert vis[:, 8, 4].tolist()[:6] == [U, E, E, E, E, O]


@pytest.mark.parametrize('margin, n_unknown', [(0, 0), (1, 0), (3, 1), (5, 2),
                                               (7, 3)])
def test_safety_cube_on_single_ray(margin, n_unknown):
    vis = raycast_visibility(
        pts((2.1, 0.1, 0.1)), SMALL, delta=0.2, safety_margin=margin)
    expect = [E] * (10 - n_unknown) + [U] * n_unknown + [O] + [U] * 5
    assert vis[:, 8, 4].tolist() == expect


def test_safety_cube_is_chebyshev_distance():
    rng = np.random.default_rng(0)
    scene = random_scene(rng, 80)
    free = raycast_visibility(scene, SMALL, safety_margin=0)
    occ = np.argwhere(free == O)
    for margin in (3, 5):
        half = margin // 2
        vis = raycast_visibility(scene, SMALL, safety_margin=margin)
        assert ((vis == O) == (free == O)).all()
        empty = np.argwhere(free == E)
        dist = np.abs(empty[:, None, :] - occ[None, :, :]).max(-1).min(1)
        keep = empty[dist > half]
        drop = empty[dist <= half]
        assert (vis[tuple(keep.T)] == E).all()
        assert (vis[tuple(drop.T)] == U).all()
        assert ((vis == E).sum() == len(keep)) and len(drop) > 0


def test_safety_cube_generic_path_for_tall_grids():
    # z > 64 layers uses the byte-mask dilation; same rule as the bit path
    tall = VoxelGrid((0.0, -0.8, -7.0), 0.2, (8, 8, 70))
    rng = np.random.default_rng(1)
    scene = random_scene(rng, 60, tall, spread=0.5)
    free = raycast_visibility(scene, tall, safety_margin=0)
    vis = raycast_visibility(scene, tall, safety_margin=5)
    occ = np.argwhere(free == O)
    empty = np.argwhere(free == E)
    dist = np.abs(empty[:, None, :] - occ[None, :, :]).max(-1).min(1)
    assert (vis[tuple(empty[dist > 2].T)] == E).all()
    assert (vis[tuple(empty[dist <= 2].T)] == U).all()
    np.testing.assert_array_equal(
        vis, reference_visibility(scene, tall, safety_margin=5))


@pytest.mark.parametrize('nz', [1, 2, 63, 64, 65])
def test_safety_cube_at_the_column_word_edges(nz):
    """The bit dilation packs a column in one uint64: grids of 1 and 2
    layers, 63 and 64 (a full word) and 65 (the byte path) against the
    reference, sensor in the middle layer, margins 3 and 5."""
    grid = VoxelGrid((0.0, -1.2, -0.1 * nz), 0.2, (12, 12, nz))
    scene = random_scene(np.random.default_rng(nz), 60, grid, spread=0.3)
    for margin in (3, 5):
        np.testing.assert_array_equal(
            raycast_visibility(scene, grid, safety_margin=margin),
            reference_visibility(scene, grid, safety_margin=margin))


def test_point_outside_grid_marks_in_grid_part():
    # beyond the far x face: the whole in-grid segment is empty, no return
    vis = raycast_visibility(pts((5.0, 0.1, 0.1)), SMALL, safety_margin=0)
    assert vis[:, 8, 4].tolist() == [E] * 16
    assert (vis == O).sum() == 0
    # above the top face (z = 0.8): only the in-grid part, no return
    vis = raycast_visibility(pts((1.0, 0.05, 2.0)), SMALL, safety_margin=0)
    assert (vis == O).sum() == 0 and (vis == E).sum() > 0
    marked = np.argwhere(vis == E)
    # ray z = 2 x: leaves through z = 0.8 at x = 0.4 -> x voxels 0, 1 only
    assert set(marked[:, 0].tolist()) <= {0, 1}
    assert set(marked[:, 2].tolist()) <= {4, 5, 6, 7}


def test_point_behind_sensor_marks_nothing():
    vis = raycast_visibility(
        pts((-1.0, 0.1, 0.1), (-30.0, 5.0, 0.0)), SMALL, safety_margin=0)
    assert (vis == U).all()


def test_z_offset_shifts_returns_and_markers():
    p = pts((2.1, 0.1, 0.1))
    v0 = raycast_visibility(p, SMALL, safety_margin=0)
    v1 = raycast_visibility(p, SMALL.with_z_offset(1), safety_margin=0)
    assert v1[:, 8, 5].tolist() == [E] * 10 + [O] + [U] * 5
    assert (v1[:, :, 4] == U).all()
    rng = np.random.default_rng(2)
    scene = random_scene(rng, 200)
    v0 = raycast_visibility(scene, SMALL, safety_margin=0)
    v1 = raycast_visibility(scene, SMALL.with_z_offset(1), safety_margin=0)
    # the metric extent is filtered before the shift (as the official v1.0
    # voxels): layer 0 stays unknown, the top metric layer falls out
    np.testing.assert_array_equal(v1[:, :, 1:], v0[:, :, :-1])
    assert (v1[:, :, 0] == U).all()
    assert (v0[:, :, -1] != U).any()


def test_invalid_and_zero_range_points_are_dropped():
    good = pts((2.1, 0.1, 0.1))
    bad = np.array([[np.nan, 0.1, 0.1, 0], [1.0, np.inf, 0, 0],
                    [0.5, 0.1, -np.inf, 0], [0.0, 0.0, 0.0, 0]], np.float32)
    ref = raycast_visibility(good, SMALL, safety_margin=0)
    for order in (np.vstack([bad, good]), np.vstack([good, bad])):
        np.testing.assert_array_equal(
            raycast_visibility(order, SMALL, safety_margin=0), ref)
    # the origin voxel (0, 8, 4) is not occupied by the zero-range point
    assert raycast_visibility(bad, SMALL)[0, 8, 4] == U
    # zero range is relative to the origin
    origin = (1.0, 0.1, 0.1)
    v = raycast_visibility(np.array([origin + (0.0, )]), SMALL, origin=origin)
    assert (v == U).all()
    np.testing.assert_array_equal(valid_point_mask(bad), [False] * 4)


@pytest.mark.parametrize(
    'scan',
    [np.zeros((0, 4), np.float32),
     np.full((5, 4), np.nan, np.float32)])
def test_empty_scan_is_all_unknown(scan):
    vis = raycast_visibility(scan, SMALL)
    assert vis.shape == SMALL.dims and (vis == U).all()
    vt = raycast_visibility_torch(torch.from_numpy(scan), SMALL)
    assert (vt == U).all()


def test_denoised_oracle_demotes_gt_occupied_and_ignored():
    p = pts((2.1, 0.1, 0.1))
    gt = np.zeros(SMALL.dims, np.uint8)
    gt[3, 8, 4] = 9  # a class on a marked voxel
    gt[5, 8, 4] = 255  # ignored / invalid on a marked voxel
    gt[10, 8, 4] = 0  # GT empty on the return voxel: stays occupied
    vis = raycast_visibility(p, SMALL, safety_margin=0, gt_ssc=gt)
    assert vis[:, 8, 4].tolist() == [E, E, E, U, E, U, E, E, E, E, O] + [U] * 5
    keep = raycast_visibility(
        p, SMALL, safety_margin=0, gt_ssc=gt, oracle_ignore='keep')
    assert keep[3, 8, 4] == U and keep[5, 8, 4] == E
    with pytest.raises(ValueError, match='gt_ssc'):
        raycast_visibility(p, SMALL, gt_ssc=np.zeros((4, 4, 4), np.uint8))


# --------------------------------------------------------------------------- #
# agreement: reference, serial/parallel, torch
@pytest.mark.parametrize('seed, z_offset, margin', [(3, 0, 5), (4, 1, 0),
                                                    (5, 1, 3), (6, -1, 5),
                                                    (7, -3, 3), (8, 2, 5)])
def test_matches_reference_on_random_scenes(seed, z_offset, margin):
    rng = np.random.default_rng(seed)
    grid = SMALL.with_z_offset(z_offset)
    scene = random_scene(rng, 400)
    scene[::37, :3] = 0.0
    scene[::53, 1] = np.nan
    origin = (0.0, 0.0, 0.0) if seed % 2 else (0.3, -0.2, 0.1)
    ref = reference_visibility(scene, grid, 0.2, margin, origin)
    np.testing.assert_array_equal(
        raycast_visibility(scene, grid, 0.2, margin, origin), ref)
    np.testing.assert_array_equal(
        raycast_visibility(scene, grid, 0.2, margin, origin, parallel=False),
        ref)
    vt = raycast_visibility_torch(
        torch.from_numpy(scene), grid, 0.2, margin, origin, max_markers=257)
    np.testing.assert_array_equal(vt.numpy(), ref)


def test_float64_points_and_oracle_agree_with_reference():
    rng = np.random.default_rng(7)
    scene = random_scene(rng, 200).astype(np.float64)
    gt = rng.choice(np.array([0, 0, 0, 3, 255], np.uint8), SMALL.dims)
    for mode in ('unknown', 'keep'):
        ref = reference_visibility(scene, SMALL, gt_ssc=gt, oracle_ignore=mode)
        np.testing.assert_array_equal(
            raycast_visibility(scene, SMALL, gt_ssc=gt, oracle_ignore=mode),
            ref)
        np.testing.assert_array_equal(
            raycast_visibility_torch(
                torch.from_numpy(scene),
                SMALL,
                gt_ssc=torch.from_numpy(gt),
                oracle_ignore=mode).numpy(), ref)


def test_torch_twin_takes_numpy_points():
    """A numpy scan (as the transforms may hand it) is converted, not
    refused: same grid as from the tensor, a CPU tensor back."""
    scene = random_scene(np.random.default_rng(11), 150)
    ref = reference_visibility(scene, SMALL)
    got = raycast_visibility_torch(scene, SMALL)
    assert isinstance(got, torch.Tensor) and got.device.type == 'cpu'
    np.testing.assert_array_equal(got.numpy(), ref)


def test_occupancy_matches_grid_voxelize():
    rng = np.random.default_rng(8)
    scene = random_scene(rng, 500)
    np.testing.assert_array_equal(
        occupancy_from_points(scene, SMALL), SMALL.voxelize(scene))


def test_real_scan_matches_reference_and_torch(real_root):
    from sscp_plugin.fileio import read_scan
    scan = read_scan(
        osp.join(real_root, 'sequences', '00', 'velodyne', '000000.bin'))
    grid = SEMANTIC_KITTI_GRID.with_z_offset(1)
    vis = raycast_visibility(scan, grid)
    ref = reference_visibility(scan, grid)
    agree = float((vis == ref).mean())
    print(f'numba vs reference identical voxels: {agree:.7f}')
    assert agree == 1.0
    counts = np.bincount(vis.ravel(), minlength=3)
    assert counts[O] > 5000 and counts[E] > 50000
    vt = raycast_visibility_torch(torch.from_numpy(scan), grid).numpy()
    print(f'torch vs numba identical voxels: {(vt == vis).mean():.7f}')
    np.testing.assert_array_equal(vt, vis)


@pytest.mark.skipif(not torch.cuda.is_available(), reason='no CUDA device')
def test_cuda_path_equals_cpu_path():
    rng = np.random.default_rng(9)
    grid = SEMANTIC_KITTI_GRID.with_z_offset(1)
    scene = random_scene(rng, 20000, grid, spread=20.0)
    cpu = raycast_visibility(scene, grid)
    gpu = raycast_visibility_torch(torch.from_numpy(scene).cuda(), grid)
    assert gpu.device.type == 'cuda'
    np.testing.assert_array_equal(gpu.cpu().numpy(), cpu)


# --------------------------------------------------------------------------- #
# arguments and compilation cache
@pytest.mark.parametrize('kw, match', [
    (dict(delta=0.0), 'delta'),
    (dict(delta=float('nan')), 'delta'),
    (dict(safety_margin=4), 'odd'),
    (dict(safety_margin=-1), 'safety_margin'),
    (dict(origin=(0, 0)), 'origin'),
    (dict(oracle_ignore='x'), 'oracle_ignore'),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        raycast_visibility(pts((1, 0, 0)), SMALL, **kw)
    with pytest.raises(ValueError, match=match):
        raycast_visibility_torch(torch.zeros(1, 4), SMALL, **kw)


def test_bad_points_shape():
    with pytest.raises(ValueError, match="'points'"):
        raycast_visibility(np.zeros((5, 2), np.float32), SMALL)
    with pytest.raises(ValueError, match="'points'"):
        raycast_visibility_torch(torch.zeros(5), SMALL)
    with pytest.raises(ValueError, match=r"'points'.*shape \(5, 2\)"):
        raycast_visibility_torch(torch.zeros(5, 2), SMALL)


def test_grid_beyond_int32_voxel_ids_is_refused():
    huge = VoxelGrid((0.0, 0.0, 0.0), 0.2, (2048, 2048, 512))  # 2**31
    with pytest.raises(ValueError, match='int32 voxel ids'):
        raycast_visibility(pts((1, 0, 0)), huge)


def test_parallel_kernel_same_for_any_thread_count():
    """Work units of 256 rays are dealt to the threads in turn; the grid
    must not depend on how many threads take them (nor on the scan being
    shorter than one unit per thread)."""
    import numba
    rng = np.random.default_rng(5)
    scene = random_scene(rng, n=3 * rc._RAYS_PER_UNIT + 17)
    serial = raycast_visibility(scene, SMALL, parallel=False)
    assert np.array_equal(serial, reference_visibility(scene, SMALL))
    before = numba.get_num_threads()
    try:
        for n in sorted({
                1,
                min(2, numba.config.NUMBA_NUM_THREADS),
                numba.config.NUMBA_NUM_THREADS
        }):
            numba.set_num_threads(n)
            for cut in (scene, scene[:5]):
                assert np.array_equal(
                    raycast_visibility(cut, SMALL, parallel=True),
                    raycast_visibility(cut, SMALL, parallel=False)), n
    finally:
        numba.set_num_threads(before)


def test_kernels_are_cached_on_disk():
    for parallel in (True, False):  # compiles or loads
        raycast_visibility(pts((2.1, 0.1, 0.1)), SMALL, parallel=parallel)
    for kernel in (rc._mark_free_parallel, rc._mark_free_serial,
                   rc._voxelize_valid, rc._dilate_demote_bits):
        cache = getattr(kernel, '_cache', None)
        assert type(cache).__name__ != 'NullCache', (
            f'{kernel.py_func.__name__} is compiled without cache=True')
        index = getattr(
            getattr(cache, '_cache_file', None), '_index_path', None)
        if index is None:
            pytest.skip('numba cache internals changed')
        assert osp.isfile(index), f'{kernel.py_func.__name__} is not cached'
    # A fresh process loads the kernels from disk instead of compiling them,
    # and may fork (data-loader workers) after a parallel call.
    code = """
import multiprocessing as mp, numpy as np
from sscp_plugin.ops import raycast as rc
from sscp_plugin.core.grid import VoxelGrid
g = VoxelGrid((0., -1.6, -0.8), 0.2, (16, 16, 8))
p = np.array([[2.1, .1, .1, 0]], np.float32)
n = int(rc.raycast_visibility(p, g).sum())
rc.raycast_visibility(p, g, parallel=False)
print('hits', *(sum(k.stats.cache_hits.values())
                for k in (rc._mark_free_parallel, rc._mark_free_serial,
                          rc._voxelize_valid, rc._dilate_demote_bits)))
def child(q):
    q.put(int(rc.raycast_visibility(p, g).sum()))
if __name__ == '__main__':
    ctx = mp.get_context('fork')
    q = ctx.Queue()
    pr = ctx.Process(target=child, args=(q,))
    pr.start()
    pr.join(60)
    print('child', pr.exitcode, q.get(timeout=5) == n if pr.exitcode == 0
          else None)
"""
    env = {k: v for k, v in os.environ.items() if k != 'NUMBA_THREADING_LAYER'}
    env['NUMBA_NUM_THREADS'] = '2'
    out = subprocess.run([sys.executable, '-c', code],
                         capture_output=True,
                         text=True,
                         timeout=180,
                         env=env,
                         cwd=osp.dirname(
                             osp.dirname(osp.dirname(osp.abspath(__file__)))))
    assert out.returncode == 0, out.stderr[-2000:]
    lines = dict(
        line.split(' ', 1) for line in out.stdout.splitlines()
        if line.startswith(('hits', 'child')))
    # every kernel was loaded from disk (a kernel compiled without
    # cache=True reports no hit, even with an old index file beside it)
    assert all(int(h) >= 1 for h in lines['hits'].split()), out.stdout
    assert lines['child'] == '0 True', out.stdout + out.stderr[-2000:]
