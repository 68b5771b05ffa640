"""Class frequencies and weights (method_and_backbones.md §4 weight table)."""
import numpy as np
import pytest

from sscp_plugin.core.class_frequencies import (JS3C_FREQUENCIES,
                                                LMSCNET_FREQUENCIES,
                                                class_weights,
                                                cube_root_inverse_weights,
                                                log_inverse_weights)

# A few rows of the reference table (class index: LMSCNet, SemCity).
TABLE = {
    0: (0.0446, 1.000),  # empty
    1: (0.0603, 7.849),  # car
    2: (0.0852, 39.363),  # bicycle
    3: (0.0856, 40.050),  # motorcycle
    9: (0.0557, 4.983),  # road
    15: (0.0530, 3.639),  # vegetation
    17: (0.0574, 5.910),  # terrain
    19: (0.0786, 28.373),  # traffic-sign
}


@pytest.mark.parametrize('cls', sorted(TABLE))
def test_weight_table(cls):
    lms, sem = TABLE[cls]
    assert log_inverse_weights()[cls] == pytest.approx(lms, abs=6e-5)
    assert cube_root_inverse_weights()[cls] == pytest.approx(sem, abs=6e-4)


def test_tables_differ_only_in_empty():
    assert LMSCNET_FREQUENCIES.shape == JS3C_FREQUENCIES.shape == (20, )
    np.testing.assert_allclose(
        LMSCNET_FREQUENCIES[1:], JS3C_FREQUENCIES[1:], rtol=1e-6)
    assert JS3C_FREQUENCIES[0] == 7_632_350_044
    with pytest.raises(ValueError):  # read-only constants
        LMSCNET_FREQUENCIES[0] = 1


def test_cube_root_is_scale_invariant_and_log_is_not():
    f = JS3C_FREQUENCIES / JS3C_FREQUENCIES.sum()
    np.testing.assert_allclose(
        cube_root_inverse_weights(f), cube_root_inverse_weights(), rtol=1e-12)
    with pytest.raises(ValueError, match='raw voxel counts'):
        log_inverse_weights(f)


def test_class_weights_resolution():
    np.testing.assert_array_equal(
        class_weights('LMSCNet'), log_inverse_weights())
    np.testing.assert_array_equal(
        class_weights('semcity'), cube_root_inverse_weights())
    assert class_weights(None) is None
    assert class_weights([1.0] * 20).tolist() == [1.0] * 20
    with pytest.raises(ValueError, match='unknown name'):
        class_weights('nope')
    with pytest.raises(ValueError, match='expected 20 weights'):
        class_weights([1.0] * 19)
    with pytest.raises(ValueError, match='> 0'):
        cube_root_inverse_weights([1.0, 0.0])


# --------------------------------------------------------------------------- #
# weights from a dataset's own counts
def test_weights_from_counts_by_hand():
    from sscp_plugin.core.class_frequencies import weights_from_counts

    # cube root: (8000 / f) ** (1/3): 1, 2, 10 for f = 8000, 1000, 8
    w = weights_from_counts([8000, 1000, 8])
    np.testing.assert_allclose(w, [1.0, 2.0, 10.0])
    # an absent class gets the largest weight of the present ones
    np.testing.assert_allclose(
        weights_from_counts([8000, 0, 1000, 8]), [1.0, 10.0, 2.0, 10.0])
    w = weights_from_counts([np.e**2 - 1e-3, 0, np.e - 1e-3],
                            scheme='log_inverse')
    np.testing.assert_allclose(w, [0.5, 1.0, 1.0])
    np.testing.assert_allclose(
        weights_from_counts([64, 1], power=0.5), [1.0, 8.0])


@pytest.mark.parametrize('counts, scheme, match', [
    ([0, 0], 'cube_root', 'at least one > 0'),
    ([5, -1], 'cube_root', '>= 0'),
    ([5, float('nan')], 'cube_root', 'finite'),
    ([[1, 2]], 'cube_root', '1-D'),
    ([5, 1], 'sqrt', "unknown scheme 'sqrt'"),
    ([5, 0.5], 'log_inverse', 'ln'),
])
def test_weights_from_counts_errors(counts, scheme, match):
    from sscp_plugin.core.class_frequencies import weights_from_counts
    with pytest.raises(ValueError, match=match):
        weights_from_counts(counts, scheme)


def test_class_weights_from_a_counts_dict():
    counts = [8000, 1000] + [8] * 18
    w = class_weights(dict(counts=counts))
    assert w.shape == (20, ) and w[1] == pytest.approx(2.0)
    w = class_weights(dict(counts=counts, scheme='log_inverse'))
    assert w[0] == pytest.approx(1 / np.log(8000.001))
    with pytest.raises(ValueError, match='needs `counts`'):
        class_weights(dict(scheme='cube_root'))
    with pytest.raises(ValueError, match=r"got keys \['count'"):
        class_weights(dict(count=counts))
    with pytest.raises(ValueError, match='expected 20 weights'):
        class_weights(dict(counts=[8, 1]))
    # a model takes the dict from its config
    from sscp_plugin.models import LMSCNetSS
    model = LMSCNetSS(num_states=2, class_weights=dict(counts=counts))
    assert float(model.class_weight[1]) == pytest.approx(2.0)
