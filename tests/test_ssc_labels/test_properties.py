"""Property-based tests (hypothesis) of the generator's kernels against the
slow reference: random small grids, geometries, occupancies and sensor
positions (inside, on faces, outside the grid), and random label votes.

Seeded (``derandomize=True``) so CI runs the same examples every time; the
example counts are in the ``settings`` below.
"""
from collections import Counter

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sscp_plugin.ssc_labels import invalid_grid, occlusion_grid, vote_labels
from tests.test_ssc_labels import reference_voxelizer as ref

SETTINGS = dict(
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def scenes(draw):
    dims = (draw(st.integers(1, 7)), draw(st.integers(1, 7)),
            draw(st.integers(1, 4)))
    res = draw(st.sampled_from([0.2, 0.5, 1.0]))
    # origins on the voxel lattice of the sensor or off it
    min_bound = tuple(
        draw(st.sampled_from([0.0, -res * d / 2, -0.3, 0.1])) for d in dims)
    n = int(np.prod(dims))
    occupied = np.array(
        draw(st.lists(st.booleans(), min_size=n, max_size=n)), bool)
    coord = st.one_of(
        st.floats(-3.0, 8.0, allow_nan=False, width=32),
        # exactly on a voxel face of the grid
        st.integers(-2, 8).map(lambda k: k * res))
    sensors = draw(
        st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=3))
    return dims, min_bound, res, occupied, sensors


def _ref_grid(dims, min_bound, res, occupied):
    grid = ref.RefGrid(dims, min_bound, res)
    for flat in np.flatnonzero(occupied):
        grid.hist[tuple(int(v) for v in np.unravel_index(flat, dims))] = (
            Counter({1: 1}))
    return grid


def _flat_occluders(want, dims):
    """The reference's {voxel: occluder} as the kernel's flat array."""
    expected = np.full(int(np.prod(dims)), -1, np.int64)
    for v, occ in want.items():
        if occ != -1:
            expected[np.ravel_multi_index(v, dims)] = np.ravel_multi_index(
                occ, dims)
    return expected


@settings(max_examples=300, **SETTINGS)
@given(scenes())
def test_occlusion_equals_the_reference(scene):
    dims, min_bound, res, occupied, sensors = scene
    grid = _ref_grid(dims, min_bound, res, occupied)
    for sensor in sensors:
        want = grid.occlusions(tuple(np.float32(c) for c in sensor))
        got = occlusion_grid(occupied, dims, min_bound, res, sensor=sensor)
        expected = np.full(got.shape, -1, np.int64)
        for v, occ in want.items():
            if occ != -1:
                expected[np.ravel_multi_index(v, dims)] = (
                    np.ravel_multi_index(occ, dims))
        assert np.array_equal(got, expected), sensor


@settings(max_examples=200, **SETTINGS)
@given(scenes())
def test_invalid_equals_the_reference(scene):
    dims, min_bound, res, occupied, sensors = scene
    grid = _ref_grid(dims, min_bound, res, occupied)
    occl = grid.occlusions()
    positions = [[np.float32(c) for c in s] for s in sensors]
    inv = grid.invalid(occl, positions)
    own = occlusion_grid(occupied, dims, min_bound, res)
    got = invalid_grid(occupied, own, sensors, dims, min_bound, res)
    expected = np.zeros(got.shape, bool)
    for v, state in inv.items():
        expected[np.ravel_multi_index(v, dims)] = state != -1 and state != v
    assert np.array_equal(got, expected)
    assert not (got & occupied).any()  # an occupied voxel is never invalid


@settings(max_examples=300, **SETTINGS)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 9), st.sampled_from([0, 1, 10, 40, 44, 252,
                                                65535])),
        max_size=60))
def test_vote_equals_a_counter_vote(points):
    vidx = np.array([p[0] for p in points], np.int64)
    labels = np.array([p[1] for p in points], np.uint16)
    voted, occupied = vote_labels(vidx, labels, 10)
    for v in range(10):
        counts = Counter(lab for vox, lab in points if vox == v)
        assert occupied[v] == bool(counts)
        if counts:
            top = max(counts.values())
            assert voted[v] == min(k for k, c in counts.items() if c == top)
        else:
            assert voted[v] == 0


def test_signed_zero_sensor_regression():
    # hypothesis' find: a sensor coordinate of -0.0 against a voxel centre
    # at +0.0 gives a -0.0 direction; IEEE (and the official C++) divide it
    # to -inf, so that axis steps first. The kernel did so; the reference
    # special-cased zero as +inf and disagreed.
    dims, min_bound, res = (2, 6, 1), (0.0, 0.0, -0.1), 0.2
    occupied = np.zeros(12, bool)
    occupied[10] = True
    grid = _ref_grid(dims, min_bound, res, occupied)
    sensor = (0.0, 0.0, -0.0)
    want = grid.occlusions(tuple(np.float32(c) for c in sensor))
    got = occlusion_grid(occupied, dims, min_bound, res, sensor=sensor)
    expected = _flat_occluders(want, dims)
    assert np.array_equal(got, expected)
    # and the -0.0 matters: +0.0 gives another answer for some voxel
    plus = occlusion_grid(
        occupied, dims, min_bound, res, sensor=(0.0, 0.0, 0.0))
    assert not np.array_equal(got, plus)


def test_memo_answer_equal_to_a_voxel_index_regression():
    """A memo answer that is a voxel index (here voxel 2) is taken as is, not
    recomputed from the voxel's own ray: the official memoises every voxel a
    ray passes. Found by mutation testing (a not-computed sentinel of +2
    instead of -2 recomputed voxel 1 as visible); random grids never hit it.
    """
    dims, min_bound, res = (7, 4, 3), (0.0, -0.4, -0.3), 0.2
    occupied = np.zeros(84, bool)
    occupied[[
        2, 3, 7, 8, 10, 13, 15, 17, 20, 30, 33, 39, 42, 46, 49, 59, 66, 67, 68,
        73, 74, 76, 79, 81
    ]] = True
    sensor = (0.09960406759604079, -0.2990966746190013, -0.10023894171675725)
    grid = _ref_grid(dims, min_bound, res, occupied)
    want = grid.occlusions(tuple(np.float32(c) for c in sensor))
    got = occlusion_grid(occupied, dims, min_bound, res, sensor=sensor)
    expected = _flat_occluders(want, dims)
    assert got[1] == expected[1] == 2
    assert np.array_equal(got, expected)
