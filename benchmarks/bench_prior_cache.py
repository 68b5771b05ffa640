"""Epoch data-loading time with and without the priors cache.

For each data set the train dataset is iterated once per epoch in the main
process (no DataLoader workers, no model), with

* the config's own pipeline (priors computed every time), and
* the same pipeline with the priors wrapped in ``CachedPriors`` reading a
  cache filled beforehand by ``tools/precompute_priors.py``'s per-frame step
  (``sscp_plugin.apis.precompute_job``),

and reported as ms per frame (median over the epochs after one warm-up
epoch, and the fastest epoch; the two variants alternate epoch by epoch so
that a changing machine load hits both alike), the speed-up, the one-off
precompute cost and the cache size per frame. Outputs are checked to be
identical.

Also timed alone: the prior step (the three prior transforms vs a
``CachedPriors`` hit) on the same prepared inputs, frame by frame.

Data sets:

* the demo train split (``configs/demo/lmscnet-ss_prior_demo.py``: sequence
  00, 24 frames, its train pipeline incl. flip + 64x64x32 crop);
* the real SemanticKITTI sample when present (``semantickitti_mini``, the
  frames that have a scan: 000000 and 000005, z_offset 1, GT point labels as
  the semantic source — the sample has no predictions and no voxel labels,
  so its pipeline is LoadLidarScan + priors + flip + PackSSCInputs).

The cache goes to a temporary directory (the data trees are not written).

Usage::

    python benchmarks/bench_prior_cache.py                  # 2 threads
    python benchmarks/bench_prior_cache.py --epochs 5 --threads 1
    python benchmarks/bench_prior_cache.py --demo-root data/sscp_demo \\
        --real-root /path/to/semantickitti_mini
"""
import argparse
import os
import os.path as osp
import shutil
import statistics
import sys
import tempfile
import time
from typing import Dict, List

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
DEFAULT_REAL = osp.normpath(
    osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'))


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--demo-root', default=osp.join(REPO, 'data', 'sscp_demo'))
    p.add_argument('--real-root', default=DEFAULT_REAL)
    p.add_argument(
        '--epochs',
        type=int,
        default=3,
        help='timed epochs per variant (after one warm-up epoch)')
    p.add_argument(
        '--threads', type=int, default=2, help='numba / torch threads')
    p.add_argument(
        '--cache-dir',
        help='cache root (default: a temp dir, '
        'removed afterwards)')
    return p.parse_args()


def time_epochs(datasets, epochs: int) -> List[List[float]]:
    """ms per frame of each epoch of each dataset.

    The datasets take turns epoch by epoch (after one untimed warm-up epoch
    each), so that a changing machine load affects all of them alike.
    """
    out: List[List[float]] = [[] for _ in datasets]
    for e in range(epochs + 1):
        for k, dataset in enumerate(datasets):
            t0 = time.perf_counter()
            for i in range(len(dataset)):
                dataset[i]
            if e:
                out[k].append((time.perf_counter() - t0) * 1e3 / len(dataset))
    return out


def bench(name: str, ds_cfg: dict, cache_root: str, epochs: int) -> Dict:
    import numpy as np

    from sscp_plugin.apis.precompute_job import wrap_prior_transforms
    from sscp_plugin.registry import DATASETS, TRANSFORMS, build_in_scope

    pipeline = list(ds_cfg['pipeline'])
    plain = build_in_scope(DATASETS, dict(ds_cfg))
    wrapped = wrap_prior_transforms(pipeline, cache_root)
    cached = build_in_scope(DATASETS, dict(ds_cfg, pipeline=wrapped))
    idx = next(i for i, t in enumerate(wrapped) if t['type'] == 'CachedPriors')
    cp = build_in_scope(TRANSFORMS, dict(wrapped[idx], write=True))
    prefix = [build_in_scope(TRANSFORMS, t) for t in pipeline[:idx]]

    # precompute (the tool's per-frame step, one process)
    t0 = time.perf_counter()
    nbytes = []
    for i in range(len(plain)):
        results = plain.get_data_info(i)
        for t in prefix:
            results = t(results)
        nbytes.append(cp.precompute(results)[2])
    pre_s = time.perf_counter() - t0

    # identical outputs (no augmentation randomness: same seed per frame)
    for i in range(len(plain)):
        np.random.seed(i)
        a = plain[i]
        np.random.seed(i)
        b = cached[i]
        assert (a['inputs']['prior'] == b['inputs']['prior']).all(), i

    # the prior step alone: the three transforms vs a CachedPriors hit, on
    # the same prepared inputs, alternating frame by frame
    n_prior = len(wrapped[idx]['transforms'])
    prior_steps = [
        build_in_scope(TRANSFORMS, t) for t in pipeline[idx:idx + n_prior]
    ]
    reader = build_in_scope(TRANSFORMS, wrapped[idx])
    step_plain, step_cached = [], []
    for i in range(len(plain)):
        base = plain.get_data_info(i)
        for t in prefix:
            base = t(base)
        for rep in range(epochs + 1):
            r = dict(base)
            t0 = time.perf_counter()
            for t in prior_steps:
                r = t(r)
            t1 = time.perf_counter()
            reader(dict(base))
            t2 = time.perf_counter()
            if rep:
                step_plain.append((t1 - t0) * 1e3)
                step_cached.append((t2 - t1) * 1e3)
    assert reader.stats['hit'] == len(plain) * (epochs + 1), reader.stats

    t_plain, t_cached = time_epochs([plain, cached], epochs)
    stats = cached.pipeline.transforms[idx].stats
    assert stats['hit'] >= len(cached) * (epochs + 1), stats
    med_p, med_c = statistics.median(t_plain), statistics.median(t_cached)
    return dict(
        name=name,
        frames=len(plain),
        plain=med_p,
        plain_min=min(t_plain),
        cached=med_c,
        cached_min=min(t_cached),
        speedup=med_p / med_c,
        precompute=pre_s,
        kib=statistics.mean(nbytes) / 1024,
        step_plain=statistics.median(step_plain),
        step_cached=statistics.median(step_cached))


def main() -> None:
    args = parse_args()
    os.environ.setdefault('NUMBA_NUM_THREADS', str(max(args.threads, 1)))
    sys.path.insert(0, REPO)
    import torch
    from mmengine.config import Config

    import sscp_plugin  # noqa: F401
    from sscp_plugin.ops.raycast import set_threads
    from sscp_plugin.utils import to_plain
    torch.set_num_threads(args.threads)
    set_threads(args.threads)

    tmp = args.cache_dir or tempfile.mkdtemp(prefix='sscp_prior_cache_')
    rows = []
    try:
        if osp.isdir(osp.join(args.demo_root, 'sequences', '00')):
            cfg = Config.fromfile(
                osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py'))
            ds = to_plain(cfg.train_dataloader.dataset)
            ds.update(
                data_root=args.demo_root, pseudo_label_root=args.demo_root)
            rows.append(
                bench('demo train (seq 00)', ds, osp.join(tmp, 'demo'),
                      args.epochs))
        else:
            print(f'demo tree not found at {args.demo_root} (python '
                  'tools/make_demo_data.py data/sscp_demo); skipped')
        if osp.isdir(osp.join(args.real_root, 'sequences', '00')):
            ds = dict(
                type='SemanticKittiSSCDataset',
                data_root=args.real_root,
                sequences=['00'],
                z_offset=1,
                max_frames=2,
                pipeline=[
                    dict(type='LoadLidarScan'),
                    dict(type='LoadPseudoLabels', source='gt'),
                    dict(
                        type='RaycastVisibility',
                        delta=0.2,
                        safety_margin=5,
                        mode='ours'),
                    dict(
                        type='BuildPriorTensor',
                        semantic=True,
                        visibility=True),
                    dict(type='RandomFlipSSC', flip_ratio_y=0.5),
                    dict(type='PackSSCInputs', keys=('prior', )),
                ])
            rows.append(
                bench('real sample (seq 00)', ds, osp.join(tmp, 'real'),
                      args.epochs))
        else:
            print(f'real sample not found at {args.real_root}; skipped')
    finally:
        if not args.cache_dir:
            shutil.rmtree(tmp, ignore_errors=True)

    print(f'\nthreads={args.threads}, epochs={args.epochs} (+1 warm-up), '
          'main process, no model; load average '
          f'{os.getloadavg()[0]:.1f}')
    print('epoch: ms per frame of the whole train pipeline, median (fastest '
          'epoch); prior step: median ms of the three prior transforms vs '
          'a CachedPriors hit')
    print(f'{"data":22s} {"frames":>6s} {"epoch no cache":>16s} '
          f'{"cached":>14s} {"speed-up":>8s} {"prior step":>16s} '
          f'{"precompute":>11s} {"KiB/frame":>9s}')
    for r in rows:
        print(f'{r["name"]:22s} {r["frames"]:6d} '
              f'{r["plain"]:8.1f} ({r["plain_min"]:5.1f}) '
              f'{r["cached"]:6.1f} ({r["cached_min"]:5.1f}) '
              f'{r["speedup"]:7.1f}x '
              f'{r["step_plain"]:6.1f} -> {r["step_cached"]:5.1f} '
              f'{r["precompute"]:9.1f} s {r["kib"]:9.1f}')


if __name__ == '__main__':
    main()
