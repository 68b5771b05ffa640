"""Seconds per scan of WaffleIron pseudo-labelling, with and without TTA.

Times what ``tools/make_pseudo_labels.py`` does for one scan, end to end
except the file writes: the preprocessing (features, augmentation, voxel
downsampling, crop, cells, k-d tree neighbours and upsampling) and the
forward of every vote, then the summed softmax and the labels
(:func:`sscp_plugin.models.waffleiron.tta_predict`). The model is the
config's (default: the official 48-256), norms folded as the official
evaluation runs it, with random weights unless ``--checkpoint`` is given
(the time does not depend on the weights). The scan defaults to
``sequences/00/velodyne/000000.bin`` of the shared real sample (124,668
points).

Usage::

    python benchmarks/bench_waffleiron.py                   # 48-256, 1 vote
    python benchmarks/bench_waffleiron.py --tta 12 --repeat 2
    python benchmarks/bench_waffleiron.py --threads 2 --tta 1 --tta 4
    python benchmarks/bench_waffleiron.py --device cuda --amp --tta 12
    python benchmarks/bench_waffleiron.py \\
        --config configs/waffleiron/waffleiron-tiny_demo.py   # quick check

Prints one line per vote count: seconds per scan (median of ``--repeat``
timed runs after ``--warmup``), seconds per vote, and the setting.
"""
import argparse
import os
import os.path as osp
import statistics
import time

import torch

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
DEFAULT_CONFIG = osp.join(REPO, 'configs', 'waffleiron',
                          'waffleiron-48-256_semantickitti.py')
SAMPLE_CANDIDATES = [
    os.environ.get('SSCP_REAL_SAMPLE', ''),
    osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'),
    '/work/shared/data/semantickitti_mini',
]


def default_scan() -> str:
    """Frame 00/000000 of the shared real sample (first candidate found)."""
    for root in SAMPLE_CANDIDATES:
        path = osp.join(root, 'sequences', '00', 'velodyne', '000000.bin')
        if root and osp.isfile(path):
            return osp.normpath(path)
    raise SystemExit('no real sample found (set SSCP_REAL_SAMPLE or --scan)')


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--config', default=DEFAULT_CONFIG)
    p.add_argument('--checkpoint', default=None, help='weights (optional)')
    p.add_argument('--scan', default=None, help='a velodyne .bin')
    p.add_argument(
        '--tta',
        type=int,
        action='append',
        help='votes per scan (repeatable; default 1)')
    p.add_argument('--batch-size', type=int, default=1, help='votes/forward')
    p.add_argument('--repeat', type=int, default=3, help='timed runs')
    p.add_argument('--warmup', type=int, default=1, help='untimed runs')
    p.add_argument('--threads', type=int, default=None, help='torch threads')
    p.add_argument('--device', default='cpu', choices=('cpu', 'cuda'))
    p.add_argument('--amp', action='store_true', help='CUDA float16')
    return p.parse_args()


def main() -> None:
    args = parse_args()
    from mmengine.config import Config

    from sscp_plugin.fileio import read_scan
    from sscp_plugin.models.waffleiron import (load_segmentor_checkpoint,
                                               tta_predict)
    from sscp_plugin.registry import MODELS, build_in_scope
    if args.threads:
        torch.set_num_threads(args.threads)
    scan_path = args.scan or default_scan()
    scan = read_scan(scan_path)
    torch.manual_seed(0)
    model = build_in_scope(MODELS, Config.fromfile(args.config).model)
    if args.checkpoint:
        load_segmentor_checkpoint(model, args.checkpoint)
    device = torch.device(args.device)
    model.to(device).fold_norms()

    def sync():
        if device.type == 'cuda':
            torch.cuda.synchronize(device)

    print(f'{osp.basename(args.config)} on {scan_path} ({len(scan):,} '
          f'points), {args.device}, {torch.get_num_threads()} torch '
          f'thread(s), amp={args.amp}, batch {args.batch_size}')
    for votes in args.tta or [1]:
        times = []
        for i in range(args.warmup + args.repeat):
            sync()
            t0 = time.perf_counter()
            tta_predict(
                model,
                scan,
                num_votes=votes,
                seed=i,
                batch_size=args.batch_size,
                amp=args.amp)
            sync()
            if i >= args.warmup:
                times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        print(f'tta {votes:3d}: {med:8.2f} s per scan ({med / votes:.2f} s '
              f'per vote; runs {", ".join(f"{t:.2f}" for t in times)})')


if __name__ == '__main__':
    main()
