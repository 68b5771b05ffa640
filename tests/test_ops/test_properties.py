"""Property-based tests (hypothesis) of the prior kernels against the slow
numpy reference (``tests/reference_priors.py``).

Random small grids (any dims, voxel size, lattice-aligned or shifted min
bound, ``z_offset``), sensor origins inside the grid, on its faces and
outside it, and point sets mixing random coordinates, points exactly on
voxel faces, points that make axis-parallel rays, points outside the grid,
duplicates, the origin itself (zero range) and NaN / inf coordinates.

* the numba ray cast (parallel and serial kernels) equals the reference,
  voxel for voxel, for every safety margin and the denoised oracle;
* its torch twin equals the numba result;
* the voxel vote (``build_prior`` / ``majority_vote``) equals a plain numpy
  vote.

Seeded (``derandomize=True``) so CI runs the same examples every time; the
example counts are in the ``settings`` below.
"""
import numpy as np
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.ops.raycast import (raycast_visibility,
                                     raycast_visibility_torch)
from sscp_plugin.ops.voxel_vote import build_prior, majority_vote
from tests.reference_priors import reference_prior, reference_visibility

SETTINGS = dict(
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def grids(draw):
    dims = (draw(st.integers(1, 9)), draw(st.integers(1, 9)),
            draw(st.integers(1, 6)))
    vs = draw(st.sampled_from([0.2, 0.25, 0.5, 1.0]))
    # on the sensor's voxel lattice (origin on voxel corners/faces) or off it
    min_bound = tuple(
        draw(
            st.one_of(
                st.integers(-d, 0).map(lambda k, vs=vs: round(k * vs, 9)),
                st.floats(-2.0, 0.5, allow_nan=False, width=32)))
        for d in dims)
    z_offset = draw(st.sampled_from([0, 0, 1, -1]))
    return VoxelGrid(min_bound, vs, dims, z_offset=z_offset)


@st.composite
def scenes(draw):
    grid = draw(grids())
    vs = grid.voxel_size
    lo = np.asarray(grid.min_bound, np.float64)
    hi = np.asarray(grid.max_bound, np.float64)

    def coord(a, far=1):
        return st.one_of(
            # anywhere in and around the grid
            st.floats(
                float(np.float32(lo[a] - 2.0)),
                float(np.float32(hi[a] + 2.0)),
                allow_nan=False,
                width=32),
            # exactly on a voxel face, in the grid or up to `far` voxels out
            st.integers(-far, grid.dims[a] +
                        far).map(lambda k, a=a: float(lo[a] + k * vs)))

    # sensors up to 12 voxels outside a face: the slab clipping's cases
    origin = tuple(draw(coord(a, far=12)) for a in range(3))
    point = st.tuples(coord(0), coord(1), coord(2))
    pts = draw(st.lists(point, min_size=0, max_size=40))
    # axis-parallel rays: the point shares two coordinates with the origin
    for _ in range(draw(st.integers(0, 4))):
        a = draw(st.integers(0, 2))
        p = list(origin)
        p[a] = draw(coord(a))
        pts.append(tuple(p))
    if pts and draw(st.booleans()):  # duplicates
        pts += draw(st.lists(st.sampled_from(pts), max_size=5))
    if draw(st.booleans()):  # zero range: neither a return nor a ray
        pts.append(origin)
    pts = np.array(pts, np.float64).reshape(-1, 3)
    if pts.shape[0] and draw(st.booleans()):  # non-finite coordinates
        bad = draw(
            st.lists(
                st.tuples(
                    st.integers(0, pts.shape[0] - 1), st.integers(0, 2),
                    st.sampled_from([np.nan, np.inf, -np.inf])),
                max_size=4))
        for i, a, v in bad:
            pts[i, a] = v
    # float32 scans as the loader gives them (coordinates above are float32)
    points = np.hstack([pts, np.zeros((pts.shape[0], 1))]).astype(np.float32)
    delta = draw(st.sampled_from([0.1, 0.2, 0.25, 0.4, vs]))
    margin = draw(st.sampled_from([0, 1, 3, 5]))
    return grid, points, origin, delta, margin


@settings(max_examples=400, **SETTINGS)
@given(scenes())
def test_raycast_equals_the_reference(scene):
    grid, points, origin, delta, margin = scene
    want = reference_visibility(
        points, grid, delta=delta, safety_margin=margin, origin=origin)
    for parallel in (True, False):
        got = raycast_visibility(
            points,
            grid,
            delta=delta,
            safety_margin=margin,
            origin=origin,
            parallel=parallel)
        assert got.shape == grid.dims and got.dtype == np.uint8
        diff = np.argwhere(got != want)
        assert diff.size == 0, (f'parallel={parallel}: {len(diff)} voxels '
                                f'differ, first {diff[:3].tolist()}')


@settings(max_examples=200, **SETTINGS)
@given(scenes())
def test_torch_twin_equals_numba(scene):
    grid, points, origin, delta, margin = scene
    want = raycast_visibility(
        points, grid, delta=delta, safety_margin=margin, origin=origin)
    # a small marker budget forces several chunks
    got = raycast_visibility_torch(
        torch.from_numpy(points),
        grid,
        delta=delta,
        safety_margin=margin,
        origin=origin,
        max_markers=64)
    assert got.dtype == torch.uint8
    assert np.array_equal(got.numpy(), want)


@settings(max_examples=150, **SETTINGS)
@given(scenes(), st.data())
def test_denoised_oracle_equals_the_reference(scene, data):
    grid, points, origin, delta, margin = scene
    n = grid.num_voxels
    gt = np.array(
        data.draw(
            st.lists(
                st.sampled_from([0, 0, 0, 1, 7, 255]), min_size=n,
                max_size=n)), np.uint8).reshape(grid.dims)
    ignore = data.draw(st.sampled_from(['unknown', 'keep']))
    want = reference_visibility(
        points,
        grid,
        delta=delta,
        safety_margin=margin,
        origin=origin,
        gt_ssc=gt,
        oracle_ignore=ignore)
    got = raycast_visibility(
        points,
        grid,
        delta=delta,
        safety_margin=margin,
        origin=origin,
        gt_ssc=gt,
        oracle_ignore=ignore)
    assert np.array_equal(got, want)


@settings(max_examples=300, **SETTINGS)
@given(scenes(), st.data())
def test_vote_equals_plain_numpy(scene, data):
    grid, points, origin, delta, margin = scene
    num_classes = data.draw(st.sampled_from([1, 3, 19]))
    # few distinct labels, so ties are frequent (smallest id must win)
    labels = np.array(
        data.draw(
            st.lists(
                st.integers(0, num_classes),
                min_size=points.shape[0],
                max_size=points.shape[0])), np.int64)
    vis = raycast_visibility(
        points, grid, delta=delta, safety_margin=margin, origin=origin)
    for visibility in (None, vis):
        for semantic in (True, False):
            want = reference_prior(
                points,
                labels,
                grid,
                visibility,
                semantic=semantic,
                num_classes=num_classes,
                origin=origin)
            got = build_prior(
                grid,
                points,
                labels,
                visibility=visibility,
                semantic=semantic,
                num_classes=num_classes,
                origin=origin)
            assert np.array_equal(got, want), (visibility is None, semantic)
    voted = majority_vote(
        points, labels, grid, num_classes=num_classes, origin=origin)
    ref = reference_prior(
        points, labels, grid, None, num_classes=num_classes, origin=origin)
    assert np.array_equal(voted, np.where(ref < num_classes, ref + 1, 0))


@st.composite
def axis_scenes(draw):
    """A sensor on the voxel lattice outside the grid, rays parallel to an
    axis through it: markers land exactly on voxel faces, where rounding
    decides (the slab clipping's hardest case)."""
    grid = draw(grids())
    vs = grid.voxel_size
    lo = np.asarray(grid.min_bound, np.float64)
    # the lattice as decimals (0.6, 3.2: how coordinates are written), whose
    # doubles round either way of lo + k * vs
    lattice = [
        st.integers(-12, grid.dims[a] +
                    12).map(lambda k, a=a: round(float(lo[a] + k * vs), 9))
        for a in range(3)
    ]
    origin = [draw(lattice[a]) for a in range(3)]
    pts = []
    for _ in range(draw(st.integers(1, 6))):
        a = draw(st.integers(0, 2))
        p = list(origin)
        p[a] = draw(lattice[a])
        pts.append(p)
    points = np.hstack([np.array(pts), np.zeros((len(pts), 1))])
    delta = draw(st.sampled_from([0.1, 0.2, 0.25, 0.4, 0.5, vs, 2 * vs]))
    return grid, points.astype(np.float32), tuple(origin), delta, 0


@settings(max_examples=300, **SETTINGS)
@given(axis_scenes())
def test_axis_parallel_rays_from_outside_equal_the_reference(scene):
    grid, points, origin, delta, margin = scene
    want = reference_visibility(
        points, grid, delta=delta, safety_margin=margin, origin=origin)
    got = raycast_visibility(
        points, grid, delta=delta, safety_margin=margin, origin=origin)
    assert np.array_equal(got, want)
