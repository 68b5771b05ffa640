"""Slab clipping of ``sscp_plugin.ops.raycast`` at exact voxel boundaries.

The kernels clip each ray's marker steps to the grid box (slab test) before
sampling; the clipping may only skip work, never change a voxel. Random
scenes almost never hit the cases where that can go wrong, so these tests
build them on purpose (issue 18, audit mutation (a): no slab pad and the
exact step range ``ceil(tmin / delta) .. floor(tmax / delta)``):

* sensor origins outside each of the six faces, at voxel multiples and at
  face distances that ``delta`` divides, so rays enter and leave the grid
  exactly at a marker step and float rounding decides the boundary marker;
* returns exactly on voxel faces (every voxel corner of the grid);
* axis-parallel rays (a zero direction component) with the origin outside,
  or exactly on, the slab of that axis.

Every ray is compared with the reference on its own: in a batch, other rays
cover a voxel that one ray wrongly skips. Coordinates are rounded to 10
decimals so that they are the doubles a config would write (0.6, not
0.6000000000000001).
"""
import numpy as np
import pytest
import torch

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.ops.raycast import (raycast_visibility,
                                     raycast_visibility_torch)
from tests.reference_priors import reference_visibility

# x in [0, 3.2), y in [-1.6, 1.6), z in [-0.8, 0.8); 0.2 m voxels
SMALL = VoxelGrid((0.0, -1.6, -0.8), 0.2, (16, 16, 8))
U, E = 0, 1


def _corner_points(grid, lo=(0, 0, 0), hi=None):
    """Voxel corners ``lo .. hi`` (inclusive, voxel units) as (N, 4) points.

    Every corner lies on three voxel faces; the default covers the grid's
    closed box.
    """
    hi = grid.dims if hi is None else hi
    ax = [np.arange(a, b + 1) for a, b in zip(lo, hi)]
    ijk = np.stack(np.meshgrid(*ax, indexing='ij'), -1).reshape(-1, 3)
    xyz = np.round(np.asarray(grid.min_bound) + ijk * grid.voxel_size, 10)
    return np.hstack([xyz, np.zeros((len(xyz), 1))])


def _assert_rays_match_reference(points, grid, delta, origin):
    """Each ray alone (serial numba kernel), then the batch on every path."""
    wrong = []
    for p in points:
        one = p[None]
        ref = reference_visibility(
            one, grid, delta, 0, origin, steps_per_chunk=64)
        got = raycast_visibility(one, grid, delta, 0, origin, parallel=False)
        if not np.array_equal(got, ref):
            wrong.append(
                (p[:3].tolist(), np.argwhere(got != ref)[:3].tolist()))
    assert not wrong, f'{len(wrong)} rays differ, e.g. (point, voxels): ' \
                      f'{wrong[:3]}'
    ref = reference_visibility(points, grid, delta, 0, origin)
    np.testing.assert_array_equal(
        raycast_visibility(points, grid, delta, 0, origin), ref)
    vt = raycast_visibility_torch(
        torch.from_numpy(points), grid, delta, 0, origin, max_markers=997)
    np.testing.assert_array_equal(vt.numpy(), ref)


# (origin outside one face at voxel multiples, delta dividing the face
# distance); the face distance is 0.8 m except above the grid (2.4 m).
FACE_CASES = {
    'x-': ((-0.8, 0.0, 0.0), 0.4),
    'x-/d0.2': ((-0.8, 0.0, 0.0), 0.2),
    'x+': ((4.0, 0.2, -0.2), 0.4),
    'y-': ((1.6, -2.4, 0.4), 0.4),
    'y+': ((0.8, 2.4, -0.4), 0.4),
    'z-': ((1.2, -0.4, -1.6), 0.4),
    'z-/d0.2': ((1.2, -0.4, -1.6), 0.2),
    'z+': ((0.0, 0.6, 3.2), 0.4),
}


@pytest.mark.parametrize(
    'origin, delta', list(FACE_CASES.values()), ids=list(FACE_CASES))
def test_origin_outside_face_rays_to_voxel_corners(origin, delta):
    _assert_rays_match_reference(_corner_points(SMALL), SMALL, delta, origin)


def test_origin_above_grid_regression():
    # Issue 18: the ray straight down from (0, 0.6, 3.2) enters the top face
    # at t = 2.4 = 6 delta; tmin / delta rounds to 6.000000000000001 while
    # marker 6 lands at z = 0.7999999999999998 (layer 7), so an exact
    # ceil(tmin / delta) start skipped it and (0, 11, 7) stayed UNKNOWN.
    origin, delta = (0.0, 0.6, 3.2), 0.4
    p = np.array([[0.0, 0.6, -0.8, 0.0]])
    ref = reference_visibility(p, SMALL, delta, 0, origin)
    assert ref[0, 11, 7] == E
    vis = raycast_visibility(p, SMALL, delta, 0, origin, parallel=False)
    assert vis[0, 11, 7] == E
    np.testing.assert_array_equal(vis, ref)
    np.testing.assert_array_equal(
        raycast_visibility(p, SMALL, delta, 0, origin), ref)
    np.testing.assert_array_equal(
        raycast_visibility_torch(torch.from_numpy(p), SMALL, delta, 0,
                                 origin).numpy(), ref)


AXIS_CASES = [(axis, where) for axis in range(3)
              for where in ('below', 'on_min', 'on_max', 'above')]


@pytest.mark.parametrize(
    'axis, where', AXIS_CASES, ids=[f'{"xyz"[a]}-{w}' for a, w in AXIS_CASES])
def test_axis_parallel_rays_outside_or_on_the_slab(axis, where):
    # Rays in the plane ``coord[axis] = origin[axis]`` have a zero direction
    # component on that axis: the slab test must reject them when the plane
    # lies outside the grid and keep them when it is a face of the grid
    # (markers on the min face are inside, on the max face outside).
    vs = SMALL.voxel_size
    n = SMALL.dims[axis]
    plane = {'below': -2, 'on_min': 0, 'on_max': n, 'above': n + 2}[where]
    lo, hi = [-1, -1, -1], [d + 1 for d in SMALL.dims]
    lo[axis] = hi[axis] = plane
    points = _corner_points(SMALL, lo, hi)[::3]
    origin = np.asarray(SMALL.min_bound) + vs * np.array([3, 5, 2])
    origin[axis] = SMALL.min_bound[axis] + plane * vs
    origin = tuple(np.round(origin, 10).tolist())
    points = points[(points[:, :3] != origin).any(axis=1)]
    for delta in (0.2, 0.4):
        _assert_rays_match_reference(points, SMALL, delta, origin)
    vis = raycast_visibility(points, SMALL, 0.2, 0, origin)
    if where == 'on_min':
        assert (vis != U).any()
    else:  # outside the slab, or on the exclusive max face
        assert (vis == U).all()
