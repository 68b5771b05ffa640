"""The SSC-Priors release's SemCity-AE (astra-vision/SSC-Priors @ a6690b3).

Facts of the released code as data, written from reading it: the network's
options (``RELEASE_MODEL_CONFIG``), the :class:`SemCityAE` options that
build the same network and training recipe (``RELEASE_MODEL_OPTIONS``), its
CE class weights, its training queries (:func:`sample_release_queries`) and
the renaming of its state dict into ours
(:func:`release_to_semcity_state_dict`, strict).
"""
import re
from collections import OrderedDict
from typing import Mapping, Optional, Tuple

import numpy as np
import torch

__all__ = [
    'RELEASE_MODEL_CONFIG', 'RELEASE_MODEL_OPTIONS', 'RELEASE_SEMANTICS',
    'RELEASE_VISIBILITY', 'RELEASE_COMPATIBLE_SEMANTICS',
    'RELEASE_CLASS_VOXEL_COUNTS', 'RELEASE_EMPTY_CLASS_WEIGHT',
    'RELEASE_MAX_QUERIES', 'release_class_weights', 'sample_release_queries',
    'release_to_semcity_state_dict', 'check_release_model_config',
    'looks_like_release_state_dict'
]

#: ``common.MODEL_CONFIG``: the options of ``AutoEncoderGroupSkip`` that
#: every released checkpoint stores under ``config['model']``; a key missing
#: there takes this (constructor default) value.
RELEASE_MODEL_CONFIG = dict(
    num_class=20,
    geo_feat_channels=16,
    feat_channel_up=64,
    mlp_hidden_channels=256,
    mlp_hidden_layers=4,
    padding_mode='replicate',
    z_down=False,
    pos=True)

#: Semantic priors of the release (``priors.SEMANTICS``) and visibility
#: priors (``priors.VISIBILITY``); 'dense' is its ray cast without a safety
#: volume (``RaycastVisibility(mode='release')`` here).
RELEASE_SEMANTICS = ('none', 'waffleiron', 'waffleiron_tta')
RELEASE_VISIBILITY = ('none', 'dense')
#: Trained with → may be evaluated with (``common.COMPATIBLE_SEMANTICS``;
#: 'waffleiron_tta' only ever appears at evaluation).
RELEASE_COMPATIBLE_SEMANTICS = {
    'none': ('none', ),
    'waffleiron': ('waffleiron', 'waffleiron_tta'),
    'waffleiron_tta': ('waffleiron_tta', ),
}

#: ``train.py``'s voxel counts per class (0 = empty) over its training set.
RELEASE_CLASS_VOXEL_COUNTS = np.array([
    5417730211, 15783539, 125136, 118809, 646799, 821951, 262978, 283696,
    204750, 61688703, 4502961, 44883650, 2269923, 56840218, 15719652,
    158442623, 2061623, 36970523, 1151988, 334146
],
                                      dtype=np.float64)
RELEASE_CLASS_VOXEL_COUNTS.flags.writeable = False
#: The CE weight the release gives the empty class instead of its formula's.
RELEASE_EMPTY_CLASS_WEIGHT = 7.0
#: Training queries per frame (``data/query.py``'s ``max_points``).
RELEASE_MAX_QUERIES = 400_000

#: :class:`SemCityAE` options of the released network and training recipe
#: (``num_states=21``: the release coding's 0 empty, 1..19, 20 = its 255,
#: for all four inputs, vanilla included).
RELEASE_MODEL_OPTIONS = dict(
    num_states=21,
    num_classes=20,
    feat_channels=16,
    up_channels=64,
    mlp_hidden=256,
    mlp_layers=4,
    pos_freqs=6,
    padding_mode='replicate',
    scene_head=True,
    query_coords='release',
    train_queries='release',
    num_train_queries=RELEASE_MAX_QUERIES,
    class_weights='ssc_priors_release',
    ce_weight=1.0,
    lovasz_weight=1.0,
    lovasz_unqueried_as_empty=True)


def release_class_weights() -> np.ndarray:
    """The release's CE weights: ``(max f / f)^(1/3)``, empty set to 7.

    Computed with ``train.py``'s operations (normalised counts first, float64)
    so that the float32 cast equals its tensor.

    Returns:
        float64 ``[20]``.

    Examples:
        >>> w = release_class_weights()
        >>> float(w[0]), round(float(w[2]), 3)
        (7.0, 35.114)
    """
    freqs = RELEASE_CLASS_VOXEL_COUNTS / RELEASE_CLASS_VOXEL_COUNTS.sum()
    weights = np.power(freqs.max() / freqs, 1 / 3.0)
    weights[0] = RELEASE_EMPTY_CLASS_WEIGHT
    return weights


def _shuffled(rows: torch.Tensor,
              generator: Optional[torch.Generator]) -> torch.Tensor:
    """``rows`` in the order of one CPU ``randperm`` of their count."""
    perm = torch.randperm(rows.shape[0], generator=generator)
    return rows[perm.to(rows.device)]


def sample_release_queries(
    target: torch.Tensor,
    max_queries: Optional[int] = RELEASE_MAX_QUERIES,
    num_classes: int = 20,
    ignore_index: int = 255,
    generator: Optional[torch.Generator] = None
) -> Tuple[torch.Tensor, torch.Tensor, int]:
    """The release's training queries of one target grid, same RNG draws.

    Every class voxel (labels ``1..num_classes-1``) in a random order, then
    a random subset of the empty voxels filling up to ``max_queries``, then
    every ``ignore_index`` voxel in a random order (the losses skip them,
    but they count as queried). Three CPU ``torch.randperm`` calls in this
    order — the global RNG when ``generator`` is None — as the release's
    data loader makes them, so after the same ``torch.manual_seed`` the
    queries are the same. The voxels are distinct.

    Args:
        target: uint8 ``[X, Y, Z]`` labels (0 empty, 1..19, 255 ignore).
        max_queries: Cap on class + empty queries (400,000); None = every
            empty voxel too. Class voxels beyond the cap are all kept.
        num_classes: Number of classes.
        ignore_index: The ignore label.
        generator: A CPU generator, or None for torch's global RNG.

    Returns:
        ``(coords long [N, 3], labels long [N], N)`` on ``target``'s device.

    Examples:
        >>> t = torch.zeros(4, 4, 2, dtype=torch.uint8); t[1, 2, 0] = 7
        >>> t[3, 3, 1] = 255
        >>> c, l, n = sample_release_queries(t, 5)
        >>> n, c[0].tolist(), l[0].item(), l[-1].item()
        (6, [1, 2, 0], 7, 255)
    """
    if target.dim() != 3:
        raise ValueError('sample_release_queries: target must be [X, Y, Z], '
                         f'got {tuple(target.shape)}')
    if max_queries is not None and int(max_queries) < 1:
        raise ValueError('sample_release_queries: max_queries must be >= 1 '
                         f'or None, got {max_queries}')
    labels = target.long()
    bad = (labels >= num_classes) & (labels != ignore_index)
    if bool(bad.any()):
        raise ValueError('sample_release_queries: target holds labels '
                         f'{torch.unique(labels[bad]).tolist()} (valid: 0..'
                         f'{num_classes - 1} and {ignore_index})')
    occupied = _shuffled(
        torch.nonzero((labels > 0) & (labels < num_classes)), generator)
    parts = [occupied]
    room = (labels.numel()
            if max_queries is None else int(max_queries)) - len(occupied)
    if room > 0:
        empty = torch.nonzero(labels == 0)
        perm = torch.randperm(empty.shape[0], generator=generator)[:room]
        parts.append(empty[perm.to(empty.device)])
    parts.append(_shuffled(torch.nonzero(labels == ignore_index), generator))
    coords = torch.cat(parts)
    x, y, z = coords.unbind(1)
    return coords, labels[x, y, z], int(coords.shape[0])


# official prefix → ours; every official key must match exactly one rule
_KEY_RULES = (
    (r'embedding\.', 'backbone.encoder.embedding.'),
    (r'geo_encoder\.conv0\.', 'backbone.encoder.conv_in.'),
    (r'geo_encoder\.convblock1\.([03])\.',
     r'backbone.encoder.block1.body.\1.'),
    (r'geo_encoder\.downsample\.0\.', 'backbone.encoder.down.0.'),
    (r'geo_encoder\.convblock2\.([03])\.',
     r'backbone.encoder.block2.body.\1.'),
    (r'geo_encoder\.scene_head\.', 'backbone.encoder.scene_head.'),
    (r'geo_convs\.in_layers\.0\.', 'backbone.plane_block.conv1.'),
    (r'geo_convs\.norm_xy\.', 'backbone.plane_block.norms.0.'),
    (r'geo_convs\.norm_xz\.', 'backbone.plane_block.norms.1.'),
    (r'geo_convs\.norm_yz\.', 'backbone.plane_block.norms.2.'),
    (r'geo_convs\.out_layers\.1\.', 'backbone.plane_block.conv2.'),
    (r'geo_convs\.shortcut\.', 'backbone.plane_block.shortcut.'),
    (r'geo_decoder\.first_layers\.(\d+)\.', r'backbone.mlp.first.\1.'),
    (r'geo_decoder\.second_layers\.(\d+)\.', r'backbone.mlp.second.\1.'),
)
_KEY_PATTERNS = tuple((re.compile(p), r) for p, r in _KEY_RULES)
_SCENE_HEAD = 'geo_encoder.scene_head.'


def _rename(key: str) -> Optional[str]:
    """Our name of the official key ``key``, or None."""
    for pattern, repl in _KEY_PATTERNS:
        m = pattern.match(key)
        if m and key[m.end():] in ('weight', 'bias'):
            return m.expand(repl) + key[m.end():]
    return None


def looks_like_release_state_dict(state_dict: Mapping) -> bool:
    """Whether a state dict carries the release network's key names."""
    return any(
        isinstance(k, str) and k.startswith(('geo_encoder.', 'geo_convs.',
                                             'geo_decoder.'))
        for k in state_dict)


def _listed(names, limit: int = 4) -> str:
    names = list(names)
    more = f', ... ({len(names)} in all)' if len(names) > limit else ''
    return ', '.join(map(str, names[:limit])) + more


def release_to_semcity_state_dict(state_dict: Mapping[str, torch.Tensor],
                                  model: torch.nn.Module,
                                  source: str = 'release state dict',
                                  strict: bool = True) -> OrderedDict:
    """Rename the release's ``AutoEncoderGroupSkip`` weights for ``model``.

    Args:
        state_dict: The release's ``checkpoint['model']``.
        model: The :class:`SemCityAE` to fill (its keys and shapes are the
            target).
        source: Name of the file, for the messages.
        strict: Every official key used exactly once, every key of ``model``
            filled, equal shapes. False only renames what it knows (a
            partial load; mmengine then reports what is left).

    Returns:
        Our state dict (same tensors, our names, ``model``'s key order
        first).

    Raises:
        ValueError: one line naming ``source`` and what does not fit.
    """
    own = model.state_dict()
    renamed, unknown = OrderedDict(), []
    for key, value in state_dict.items():
        ours = _rename(key) if isinstance(key, str) else None
        if ours is None:
            unknown.append(key)
        elif ours in renamed:  # two official names for one of ours
            raise ValueError(f'{source}: official keys map twice onto {ours}')
        else:
            renamed[ours] = value
    if not strict:
        return renamed
    if unknown:
        raise ValueError(f'{source}: keys the release network does not have: '
                         f'{_listed(unknown)}')
    has_head = getattr(model.backbone.encoder, 'scene_head', None) is not None
    if has_head and not any(k.startswith(_SCENE_HEAD) for k in state_dict):
        raise ValueError(
            f'{source}: no {_SCENE_HEAD}* weights: not the released network '
            '(its encoder ends with scene_head); the model expects them')
    if not has_head and any(k.startswith(_SCENE_HEAD) for k in state_dict):
        raise ValueError(
            f'{source}: holds the release encoder\'s {_SCENE_HEAD}* but the '
            'model is built without it; build SemCityAE with '
            'scene_head=True (RELEASE_MODEL_OPTIONS)')
    missing = [k for k in own if k not in renamed]
    extra = [k for k in renamed if k not in own]
    shapes = [
        f'{k} {tuple(renamed[k].shape)} vs model {tuple(own[k].shape)}'
        for k in own if k in renamed and renamed[k].shape != own[k].shape
    ]
    problems = []
    if missing:
        problems.append(f'missing {_listed(missing)}')
    if extra:
        problems.append(f'not in the model {_listed(extra)}')
    if shapes:
        problems.append(f'shapes differ: {_listed(shapes, 2)}')
    if problems:
        raise ValueError(f'{source}: the release weights do not fit the '
                         f'model: {"; ".join(problems)}')
    return OrderedDict((k, renamed[k]) for k in own)


def check_release_model_config(release_cfg: Optional[Mapping],
                               model: torch.nn.Module,
                               source: str = 'release checkpoint') -> None:
    """Refuse a release ``config['model']`` that ``model`` does not build.

    Args:
        release_cfg: The checkpoint's ``config['model']`` (None = the
            release's defaults).
        model: A :class:`SemCityAE`.
        source: Name of the file, for the message.

    Raises:
        ValueError: one line naming ``source``, the option, both values.
    """
    cfg = dict(RELEASE_MODEL_CONFIG)
    unknown = sorted(set(release_cfg or {}) - set(cfg))
    if unknown:
        raise ValueError(f'{source}: config.model has options this converter '
                         f'does not know: {unknown}')
    cfg.update(release_cfg or {})
    net = model.backbone
    encoder = net.encoder
    mlp_layers = len(net.mlp.first) // 2 + len(net.mlp.second) // 2 - 1
    ours = dict(
        num_class=model.num_classes,
        geo_feat_channels=encoder.embedding.embedding_dim,
        feat_channel_up=net.plane_block.norms[0].num_features,
        mlp_hidden_channels=net.mlp.first[0].out_features,
        mlp_hidden_layers=mlp_layers,
        padding_mode=encoder.conv_in.padding_mode,
        # our encoder never pools z and always encodes positions
        z_down=False,
        pos=net.pos_freqs == 6)
    names = dict(
        num_class='num_classes',
        geo_feat_channels='feat_channels',
        feat_channel_up='up_channels',
        mlp_hidden_channels='mlp_hidden',
        mlp_hidden_layers='mlp_layers',
        padding_mode='padding_mode',
        z_down='(not supported)',
        pos='pos_freqs=6')
    for key, value in cfg.items():
        if ours[key] != value:
            raise ValueError(
                f'{source}: trained with {key}={value!r} but the model has '
                f'{names[key]}: {ours[key]!r}')
    if encoder.num_states != cfg['num_class'] + 1:
        raise ValueError(
            f'{source}: the release embeds {cfg["num_class"] + 1} values (0 '
            f'empty, 1..{cfg["num_class"] - 1}, 255) but the model has '
            f'num_states={encoder.num_states}; use num_states='
            f'{cfg["num_class"] + 1} with the release coding')
    if getattr(model, 'query_coords', None) != 'release':
        raise ValueError(
            f'{source}: the release weights were trained on queries 2i/(n-1)'
            f'-1 but the model has query_coords='
            f'{getattr(model, "query_coords", None)!r}; set '
            "query_coords='release'")
