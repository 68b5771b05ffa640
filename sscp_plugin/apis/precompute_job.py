"""Precompute the prior grids of a config's splits into a priors cache.

:func:`precompute_priors` builds each selected dataloader's dataset, takes
its prior stage (``prior``; in a plain ``pipeline``: its prior transforms or
``CachedPriors``), computes every frame's prior once in worker processes
and writes it atomically to ``DIR/<settings key>/sequences/XX/NNNNNN-<source
key>.npz``; ``tools/precompute_priors.py`` is its command line. Keys and
layout: docs/priors_cache.md.
"""
import os
import os.path as osp
import signal
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from mmengine.config import Config
from mmengine.utils import ProgressBar

from ..datasets.prior_stage import (dataset_pipeline, prior_transforms,
                                    without_stage)
from ..datasets.transforms.cached_priors import EXTRA_KEYS, PRIOR_TRANSFORMS
from ..fileio import atomic_write_bytes
from ..ops.raycast import set_threads
from ..registry import DATASETS, TRANSFORMS, build_in_scope
from ..utils import to_plain

__all__ = [
    'SPLITS', 'PrecomputeJob', 'precompute_priors', 'find_prior_transforms',
    'wrap_prior_transforms', 'build_jobs', 'format_child_config'
]

SPLITS = ('train', 'val', 'test')


# --------------------------------------------------------------------------- #
class PrecomputeJob:
    """One dataloader's dataset, pre-prior transforms and cache transform.

    ``override`` is what the child config writes into the dataset config
    (``cfg_path``) to read the cache: ``prior=dict(cache=...)`` for a prior
    stage, ``pipeline=wrapped`` for a plain pipeline.
    """

    def __init__(self,
                 split: str,
                 dataset,
                 prefix: List,
                 cached,
                 cfg_path: Tuple[str, ...],
                 pipeline: List,
                 wrapped: Optional[List] = None,
                 override: Optional[dict] = None,
                 changed: Optional[bool] = None) -> None:
        self.split = split
        self.dataset = dataset
        self.prefix = prefix
        self.cached = cached
        self.cfg_path = cfg_path  # keys from the dataloader to the pipeline
        self.pipeline = pipeline
        self.wrapped = wrapped
        self.override = dict(pipeline=wrapped) if override is None else \
            override
        self.changed = wrapped != pipeline if changed is None else changed


_JOBS: List[PrecomputeJob] = []  # inherited by forked workers


def _init_worker() -> None:
    """Worker setup: one compute thread each; SIGTERM -> clean exit."""
    import torch
    torch.set_num_threads(1)
    set_threads(1)
    # Pool.terminate() sends SIGTERM: exit through Python so that an
    # interrupted atomic write removes its temp file.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))


def _run_task(task: Tuple[int, int]) -> Dict[str, Any]:
    """Compute one frame; never raises (errors are reported)."""
    j, i = task
    job = _JOBS[j]
    token = '?'
    try:
        info = job.dataset.get_data_info(i)
        token = info.get('token', str(i))
        results = info
        for t in job.prefix:
            results = t(results)
            if results is None:
                raise RuntimeError(f'{type(t).__name__} returned None')
        status, path, nbytes = job.cached.precompute(results)
        return dict(
            split=job.split,
            token=token,
            status=status,
            path=path,
            nbytes=nbytes)
    except Exception as e:  # noqa: BLE001 - reported per frame
        return dict(
            split=job.split,
            token=token,
            status='error',
            error=f'{type(e).__name__}: {e}')


# --------------------------------------------------------------------------- #
# pipeline surgery: locate the prior transforms, wrap them in CachedPriors
def _cfg_type(entry: Any) -> Optional[str]:
    """Type name of a transform config or instance (``sscp.`` dropped)."""
    if isinstance(entry, dict) or hasattr(entry, 'get'):
        t = entry.get('type')
        if isinstance(t, str):
            return t.split('.', 1)[1] if t.startswith('sscp.') else t
        return getattr(t, '__name__', None)
    return type(entry).__name__


def find_prior_transforms(
        pipeline: Sequence[Any]) -> Optional[Tuple[int, int]]:
    """Locate the prior transforms in a pipeline config.

    Args:
        pipeline: A list of transform configs (or instances).

    Returns:
        tuple or None: ``(start, stop)`` slice of the contiguous run of
        prior transforms — or of a single ``CachedPriors`` entry — or
        ``None`` when the pipeline has none.

    Raises:
        ValueError: the prior transforms are not adjacent, or a random
            transform (``Random*``) runs before them (its output would
            differ every epoch, so a cache cannot hold it).

    Examples:
        >>> find_prior_transforms([dict(type='LoadLidarScan'),
        ...     dict(type='RaycastVisibility'), dict(type='BuildPriorTensor'),
        ...     dict(type='PackSSCInputs')])
        (1, 3)
    """
    types = [_cfg_type(e) for e in pipeline]
    idx = [
        i for i, t in enumerate(types)
        if t in PRIOR_TRANSFORMS or t == 'CachedPriors'
    ]
    if not idx:
        return None
    start, stop = idx[0], idx[-1] + 1
    if idx != list(range(start, stop)):
        gap = [types[i] for i in range(start, stop) if i not in idx]
        raise ValueError(f'the prior transforms (positions {idx}) are not '
                         f'adjacent in the pipeline: move {gap} before or '
                         'after them to cache them')
    if 'CachedPriors' in types[start:stop] and stop - start > 1:
        raise ValueError('the pipeline mixes CachedPriors with unwrapped '
                         'prior transforms')
    rnd = [t for t in types[:start] if t and t.startswith('Random')]
    if rnd:
        raise ValueError(f'random transform(s) {rnd} run before the priors: '
                         'their prior changes every epoch and cannot be '
                         'cached; move them after BuildPriorTensor')
    return start, stop


def _needed_keys(rest: Sequence[Any]) -> Tuple[str, ...]:
    """The extra CachedPriors keys that a later ``PackSSCInputs`` packs."""
    extra = []
    for e in rest:
        if _cfg_type(e) == 'PackSSCInputs' and hasattr(e, 'get'):
            for k in e.get('keys', ('prior', )):
                if k in EXTRA_KEYS and k not in extra:
                    extra.append(k)
    return tuple(extra)


def wrap_prior_transforms(pipeline: Sequence[Any], cache_root: str,
                          **kwargs) -> List[Any]:
    """Return ``pipeline`` with its prior transforms wrapped in CachedPriors.

    ``keys`` defaults to what a later ``PackSSCInputs`` packs of
    ``visibility`` / ``pts_semantic_mask`` / ``pts_semantic_prob``. An
    existing ``CachedPriors`` entry gets ``cache_root`` and ``kwargs``.

    Args:
        pipeline: Transform configs.
        cache_root: The cache directory.
        **kwargs: Further :class:`CachedPriors` arguments (``write``, ...).

    Returns:
        list: a new list of configs (the input is not modified).

    Raises:
        ValueError: see :func:`find_prior_transforms`; also when the
            pipeline has no prior transforms.

    Examples:
        >>> p = wrap_prior_transforms([dict(type='LoadLidarScan'),
        ...     dict(type='BuildPriorTensor'), dict(type='PackSSCInputs')],
        ...     'cache')
        >>> [e['type'] for e in p]
        ['LoadLidarScan', 'CachedPriors', 'PackSSCInputs']
    """
    loc = find_prior_transforms(pipeline)
    if loc is None:
        raise ValueError('the pipeline has no prior transforms '
                         f'({PRIOR_TRANSFORMS}) to cache')
    start, stop = loc
    plain = [to_plain(e) for e in pipeline]
    if _cfg_type(plain[start]) == 'CachedPriors':
        wrapped = dict(plain[start], cache_root=cache_root, **kwargs)
    else:
        wrapped = dict(
            type='CachedPriors',
            cache_root=cache_root,
            transforms=plain[start:stop])
        keys = _needed_keys(plain[stop:])
        if keys:
            wrapped['keys'] = ('prior', 'num_states') + keys
        wrapped.update(kwargs)
    if isinstance(pipeline[start], dict) and str(pipeline[start].get(
            'type', '')).startswith('sscp.'):
        wrapped['type'] = 'sscp.CachedPriors'
    return plain[:start] + [wrapped] + plain[stop:]


def _dataset_cfg(dl_cfg) -> Tuple[dict, Tuple[str, ...]]:
    """The dataset config holding the pipeline (through dataset wrappers)."""
    ds, path = dl_cfg['dataset'], ('dataset', )
    while 'pipeline' not in ds and 'prior' not in ds and isinstance(
            ds.get('dataset'), dict):
        ds, path = ds['dataset'], path + ('dataset', )
    return ds, path


def build_jobs(cfg: Config, splits: List[str], cache_dir: Optional[str],
               log) -> List[PrecomputeJob]:
    """One :class:`PrecomputeJob` per selected dataloader with priors.

    Raises:
        ValueError: a pipeline whose priors cannot be cached.
    """
    jobs = []
    for split in splits:
        dl = cfg.get(f'{split}_dataloader')
        if not dl or not dl.get('dataset'):
            log(f'{split}: the config has no {split}_dataloader.dataset; '
                'skipped')
            continue
        ds_cfg, path = _dataset_cfg(dl)
        if ds_cfg.get('prior') is not None:
            jobs.append(_stage_job(split, to_plain(ds_cfg), path, cache_dir))
            continue
        pipeline = to_plain(list(ds_cfg.get('pipeline', [])))
        try:
            loc = find_prior_transforms(pipeline)
        except ValueError as e:
            raise ValueError(f'{split}_dataloader: {e}') from e
        if loc is None:
            log(f'{split}: no prior transforms in the pipeline; skipped')
            continue
        start, stop = loc
        own = pipeline[start] if stop - start == 1 and str(
            pipeline[start].get('type', '')).split('.')[-1] == \
            'CachedPriors' else None
        dataset = build_in_scope(DATASETS, without_stage(to_plain(ds_cfg)))
        root = cache_dir or (own or {}).get('cache_root') or osp.join(
            dataset.data_root, 'priors_cache')
        wrapped = wrap_prior_transforms(pipeline, root)
        entry = dict(wrapped[start], write=True)
        cached = build_in_scope(TRANSFORMS, entry)
        prefix = [build_in_scope(TRANSFORMS, t) for t in pipeline[:start]]
        jobs.append(
            PrecomputeJob(split, dataset, prefix, cached, path, pipeline,
                          wrapped))
    return jobs


def _stage_job(split: str, ds_cfg: dict, path: Tuple[str, ...],
               cache_dir: Optional[str]) -> PrecomputeJob:
    """The job of a dataset with a prior stage: its ``prior.cache``."""
    prior = ds_cfg['prior']
    own = dict(prior.get('cache') or {})
    dataset = build_in_scope(DATASETS, without_stage(ds_cfg))
    root = cache_dir or own.get('root') or osp.join(dataset.data_root,
                                                    'priors_cache')
    stage = prior_transforms(dict(prior, cache=dict(own, root=root)))
    cached = build_in_scope(TRANSFORMS, dict(stage[0], write=True))
    prefix = [build_in_scope(TRANSFORMS, t) for t in ds_cfg['pipeline']]
    return PrecomputeJob(
        split,
        dataset,
        prefix,
        cached,
        path,
        dataset_pipeline(ds_cfg),
        override=dict(prior=dict(cache=dict(root=root))),
        changed=own.get('root') != root)


# --------------------------------------------------------------------------- #
def _py(value: Any, indent: int) -> str:
    """Config-file text of a value (dicts as ``dict(...)``)."""
    pad = ' ' * indent
    if isinstance(value, dict):
        keys = sorted(value, key=lambda k: (k != 'type', k != 'transforms'))
        keys = [k for k in keys if k != 'transforms'
                ] + (['transforms'] if 'transforms' in value else [])
        if all(isinstance(k, str) and k.isidentifier() for k in keys):
            parts = [f'{k}={_py(value[k], indent)}' for k in keys]
            return 'dict(' + ', '.join(parts) + ')'
        return '{' + ', '.join(f'{k!r}: {_py(v, indent)}'
                               for k, v in value.items()) + '}'
    if isinstance(value, list):
        if any(isinstance(v, dict) for v in value):
            inner = ''.join(f'{pad}    {_py(v, indent + 4)},\n' for v in value)
            return '[\n' + inner + pad + ']'
        return '[' + ', '.join(_py(v, indent) for v in value) + ']'
    if isinstance(value, tuple):
        items = ', '.join(_py(v, indent) for v in value)
        return f'({items},)' if len(value) == 1 else f'({items})'
    return repr(value)


def format_child_config(base: str,
                        jobs: List[PrecomputeJob],
                        cfg_options: Optional[dict] = None) -> str:
    """Text of a config inheriting ``base`` whose pipelines read the cache.

    Args:
        base: Path written into ``_base_`` (relative to the new file).
        jobs: The jobs whose wrapped pipelines are written.
        cfg_options: The ``--cfg-options`` of the run, noted in a comment
            (they are not part of the new config).

    Returns:
        str: the config file text.
    """
    lines = [
        '# Reads the priors cache filled by tools/precompute_priors.py; '
        'generated', f'# from {osp.basename(base)}. A changed '
        'setting or input is detected (logged, recomputed).'
    ]
    if cfg_options:
        opts = ' '.join(f'{k}={v}' for k, v in cfg_options.items())
        lines.append(f'# The cache was filled with --cfg-options {opts}: '
                     'pass them to tools/train.py too.')
    lines += [f'_base_ = [{base!r}]', '']
    for job in jobs:
        body = ', '.join(f'{k}={_py(v, 0)}' for k, v in job.override.items())
        opening = f'{job.split}_dataloader = dict(' + ''.join(
            f'{k}=dict(' for k in job.cfg_path)
        closing = ')' * (len(job.cfg_path) + 1)
        lines.append(f'{opening}{body}{closing}')
    return '\n'.join(lines) + '\n'


def _sweep_temp_files(dirs, since: float) -> int:
    """Remove temp files of interrupted writes (created by this run)."""
    n = 0
    for d in dirs:
        if not osp.isdir(d):
            continue
        for f in os.listdir(d):
            p = osp.join(d, f)
            if f.startswith('.') and f.endswith('.tmp'):
                try:
                    if os.stat(p).st_mtime >= since - 1:
                        os.unlink(p)
                        n += 1
                except OSError:
                    pass
    return n


def run_tasks(tasks: List[Tuple[int, int]], workers: int,
              progress: bool) -> List[Dict[str, Any]]:
    """Run the frame tasks (in a fork pool when ``workers > 1``)."""
    import multiprocessing as mp
    bar = ProgressBar(len(tasks)) if progress and tasks else None
    out: List[Dict[str, Any]] = []
    if workers <= 1 or len(tasks) <= 1:
        for task in tasks:
            out.append(_run_task(task))
            if bar:
                bar.update()
    else:
        ctx = mp.get_context('fork')
        pool = ctx.Pool(workers, initializer=_init_worker)
        try:
            for res in pool.imap_unordered(_run_task, tasks, chunksize=1):
                out.append(res)
                if bar:
                    bar.update()
            pool.close()
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.join()
    if bar:
        bar.file.write('\n')
    return out


def precompute_priors(cfg: Config,
                      config_path: str,
                      splits: Sequence[str] = SPLITS,
                      cache_dir: Optional[str] = None,
                      workers: Optional[int] = None,
                      progress: bool = True,
                      out_config: Optional[str] = None,
                      cfg_options: Optional[dict] = None,
                      log: Optional[Callable[[str], None]] = None) -> int:
    """Fill the priors cache of ``cfg``'s ``splits``; returns an exit status.

    Frames shared by several dataloaders (val and test are often the same
    sequence) are computed once; valid entries are skipped, stale or
    corrupt ones rewritten. The cache lives beside the data
    (``<data_root>/priors_cache``) unless ``cache_dir`` is given or the
    config's ``prior.cache`` (or ``CachedPriors``) names one. To read it, the
    prior stage needs ``cache=dict(root=...)`` (a plain pipeline: its prior
    transforms wrapped in ``CachedPriors``): the child config of
    ``config_path`` that does so is logged, or written to ``out_config``.

    Args:
        cfg: The loaded config (demo data prepared, custom imports done).
        config_path: Its file, named in the child config's ``_base_``.
        splits: Dataloaders to precompute (``train`` -> ``train_dataloader``).
        cache_dir: Cache root (default: see above).
        workers: Worker processes (default: CPU count, at most 8).
        progress: Show a progress bar.
        out_config: Write the child config here.
        cfg_options: The ``--cfg-options`` used, noted in the child config.
        log: Message sink (default: print with a ``precompute_priors:``
            prefix).

    Returns:
        int: 0 on success, 1 when there is nothing to compute or some frames
        failed, 2 for a config that cannot be cached.
    """
    if log is None:

        def log(msg):
            print(f'precompute_priors: {msg}', flush=True)

    def fail(msg, code):
        print(f'precompute_priors: error: {msg}', file=sys.stderr, flush=True)
        return code

    splits = list(dict.fromkeys(splits))
    try:
        jobs = build_jobs(cfg, splits, cache_dir, log)
    except (ValueError, TypeError, KeyError, FileNotFoundError) as e:
        return fail(str(e), 2)
    if not jobs:
        return fail(
            f'nothing to precompute: no prior transforms '
            f'(LoadPseudoLabels/RaycastVisibility/BuildPriorTensor) '
            f'in the {"/".join(splits)} pipeline(s) of '
            f'{config_path}', 1)

    # one task per distinct cache entry (val and test often share frames)
    tasks, seen, dirs = [], {}, set()
    for j, job in enumerate(jobs):
        n_dup = 0
        for i in range(len(job.dataset)):
            path = job.cached.entry_path(job.dataset.get_data_info(i))
            if path in seen:
                n_dup += 1
                continue
            seen[path] = (j, i)
            dirs.add(osp.dirname(path))
            tasks.append((j, i))
        log(f'{job.split}: {len(job.dataset)} frames -> '
            f'{job.cached.key_dir}' +
            (f' ({n_dup} shared with an earlier split)' if n_dup else ''))
    for job in jobs:
        try:
            os.makedirs(job.cached.key_dir, exist_ok=True)
            job.cached.ensure_meta()
        except OSError as e:
            return fail(
                f'cannot write the cache under '
                f'{job.cached.cache_root} ({e}); choose another '
                'location with --cache-dir', 2)

    workers = workers or min(8, os.cpu_count() or 1)
    _JOBS[:] = jobs
    t0 = time.time()
    try:
        results = run_tasks(tasks, workers, progress)
    except BaseException:
        n = _sweep_temp_files(dirs, t0)
        print(
            f'precompute_priors: interrupted; removed {n} temp file(s), '
            'finished entries are kept',
            file=sys.stderr)
        raise
    finally:
        _JOBS[:] = []
    seconds = time.time() - t0
    _sweep_temp_files(dirs, t0)

    counts: Dict[str, int] = {}
    for r in results:
        counts[r['status']] = counts.get(r['status'], 0) + 1
    ok = [r for r in results if r['status'] != 'error']
    nbytes = sum(r['nbytes'] for r in ok)
    computed = counts.get('written', 0) + counts.get('refreshed', 0)
    log(f'{len(results)} entries: {counts.get("written", 0)} written, '
        f'{counts.get("refreshed", 0)} refreshed (stale/corrupt), '
        f'{counts.get("skipped", 0)} skipped (valid), '
        f'{counts.get("error", 0)} failed; {seconds:.1f} s with {workers} '
        f'worker(s)' +
        (f', {seconds / computed:.3f} s per computed frame' if computed else ''
         ))
    if ok:
        log(f'cache size: {nbytes / 2**20:.2f} MiB for {len(ok)} frames, '
            f'{nbytes / len(ok) / 1024:.1f} KiB per frame')
    errors = [r for r in results if r['status'] == 'error']
    for r in errors[:10]:
        print(
            f'precompute_priors: {r["split"]} {r["token"]}: {r["error"]}',
            file=sys.stderr)
    if len(errors) > 10:
        print(
            f'precompute_priors: ... and {len(errors) - 10} more failures',
            file=sys.stderr)

    changed = [job for job in jobs if job.changed]
    if not changed:
        log('the config already reads this cache (CachedPriors)')
    elif out_config:
        src = osp.abspath(config_path)
        out_dir = osp.dirname(osp.abspath(out_config))
        base = (
            osp.relpath(src, out_dir)
            if osp.commonpath([src, out_dir]) != os.sep else src)
        atomic_write_bytes(
            out_config,
            format_child_config(base, changed, cfg_options).encode())
        log(f'wrote {out_config}; train with the cache: python '
            f'tools/train.py {out_config}')
    else:
        log('to read the cache, save these lines as a config (or rerun with '
            '--out-config PATH):\n\n' +
            format_child_config(config_path, changed, cfg_options))
    return 1 if errors else 0
