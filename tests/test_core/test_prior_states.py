"""State layouts: the table of sscp_plugin.core.prior_states."""
import pytest

from sscp_plugin.core.prior_states import (num_prior_states, prior_states,
                                           states_from_count)


@pytest.mark.parametrize('semantic,visibility,count,empty,unknown', [
    (True, True, 21, 19, 20),
    (True, False, 21, 19, 20),
    (False, True, 3, 1, 2),
    (False, False, 2, None, 1),
])
def test_table(semantic, visibility, count, empty, unknown):
    layout = prior_states(semantic, visibility)
    assert num_prior_states(semantic, visibility) == count
    assert (layout.empty, layout.unknown) == (empty, unknown)
    back = states_from_count(count)
    assert (back.empty, back.unknown, back.semantic) == (empty, unknown,
                                                         semantic)


def test_count_of_another_class_set_and_bad_counts():
    assert states_from_count(14, num_classes=12).unknown == 13  # nuScenes
    for bad in (1, 4, 20, 22):
        with pytest.raises(ValueError, match='match no layout'):
            states_from_count(bad)


def test_documented_codes_written_out():
    """The module table's codes as literals (the other tests import the
    constants on both sides, so a changed constant would go unseen while
    every stored prior, visibility grid and checkpoint changed meaning)."""
    from sscp_plugin.core import prior_states as ps
    assert (ps.VISIBILITY_UNKNOWN, ps.VISIBILITY_EMPTY,
            ps.VISIBILITY_OCCUPIED) == (0, 1, 2)
    assert (ps.SEMANTIC_EMPTY, ps.SEMANTIC_UNKNOWN) == (19, 20)
    assert (ps.GEOMETRY_OCCUPIED, ps.GEOMETRY_EMPTY,
            ps.GEOMETRY_UNKNOWN) == (0, 1, 2)
    assert (ps.BASELINE_OCCUPIED, ps.BASELINE_UNKNOWN) == (0, 1)
    sem = prior_states(True, True)
    assert (sem.empty, sem.unknown) == (ps.SEMANTIC_EMPTY, ps.SEMANTIC_UNKNOWN)
    geo = prior_states(False, True)
    assert (geo.occupied, geo.empty,
            geo.unknown) == (ps.GEOMETRY_OCCUPIED, ps.GEOMETRY_EMPTY,
                             ps.GEOMETRY_UNKNOWN)
    base = prior_states(False, False)
    assert (base.occupied, base.unknown) == (ps.BASELINE_OCCUPIED,
                                             ps.BASELINE_UNKNOWN)


def test_default_is_semantickitti():
    from sscp_plugin.core.prior_states import PriorStates
    layout = PriorStates(True, True)
    assert (layout.num_classes, layout.num_states) == (19, 21)
    # the functions default to the paper's full input: both priors on
    assert prior_states() == PriorStates(True, True, 19)
    assert num_prior_states() == 21
    assert num_prior_states(visibility=False) == 21
    assert num_prior_states(semantic=False) == 3


def test_count_gives_the_documented_layout():
    """C + 2 states read back as both priors on (the shared channel layout),
    3 as visibility only, 2 as the baseline."""
    from sscp_plugin.core.prior_states import PriorStates
    assert states_from_count(21) == PriorStates(True, True, 19)
    assert states_from_count(3) == PriorStates(False, True, 19)
    assert states_from_count(2) == PriorStates(False, False, 19)


def test_one_class_is_a_valid_layout():
    layout = prior_states(True, True, num_classes=1)
    assert (layout.num_states, layout.empty, layout.unknown) == (3, 1, 2)
    assert layout.class_state(1) == 0


def test_class_state_ids_and_range():
    layout = prior_states(True, True)
    assert [layout.class_state(c) for c in (1, 2, 19)] == [0, 1, 18]
    for bad in (0, -1, 20, 255):
        with pytest.raises(ValueError, match=rf'1\.\.19, got {bad}$'):
            layout.class_state(bad)
    nusc = prior_states(True, False, num_classes=12)
    assert nusc.class_state(12) == 11
    with pytest.raises(ValueError, match=r'1\.\.12'):
        nusc.class_state(13)
    with pytest.raises(ValueError, match='no semantic states'):
        prior_states(False, True).class_state(1)


def test_state_names():
    assert prior_states(False,
                        True).names() == ['occupied', 'empty', 'unknown']
    assert prior_states(False, False).names() == ['occupied', 'unknown']
    names = prior_states(True, True).names()
    assert names == [f'class_{c}' for c in range(1, 20)] + ['empty', 'unknown']
    given = [f'c{c}' for c in range(12)]
    assert prior_states(True, False,
                        12).names(given) == given + ['empty', 'unknown']
    for wrong in (18, 20):
        with pytest.raises(
                ValueError, match=f'expected 19 class names, got {wrong}$'):
            prior_states(True, True).names(['x'] * wrong)


@pytest.mark.parametrize('bad', [0, -3, 2.5])
def test_bad_num_classes(bad):
    with pytest.raises(ValueError, match='positive int'):
        prior_states(True, True, num_classes=bad)


def test_bad_count_names_the_layouts():
    with pytest.raises(ValueError, match=r'\(expected 2, 3 or 21\)$'):
        states_from_count(5)
    with pytest.raises(ValueError, match=r'12 classes \(expected 2, 3 or 14'):
        states_from_count(5, num_classes=12)


def test_layout_is_an_immutable_value():
    """A layout is shared by the transforms and the model: it cannot be
    changed in place, and equal layouts hash alike."""
    import dataclasses
    layout = prior_states(True, True)
    with pytest.raises(dataclasses.FrozenInstanceError):
        layout.num_classes = 12
    assert {layout: 1}[prior_states(True, True, 19)] == 1
