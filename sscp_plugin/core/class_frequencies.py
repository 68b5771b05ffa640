"""SemanticKITTI SSC voxel class frequencies and the backbones' class weights.

Two published count tables of the 20 SSC classes (0 = empty, 1..19 = car ..
traffic-sign, the order of :data:`~sscp_plugin.core.label_map.SEMANTIC_KITTI`)
and their weight formulas: :data:`LMSCNET_FREQUENCIES` (LMSCNet / SSA-SC
``data/SemanticKITTI.py``) with :func:`log_inverse_weights`, and
:data:`JS3C_FREQUENCIES` (JS3C-Net / SemCity / EditSSC) with
:func:`cube_root_inverse_weights`; :data:`JS3C_SEG_FREQUENCIES` is JS3C-Net's
per-point count. Weights for other data:
docs/semantickitti.md#class-weights-for-other-data.
"""
from typing import Mapping, Optional, Sequence, Union

import numpy as np

__all__ = [
    'LMSCNET_FREQUENCIES', 'JS3C_FREQUENCIES', 'JS3C_SEG_FREQUENCIES',
    'log_inverse_weights', 'cube_root_inverse_weights', 'class_weights',
    'weights_from_counts', 'WEIGHT_SCHEMES'
]

#: LMSCNet / SSA-SC train-split voxel counts, index 0..19 (empty .. sign).
LMSCNET_FREQUENCIES = np.array([
    5.41773033e9, 1.57835390e7, 1.25136e5, 1.18809e5, 6.46799e5, 8.21951e5,
    2.62978e5, 2.83696e5, 2.04750e5, 6.16887030e7, 4.502961e6, 4.488365e7,
    2.269923e6, 5.68402180e7, 1.57196520e7, 1.58442623e8, 2.061623e6,
    3.69705220e7, 1.151988e6, 3.34146e5
],
                               dtype=np.float64)
LMSCNET_FREQUENCIES.flags.writeable = False

#: JS3C-Net / SemCity ``complt_num_per_class`` (only ``empty`` differs).
JS3C_FREQUENCIES = np.array([
    7632350044, 15783539, 125136, 118809, 646799, 821951, 262978, 283696,
    204750, 61688703, 4502961, 44883650, 2269923, 56840218, 15719652,
    158442623, 2061623, 36970522, 1151988, 334146
],
                            dtype=np.float64)
JS3C_FREQUENCIES.flags.writeable = False

#: JS3C-Net ``seg_num_per_class``: per-point counts of car .. traffic-sign.
JS3C_SEG_FREQUENCIES = np.array([
    55437630, 320797, 541736, 2578735, 3274484, 552662, 184064, 78858,
    240942562, 17294618, 170599734, 6369672, 230413074, 101130274, 476491114,
    9833174, 129609852, 4506626, 1168181
],
                                dtype=np.float64)
JS3C_SEG_FREQUENCIES.flags.writeable = False


def _as_frequencies(frequencies: Sequence[float], name: str) -> np.ndarray:
    freqs = np.asarray(frequencies, dtype=np.float64)
    if freqs.ndim != 1 or freqs.size == 0:
        raise ValueError(f'{name}: frequencies must be a non-empty 1-D '
                         f'sequence, got shape {freqs.shape}')
    if not np.all(np.isfinite(freqs)) or np.any(freqs <= 0):
        raise ValueError(f'{name}: frequencies must be finite and > 0, got '
                         f'{freqs.tolist()}')
    return freqs


def log_inverse_weights(frequencies: Sequence[float] = LMSCNET_FREQUENCIES,
                        eps: float = 1e-3) -> np.ndarray:
    """LMSCNet's class weights ``1 / ln(f + eps)``.

    Args:
        frequencies: Per-class voxel counts (raw counts, not normalised: the
            formula is not scale invariant). Defaults to
            :data:`LMSCNET_FREQUENCIES`.
        eps: The additive constant of the original (0.001).

    Returns:
        float64 array, one weight per class.

    Examples:
        >>> w = log_inverse_weights()
        >>> w.shape, round(float(w[0]), 4), round(float(w[9]), 4)
        ((20,), 0.0446, 0.0557)
    """
    freqs = _as_frequencies(frequencies, 'log_inverse_weights')
    if np.any(freqs + eps <= 1):
        raise ValueError('log_inverse_weights: every count must be > 1 - eps '
                         '(ln(f + eps) must be positive); pass raw voxel '
                         'counts, not normalised frequencies')
    return 1.0 / np.log(freqs + eps)


def cube_root_inverse_weights(frequencies: Sequence[float] = JS3C_FREQUENCIES,
                              power: float = 1.0 / 3.0) -> np.ndarray:
    """JS3C-Net / SemCity class weights ``(max f / f) ** power``.

    The most frequent class (``empty``) gets weight 1. The formula is scale
    invariant, so counts and normalised frequencies give the same weights.

    Args:
        frequencies: Per-class counts; defaults to :data:`JS3C_FREQUENCIES`.
        power: Exponent (1/3 in JS3C-Net and SemCity).

    Returns:
        float64 array, one weight per class.

    Examples:
        >>> w = cube_root_inverse_weights()
        >>> float(w[0]), round(float(w[1]), 3), round(float(w[2]), 3)
        (1.0, 7.849, 39.363)
    """
    freqs = _as_frequencies(frequencies, 'cube_root_inverse_weights')
    return np.power(freqs.max() / freqs, power)


#: Weight formulas of :func:`weights_from_counts`.
WEIGHT_SCHEMES = ('cube_root', 'log_inverse')


def weights_from_counts(counts: Sequence[float],
                        scheme: str = 'cube_root',
                        power: float = 1.0 / 3.0,
                        eps: float = 1e-3) -> np.ndarray:
    """Class weights from a dataset's own voxel counts.

    The published weights derive from SemanticKITTI's train-split counts;
    other data (SSCBench, the demo, your own) has other frequencies, so a
    rare class there may get a small weight. ``tools/class_frequencies.py``
    counts a config's training split. Classes with a count of 0 never occur
    as targets; they get the largest weight of the others (any value would
    do for the loss, a finite one keeps the weight vector valid).

    Args:
        counts: Per-class voxel counts (index 0 = empty), >= 0, some > 0.
        scheme: ``'cube_root'`` (``(max f / f) ** power``, JS3C-Net /
            SemCity) or ``'log_inverse'`` (``1 / ln(f + eps)``, LMSCNet;
            raw counts, every non-zero count > 1).
        power: Exponent of ``'cube_root'``.
        eps: Constant of ``'log_inverse'``.

    Returns:
        float64 array, one weight per class.

    Examples:
        >>> w = weights_from_counts([8000, 1000, 0, 8])
        >>> [round(float(v), 3) for v in w]
        [1.0, 2.0, 10.0, 10.0]
    """
    freqs = np.asarray(counts, dtype=np.float64)
    if freqs.ndim != 1 or freqs.size == 0 or not np.all(np.isfinite(freqs)) \
            or np.any(freqs < 0) or not np.any(freqs > 0):
        raise ValueError('weights_from_counts: counts must be a 1-D sequence '
                         'of finite numbers >= 0 with at least one > 0, got '
                         f'{freqs.tolist()}')
    present = freqs > 0
    if scheme == 'cube_root':
        weights = cube_root_inverse_weights(freqs[present], power)
    elif scheme == 'log_inverse':
        weights = log_inverse_weights(freqs[present], eps)
    else:
        raise ValueError(f'weights_from_counts: unknown scheme {scheme!r}; '
                         f'use one of {WEIGHT_SCHEMES}')
    out = np.full(freqs.shape, weights.max())
    out[present] = weights
    return out


_NAMED = {
    'lmscnet': lambda: log_inverse_weights(LMSCNET_FREQUENCIES),
    'ssasc': lambda: log_inverse_weights(LMSCNET_FREQUENCIES),
    'js3c': lambda: cube_root_inverse_weights(JS3C_FREQUENCIES),
    'semcity': lambda: cube_root_inverse_weights(JS3C_FREQUENCIES),
}


def class_weights(spec: Union[None, str, Sequence[float], Mapping],
                  num_classes: int = 20) -> Optional[np.ndarray]:
    """Resolve a config's ``class_weights`` option to an array (or None).

    Args:
        spec: ``None`` (unweighted), a name (``'lmscnet'`` / ``'ssasc'`` →
            :func:`log_inverse_weights`; ``'js3c'`` / ``'semcity'`` →
            :func:`cube_root_inverse_weights`), explicit per-class weights,
            or ``dict(counts=[...], scheme='cube_root' | 'log_inverse')``
            (optionally ``power`` / ``eps``): the weights of a dataset's own
            voxel counts (:func:`weights_from_counts`; the counts come from
            ``tools/class_frequencies.py``).
        num_classes: Expected number of weights.

    Returns:
        float64 array of ``num_classes`` weights, or None.

    Examples:
        >>> class_weights('semcity').shape
        (20,)
        >>> class_weights(None) is None
        True
        >>> class_weights(dict(counts=[8, 1], scheme='cube_root'), 2)
        array([1., 2.])
    """
    if spec is None:
        return None
    if isinstance(spec, Mapping):
        unknown = sorted(set(spec) - {'counts', 'scheme', 'power', 'eps'})
        if unknown or 'counts' not in spec:
            raise ValueError(
                'class_weights: a dict needs `counts` (per-class voxel counts '
                'of the training split, see tools/class_frequencies.py) and '
                "may set `scheme` ('cube_root' | 'log_inverse'), `power`, "
                f'`eps`; got keys {sorted(spec)}')
        weights = weights_from_counts(spec['counts'],
                                      spec.get('scheme', 'cube_root'),
                                      spec.get('power', 1.0 / 3.0),
                                      spec.get('eps', 1e-3))
    elif isinstance(spec, str):
        key = spec.lower()
        if key not in _NAMED:
            raise ValueError(f'class_weights: unknown name {spec!r}; use one '
                             f'of {sorted(_NAMED)}, a list of '
                             f'{num_classes} numbers or None')
        weights = _NAMED[key]()
    else:
        weights = np.asarray(spec, dtype=np.float64)
    if weights.shape != (num_classes, ):
        raise ValueError(f'class_weights: expected {num_classes} weights, got '
                         f'shape {weights.shape}')
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError('class_weights: weights must be finite and >= 0')
    return weights
