"""Time the three input priors on a real scan and check them against the
straightforward numpy implementation (``tests/reference_priors.py``).

Reported (wall-clock medians after warm-up, plus the 10th percentile, which
is closer to the quiet-machine figure on a shared box):

* ``RaycastVisibility`` (delta 0.2 m, 5x5x5 safety margin), numba, N threads
  and 1 thread;
* the whole prior path: read scan + labels -> LoadPseudoLabels ->
  RaycastVisibility -> BuildPriorTensor (starting from file paths);
* the torch path on CPU (and on CUDA when available, synchronized): the
  paper-style sampling, all markers of a chunk of rays broadcast at once;
* the reference implementation side by side: speed ratio and the fraction of
  identical voxel states (visibility and the 21-state prior).

Usage::

    python benchmarks/bench_priors.py                 # 2 threads, real scan
    python benchmarks/bench_priors.py --threads 1 --iters 50
    python benchmarks/bench_priors.py --scan S.bin --labels S.label \\
        --z-offset 0
    python benchmarks/bench_priors.py --codegen avx2  # AVX2 code anywhere

``--codegen`` picks the machine code numba generates (set before numba is
imported; its disk cache keeps one entry per target):

* ``host`` (default): this processor's name and features;
* ``avx2``: the code an AVX2-only machine of the fleet runs — CPU name
  ``haswell`` and this processor's features with every AVX-512 one
  switched off, so an AVX-512 machine measures the AVX2 path too;
* any other name: an LLVM CPU name (``znver2``, ``skylake-avx512``, ...) for
  ``NUMBA_CPU_NAME``, with ``NUMBA_CPU_FEATURES`` as set by the caller.
"""
import argparse
import os
import os.path as osp
import statistics
import sys
import time
from typing import Callable, Dict, List

# the repository root locates the sample data and tests/reference_priors.py
# only (sscp_plugin itself is installed)
REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
DATA_ROOT = osp.normpath(
    osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'))


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    # defaults resolved in main(): importing sscp_plugin here would load
    # numba before NUMBA_NUM_THREADS is set
    p.add_argument(
        '--scan',
        help='scan (default: sequence 00, frame 0 of '
        f'{DATA_ROOT})')
    p.add_argument('--labels', help='its point labels (default: same frame)')
    p.add_argument(
        '--z-offset',
        type=int,
        default=1,
        help='voxel layer shift of the data (1 for the v1.0 '
        'sample, 0 for v1.1)')
    p.add_argument(
        '--codegen',
        default='host',
        help="numba's target: host (default), avx2, or an LLVM CPU name")
    p.add_argument('--threads', type=int, default=2)
    p.add_argument('--iters', type=int, default=30)
    p.add_argument('--ref-iters', type=int, default=3)
    p.add_argument('--safety-margin', type=int, default=5)
    p.add_argument(
        '--no-torch', action='store_true', help='skip the torch paths')
    return p.parse_args()


def set_codegen(name: str) -> str:
    """Point numba at the ``--codegen`` target; returns a description."""
    if name == 'host':
        return 'host'
    if name == 'avx2':
        import llvmlite.binding as llvm
        feats = llvm.get_host_cpu_features()
        for key in list(feats):
            if key.startswith('avx512') or key.startswith('amx') or \
                    key.startswith('avx10'):
                feats[key] = False
        os.environ['NUMBA_CPU_NAME'] = 'haswell'
        os.environ['NUMBA_CPU_FEATURES'] = feats.flatten()
        return 'avx2 (haswell, host features without AVX-512)'
    os.environ['NUMBA_CPU_NAME'] = name
    return f'{name} (features: ' \
        f'{os.environ.get("NUMBA_CPU_FEATURES", "the host") or "none"})'


def timeit(fn: Callable[[], object],
           iters: int,
           sync: Callable = None) -> Dict[str, float]:
    """Wall-clock statistics (ms) of ``iters`` calls after one warm-up."""
    fn()
    if sync:
        sync()
    wall: List[float] = []
    cpu: List[float] = []
    for _ in range(iters):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        if sync:
            sync()
        wall.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    wall.sort()
    return dict(
        median=statistics.median(wall),
        p10=wall[max(0,
                     int(0.1 * len(wall)) - 1)],
        cpu=statistics.median(cpu),
        n=iters)


def _reference_module():
    """``tests/reference_priors.py``, loaded from its file (the tests are no
    installed package, and sys.path stays as it is)."""
    import importlib.util
    path = osp.join(REPO, 'tests', 'reference_priors.py')
    spec = importlib.util.spec_from_file_location('reference_priors', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    args = parse_args()
    os.environ.setdefault('NUMBA_NUM_THREADS', str(max(args.threads, 1)))
    codegen = set_codegen(args.codegen)
    import numba
    import numpy as np
    import torch

    import sscp_plugin  # noqa: F401  (picks numba's fork-safe layer first)
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    torch.set_num_threads(args.threads)

    from mmcv.transforms import Compose

    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
    from sscp_plugin.fileio import layout
    args.scan = args.scan or layout.scan_path(DATA_ROOT, 0, 0)
    args.labels = args.labels or layout.point_label_path(DATA_ROOT, 0, 0)
    from sscp_plugin.datasets.transforms import (BuildPriorTensor,
                                                 LoadPseudoLabels,
                                                 RaycastVisibility)
    from sscp_plugin.fileio import read_scan
    from sscp_plugin.ops import raycast_visibility_torch
    ref = _reference_module()
    reference_prior, reference_visibility = (ref.reference_prior,
                                             ref.reference_visibility)

    if not osp.isfile(args.scan):
        sys.exit(f'{args.scan}: scan not found (pass --scan / --labels)')
    load0 = os.getloadavg()
    grid = SEMANTIC_KITTI_GRID.with_z_offset(args.z_offset)
    info = dict(
        lidar_path=args.scan,
        pts_semantic_mask_path=args.labels,
        z_offset=args.z_offset,
        token=osp.basename(args.scan))
    t0 = time.perf_counter()
    ray = RaycastVisibility(safety_margin=args.safety_margin)
    ray_1t = RaycastVisibility(
        safety_margin=args.safety_margin, parallel=False)
    ray(dict(points=read_scan(args.scan), z_offset=args.z_offset))  # JIT
    first_ms = (time.perf_counter() - t0) * 1e3
    path = Compose([
        dict(type='sscp.LoadLidarScan'),
        LoadPseudoLabels(source='gt'), ray,
        BuildPriorTensor()
    ])
    frame = path(dict(info))
    points, labels = frame['points'], frame['pts_semantic_mask']

    rows = []
    res = timeit(lambda: ray(dict(points=points, z_offset=args.z_offset)),
                 args.iters)
    rows.append((f'RaycastVisibility, numba, {args.threads} threads', res))
    ray_ms = res['median']
    res = timeit(lambda: ray_1t(dict(points=points, z_offset=args.z_offset)),
                 args.iters)
    rows.append(('RaycastVisibility, numba, 1 thread', res))
    build = BuildPriorTensor()
    res = timeit(
        lambda: build(
            dict(
                points=points,
                pts_semantic_mask=labels,
                visibility=frame['visibility'],
                z_offset=args.z_offset)), args.iters)
    rows.append(('BuildPriorTensor (21 states)', res))
    res = timeit(lambda: path(dict(info)), args.iters)
    rows.append(('whole path: read scan + labels -> 3 transforms', res))
    path_ms = res['median']
    torch_ms = float('nan')
    if not args.no_torch:
        tp = torch.from_numpy(points)
        res = timeit(
            lambda: raycast_visibility_torch(
                tp, grid, safety_margin=args.safety_margin),
            max(3, args.iters // 6))
        rows.append((f'raycast torch path, CPU, {args.threads} threads', res))
        torch_ms = res['median']
        if torch.cuda.is_available():
            tc = tp.cuda()
            res = timeit(
                lambda: raycast_visibility_torch(
                    tc, grid, safety_margin=args.safety_margin),
                args.iters,
                sync=torch.cuda.synchronize)
            rows.append((f'raycast torch path, CUDA '
                         f'({torch.cuda.get_device_name()})', res))
    ref_vis = reference_visibility(
        points, grid, safety_margin=args.safety_margin)
    res = timeit(
        lambda: reference_visibility(
            points, grid, safety_margin=args.safety_margin),
        max(1, args.ref_iters - 1))
    rows.append(('reference numpy visibility', res))
    ref_ms = res['median']
    ref_prior = reference_prior(points, labels, grid, ref_vis)
    load1 = os.getloadavg()

    vis_same = float((frame['visibility'] == ref_vis).mean())
    prior_same = float((frame['prior'] == ref_prior).mean())
    torch_same = float('nan')
    if not args.no_torch:
        torch_same = float((raycast_visibility_torch(
            torch.from_numpy(points), grid,
            safety_margin=args.safety_margin).numpy() == frame['visibility']
                            ).mean())

    print(f'\nscan {args.scan}: {len(points):,} points, z_offset '
          f'{args.z_offset}, delta 0.2 m, safety margin {args.safety_margin}; '
          f'numba {numba.__version__} ({numba.threading_layer()}), '
          f'torch {torch.__version__}, {os.cpu_count()} CPUs, load average '
          f'{load0[0]:.2f} before / {load1[0]:.2f} after; numba codegen '
          f'{codegen}')
    print(f'first RaycastVisibility call (kernels from the disk cache or '
          f'compiled): {first_ms:.0f} ms\n')
    print('| what | median ms | p10 ms | CPU ms | runs |')
    print('|---|---:|---:|---:|---:|')
    for name, r in rows:
        print(f'| {name} | {r["median"]:.1f} | {r["p10"]:.1f} | '
              f'{r["cpu"]:.1f} | {r["n"]} |')
    counts = np.bincount(frame['visibility'].ravel(), minlength=3)
    print()
    print('| check | value | target |')
    print('|---|---:|---:|')
    print(f'| RaycastVisibility median | {ray_ms:.1f} ms | <= 20 ms |')
    print(f'| whole prior path median | {path_ms:.1f} ms | <= 30 ms |')
    print(f'| speed-up over the paper-style torch sampling (CPU, side by '
          f'side) | {torch_ms / ray_ms:.0f}x | >= 35x |')
    print(f'| speed-up over the numpy reference (visibility) | '
          f'{ref_ms / ray_ms:.0f}x | |')
    print(f'| identical visibility voxels vs reference | {vis_same:.5%} | '
          '>= 99.9 % |')
    print(f'| identical prior states vs reference | {prior_same:.5%} | '
          '>= 99.9 % |')
    print(f'| identical voxels torch vs numba | {torch_same:.5%} | 100 % |')
    print(f'| visibility voxels unknown / empty / occupied | '
          f'{counts[0]:,} / {counts[1]:,} / {counts[2]:,} | |')


if __name__ == '__main__':
    main()
