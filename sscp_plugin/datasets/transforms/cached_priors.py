"""Priors cache: compute each frame's prior grid once, read it back later.

:class:`CachedPriors` wraps ``LoadPseudoLabels`` -> ``RaycastVisibility`` ->
``BuildPriorTensor`` (the most expensive steps of a data pipeline): it reads
a frame's ``prior`` from the cache when its entry is valid and runs the
transforms otherwise; ``tools/precompute_priors.py`` fills the cache. What a
key covers, when an entry is stale or corrupt, the layout:
docs/priors_cache.md; the store is :mod:`sscp_plugin.fileio.prior_cache`.
"""
import json
import logging
import os
import os.path as osp
import re
from collections import Counter
from typing import (Any, Dict, List, NamedTuple, Optional, Sequence, Tuple,
                    Union)

import numpy as np
from mmcv.transforms import BaseTransform
from mmengine.logging import print_log

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from ...fileio import atomic_write_bytes
from ...fileio.prior_cache import (CACHE_META_FILE, DIGEST_CHARS,
                                   PRIOR_CACHE_VERSION, PriorCacheError,
                                   array_digest, diff_specs, file_identity,
                                   read_cache_entry, spec_key,
                                   write_cache_entry)
from ...registry import TRANSFORMS, build_in_scope
from ...utils.arrays import to_numpy
from .priors import (BuildPriorTensor, LoadPseudoLabels, RaycastVisibility,
                     resolve_grid)

__all__ = [
    'PRIOR_TRANSFORMS', 'EXTRA_KEYS', 'CacheLookup', 'CachedPriors',
    'transform_spec', 'prior_settings_spec'
]

#: Transform types a :class:`CachedPriors` may wrap (in pipeline order).
PRIOR_TRANSFORMS = ('LoadPseudoLabels', 'RaycastVisibility',
                    'BuildPriorTensor')
#: Keys the wrapped transforms may add besides ``prior`` / ``num_states``.
EXTRA_KEYS = ('visibility', 'pts_semantic_mask', 'pts_semantic_prob')
_ADDED_KEYS = ('prior', 'num_states') + EXTRA_KEYS
_POLICIES = ('recompute', 'error')
_MAX_LOGS = 5  # full warnings per kind and process, then one notice

_TYPES = {
    'LoadPseudoLabels': LoadPseudoLabels,
    'RaycastVisibility': RaycastVisibility,
    'BuildPriorTensor': BuildPriorTensor
}


class CacheLookup(NamedTuple):
    """Result of :meth:`CachedPriors.lookup`."""

    status: str
    path: str
    entry: Optional[dict]
    reason: str
    source: dict
    inputs: dict


# --------------------------------------------------------------------------- #
# settings and source keys
def _grid_spec(grid_arg) -> dict:
    g = resolve_grid({}, grid_arg, 0)
    return dict(
        min_bound=list(g.min_bound),
        voxel_size=float(g.voxel_size),
        dims=list(g.dims))


def _type_name(t: BaseTransform) -> str:
    for name, cls in _TYPES.items():
        if type(t) is cls:
            return name
    return f'{type(t).__module__}.{type(t).__qualname__}'


def transform_spec(t: BaseTransform) -> dict:
    """The result-affecting arguments of one prior transform.

    Args:
        t: A ``LoadPseudoLabels``, ``RaycastVisibility`` or
            ``BuildPriorTensor`` (or a subclass) instance.

    Returns:
        dict: ``type`` plus the arguments that change the grid
        (docs/priors_cache.md).

    Raises:
        TypeError: ``t`` is not one of the three prior transforms.

    Examples:
        >>> transform_spec(RaycastVisibility(backend='torch'))['mode']
        'ours'
        >>> 'backend' in transform_spec(RaycastVisibility())
        False
    """
    spec: Dict[str, Any] = dict(type=_type_name(t))
    if isinstance(t, LoadPseudoLabels):
        spec['source'] = t.source
        if t.source == 'npy':
            spec['label_space'] = t.label_space
        if t.source in ('npy', 'probs'):
            spec['npz_key'] = t.npz_key
    elif isinstance(t, RaycastVisibility):
        spec.update(
            delta=float(t.delta),
            safety_margin=int(t.safety_margin),
            origin=[float(v) for v in t.origin],
            mode=t.mode,
            grid=_grid_spec(t.grid))
        if t.mode == 'denoised':
            spec['oracle_ignore'] = t.oracle_ignore
        if callable(getattr(t, 'cache_spec', None)):  # e.g. multi-frame
            spec.update(t.cache_spec())
    elif isinstance(t, BuildPriorTensor):
        spec.update(
            semantic=t.semantic,
            visibility=t.visibility,
            encoding=t.encoding,
            origin=[float(v) for v in t.origin],
            grid=_grid_spec(t.grid))
        if t.coding != 'states':  # only then: older keys stay valid
            spec['coding'] = t.coding
    else:
        raise TypeError(f'CachedPriors can only wrap {PRIOR_TRANSFORMS}, '
                        f'got {type(t).__name__}')
    return spec


def prior_settings_spec(transforms: Sequence[BaseTransform]) -> dict:
    """Settings spec (directory key) of a list of prior transforms.

    Examples:
        >>> prior_settings_spec([BuildPriorTensor()])['version']
        2
    """
    return dict(
        version=PRIOR_CACHE_VERSION,
        transforms=[transform_spec(t) for t in transforms])


_LABEL_MAP_DIGESTS: Dict[int, Tuple[LabelMap, str]] = {}


def _label_map_digest(label_map: LabelMap) -> str:
    hit = _LABEL_MAP_DIGESTS.get(id(label_map))
    if hit is not None and hit[0] is label_map:
        return hit[1]
    digest = spec_key(
        dict(
            learning_map=sorted(
                (int(k), int(v)) for k, v in label_map.learning_map.items()),
            learning_map_inv=sorted(
                (int(k), int(v))
                for k, v in label_map.learning_map_inv.items())))
    digest = digest[:DIGEST_CHARS]
    _LABEL_MAP_DIGESTS[id(label_map)] = (label_map, digest)
    return digest


_SAFE = re.compile(r'^[A-Za-z0-9_.\-]+$')


def _safe_name(value: Any, what: str) -> str:
    s = str(value)
    if not _SAFE.match(s) or s in ('.', '..'):
        raise ValueError(f'CachedPriors: {what} {s!r} cannot name a cache '
                         'file (letters, digits, "_", "-", "." only)')
    return s


# --------------------------------------------------------------------------- #
@TRANSFORMS.register_module()
class CachedPriors(BaseTransform):
    """Run the prior transforms through an on-disk cache.

    On a valid cache entry the frame's ``prior`` (and ``num_states``, and
    the optional ``keys``) come from the cache and the wrapped transforms do
    not run; otherwise they run as usual (and the result is written when
    ``write=True``). Keys, layout and validity rules: docs/priors_cache.md.
    Hit and miss give the same output keys: keys the wrapped transforms add
    that are not in ``keys`` are dropped, so a pipeline never depends on
    whether a frame was cached.

    Works in DataLoader worker processes (each has its own counters and log
    limits; concurrent writers of one entry are safe, the last atomic rename
    wins) and from any scope (``type='sscp.CachedPriors'``; the wrapped
    transforms are built in the ``sscp`` scope). Hits return numpy arrays.

    Required Keys:
        - points (content-keyed), label_map (optional), z_offset (optional)
        - sequence + frame_id (or token ``'XX/NNNNNN'``): the entry's name
        - the wrapped transforms' Required Keys on a miss (pseudo-label path,
          ``gt_ssc`` for the oracle modes — also needed on a hit then)

    Added Keys:
        - prior: uint8 ``[x, y, z]`` state-id grid.
        - num_states: int.
        - visibility / pts_semantic_mask / pts_semantic_prob: when listed in
          ``keys`` (visibility is stored in the cache; the point labels are
          re-read by the wrapped ``LoadPseudoLabels``, a cheap file read).

    Modified Keys:
        - none; what the wrapped transforms add beyond ``keys``
          (``visibility``, ``pts_semantic_mask``, ...) is removed again on a
          miss, unless it was in the results before.

    Args:
        transforms: The wrapped prior transforms (configs or instances):
            ``BuildPriorTensor`` last, optionally preceded by
            ``LoadPseudoLabels`` and/or ``RaycastVisibility``, each at most
            once. ``BuildPriorTensor(encoding='index')`` only.
        cache_root: Cache directory (``tools/precompute_priors.py`` defaults
            to ``<data_root>/priors_cache``).
        write: Write computed entries (misses, stale and corrupt ones).
            A failed write is logged once and training goes on.
        on_stale: ``'recompute'`` (log a warning naming the file and the
            changed fields, then compute) or ``'error'`` (raise).
        on_corrupt: The same for unreadable / inconsistent entries.
        keys: Output keys; ``'prior'`` and ``'num_states'`` always, plus any
            of ``'visibility'``, ``'pts_semantic_mask'``,
            ``'pts_semantic_prob'`` that later transforms need.

    Raises:
        PriorCacheError: a stale/corrupt entry with the ``'error'`` policy.

    Examples:
        >>> t = CachedPriors(cache_root='/tmp/pc', transforms=[
        ...     dict(type='RaycastVisibility'), dict(type='BuildPriorTensor',
        ...     semantic=False)])
        >>> [type(x).__name__ for x in t.transforms]
        ['RaycastVisibility', 'BuildPriorTensor']
        >>> len(t.settings_key)
        40
    """

    def __init__(
        self,
        transforms: Sequence[Union[dict, BaseTransform]],
        cache_root: str,
        write: bool = False,
        on_stale: str = 'recompute',
        on_corrupt: str = 'recompute',
        keys: Sequence[str] = ('prior', 'num_states')
    ) -> None:
        if not cache_root or not isinstance(cache_root, (str, os.PathLike)):
            raise ValueError(f'CachedPriors: cache_root must be a directory '
                             f'path, got {cache_root!r}')
        for name, pol in (('on_stale', on_stale), ('on_corrupt', on_corrupt)):
            if pol not in _POLICIES:
                raise ValueError(f'CachedPriors: {name} must be one of '
                                 f'{_POLICIES}, got {pol!r}')
        built = [
            build_in_scope(TRANSFORMS, t) if isinstance(t, dict) else t
            for t in (transforms or [])
        ]
        self._check_transforms(built)
        self.transforms = built
        self.cache_root = osp.expanduser(os.fspath(cache_root))
        self.write = bool(write)
        self.on_stale = on_stale
        self.on_corrupt = on_corrupt
        keys = tuple(dict.fromkeys(('prior', 'num_states') + tuple(keys)))
        bad = [k for k in keys if k not in _ADDED_KEYS]
        if bad:
            raise ValueError(f'CachedPriors: keys {bad} are not produced by '
                             f'the prior transforms (allowed: {_ADDED_KEYS})')
        if 'visibility' in keys and self._find(RaycastVisibility) is None:
            raise ValueError("CachedPriors: keys has 'visibility' but no "
                             'RaycastVisibility is wrapped')
        for k in ('pts_semantic_mask', 'pts_semantic_prob'):
            if k in keys and self._find(LoadPseudoLabels) is None:
                raise ValueError(f'CachedPriors: keys has {k!r} but no '
                                 'LoadPseudoLabels is wrapped')
        self.keys = keys
        self.settings = prior_settings_spec(built)
        self.settings_key = spec_key(self.settings)
        self.key_dir = osp.join(self.cache_root, self.settings_key[:12])
        self.stats: Counter = Counter()
        self._logged: Counter = Counter()

    # ------------------------------------------------------------------ #
    @staticmethod
    def _check_transforms(built: List[BaseTransform]) -> None:
        if not built:
            raise ValueError('CachedPriors: transforms is empty; wrap at '
                             'least BuildPriorTensor')
        names = []
        for t in built:
            kind = next((n for n, c in _TYPES.items() if isinstance(t, c)),
                        None)
            if kind is None:
                raise TypeError(f'CachedPriors can only wrap '
                                f'{PRIOR_TRANSFORMS}, got '
                                f'{type(t).__name__}; keep other transforms '
                                'outside it')
            names.append(kind)
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f'CachedPriors: {dup} wrapped more than once')
        if names[-1] != 'BuildPriorTensor':
            raise ValueError('CachedPriors: the last wrapped transform must '
                             f'be BuildPriorTensor, got {names}')
        order = [PRIOR_TRANSFORMS.index(n) for n in names]
        if order != sorted(order):
            raise ValueError(f'CachedPriors: wrap the transforms in the order '
                             f'{PRIOR_TRANSFORMS}, got {names}')
        if built[-1].encoding != 'index':
            raise ValueError("CachedPriors caches the uint8 index grid: use "
                             "BuildPriorTensor(encoding='index') (the model's "
                             'data preprocessor expands it to one-hot)')

    def _find(self, cls):
        return next((t for t in self.transforms if isinstance(t, cls)), None)

    def _log(self, kind: str, msg: str, level: int = logging.WARNING) -> None:
        self._logged[kind] += 1
        n = self._logged[kind]
        if n <= _MAX_LOGS:
            print_log(msg, logger='current', level=level)
        if n == _MAX_LOGS and kind != 'miss':
            print_log(
                f'CachedPriors: further {kind} entries are not logged '
                f'(see .stats)',
                logger='current',
                level=level)

    # ------------------------------------------------------------------ #
    def _grid_transforms(self):
        return [
            t for t in self.transforms
            if isinstance(t, (RaycastVisibility, BuildPriorTensor))
        ]

    def source_spec(self, results: dict) -> dict:
        """The frame's source key fields (they select the entry file).

        Args:
            results: The frame's results (a data info works: nothing is
                loaded).

        Returns:
            dict: ``z_offset``, ``label_map`` digest and ``pseudo_labels``
            (real path of the label file, when ``LoadPseudoLabels`` is
            wrapped).
        """
        zs = sorted({
            resolve_grid(results, t.grid, t.z_offset).z_offset
            for t in self._grid_transforms()
        })
        spec: Dict[str, Any] = dict(
            z_offset=zs[0] if len(zs) == 1 else zs,
            label_map=_label_map_digest(
                results.get('label_map', SEMANTIC_KITTI)))
        lp = self._find(LoadPseudoLabels)
        if lp is not None:
            spec['pseudo_labels'] = file_identity(results.get(lp.path_key))[0]
        spec.update(self._hook_fields('cache_source', results))
        return spec

    def _hook_fields(self, hook: str, results: dict) -> dict:
        """Key fields a wrapped transform adds itself (``cache_source`` /
        ``cache_inputs``: e.g. the past scans of a multi-frame prior)."""
        out: Dict[str, Any] = {}
        for t in self.transforms:
            if callable(getattr(t, hook, None)):
                out.update(getattr(t, hook)(results))
        return out

    def inputs_spec(self, results: dict) -> dict:
        """The frame's input identities, checked on every read.

        Raises:
            KeyError: no ``points`` (or no ``gt_ssc`` in oracle mode).
        """
        if 'points' not in results:
            raise KeyError(f"CachedPriors: results of frame "
                           f"{results.get('token', '?')} have no 'points' "
                           '(add LoadLidarScan before it)')
        spec: Dict[str, Any] = dict(
            points=array_digest(to_numpy(results['points'])))
        lp = self._find(LoadPseudoLabels)
        if lp is not None:
            spec['pseudo_labels'] = file_identity(results.get(lp.path_key))[1]
        rv = self._find(RaycastVisibility)
        if rv is not None and rv.mode != 'ours':
            if results.get('gt_ssc') is None:
                raise KeyError(f'CachedPriors(mode={rv.mode!r}): frame '
                               f"{results.get('token', '?')} has no 'gt_ssc'"
                               ' (add LoadSSCTarget before it)')
            spec['gt_ssc'] = array_digest(to_numpy(results['gt_ssc']))
        spec.update(self._hook_fields('cache_inputs', results))
        return spec

    def entry_path(self, results: dict, source: Optional[dict] = None) -> str:
        """Cache file of a frame (``KEY_DIR/sequences/XX/NNNNNN-S.npz``).

        Args:
            results: The frame's results (or data info).
            source: Its :meth:`source_spec` (computed when ``None``).

        Returns:
            str: the path (it may not exist).
        """
        seq, frame = results.get('sequence'), results.get('frame_id')
        if seq is None or frame is None:
            token = results.get('token')
            if token is None or '/' not in str(token):
                raise KeyError('CachedPriors: the results have no '
                               "'sequence'/'frame_id' (or 'token' "
                               "'XX/NNNNNN') to name the cache entry")
            seq, frame = str(token).rsplit('/', 1)
        source = self.source_spec(results) if source is None else source
        name = (f'{_safe_name(frame, "frame_id")}-'
                f'{spec_key(source)[:8]}.npz')
        return osp.join(self.key_dir, 'sequences', _safe_name(seq, 'sequence'),
                        name)

    # ------------------------------------------------------------------ #
    def _expected_shape(self, results: dict) -> Tuple[int, ...]:
        build = self.transforms[-1]
        return tuple(resolve_grid(results, build.grid, build.z_offset).dims)

    def lookup(self, results: dict) -> 'CacheLookup':
        """Check a frame's cache entry.

        Args:
            results: The frame's results (points loaded).

        Returns:
            CacheLookup: ``status`` is ``'hit'``, ``'miss'``,
            ``'incomplete'`` (valid but lacks a requested ``visibility``),
            ``'stale'``, ``'corrupt'`` or ``'no_labels'`` (the label file is
            missing and ``missing='raise'``: computing raises the wrapped
            transform's error); ``entry`` is the read entry on a
            hit, ``reason`` explains the other states; ``source`` and
            ``inputs`` are the frame's current key fields.
        """
        source = self.source_spec(results)
        path = self.entry_path(results, source)
        inputs = self.inputs_spec(results)

        def out(status, entry=None, reason=''):
            return CacheLookup(status, path, entry, reason, source, inputs)

        lp = self._find(LoadPseudoLabels)
        if (lp is not None and lp.missing == 'raise'
                and not inputs['pseudo_labels']['exists']):
            # an entry computed under missing='unknown' must not hide the
            # error this configuration asks for: compute (and raise)
            return out('no_labels', reason='the label file is missing')
        try:
            entry = read_cache_entry(path)
        except FileNotFoundError:
            return out('miss', reason='not cached')
        except PriorCacheError as e:
            return out('corrupt', reason=str(e))
        meta = entry['meta']
        token = results.get('token', '?')
        stored = dict(
            settings=meta.get('settings'),
            source=meta.get('source'),
            inputs=meta.get('inputs'))
        current = dict(settings=self.settings, source=source, inputs=inputs)
        diffs = diff_specs(stored, current)
        if diffs:
            return out(
                'stale',
                reason=(f'{path}: stale priors cache entry for frame {token}, '
                        f'changed: {"; ".join(diffs)}'))
        prior = entry['prior']
        num_states = meta.get('num_states')
        shape = self._expected_shape(results)
        problem = None
        if prior.dtype != np.uint8 or prior.shape != shape:
            problem = (f'prior is {prior.dtype} {prior.shape}, expected uint8 '
                       f'{shape}')
        elif (not isinstance(num_states, int) or isinstance(num_states, bool)
              or not 0 < num_states <= 256):
            problem = f'bad num_states {num_states!r}'
        elif prior.size and int(prior.max()) >= num_states:
            problem = (f'prior holds state {int(prior.max())} >= num_states '
                       f'{num_states}')
        elif 'visibility' in entry and entry['visibility'].shape != shape:
            problem = (f'visibility has shape {entry["visibility"].shape}, '
                       f'expected {shape}')
        if problem:
            return out(
                'corrupt',
                reason=(
                    f'{path}: corrupt priors cache entry for frame {token}: '
                    f'{problem}'))
        if 'visibility' in self.keys and 'visibility' not in entry:
            return out(
                'incomplete',
                reason=(
                    f'{path}: the entry has no visibility grid (keys asks for '
                    'it)'))
        return out('hit', entry=entry)

    def _compute(self, results: dict) -> dict:
        before = set(results)
        for t in self.transforms:
            results = t(results)
            if results is None:
                raise RuntimeError(f'CachedPriors: {type(t).__name__} '
                                   'returned None')
        for k in _ADDED_KEYS:
            if k not in self.keys and k not in before:
                results.pop(k, None)
        return results

    def _store(self, path: str, results: dict, source: dict,
               inputs: dict) -> int:
        prior = to_numpy(results['prior'])
        vis = None
        if 'visibility' in self.keys and results.get('visibility') is not None:
            vis = to_numpy(results['visibility'])
        meta = dict(
            version=PRIOR_CACHE_VERSION,
            settings=self.settings,
            source=source,
            inputs=inputs,
            token=str(results.get('token', '?')),
            num_states=int(results['num_states']))
        self.ensure_meta()
        n = write_cache_entry(path, prior, meta, visibility=vis)
        self.stats['written'] += 1
        return n

    def ensure_meta(self) -> None:
        """Write ``KEY_DIR/cache_meta.json`` (the settings) if it is absent."""
        meta_path = osp.join(self.key_dir, CACHE_META_FILE)
        if osp.isfile(meta_path):
            return
        atomic_write_bytes(
            meta_path,
            json.dumps(
                dict(settings=self.settings, key=self.settings_key),
                indent=2,
                sort_keys=True).encode())

    def _handle_invalid(self, status: str, reason: str) -> None:
        policy = self.on_stale if status == 'stale' else self.on_corrupt
        if policy == 'error':
            raise PriorCacheError(
                f'{reason} (on_{status}=\'error\'; recompute with '
                'tools/precompute_priors.py, or delete the file)')
        self._log(
            status, f'CachedPriors: {reason}; recomputing' +
            (' and rewriting it' if self.write else ''))

    def _report_miss(self, path: str, source: dict) -> None:
        """Log (once per process) why the first missing entry is missing."""
        if self._logged['miss']:
            return
        closest = None
        if osp.isdir(self.key_dir):
            seq_dir, name = osp.split(path)
            stem = name.rsplit('-', 1)[0]
            others = sorted(
                f for f in os.listdir(seq_dir) if f.startswith(stem + '-')
                and f.endswith('.npz')) if osp.isdir(seq_dir) else []
            for f in others:
                try:
                    meta = read_cache_entry(osp.join(seq_dir, f))['meta']
                except (PriorCacheError, OSError):
                    continue
                d = diff_specs(meta.get('source'), source, 'source')
                if d and (closest is None or len(d) < len(closest[1])):
                    closest = (osp.join(seq_dir, f), d)
        elif osp.isdir(self.cache_root):
            for d_name in sorted(os.listdir(self.cache_root)):
                meta_path = osp.join(self.cache_root, d_name, CACHE_META_FILE)
                try:
                    with open(meta_path) as f:
                        other = json.load(f)['settings']
                except (OSError, ValueError, KeyError, TypeError):
                    continue
                d = diff_specs(other, self.settings, 'settings')
                if d and (closest is None or len(d) < len(closest[1])):
                    closest = (osp.dirname(meta_path), d)
        if closest is None:
            self._log(
                'miss', f'CachedPriors: {path} is not cached; computing '
                'the priors (fill the cache with tools/precompute_'
                'priors.py or write=True)', logging.INFO)
        else:
            self._log(
                'miss', f'CachedPriors: {path} is not cached for these '
                f'settings; the cache holds {closest[0]}, which differs'
                f' in: {"; ".join(closest[1])}. Computing the priors '
                '(rerun tools/precompute_priors.py for the new '
                'settings)')

    def _apply_hit(self, results: dict, entry: dict) -> dict:
        results['prior'] = entry['prior']
        results['num_states'] = int(entry['meta']['num_states'])
        if 'visibility' in self.keys:
            results['visibility'] = entry['visibility']
        if ('pts_semantic_mask' in self.keys
                or 'pts_semantic_prob' in self.keys):
            before = set(results)
            results = self._find(LoadPseudoLabels)(results)
            for k in ('pts_semantic_mask', 'pts_semantic_prob'):
                if k not in self.keys and k not in before:
                    results.pop(k, None)
        return results

    # ------------------------------------------------------------------ #
    def transform(self, results: dict) -> dict:
        """Add ``prior`` / ``num_states`` (+ ``keys``) from cache or compute.

        Args:
            results: The frame's results.

        Returns:
            dict: ``results`` with the prior keys.
        """
        look = self.lookup(results)
        self.stats[look.status] += 1
        if look.status == 'hit':
            return self._apply_hit(results, look.entry)
        if look.status in ('stale', 'corrupt'):
            self._handle_invalid(look.status, look.reason)
        elif look.status == 'miss':
            self._report_miss(look.path, look.source)
        results = self._compute(results)
        if self.write:
            try:
                self._store(look.path, results, look.source, look.inputs)
            except OSError as e:
                self.stats['write_failed'] += 1
                self._log(
                    'write_failed', f'CachedPriors: cannot write '
                    f'{look.path} ({e}); going on without caching it')
        return results

    def precompute(self, results: dict) -> Tuple[str, str, int]:
        """Make the frame's entry valid (the tool's per-frame step).

        Args:
            results: The frame's results after the transforms that precede
                the priors in the pipeline.

        Returns:
            tuple: ``(status, path, nbytes)``; status ``'skipped'`` (already
            valid), ``'written'`` (was missing) or ``'refreshed'`` (was
            stale, corrupt or incomplete; the old reason is logged).

        Raises:
            OSError: the entry cannot be written.
        """
        look = self.lookup(results)
        if look.status == 'hit':
            return 'skipped', look.path, os.path.getsize(look.path)
        if look.status in ('stale', 'corrupt', 'incomplete'):
            self._log(look.status, f'CachedPriors: {look.reason}; rewriting '
                      'it')
        computed = self._compute(dict(results))
        n = self._store(look.path, computed, look.source, look.inputs)
        status = 'written' if look.status == 'miss' else 'refreshed'
        return status, look.path, n

    def __repr__(self) -> str:
        inner = ', '.join(repr(t) for t in self.transforms)
        return (f'{type(self).__name__}(cache_root={self.cache_root!r}, '
                f'key={self.settings_key[:12]}, write={self.write}, '
                f'keys={self.keys}, transforms=[{inner}])')
