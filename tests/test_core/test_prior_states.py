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
