"""Colours of SSC pictures: label grids, prior states and scans.

Label grids (prediction, GT) take the SemanticKITTI palette
(:func:`label_colors`; empty 0 and ignore 255 voxels are not drawn). Prior
grids (:func:`prior_state_lut`): a class state ``c - 1`` the colour of class
``c``, EMPTY :data:`EMPTY_COLOR` (light cyan), UNKNOWN :data:`UNKNOWN_COLOR`
(dark grey), the class-less OCCUPIED state of the geometry-only layouts
:data:`OCCUPIED_COLOR` (orange: those layouts have no classes to confuse it
with). Scans: the height in matplotlib's ``viridis`` (:func:`height_colors`).
"""
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI
from ..core.prior_states import PriorStates

__all__ = [
    'EMPTY_COLOR', 'UNKNOWN_COLOR', 'OCCUPIED_COLOR', 'IGNORE_COLOR',
    'BACKGROUND_COLOR', 'label_colors', 'prior_state_lut', 'prior_colors',
    'prior_state_names', 'height_colors', 'shade', 'infer_prior_states',
    'as_palette'
]

RGB = Tuple[int, int, int]

#: Prior EMPTY (observed free space): light cyan.
EMPTY_COLOR: RGB = (170, 230, 240)
#: Prior UNKNOWN (never observed, or occupied without a class): dark grey.
UNKNOWN_COLOR: RGB = (64, 64, 64)
#: Class-less OCCUPIED state (visibility-only / baseline prior layouts).
OCCUPIED_COLOR: RGB = (240, 140, 20)
#: GT ignore (255) voxels, where a view chooses to draw them.
IGNORE_COLOR: RGB = (200, 200, 200)
#: Canvas of label panels (white).
BACKGROUND_COLOR: RGB = (255, 255, 255)


def as_palette(palette: Optional[Sequence] = None) -> np.ndarray:
    """``palette`` as a ``(C, 3)`` uint8 RGB array (SemanticKITTI's if None).

    Raises:
        ValueError: not a ``(C, 3)`` table of 0..255 values.
    """
    if palette is None:
        return SEMANTIC_KITTI.palette
    arr = np.asarray(palette)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
        raise ValueError(f'palette must be a (C, 3) RGB table, got shape '
                         f'{arr.shape}')
    if arr.min() < 0 or arr.max() > 255:
        raise ValueError('palette values must lie in 0..255')
    return arr.astype(np.uint8)


def label_colors(labels: np.ndarray,
                 palette: Optional[Sequence] = None) -> np.ndarray:
    """RGB colour of every train id.

    Args:
        labels: Integer train ids (any shape), 0..C-1; ``IGNORE_INDEX``
            gets :data:`IGNORE_COLOR`.
        palette: ``(C, 3)`` RGB table; SemanticKITTI's by default.

    Returns:
        np.ndarray: uint8 array of shape ``labels.shape + (3,)``.

    Raises:
        ValueError: an id that is neither a class nor ``IGNORE_INDEX``.

    Examples:
        >>> label_colors(np.array([1, 9]))[:, 0].tolist()   # car, road (R)
        [100, 255]
    """
    pal = as_palette(palette)
    labels = np.asarray(labels)
    lut = np.zeros((256, 3), dtype=np.uint8)
    lut[:len(pal)] = pal
    lut[IGNORE_INDEX] = IGNORE_COLOR
    bad = (labels < 0) | (labels > 255) | ((labels >= len(pal)) &
                                           (labels != IGNORE_INDEX))
    if bad.any():
        raise ValueError(f'label ids {np.unique(labels[bad])[:10].tolist()} '
                         f'are outside 0..{len(pal) - 1} (and not the '
                         f'ignore id {IGNORE_INDEX})')
    return lut[labels.astype(np.int64)]


def prior_state_lut(states: PriorStates,
                    palette: Optional[Sequence] = None) -> np.ndarray:
    """``(S, 3)`` uint8 RGB colour of every prior state id.

    Args:
        states: The prior layout (:func:`sscp_plugin.core.prior_states.
            prior_states`).
        palette: Train-id palette (class ``c`` = row ``c``).

    Returns:
        np.ndarray: row ``s`` = colour of state ``s``.

    Examples:
        >>> from sscp_plugin.core.prior_states import prior_states
        >>> lut = prior_state_lut(prior_states(True, True))
        >>> lut.shape, tuple(lut[19]) == EMPTY_COLOR
        ((21, 3), True)
        >>> tuple(lut[20]) == UNKNOWN_COLOR
        True
    """
    pal = as_palette(palette)
    lut = np.zeros((states.num_states, 3), dtype=np.uint8)
    if states.semantic:
        if len(pal) < states.num_classes + 1:
            raise ValueError(f'the palette has {len(pal)} rows; the prior '
                             f'has {states.num_classes} classes')
        lut[:states.num_classes] = pal[1:states.num_classes + 1]
    else:
        lut[states.occupied] = OCCUPIED_COLOR
    if states.empty is not None:
        lut[states.empty] = EMPTY_COLOR
    lut[states.unknown] = UNKNOWN_COLOR
    return lut


def prior_colors(prior: np.ndarray,
                 states: PriorStates,
                 palette: Optional[Sequence] = None) -> np.ndarray:
    """RGB colour of every prior voxel (``prior`` holds state ids).

    Raises:
        ValueError: a state id outside ``0..S-1``.
    """
    prior = np.asarray(prior)
    if prior.size and (prior.min() < 0 or prior.max() >= states.num_states):
        raise ValueError(f'prior state ids span [{prior.min()}, '
                         f'{prior.max()}] but the layout has '
                         f'{states.num_states} states')
    return prior_state_lut(states, palette)[prior.astype(np.int64)]


def prior_state_names(
        states: PriorStates,
        class_names: Optional[Sequence[str]] = None) -> List[str]:
    """Name of every state; ``class_names`` are the C+1 train-id names
    (index 0 = empty) or the C class names."""
    if class_names is not None and states.semantic:
        names = list(class_names)
        if len(names) == states.num_classes + 1:
            names = names[1:]
        return states.names(names)
    return states.names()


def infer_prior_states(num_states: Optional[int],
                       num_classes: int = 19,
                       prior: Optional[np.ndarray] = None) -> PriorStates:
    """The prior layout from a sample's ``num_states`` metainfo.

    ``C + 2`` states → semantic layout (with visibility; the semantic-only
    variant shares it), 3 → visibility only, 2 → baseline. Without
    ``num_states`` the layout is guessed from the largest id in ``prior``
    (> 2: semantic, 2: visibility only, else baseline).

    Raises:
        ValueError: a ``num_states`` that no layout has.

    Examples:
        >>> infer_prior_states(21).semantic, infer_prior_states(3).empty
        (True, 1)
    """
    if num_states is None:
        top = int(np.asarray(prior).max(initial=0)) if prior is not None \
            else 0
        num_states = num_classes + 2 if top > 2 else (3 if top == 2 else 2)
    num_states = int(num_states)
    if num_states == num_classes + 2:
        return PriorStates(True, True, num_classes)
    if num_states == 3:
        return PriorStates(False, True, num_classes)
    if num_states == 2:
        return PriorStates(False, False, num_classes)
    raise ValueError(f'num_states={num_states} matches no prior layout for '
                     f'{num_classes} classes ({num_classes + 2}, 3 or 2)')


def height_colors(z: np.ndarray,
                  z_min: float,
                  z_max: float,
                  cmap: str = 'viridis') -> np.ndarray:
    """uint8 RGB of heights ``z`` through a matplotlib colour map.

    Heights are clipped to ``[z_min, z_max]``.
    """
    from matplotlib import colormaps
    z = np.asarray(z, dtype=np.float64)
    span = max(float(z_max) - float(z_min), 1e-6)
    t = np.clip((z - float(z_min)) / span, 0.0, 1.0)
    rgba = colormaps[cmap](t)
    return np.round(rgba[..., :3] * 255).astype(np.uint8)


def shade(colors: np.ndarray, factor) -> np.ndarray:
    """Multiply uint8 colours ``(..., 3)`` by ``factor`` (a scalar or an
    array of shape ``colors.shape[:-1]``), clipped to 0..255."""
    f = np.asarray(factor, dtype=np.float32)
    if f.ndim:
        f = f[..., None]
    out = np.asarray(colors, dtype=np.float32) * f
    return np.clip(np.round(out), 0, 255).astype(np.uint8)
