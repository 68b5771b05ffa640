"""WaffleIron test-time augmentation and votes (``tta.py``).

The augmentations are checked on hand-worked inputs against the official
rules (``datasets/pc_dataset.py`` l. 88-97 and ``utils/transforms.py`` of
valeoai/WaffleIron, restated in the module docstring of
:mod:`sscp_plugin.models.waffleiron.tta`); the equality with the official
code itself was checked outside the repository (see the report of the
change that added this file).
"""
import math

import numpy as np
import pytest
import torch

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.models import WaffleIronSegmentor
from sscp_plugin.models.waffleiron import (Augmentation, DropPath,
                                           augment_points)
from sscp_plugin.models.waffleiron import tta as tta_mod
from sscp_plugin.models.waffleiron.tta import (TTA_FLIP_PROB,
                                               draw_augmentation, tta_predict)
from sscp_plugin.ops.waffleiron_inputs import point_features, rotate_columns
from .test_model import SMALL, _randomise_norms, _scan


@pytest.fixture(scope='module')
def folded():
    """The small model, non-trivial norms, folded (as the evaluation)."""
    torch.manual_seed(0)
    model = WaffleIronSegmentor(**SMALL)
    _randomise_norms(model, 4)
    return model.fold_norms()


@pytest.fixture(scope='module')
def scan():
    return _scan(1500, 11)


# --------------------------------------------------------------------------- #
# the augmentations on hand-worked inputs
def f32(rows):
    return np.asarray(rows, dtype=np.float32)


def test_rotation_is_counter_clockwise_row_vector_product():
    # [a, b] @ [[c, s], [-s, c]] = [a c - b s, a s + b c]; t = pi / 2:
    # (1, 0) -> (0, 1), (0, 1) -> (-1, 0), (2, 3) -> (-3, 2)
    pts = f32([[1, 0, 7], [0, 1, 7], [2, 3, 7]])
    rotate_columns(pts, (0, 1), math.pi / 2)
    np.testing.assert_allclose(
        pts, [[0, 1, 7], [-1, 0, 7], [-3, 2, 7]], atol=1e-6)
    assert pts.dtype == np.float32
    # t = pi / 6 on other columns: (1, 0) -> (cos, sin) = (0.866, 0.5)
    pts = f32([[9, 1, 0]])
    rotate_columns(pts, (1, 2), math.pi / 6)
    np.testing.assert_allclose(pts, [[9, math.sqrt(3) / 2, 0.5]], rtol=1e-6)


def test_augment_points_hand_worked():
    # [x, y, z | intensity, fx, fy, fz, radius] of the point (1, 0, 0.5)
    pts = point_features(f32([[1, 0, 0.5, 0.25]]))
    np.testing.assert_allclose(
        pts, [[1, 0, .5, .25, 1, 0, .5, 1.118034]], rtol=1e-6)
    aug = Augmentation(
        theta_xyz=math.pi / 2, theta_feat=math.pi, flip_axis=1, scale=1.1)
    out = augment_points(pts, aug)
    # coordinates: rotate (1, 0) by pi/2 -> (0, 1); flip y -> (0, -1);
    # scale 1.1 -> (0, -1.1, 0.55). Features: (fx, fy) = (1, 0) rotated by
    # pi -> (-1, 0) with its own angle; no flip, no scale; intensity, fz
    # and radius untouched
    np.testing.assert_allclose(
        out, [[0, -1.1, 0.55, 0.25, -1, 0, 0.5, 1.118034]],
        rtol=1e-6,
        atol=1e-6)
    # the input is not modified
    np.testing.assert_allclose(pts[0, :3], [1, 0, 0.5])


def test_flip_and_scale_touch_only_coordinates():
    pts = point_features(_scan(50, 1))
    flip_x = augment_points(pts, Augmentation(0.0, 0.0, 0, 1.0))
    np.testing.assert_array_equal(flip_x[:, 0], -pts[:, 0])
    np.testing.assert_array_equal(flip_x[:, 1:], pts[:, 1:])
    flip_y = augment_points(pts, Augmentation(0.0, 0.0, 1, 1.0))
    np.testing.assert_array_equal(flip_y[:, 1], -pts[:, 1])
    np.testing.assert_array_equal(flip_y[:, [0, 2, 3, 4, 5, 6, 7]],
                                  pts[:, [0, 2, 3, 4, 5, 6, 7]])
    scaled = augment_points(pts, Augmentation(0.0, 0.0, None, 1.05))
    # float32 product with the scale, as the official in-place multiply
    np.testing.assert_array_equal(scaled[:, :3], pts[:, :3] * np.float32(1.05))
    np.testing.assert_array_equal(scaled[:, 3:], pts[:, 3:])  # radius too
    assert scaled.dtype == np.float32


def test_the_two_rotations_have_their_own_angles():
    pts = point_features(_scan(20, 2))
    out = augment_points(pts, Augmentation(0.3, -1.2, None, 1.0))
    ref_xyz, ref_feat = pts.copy(), pts.copy()
    rotate_columns(ref_xyz, (0, 1), 0.3)
    rotate_columns(ref_feat, (4, 5), -1.2)
    np.testing.assert_array_equal(out[:, :2], ref_xyz[:, :2])
    np.testing.assert_array_equal(out[:, 4:6], ref_feat[:, 4:6])
    np.testing.assert_array_equal(out[:, [2, 3, 6, 7]], pts[:, [2, 3, 6, 7]])
    with pytest.raises(ValueError, match='point features'):
        augment_points(pts[:, :5], Augmentation(0, 0, None, 1))


def test_draws_follow_the_official_calls_and_ranges():
    # the official Compose per vote: rand (rotation xyz), rand (rotation
    # of the features), rand < 2/3 (flip gate), randint(2) only if the
    # flip applies, rand (scale), all in that order
    g, ref = torch.Generator(), torch.Generator()
    flips, axes = 0, set()
    for seed in range(300):
        g.manual_seed(seed)
        ref.manual_seed(seed)
        aug = draw_augmentation(g)
        t1 = float((2 * torch.rand(1, generator=ref)[0] - 1) * math.pi)
        t2 = float((2 * torch.rand(1, generator=ref)[0] - 1) * math.pi)
        gate = bool(torch.rand(1, generator=ref) < 2 / 3)
        axis = int(torch.randint(2, (1, ), generator=ref)[0]) if gate else None
        scale = 1 + (2 * torch.rand(1, generator=ref).item() - 1) * 0.1
        assert aug == Augmentation(t1, t2, axis, scale)
        assert torch.equal(g.get_state(), ref.get_state())  # same draws
        assert -math.pi <= aug.theta_xyz <= math.pi
        assert 0.9 <= aug.scale <= 1.1
        flips += aug.flip_axis is not None
        axes.add(aug.flip_axis)
    assert axes == {None, 0, 1}
    assert abs(flips / 300 - TTA_FLIP_PROB) < 0.1


def test_augmentation_acts_before_the_downsampling(folded, scan, monkeypatch):
    # the first vote's network input is preprocess_points of the augmented
    # point-feature array of the whole scan
    seen = []
    real = tta_mod.preprocess_points

    def spy(points, **kwargs):
        seen.append(points.copy())
        return real(points, **kwargs)

    monkeypatch.setattr(tta_mod, 'preprocess_points', spy)
    tta_predict(folded, scan, num_votes=2, seed=3)
    expected = augment_points(
        point_features(scan),
        draw_augmentation(torch.Generator().manual_seed(3)))
    assert len(seen) == 2
    np.testing.assert_array_equal(seen[0], expected)
    assert not np.array_equal(seen[1], seen[0])


# --------------------------------------------------------------------------- #
# votes
def test_one_vote_is_the_plain_eval_forward(folded, scan):
    res = tta_predict(folded, scan, num_votes=1)
    ref = torch.softmax(folded.forward_scan(scan), dim=1).numpy()
    assert res.scores.shape == (len(scan), 19)
    assert res.scores.dtype == np.float32
    np.testing.assert_array_equal(res.scores, ref)
    np.testing.assert_array_equal(res.labels, ref.argmax(1) + 1)
    assert res.labels.min() >= 1 and res.labels.max() <= 19
    inv = SEMANTIC_KITTI.learning_map_inv
    assert res.raw_labels.dtype == np.uint32
    assert res.raw_labels.tolist() == [inv[int(c)] for c in res.labels]
    # no augmentation and no drop path: the seed does not matter
    np.testing.assert_array_equal(
        tta_predict(folded, scan, num_votes=1, seed=5).scores, res.scores)


def test_votes_are_seeded(folded, scan):
    a = tta_predict(folded, scan, num_votes=3, seed=7)
    b = tta_predict(folded, scan, num_votes=3, seed=7)
    c = tta_predict(folded, scan, num_votes=3, seed=8)
    np.testing.assert_array_equal(a.scores, b.scores)
    np.testing.assert_array_equal(a.raw_labels, b.raw_labels)
    assert not np.array_equal(a.scores, c.scores)
    np.testing.assert_allclose(a.scores.sum(1), 3.0, rtol=1e-5)
    assert a.num_votes == 3
    # a generator passed in = the one built from the seed, and it advances
    g = torch.Generator().manual_seed(7)
    np.testing.assert_array_equal(
        tta_predict(folded, scan, num_votes=3, generator=g).scores, a.scores)
    assert not np.array_equal(
        tta_predict(folded, scan, num_votes=3, generator=g).scores, a.scores)
    # the model is back to plain eval: drop path off, no generator
    assert not folded.training
    drops = [m for m in folded.modules() if isinstance(m, DropPath)]
    assert drops and not any(m.training or m.generator for m in drops)


def test_drop_path_is_part_of_the_votes(scan):
    # the same seed and weights, with and without drop path (the drop
    # draws also shift the later votes' augmentation draws)
    torch.manual_seed(0)
    with_drop = WaffleIronSegmentor(**SMALL)
    _randomise_norms(with_drop, 5)
    without = WaffleIronSegmentor(**dict(SMALL, drop_path=0.0))
    without.load_state_dict(with_drop.state_dict())
    with_drop.fold_norms()
    without.fold_norms()
    a = tta_predict(with_drop, scan, num_votes=2, seed=1).scores
    b = tta_predict(without, scan, num_votes=2, seed=1).scores
    assert not np.allclose(a, b)
    # without drop path a batch of votes = one vote per forward (the real
    # points' outputs do not depend on the padding)
    batched = tta_predict(without, scan, num_votes=3, seed=2, batch_size=2)
    single = tta_predict(without, scan, num_votes=3, seed=2)
    np.testing.assert_allclose(batched.scores, single.scores, atol=1e-5)


def test_drop_path_generator_draws():
    drop = DropPath(0.5).train()
    x = torch.ones(64, 2, 3)
    drop.generator = torch.Generator().manual_seed(4)
    a = drop(x)
    drop.generator.manual_seed(4)
    assert torch.equal(drop(x), a)
    keep = torch.floor(0.5 + torch.rand(
        (64, 1, 1), generator=torch.Generator().manual_seed(4)))
    assert torch.equal(a, x / 0.5 * keep)
    assert 0 < int(keep.sum()) < 64


def test_bad_arguments(folded, scan):
    with pytest.raises(ValueError, match='num_votes'):
        tta_predict(folded, scan, num_votes=0)
    with pytest.raises(ValueError, match='not both'):
        tta_predict(
            folded, scan, num_votes=2, seed=1, generator=torch.Generator())
    with pytest.raises(ValueError, match='amp'):
        tta_predict(folded, scan, amp=True)
    other = WaffleIronSegmentor(
        input_feat=('xyz', 'intensity', 'radius'), **SMALL).eval()
    with pytest.raises(ValueError, match='input_feat'):
        tta_predict(other, scan, num_votes=2)
    tta_predict(other, scan, num_votes=1)  # no rotation: allowed
