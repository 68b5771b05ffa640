"""What a checkpoint file holds, told by content, and the release's layout.

:func:`adapt_checkpoint` turns what a Runner is given into mmengine's
``{'state_dict', 'meta'}`` for the model at hand — converting the SSC-Priors
release's ``{'model', 'epoch', 'config'}`` — or refuses it in one line that
names the file (:class:`CheckpointMismatchError`). Also: the strict key and
shape check, the release's priors against a config's pipeline, and
:func:`convert_release_checkpoint` (``tools/convert_checkpoint.py``).
"""
import io
import os
import os.path as osp
import re
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import torch

from ..datasets.prior_stage import dataset_pipeline
from ..fileio import atomic_write_bytes, file_sha256
from ..models.semcity_ae import SemCityAE
from ..models.semcity_ae.release import (RELEASE_COMPATIBLE_SEMANTICS,
                                         RELEASE_MODEL_OPTIONS,
                                         RELEASE_SEMANTICS, RELEASE_VISIBILITY,
                                         check_release_model_config,
                                         looks_like_release_state_dict,
                                         release_to_semcity_state_dict)
from ..utils.checkpoint import CheckpointLoadError, load_torch_file

__all__ = [
    'CheckpointMismatchError', 'LAYOUTS', 'checkpoint_layout',
    'PipelinePriors', 'pipeline_priors', 'check_release_priors',
    'release_to_mmengine', 'adapt_checkpoint', 'check_state_dict_fits',
    'convert_release_checkpoint', 'RELEASE_META_KEY'
]

#: Layouts :func:`checkpoint_layout` tells apart.
LAYOUTS = ('mmengine', 'release', 'waffleiron', 'state_dict', 'unknown')
#: ``meta`` entry of a converted release checkpoint.
RELEASE_META_KEY = 'ssc_priors_release'
_RELEASE_KEYS = ('model', 'epoch', 'config')
# train.py's last.pt adds these; the weights do not depend on them
_RELEASE_TRAINING_KEYS = ('optimizer', 'scheduler', 'global_step', 'best_miou')
_RELEASE_CONFIG_KEYS = ('model', 'semantics', 'visibility')
_OPT_OUT = ('set checkpoint_strict = False in the config (or '
            '--no-strict-load) for a partial load')


class CheckpointMismatchError(CheckpointLoadError):
    """A readable checkpoint that does not fit the model or the config."""


def checkpoint_layout(obj: Any) -> str:
    """Which layout a loaded checkpoint object has (one of :data:`LAYOUTS`).

    Args:
        obj: What ``torch.load`` returned.

    Returns:
        ``'mmengine'`` (``state_dict`` entry), ``'waffleiron'`` (the
        official segmentor trainer's ``net``), ``'release'`` (SSC-Priors'
        ``model`` + ``config``, or ``model`` with the release network's
        names), ``'state_dict'`` (tensors only) or ``'unknown'``.

    Examples:
        >>> checkpoint_layout({'state_dict': {}, 'meta': {}})
        'mmengine'
        >>> checkpoint_layout({'w': torch.zeros(1)})
        'state_dict'
    """
    if not isinstance(obj, Mapping) or not obj:
        return 'unknown'
    if isinstance(obj.get('state_dict'), Mapping):
        return 'mmengine'
    if isinstance(obj.get('net'), Mapping):
        return 'waffleiron'
    model = obj.get('model')
    if isinstance(model, Mapping) and ('config' in obj or
                                       looks_like_release_state_dict(model)):
        return 'release'
    if all(isinstance(v, torch.Tensor) for v in obj.values()):
        return 'state_dict'
    return 'unknown'


def _keys_of(obj: Any) -> str:
    if isinstance(obj, Mapping):
        return f'a dict with keys {sorted(map(str, obj))[:8]}'
    return type(obj).__name__


# ------------------------------------------------------------------------ #
# the priors a config's pipeline builds
@dataclass
class PipelinePriors:
    """The prior steps of one pipeline, as the config writes them.

    Attributes:
        split: ``'train'``, ``'val'`` or ``'test'``.
        semantic: ``BuildPriorTensor(semantic=...)``.
        semantic_source: ``LoadPseudoLabels(source=...)`` (None: absent).
        visibility: ``BuildPriorTensor(visibility=...)``.
        visibility_mode: ``RaycastVisibility(mode=...)`` (None: absent).
        coding: ``BuildPriorTensor(coding=...)``.
    """
    split: str
    semantic: bool
    semantic_source: Optional[str]
    visibility: bool
    visibility_mode: Optional[str]
    coding: str


def _type_name(step: Mapping) -> str:
    kind = step.get('type')
    name = getattr(kind, '__name__', kind)
    return str(name).split('.')[-1]


def _steps(pipeline: Sequence) -> Iterator[Mapping]:
    """Every step dict, wrapped ones (``CachedPriors.transforms``) too."""
    for step in pipeline or ():
        if isinstance(step, Mapping):
            yield step
            yield from _steps(step.get('transforms') or ())


def _pipeline_of(dataset: Any) -> Optional[Sequence]:
    """The full pipeline of a dataset config (its prior stage expanded),
    through dataset wrappers."""
    while isinstance(dataset, Mapping):
        if dataset.get('pipeline') is not None or dataset.get(
                'prior') is not None:
            return dataset_pipeline(dataset)
        inner = dataset.get('dataset')
        if inner is None and dataset.get('datasets'):
            inner = dataset['datasets'][0]
        dataset = inner
    return None


def pipeline_priors(cfg: Mapping, split: str) -> Optional[PipelinePriors]:
    """The prior steps of ``cfg``'s ``{split}_dataloader`` pipeline.

    Args:
        cfg: A config (dict-like; dataloaders as dicts).
        split: ``'train'``, ``'val'`` or ``'test'``.

    Returns:
        :class:`PipelinePriors`, or None when the split has no dataloader
        config or its pipeline builds no prior.
    """
    loader = cfg.get(f'{split}_dataloader')
    if not isinstance(loader, Mapping):
        return None
    steps = list(_steps(_pipeline_of(loader.get('dataset'))))
    found = {}
    for step in steps:  # the last of each kind decides, as it runs last
        found[_type_name(step)] = step
    build = found.get('BuildPriorTensor')
    if build is None:
        return None
    labels = found.get('LoadPseudoLabels')
    vis = found.get('RaycastVisibility')
    return PipelinePriors(
        split=split,
        semantic=bool(build.get('semantic', True)),
        semantic_source=None if labels is None else labels.get(
            'source', 'label'),
        visibility=bool(build.get('visibility', True)),
        visibility_mode=None if vis is None else vis.get('mode', 'ours'),
        coding=build.get('coding', 'states'))


def check_release_priors(semantics: str, visibility: str,
                         priors: PipelinePriors, source: str) -> None:
    """Refuse a pipeline whose input differs from the release model's.

    ``semantics='none'`` needs ``BuildPriorTensor(semantic=False)``, the
    others ``semantic=True`` (the pseudo-label tree decides between
    WaffleIron and WaffleIron-TTA, as the release allows); ``'dense'`` needs
    ``RaycastVisibility(mode='release')`` and ``visibility=True``, ``'none'``
    ``visibility=False``; both need ``coding='release'``.

    Args:
        semantics: The checkpoint's ``config['semantics']``.
        visibility: The checkpoint's ``config['visibility']``.
        priors: What the config's pipeline builds.
        source: The file, for the message.

    Raises:
        CheckpointMismatchError: one line naming ``source``.
    """
    builds = f"the config's {priors.split} pipeline builds"
    if priors.coding != 'release':
        raise CheckpointMismatchError(
            f'{source}: trained on the release input coding (0 empty, 1..19 '
            f'classes, 20 unknown) but {builds} BuildPriorTensor(coding='
            f"{priors.coding!r}); use coding='release'")
    if semantics == 'none' and priors.semantic:
        raise CheckpointMismatchError(
            f"{source}: trained with semantics='none' but {builds} a "
            f'semantic prior (LoadPseudoLabels(source='
            f'{priors.semantic_source!r}), BuildPriorTensor(semantic=True))')
    if semantics != 'none' and not priors.semantic:
        allowed = RELEASE_COMPATIBLE_SEMANTICS.get(semantics, (semantics, ))
        raise CheckpointMismatchError(
            f'{source}: trained with semantics={semantics!r} but {builds} no '
            'semantic prior (BuildPriorTensor(semantic=False)); it takes '
            f'{" or ".join(map(repr, allowed))} labels')
    if visibility == 'dense':
        if not priors.visibility or priors.visibility_mode is None:
            raise CheckpointMismatchError(
                f"{source}: trained with visibility='dense' (release ray cast)"
                f' but {builds} no visibility prior')
        if priors.visibility_mode != 'release':
            raise CheckpointMismatchError(
                f"{source}: trained with visibility='dense' (release ray cast)"
                f' but {builds} visibility mode={priors.visibility_mode!r}')
    elif priors.visibility:
        raise CheckpointMismatchError(
            f"{source}: trained with visibility='none' but {builds} "
            f'visibility mode={priors.visibility_mode!r} '
            '(BuildPriorTensor(visibility=True))')


# ------------------------------------------------------------------------ #
# the release layout
def _read_release(obj: Mapping, source: str) -> dict:
    """Validate the release layout; its weights, epoch, config."""
    extra = sorted(
        set(map(str, obj)) - set(_RELEASE_KEYS) - set(_RELEASE_TRAINING_KEYS))
    if extra:
        raise CheckpointMismatchError(
            f'{source}: release layout with entries it never writes: {extra}')
    config = obj.get('config')
    if not isinstance(config, Mapping):
        raise CheckpointMismatchError(
            f"{source}: release weights without the 'config' entry "
            '(semantics, visibility, model); export it with the release\'s '
            'tools/export_checkpoint.py first')
    unknown = sorted(set(map(str, config)) - set(_RELEASE_CONFIG_KEYS))
    if unknown:
        raise CheckpointMismatchError(
            f'{source}: release config with unknown entries {unknown}')
    semantics, visibility = config.get('semantics'), config.get('visibility')
    if semantics not in RELEASE_SEMANTICS:
        raise CheckpointMismatchError(
            f'{source}: config semantics={semantics!r}, the release knows '
            f'{RELEASE_SEMANTICS}')
    if visibility not in RELEASE_VISIBILITY:
        raise CheckpointMismatchError(
            f'{source}: config visibility={visibility!r}, the release knows '
            f'{RELEASE_VISIBILITY}')
    model_cfg = config.get('model')
    if model_cfg is not None and not isinstance(model_cfg, Mapping):
        raise CheckpointMismatchError(
            f'{source}: config.model must be a dict, got '
            f'{type(model_cfg).__name__}')
    state = obj['model']
    bad = [k for k, v in state.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise CheckpointMismatchError(
            f"{source}: 'model' entries that are not tensors: {bad[:4]}")
    epoch = obj.get('epoch')
    if epoch is not None and (isinstance(epoch, bool)
                              or not isinstance(epoch, (int, np.integer))):
        raise CheckpointMismatchError(
            f'{source}: epoch must be an int or None, got {epoch!r}')
    return dict(
        state_dict=state,
        epoch=None if epoch is None else int(epoch),
        semantics=semantics,
        visibility=visibility,
        model_config=dict(model_cfg or {}))


def release_to_mmengine(obj: Mapping,
                        model: torch.nn.Module,
                        source: str,
                        source_sha256: Optional[str] = None,
                        strict: bool = True) -> dict:
    """A release checkpoint as an mmengine checkpoint of ``model``.

    Args:
        obj: The loaded release file.
        model: The :class:`SemCityAE` it is for.
        source: The file, for the messages (its base name goes to meta).
        source_sha256: The file's sha256, recorded in ``meta``.
        strict: Check the model options and rename strictly (see
            :func:`~sscp_plugin.models.semcity_ae.release.
            release_to_semcity_state_dict`).

    Returns:
        ``dict(state_dict=..., meta={RELEASE_META_KEY: dict(epoch,
        semantics, visibility, model_config, source, source_sha256)})``.

    Raises:
        CheckpointMismatchError: one line naming ``source``.
    """
    info = _read_release(obj, source)
    if not isinstance(model, SemCityAE):
        raise CheckpointMismatchError(
            f'{source}: an SSC-Priors release checkpoint (SemCity-AE weights)'
            f' cannot load into {type(model).__name__}')
    try:
        if strict:
            check_release_model_config(info['model_config'], model, source)
        state = release_to_semcity_state_dict(info['state_dict'], model,
                                              source, strict)
    except ValueError as e:
        raise CheckpointMismatchError(str(e)) from e
    meta = {
        k: info[k]
        for k in ('epoch', 'semantics', 'visibility', 'model_config')
    }
    meta.update(source=osp.basename(source), source_sha256=source_sha256)
    return dict(state_dict=state, meta={RELEASE_META_KEY: meta})


# ------------------------------------------------------------------------ #
def _is_waffleiron(model: torch.nn.Module) -> bool:
    from ..models.waffleiron import WaffleIronSegmentor
    return isinstance(model, WaffleIronSegmentor)


def _no_resume(source: str, what: str) -> CheckpointMismatchError:
    return CheckpointMismatchError(
        f'{source}: cannot resume from {what}: it holds weights only, not a '
        "Runner's training state (meta, message_hub, optimizer); start from "
        f"its weights with load_from='{source}' instead")


def adapt_checkpoint(checkpoint: Any,
                     model: torch.nn.Module,
                     source: str,
                     strict: bool = True,
                     resuming: bool = False) -> Tuple[dict, Optional[dict]]:
    """Turn a loaded checkpoint into mmengine's layout for ``model``.

    Args:
        checkpoint: The loaded object.
        model: The (unwrapped) model it is loaded into.
        source: The file, for the messages.
        strict: Strict release conversion (see :func:`release_to_mmengine`).
        resuming: Refuse what cannot resume a Runner (no ``meta`` /
            ``message_hub``).

    Returns:
        ``(checkpoint, release_meta)``: a dict mmengine loads, and the
        release's ``meta`` entry (None for other checkpoints).

    Raises:
        CheckpointMismatchError: the layout cannot fit ``model``; one line
            naming ``source``.
    """
    layout = checkpoint_layout(checkpoint)
    name = type(model).__name__
    if layout == 'waffleiron':
        if not _is_waffleiron(model):
            raise CheckpointMismatchError(
                f"{source}: a WaffleIron checkpoint ({{'net': ...}}, segmentor"
                f' weights), not weights of {name}')
        if resuming:
            raise _no_resume(source, 'an official WaffleIron checkpoint')
        return dict(state_dict=checkpoint['net'], meta={}), None
    if layout == 'release':
        if resuming:
            raise _no_resume(source, 'an SSC-Priors release checkpoint')
        converted = release_to_mmengine(checkpoint, model, source, None,
                                        strict)
        return converted, converted['meta'][RELEASE_META_KEY]
    if layout == 'unknown':
        raise CheckpointMismatchError(
            f'{source}: not a model checkpoint: expected an mmengine '
            "{'state_dict', 'meta'}, the release's {'model', 'epoch', "
            f"'config'}} or a bare state dict, got {_keys_of(checkpoint)}")
    if layout == 'state_dict':
        if looks_like_release_state_dict(checkpoint):
            raise CheckpointMismatchError(
                f'{source}: the release network\'s weights without its '
                "'config' (semantics, visibility); export them with the "
                "release's tools/export_checkpoint.py first")
        if resuming:
            raise _no_resume(source, 'a bare state dict')
        return dict(state_dict=checkpoint), None
    meta = checkpoint.get('meta')
    release = meta.get(RELEASE_META_KEY) if isinstance(meta, Mapping) else None
    if resuming and (not isinstance(meta, Mapping) or 'iter' not in meta
                     or 'message_hub' not in checkpoint):
        what = ('a converted release checkpoint'
                if release is not None else 'this checkpoint')
        raise _no_resume(source, what)
    if release is not None and strict:
        try:
            check_release_model_config(
                release.get('model_config'), model, source)
        except ValueError as e:
            raise CheckpointMismatchError(str(e)) from e
    return checkpoint, release


def _revised(state_dict: Mapping, revise_keys: Sequence) -> dict:
    out = dict(state_dict)
    for pattern, repl in revise_keys:
        out = {re.sub(pattern, repl, k): v for k, v in out.items()}
    return out


def _few(names: Sequence[str], limit: int = 3) -> str:
    more = ', ...' if len(names) > limit else ''
    return ', '.join(names[:limit]) + more


def check_state_dict_fits(
    model: torch.nn.Module,
    state_dict: Mapping,
    source: str,
    revise_keys: Sequence = ((r'^module\.', ''), )) -> None:
    """Strict load check: the same keys as ``model``, the same shapes.

    mmengine's strict load raises on rank 0 only and in many lines; this
    raises on every rank in one line. BatchNorm ``num_batches_tracked``
    missing from the file is allowed (as mmengine does).

    Args:
        model: The (unwrapped) model.
        state_dict: The checkpoint's state dict.
        source: The file, for the message.
        revise_keys: mmengine's key rewrites, applied first.

    Raises:
        CheckpointMismatchError: keys or shapes differ.
    """
    state = _revised(state_dict, revise_keys)
    own = model.state_dict()
    missing = [
        k for k in own
        if k not in state and not k.endswith('num_batches_tracked')
    ]
    extra = [k for k in state if k not in own]
    shapes = [
        f'{k} {tuple(state[k].shape)} vs {tuple(own[k].shape)}' for k in own
        if k in state and hasattr(state[k], 'shape')
        and tuple(state[k].shape) != tuple(own[k].shape)
    ]
    if not (missing or extra or shapes):
        return
    name = type(model).__name__
    parts = []
    if missing:
        parts.append(f'{len(missing)} of its keys missing ({_few(missing)})')
    if extra:
        parts.append(f'{len(extra)} unexpected ({_few(extra)})')
    if shapes:
        parts.append(f'{len(shapes)} of other shape ({_few(shapes, 2)})')
    shared = len(set(own) & set(state))
    hint = (f'none of its {len(state)} keys belongs to {name} (another '
            "model's checkpoint?); " if shared == 0 else '')
    raise CheckpointMismatchError(
        f'{source}: does not fit {name}: {", ".join(parts)}; {hint}{_OPT_OUT}')


# ------------------------------------------------------------------------ #
def _first_priors(cfg: Mapping) -> Optional[PipelinePriors]:
    for split in ('test', 'val'):
        priors = pipeline_priors(cfg, split)
        if priors is not None:
            return priors
    return None


def convert_release_checkpoint(src: str,
                               dst: str,
                               config: Union[None, str,
                                             Mapping] = None) -> dict:
    """Convert a released ``.pt`` into an mmengine checkpoint of SemCityAE.

    Strict: the layout, the release's ``config['model']`` against the
    model's options, every key once, every shape; with ``config``, also its
    test (or val) pipeline's priors against the release's semantics and
    visibility. Written atomically (temp file + rename).

    Args:
        src: The release file (``{'model', 'epoch', 'config', ...}``),
            loaded with ``weights_only=True``.
        dst: Output path.
        config: A config path or dict whose ``model`` is the target; None =
            ``SemCityAE(**RELEASE_MODEL_OPTIONS)``.

    Returns:
        The written ``meta`` (``meta[RELEASE_META_KEY]``: epoch, semantics,
        visibility, model_config, source, source_sha256).

    Raises:
        CheckpointLoadError: unreadable ``src`` or anything that does not
            fit; one line naming ``src``.
    """
    from mmengine.config import Config

    from ..registry import MODELS, build_in_scope
    src = osp.expanduser(os.fspath(src))
    try:
        obj = load_torch_file(src, map_location='cpu', weights_only=True)
    except FileNotFoundError as e:
        raise CheckpointLoadError(str(e)) from e
    layout = checkpoint_layout(obj)
    if layout != 'release':
        raise CheckpointMismatchError(
            f'{src}: not an SSC-Priors release checkpoint ({layout} layout: '
            f"{_keys_of(obj)}); expected {{'model', 'epoch', 'config'}}")
    cfg = None
    if config is None:
        model = SemCityAE(**RELEASE_MODEL_OPTIONS)
    else:
        cfg = Config.fromfile(config) if isinstance(config,
                                                    (str,
                                                     os.PathLike)) else config
        model = build_in_scope(MODELS, dict(cfg['model']))
    converted = release_to_mmengine(obj, model, src, file_sha256(src))
    model.load_state_dict(converted['state_dict'], strict=True)
    release = converted['meta'][RELEASE_META_KEY]
    if cfg is not None:
        priors = _first_priors(cfg)
        if priors is not None:
            check_release_priors(release['semantics'], release['visibility'],
                                 priors, src)
    buffer = io.BytesIO()
    torch.save(converted, buffer)
    atomic_write_bytes(osp.expanduser(os.fspath(dst)), buffer.getvalue())
    return converted['meta']
