"""The prior stage of an SSC pipeline: one owner, configured by scalars.

A dataset config's ``prior`` dict (scalars, so config bases merge it)
expands here into the registered transforms ``LoadPseudoLabels`` ->
``RaycastVisibility`` (or ``RaycastVisibilityMultiFrame``) ->
``BuildPriorTensor``, optionally wrapped in ``CachedPriors``, then the
training flip the rays allow. :func:`dataset_pipeline` is the pipeline a
dataset config runs: ``pipeline`` + the stage + ``post_pipeline``
(configs/README.md, "Prior variants").
"""
import copy
from typing import Any, List, Mapping, Optional

__all__ = [
    'PRIOR_DEFAULTS', 'VISIBILITY_MODES', 'check_prior', 'prior_transforms',
    'flip_transforms', 'reads_pseudo_labels', 'dataset_pipeline',
    'runnable_dataset_cfg', 'without_stage'
]

#: Every key of a ``prior`` dict and its value when absent.
PRIOR_DEFAULTS = dict(
    semantic='label',  # LoadPseudoLabels(source=...); None: no semantics
    visibility='ours',  # RaycastVisibility(mode=...); None: no rays
    delta=0.2,  # marker spacing (m)
    margin=5,  # safety_margin (voxels); None: the transform's default
    coding=None,  # BuildPriorTensor(coding=...); None: its default
    multi_frame=None,  # dict(num_past=...): RaycastVisibilityMultiFrame
    flip=None,  # training flip: a ratio, 'release' or None (no flip)
    cache=None,  # dict(root=DIR, ...): CachedPriors around the priors
)
#: ``prior['visibility']`` values: the modes of ``RaycastVisibility``.
VISIBILITY_MODES = ('ours', 'oracle', 'denoised', 'release')


def check_prior(prior: Mapping) -> dict:
    """``prior`` with the defaults filled in.

    Raises:
        ValueError: an unknown key, visibility mode, flip or a multi-frame
            prior without ``visibility='ours'``.

    Examples:
        >>> check_prior(dict(semantic=None))['visibility']
        'ours'
    """
    unknown = sorted(set(prior) - set(PRIOR_DEFAULTS))
    if unknown:
        raise ValueError(f'prior: unknown key(s) {unknown}; the keys are '
                         f'{list(PRIOR_DEFAULTS)}')
    p = dict(PRIOR_DEFAULTS, **copy.deepcopy(dict(prior)))
    vis = p['visibility']
    if vis is not None and vis not in VISIBILITY_MODES:
        raise ValueError(f'prior: visibility must be one of '
                         f'{VISIBILITY_MODES} or None, got {vis!r}')
    if p['multi_frame'] is not None and vis != 'ours':
        raise ValueError("prior: multi_frame needs visibility='ours' (the "
                         f'multi-frame ray cast), got {vis!r}')
    flip = p['flip']
    if not (flip is None or flip == 'release'
            or isinstance(flip, (int, float)) and 0 <= flip <= 1):
        raise ValueError("prior: flip must be a ratio in [0, 1], 'release' "
                         f'or None, got {flip!r}')
    if p['cache'] is not None and not (isinstance(p['cache'], Mapping)
                                       and p['cache'].get('root')):
        raise ValueError('prior: cache must be dict(root=DIR, ...) or None, '
                         f'got {p["cache"]!r}')
    return p


def prior_transforms(prior: Mapping) -> List[dict]:
    """The transform configs of the priors (deterministic: cacheable).

    The rules live here: ``BuildPriorTensor`` votes semantics when there is
    a semantic source and marks visibility when there are rays.

    Examples:
        >>> [t['type'] for t in prior_transforms(dict(semantic=None))]
        ['RaycastVisibility', 'BuildPriorTensor']
    """
    p = check_prior(prior)
    steps = []
    if p['semantic'] is not None:
        steps.append(dict(type='LoadPseudoLabels', source=p['semantic']))
    if p['visibility'] is not None:
        rays = dict(type='RaycastVisibility', delta=p['delta'])
        if p['margin'] is not None:
            rays['safety_margin'] = p['margin']
        if p['multi_frame'] is not None:
            rays.update(type='RaycastVisibilityMultiFrame', **p['multi_frame'])
        else:
            rays['mode'] = p['visibility']
        steps.append(rays)
    build = dict(
        type='BuildPriorTensor',
        semantic=p['semantic'] is not None,
        visibility=p['visibility'] is not None)
    if p['coding'] is not None:
        build['coding'] = p['coding']
    steps.append(build)
    if p['cache'] is None:
        return steps
    cache = dict(p['cache'])
    keys = ('prior', 'num_states')  # cached or not: the same keys out
    if p['semantic'] is not None:
        keys += ('pts_semantic_mask', )
    if p['semantic'] == 'probs':
        keys += ('pts_semantic_prob', )
    keys += tuple(k for k in cache.pop('keys', ()) if k not in keys)
    return [
        dict(
            type='CachedPriors',
            cache_root=cache.pop('root'),
            transforms=steps,
            keys=keys,
            **cache)
    ]


def flip_transforms(prior: Mapping) -> List[dict]:
    """The training flip after the priors: y-flips only when there are rays
    (an x-flip would make them come from the far face), x and y without;
    ``'release'``: the SSC-Priors release's draw.

    Examples:
        >>> flip_transforms(dict(visibility=None, flip=0.5))[0]['flip_ratio_x']
        0.5
    """
    p = check_prior(prior)
    if p['flip'] is None:
        return []
    if p['flip'] == 'release':
        return [dict(type='RandomFlipSSC', flip_choices='release')]
    flip = dict(type='RandomFlipSSC', flip_ratio_y=p['flip'])
    if p['visibility'] is None:
        flip['flip_ratio_x'] = p['flip']
    return [flip]


def reads_pseudo_labels(prior: Optional[Mapping]) -> bool:
    """Whether the stage reads the segmentor's files (``pseudo_label_root``);
    True without a stage (a plain ``pipeline`` may)."""
    return prior is None or check_prior(prior)['semantic'] not in (None, 'gt')


def dataset_pipeline(dataset: Mapping) -> List[Any]:
    """The full pipeline of a dataset config, as the dataset builds it.

    Args:
        dataset: A dataset config with ``pipeline`` and, optionally,
            ``prior`` and ``post_pipeline``; dataset wrappers
            (``dataset=dict(...)``) are followed.

    Returns:
        list: ``pipeline`` + the prior stage + ``post_pipeline`` (copies).
    """
    while 'pipeline' not in dataset and 'prior' not in dataset and \
            isinstance(dataset.get('dataset'), Mapping):
        dataset = dataset['dataset']
    steps = list(dataset.get('pipeline') or ())
    prior = dataset.get('prior')
    if prior is not None:
        steps += prior_transforms(prior) + flip_transforms(prior)
    return steps + list(dataset.get('post_pipeline') or ())


def without_stage(dataset: Mapping, pipeline=()) -> dict:
    """``dataset`` running ``pipeline`` alone (no prior stage, nothing
    after, no memory cache): for tools that build a dataset for its data
    infos."""
    out = {
        k: v
        for k, v in dict(dataset).items()
        if k not in ('prior', 'post_pipeline', 'memory_cache')
    }
    if not reads_pseudo_labels(dataset.get('prior')):
        out['pseudo_label_root'] = None
    return dict(out, pipeline=list(pipeline))


def runnable_dataset_cfg(dataset: Mapping) -> dict:
    """``dataset`` with its stage expanded: one ``pipeline``, no ``prior`` /
    ``post_pipeline``, ``pseudo_label_root`` None when the stage reads none
    (what :class:`SemanticKittiSSCDataset` runs; the config snapshot's
    canonical form)."""
    if 'prior' not in dataset and 'post_pipeline' not in dataset:
        return dict(dataset)
    out = without_stage(dataset, dataset_pipeline(dataset))
    if 'memory_cache' in dataset:
        out['memory_cache'] = dataset['memory_cache']
    return out
