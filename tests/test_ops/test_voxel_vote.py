"""Tests of ``sscp_plugin.ops.voxel_vote`` and ``core.prior_states``."""
import numpy as np
import pytest

from sscp_plugin.core import prior_states as ps
from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.ops.raycast import raycast_visibility
from sscp_plugin.ops.voxel_vote import (build_prior, majority_vote,
                                        prior_to_onehot)
from tests.reference_priors import reference_prior

# 1 m voxels, 4 x 2 x 2: voxel (i, j, k) has centre (i + .5, j + .5, k + .5)
TINY = VoxelGrid((0.0, 0.0, 0.0), 1.0, (4, 2, 2))
SMALL = VoxelGrid((0.0, -1.6, -0.8), 0.2, (16, 16, 8))


def in_voxel(i, j, k, n=1, jitter=0.3, seed=0):
    rng = np.random.default_rng(seed)
    c = np.array([i + 0.5, j + 0.5, k + 0.5])
    return c + rng.uniform(-jitter, jitter, (n, 3))


def test_state_layouts():
    full = ps.prior_states(True, True)
    assert (full.num_states, full.empty, full.unknown) == (21, 19, 20)
    assert [full.class_state(c) for c in (1, 19)] == [0, 18]
    sem = ps.prior_states(True, False)
    assert (sem.num_states, sem.empty, sem.unknown) == (21, 19, 20)
    geo = ps.prior_states(False, True)
    assert (geo.num_states, geo.occupied, geo.empty, geo.unknown) == \
        (3, 0, 1, 2)
    base = ps.prior_states(False, False)
    assert (base.num_states, base.occupied, base.empty, base.unknown) == \
        (2, 0, None, 1)
    assert ps.num_prior_states(True, True, num_classes=12) == 14
    assert (ps.SEMANTIC_EMPTY, ps.SEMANTIC_UNKNOWN) == (19, 20)
    assert (ps.GEOMETRY_OCCUPIED, ps.GEOMETRY_EMPTY, ps.GEOMETRY_UNKNOWN) == \
        (0, 1, 2)
    assert (ps.BASELINE_OCCUPIED, ps.BASELINE_UNKNOWN) == (0, 1)
    assert full.names(
        list('abcdefghijklmnopqrs'))[-3:] == ['s', 'empty', 'unknown']
    with pytest.raises(ValueError):
        geo.class_state(1)
    with pytest.raises(ValueError):
        full.class_state(20)


def test_majority_vote_and_ties():
    p = np.vstack([
        in_voxel(0, 0, 0, 5, seed=1),
        in_voxel(1, 0, 0, 4, seed=2),
        in_voxel(2, 1, 1, 3, seed=3),
        in_voxel(3, 1, 0, 2, seed=4)
    ])
    lab = np.array([
        4,
        4,
        7,
        7,
        4,  # voxel 0: 4 wins 3:2
        9,
        2,
        2,
        9,  # voxel 1: tie 2/9 -> 2
        0,
        0,
        5,  # voxel 2: unlabelled don't vote
        0,
        0
    ])  # voxel 3: only unlabelled
    out = build_prior(TINY, p, lab)
    assert out.dtype == np.uint8
    assert out[0, 0, 0] == 3  # class 4 -> state 3
    assert out[1, 0, 0] == 1  # class 2
    assert out[2, 1, 1] == 4  # class 5 despite two 0s
    assert out[3, 1, 0] == 20  # occupied but class-less: UNKNOWN
    others = np.ones(TINY.dims, bool)
    others[0, 0, 0] = others[1, 0, 0] = others[2, 1, 1] = others[3, 1, 0] = 0
    assert (out[others] == 20).all()
    mv = majority_vote(p, lab, TINY)
    assert mv[0, 0, 0] == 4 and mv[1, 0, 0] == 2 and mv[3, 1, 0] == 0
    # order of points does not matter
    perm = np.random.default_rng(5).permutation(len(p))
    np.testing.assert_array_equal(build_prior(TINY, p[perm], lab[perm]), out)


def test_three_way_tie_takes_smallest_id():
    p = in_voxel(0, 0, 0, 6, seed=6)
    lab = np.array([19, 11, 3, 19, 3, 11])
    assert build_prior(TINY, p, lab)[0, 0, 0] == 2  # class 3


def test_majority_vote_defaults_to_the_19_classes():
    """Train id 19 (traffic-sign) is a class of the default label set."""
    vote = majority_vote(in_voxel(1, 0, 1, 3), np.array([19, 19, 4]), TINY)
    assert vote[1, 0, 1] == 19 and vote.sum() == 19
    with pytest.raises(ValueError, match=r'0\.\.19 \(0 = unlabelled\)'):
        majority_vote(in_voxel(1, 0, 1, 1), np.array([20]), TINY)


def test_layouts_with_visibility():
    vis = np.zeros(TINY.dims, np.uint8)
    vis[0, 0, 0] = 1  # empty
    vis[1, 0, 0] = 2  # occupied
    p = in_voxel(1, 0, 0, 2, seed=7)
    lab = np.array([6, 6])
    full = build_prior(TINY, p, lab, visibility=vis)
    assert (full[0, 0, 0], full[1, 0, 0], full[2, 0, 0]) == (19, 5, 20)
    sem_only = build_prior(TINY, p, lab, visibility=vis, use_empty=False)
    assert (sem_only[0, 0, 0], sem_only[1, 0, 0]) == (20, 5)
    assert not (sem_only == 19).any()
    geo = build_prior(TINY, visibility=vis, semantic=False)
    assert (geo[0, 0, 0], geo[1, 0, 0], geo[2, 0, 0]) == (1, 0, 2)
    base = build_prior(TINY, visibility=vis, semantic=False, use_empty=False)
    assert (base[0, 0, 0], base[1, 0, 0], base[2, 0, 0]) == (1, 0, 1)
    base_pts = build_prior(TINY, p, semantic=False)
    np.testing.assert_array_equal(base_pts, base)


def test_points_outside_grid_and_invalid_points_ignored():
    p = np.vstack([
        in_voxel(0, 0, 0, 1, seed=8), [[-1.0, 0.5, 0.5]], [[9.0, 0.5, 0.5]],
        [[np.nan, 0.5, 0.5]], [[0.0, 0.0, 0.0]]
    ])
    lab = np.array([8, 1, 1, 1, 1])
    out = build_prior(TINY, p, lab)
    assert out[0, 0, 0] == 7
    assert (out.reshape(-1)[1:] == 20).all()


def test_z_offset_is_honoured():
    p = in_voxel(1, 0, 0, 1, seed=9)
    out = build_prior(TINY.with_z_offset(1), p, np.array([2]))
    assert out[1, 0, 1] == 1 and out[1, 0, 0] == 20


@pytest.mark.parametrize('semantic, with_vis', [(True, True), (True, False),
                                                (False, True), (False, False)])
def test_matches_reference(semantic, with_vis):
    rng = np.random.default_rng(10)
    grid = SMALL.with_z_offset(1)
    lo = np.asarray(grid.min_bound) - 0.5
    hi = np.asarray(grid.max_bound) + 0.5
    p = rng.uniform(lo, hi, (3000, 3)).astype(np.float32)
    lab = rng.integers(0, 20, len(p))
    vis = raycast_visibility(p, grid) if with_vis else None
    ours = build_prior(
        grid, p, lab if semantic else None, visibility=vis, semantic=semantic)
    ref = reference_prior(p, lab, grid, vis, semantic=semantic)
    np.testing.assert_array_equal(ours, ref)


def test_label_and_shape_errors():
    p = in_voxel(0, 0, 0, 2)
    with pytest.raises(ValueError, match='0..19'):
        build_prior(TINY, p, np.array([1, 20]))
    with pytest.raises(ValueError, match=r'expected \(2,\)'):
        build_prior(TINY, p, np.array([1, 2, 3]))
    with pytest.raises(ValueError, match='integer'):
        build_prior(TINY, p, np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match='pts_semantic_mask'):
        build_prior(TINY, p, None)
    with pytest.raises(ValueError, match='shape'):
        build_prior(
            TINY,
            p,
            np.array([1, 2]),
            visibility=np.zeros((2, 2, 2), np.uint8))
    with pytest.raises(ValueError, match='visibility'):
        build_prior(TINY, p, np.array([1, 2]), use_empty=True)
    # a visibility code beyond OCCUPIED (2) would index past the state table
    vis = np.zeros(TINY.dims, np.uint8)
    vis[0, 0, 0] = 3
    for semantic in (True, False):
        with pytest.raises(
                ValueError,
                match=r"'visibility' values must be 0 \(unknown\), 1 "
                r'\(empty\) or 2 \(occupied\), got max 3$'):
            build_prior(
                TINY, p, np.array([1, 2]), visibility=vis, semantic=semantic)


def test_onehot_channel_order():
    prior = np.array([0, 19, 20, 5], np.uint8).reshape(4, 1, 1)
    oh = prior_to_onehot(prior, 21)
    assert oh.shape == (21, 4, 1, 1) and oh.dtype == np.float32
    assert (oh.sum(0) == 1).all()
    assert [int(np.argmax(oh[:, i, 0, 0])) for i in range(4)] == [0, 19, 20, 5]
    with pytest.raises(ValueError, match='num_states'):
        prior_to_onehot(prior, 3)
