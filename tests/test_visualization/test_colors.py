"""Colour maps of the pictures: palette, prior states, heights."""
import numpy as np
import pytest

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.core.prior_states import prior_states
from sscp_plugin.visualization.colors import (BACKGROUND_COLOR, EMPTY_COLOR,
                                              IGNORE_COLOR, OCCUPIED_COLOR,
                                              UNKNOWN_COLOR, height_colors,
                                              infer_prior_states, label_colors,
                                              prior_colors, prior_state_lut,
                                              shade)

# RGB of some train ids, hand-converted from the BGR ``color_map`` of the
# official semantic-kitti.yaml (raw id in brackets).
EXPECTED_RGB = {
    1: (100, 150, 245),  # car [10]: BGR 245, 150, 100
    9: (255, 0, 255),  # road [40]: BGR 255, 0, 255
    11: (75, 0, 75),  # sidewalk [48]: BGR 75, 0, 75
    13: (255, 200, 0),  # building [50]: BGR 0, 200, 255
    15: (0, 175, 0),  # vegetation [70]: BGR 0, 175, 0
    19: (255, 0, 0),  # traffic-sign [81]: BGR 0, 0, 255
}


def test_label_colors_follow_the_semantickitti_palette():
    ids = np.array(sorted(EXPECTED_RGB))
    rgb = label_colors(ids)
    assert rgb.dtype == np.uint8 and rgb.shape == (len(ids), 3)
    assert [tuple(c) for c in rgb] == [EXPECTED_RGB[i] for i in ids]
    # any shape, ignore id gets its own grey
    grid = np.array([[[1, 255]]])
    out = label_colors(grid)
    assert out.shape == (1, 1, 2, 3)
    assert tuple(out[0, 0, 1]) == IGNORE_COLOR


def test_label_colors_reject_ids_outside_the_palette():
    with pytest.raises(ValueError, match=r'\[20, 77\]'):
        label_colors(np.array([3, 20, 77]))
    with pytest.raises(ValueError, match='palette'):
        label_colors(np.array([1]), palette=np.zeros((5, 4)))


def test_custom_palette():
    pal = np.array([[0, 0, 0], [1, 2, 3], [4, 5, 6]])
    assert label_colors(np.array([2, 1])).shape == (2, 3)
    assert label_colors(np.array([2, 1]), pal).tolist() == [[4, 5, 6],
                                                            [1, 2, 3]]


def test_semantic_prior_states_use_class_colours_and_distinct_specials():
    states = prior_states(semantic=True, visibility=True)
    lut = prior_state_lut(states)
    assert lut.shape == (21, 3)
    for train_id, rgb in EXPECTED_RGB.items():  # state of class c is c - 1
        assert tuple(lut[train_id - 1]) == rgb
    assert tuple(lut[19]) == EMPTY_COLOR and tuple(lut[20]) == UNKNOWN_COLOR
    specials = {EMPTY_COLOR, UNKNOWN_COLOR, BACKGROUND_COLOR}
    assert len(specials) == 3  # EMPTY, UNKNOWN and canvas all differ
    classes = {tuple(c) for c in SEMANTIC_KITTI.palette[1:]}
    assert not specials & classes  # and none is a class colour
    # semantics without visibility: same 21-state layout
    assert prior_state_lut(prior_states(True, False)).tolist() == lut.tolist()


def test_geometry_prior_layouts():
    vis = prior_state_lut(prior_states(semantic=False, visibility=True))
    assert [tuple(c)
            for c in vis] == [OCCUPIED_COLOR, EMPTY_COLOR, UNKNOWN_COLOR]
    base = prior_state_lut(prior_states(semantic=False, visibility=False))
    assert [tuple(c) for c in base] == [OCCUPIED_COLOR, UNKNOWN_COLOR]


def test_prior_colors_of_a_grid_and_bad_ids():
    states = prior_states(True, True)
    grid = np.array([[[0, 19, 20]]], dtype=np.uint8)
    out = prior_colors(grid, states)
    assert [tuple(c)
            for c in out[0,
                         0]] == [EXPECTED_RGB[1], EMPTY_COLOR, UNKNOWN_COLOR]
    with pytest.raises(ValueError, match='21 states'):
        prior_colors(np.array([21]), states)


@pytest.mark.parametrize('num_states, semantic, empty, unknown',
                         [(21, True, 19, 20), (3, False, 1, 2),
                          (2, False, None, 1)])
def test_infer_prior_states_from_num_states(num_states, semantic, empty,
                                            unknown):
    s = infer_prior_states(num_states)
    assert (s.semantic, s.empty, s.unknown) == (semantic, empty, unknown)


def test_infer_prior_states_guesses_without_num_states():
    assert infer_prior_states(None, prior=np.array([0, 20])).num_states == 21
    assert infer_prior_states(None, prior=np.array([0, 2])).num_states == 3
    assert infer_prior_states(None, prior=np.array([0, 1])).num_states == 2
    assert infer_prior_states(14, num_classes=12).semantic  # nuScenes-like
    with pytest.raises(ValueError, match='num_states=7'):
        infer_prior_states(7)


def test_height_colors_and_shade():
    rgb = height_colors(np.array([-5.0, -2.0, 4.4, 9.0]), -2.0, 4.4)
    assert rgb.dtype == np.uint8
    assert rgb[0].tolist() == rgb[1].tolist()  # clipped below
    assert rgb[2].tolist() == rgb[3].tolist()  # clipped above
    assert rgb[1].tolist() != rgb[2].tolist()
    assert shade(np.array([[200, 100, 10]], np.uint8), 0.5).tolist() == \
        [[100, 50, 5]]
    assert shade(
        np.array([[200, 0, 0], [200, 0, 0]], np.uint8),
        np.array([1.0, 2.0])).tolist() == [[200, 0, 0], [255, 0, 0]]
