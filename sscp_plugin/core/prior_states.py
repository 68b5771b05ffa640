"""The one module that owns the state ids of the input prior grid ``V``.

``BuildPriorTensor`` writes them and the models' data preprocessors expand
them to one-hot channels (channel order = state order), so every producer
and consumer imports them from here. Do not confuse the **visibility codes**
(``RaycastVisibility``'s grid: 0 unknown, 1 empty, 2 occupied) with the
**prior state ids** (:class:`PriorStates`; they depend on which priors are
on) or the **release state ids** (``BuildPriorTensor(coding='release')``).
Every layout: docs/priors.md#the-transforms.
"""
from dataclasses import dataclass
from typing import List, Optional, Sequence

__all__ = [
    'VISIBILITY_UNKNOWN', 'VISIBILITY_EMPTY', 'VISIBILITY_OCCUPIED',
    'SEMANTIC_EMPTY', 'SEMANTIC_UNKNOWN', 'GEOMETRY_OCCUPIED',
    'GEOMETRY_EMPTY', 'GEOMETRY_UNKNOWN', 'BASELINE_OCCUPIED',
    'BASELINE_UNKNOWN', 'RELEASE_EMPTY', 'RELEASE_UNKNOWN',
    'RELEASE_NUM_STATES', 'PriorStates', 'prior_states', 'num_prior_states',
    'states_from_count'
]

#: Visibility grid codes (``results['visibility']``).
VISIBILITY_UNKNOWN = 0
VISIBILITY_EMPTY = 1
VISIBILITY_OCCUPIED = 2

#: Prior state ids with semantics (SemanticKITTI, C = 19).
SEMANTIC_EMPTY = 19
SEMANTIC_UNKNOWN = 20
#: Prior state ids with visibility but no semantics.
GEOMETRY_OCCUPIED = 0
GEOMETRY_EMPTY = 1
GEOMETRY_UNKNOWN = 2
#: Prior state ids of the vanilla baseline (no semantics, no visibility).
BASELINE_OCCUPIED = 0
BASELINE_UNKNOWN = 1
#: Release state ids (SemanticKITTI): EMPTY, class c -> c, UNKNOWN (its 255).
RELEASE_EMPTY = 0
RELEASE_UNKNOWN = 20
RELEASE_NUM_STATES = 21


@dataclass(frozen=True)
class PriorStates:
    """State-id layout of a prior configuration.

    Args:
        semantic: Occupied voxels carry a class (majority vote).
        visibility: Ray-cast free space is marked EMPTY.
        num_classes: Number of semantic classes C, without "empty" (19 on
            SemanticKITTI, 12 on SSCBench-nuScenes).

    Examples:
        >>> PriorStates(True, False).names([str(c) for c in range(1, 20)])[-2:]
        ['empty', 'unknown']
    """

    semantic: bool
    visibility: bool
    num_classes: int = 19

    def __post_init__(self) -> None:
        if int(self.num_classes) != self.num_classes or self.num_classes < 1:
            raise ValueError(
                f'num_classes must be a positive int, got {self.num_classes}')
        object.__setattr__(self, 'semantic', bool(self.semantic))
        object.__setattr__(self, 'visibility', bool(self.visibility))
        object.__setattr__(self, 'num_classes', int(self.num_classes))

    @property
    def num_states(self) -> int:
        """Number of states (= one-hot channels)."""
        if self.semantic:
            return self.num_classes + 2
        return 3 if self.visibility else 2

    @property
    def occupied(self) -> Optional[int]:
        """State of an occupied voxel without semantics (None with them)."""
        return None if self.semantic else 0

    @property
    def empty(self) -> Optional[int]:
        """State id of EMPTY (reserved but unused for semantics only).

        ``None`` for the vanilla baseline, which has no EMPTY state.
        """
        if self.semantic:
            return self.num_classes
        return 1 if self.visibility else None

    @property
    def unknown(self) -> int:
        """State id of UNKNOWN (also class-less occupied voxels)."""
        if self.semantic:
            return self.num_classes + 1
        return 2 if self.visibility else 1

    def class_state(self, train_id: int) -> int:
        """State id of train id ``train_id`` in 1..C (semantic layouts only).

        Raises:
            ValueError: without semantics or for an id outside 1..C.
        """
        if not self.semantic:
            raise ValueError('this prior layout has no semantic states')
        if not 1 <= int(train_id) <= self.num_classes:
            raise ValueError(f'train id must lie in 1..{self.num_classes}, '
                             f'got {train_id}')
        return int(train_id) - 1

    def names(self, class_names: Optional[Sequence[str]] = None) -> List[str]:
        """Human-readable name of every state, in state order.

        Args:
            class_names: The C class names (train ids 1..C); defaults to
                ``'class_<c>'``.
        """
        if not self.semantic:
            return (['occupied', 'empty', 'unknown']
                    if self.visibility else ['occupied', 'unknown'])
        if class_names is None:
            class_names = [
                f'class_{c}' for c in range(1, self.num_classes + 1)
            ]
        if len(class_names) != self.num_classes:
            raise ValueError(f'expected {self.num_classes} class names, got '
                             f'{len(class_names)}')
        return list(class_names) + ['empty', 'unknown']


def prior_states(semantic: bool = True,
                 visibility: bool = True,
                 num_classes: int = 19) -> PriorStates:
    """State layout of a prior configuration (table: docs/priors.md).

    Args:
        semantic: Semantic prior on.
        visibility: Visibility prior on.
        num_classes: Number of semantic classes C.

    Returns:
        PriorStates: the layout.

    Examples:
        >>> prior_states(False, True).names()
        ['occupied', 'empty', 'unknown']
        >>> s = prior_states(semantic=True, visibility=True)
        >>> s.class_state(1), s.empty, s.unknown
        (0, 19, 20)
        >>> prior_states(semantic=False, visibility=False).unknown
        1
    """
    return PriorStates(semantic, visibility, num_classes)


def num_prior_states(semantic: bool = True,
                     visibility: bool = True,
                     num_classes: int = 19) -> int:
    """Number of prior states (one-hot channels) of a configuration.

    Args:
        semantic: Semantic prior on.
        visibility: Visibility prior on.
        num_classes: Number of semantic classes C.

    Returns:
        int: ``C + 2`` with semantics, 3 with visibility only, 2 otherwise.

    Examples:
        >>> num_prior_states(False, False), num_prior_states(True, False)
        (2, 21)
        >>> num_prior_states(semantic=True, visibility=True)
        21
    """
    return prior_states(semantic, visibility, num_classes).num_states


def states_from_count(num_states: int, num_classes: int = 19) -> PriorStates:
    """The state layout implied by a number of states alone.

    A model only knows how many input states it gets; the count identifies
    the layout (2: baseline, 3: visibility only, ``C + 2``: semantics, with
    or without visibility -- both share one channel layout).

    Args:
        num_states: Number of prior states S.
        num_classes: Number of semantic classes C.

    Returns:
        PriorStates: the layout (``visibility=True`` for ``C + 2``).

    Raises:
        ValueError: for a count that matches no layout.

    Examples:
        >>> states_from_count(3).names()
        ['occupied', 'empty', 'unknown']
        >>> states_from_count(21).unknown
        20
    """
    if num_states == 2:
        return PriorStates(False, False, num_classes)
    if num_states == 3:
        return PriorStates(False, True, num_classes)
    if num_states == num_classes + 2:
        return PriorStates(True, True, num_classes)
    raise ValueError(f'{num_states} prior states match no layout with '
                     f'{num_classes} classes (expected 2, 3 or '
                     f'{num_classes + 2})')
