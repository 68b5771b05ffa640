"""Time ``sscp-infer`` per scan and backbone: reading, priors, forward,
writing, and the inferencer's own overhead (the rest of the wall time).

Each backbone (random weights: the time does not depend on them) runs
``infer_scans`` on real scans of the sample (labels/ as the per-point
labels), one warm-up scan first (numba compilation, allocator), then the
median of the timed scans is printed and written as JSON.

Usage::

    python benchmarks/bench_inferencer.py [--root SAMPLE] [--scans N]
        [--backbones lmscnet-ss ssa-sc js3c-net semcity-ae]
        [--outputs label npz ply png] [--threads 2] [--json OUT]
"""
import argparse
import json
import os
import os.path as osp
import sys
import tempfile

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
CONFIGS = {
    'lmscnet-ss': 'demo/lmscnet-ss_prior_demo.py',
    'ssa-sc': 'demo/ssa-sc_prior_demo.py',
    'js3c-net': 'demo/js3c-net_prior_demo.py',
    'semcity-ae': 'semcity-ae/semcity-ae_sem-wi-vis_1xb4-50e_semantickitti.py',
}


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument(
        '--root',
        default=osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'))
    p.add_argument('--sequence', default='00')
    p.add_argument('--scans', type=int, default=3, help='timed scans')
    p.add_argument('--backbones', nargs='+', default=list(CONFIGS))
    p.add_argument(
        '--outputs', nargs='+', default=['label', 'npz', 'ply', 'png'])
    p.add_argument('--threads', type=int, default=2)
    p.add_argument('--json', help='write the medians here')
    return p.parse_args()


def main() -> int:
    args = parse_args()
    os.environ.setdefault('OMP_NUM_THREADS', str(args.threads))
    import torch
    torch.set_num_threads(args.threads)
    sys.path.insert(0, REPO)
    from sscp_plugin.apis import SSCInferencer, infer_scans
    from sscp_plugin.fileio import layout
    frames = layout.list_sequence_frames(args.root, args.sequence,
                                         'velodyne')[:args.scans + 1]
    scans = [layout.scan_path(args.root, args.sequence, f) for f in frames]
    labels = osp.join(args.root, 'sequences', args.sequence, 'labels')
    table = {}
    for name in args.backbones:
        torch.manual_seed(0)
        inf = SSCInferencer(
            osp.join(REPO, 'configs', CONFIGS[name]),
            None,
            device='cpu',
            labels=labels)
        with tempfile.TemporaryDirectory() as out:
            infer_scans(
                inf,
                scans[:1],
                out,
                args.outputs,
                viewer='none',
                progress=False)  # warm-up
            summary = infer_scans(
                inf,
                scans[1:],
                out,
                args.outputs,
                viewer='none',
                progress=False)
        assert not summary.failed, summary.failed
        med = summary.stage_medians()
        med['overhead_of_forward'] = med['other'] / med['forward']
        table[name] = med
        print(
            f'{name:11s} total {med["total"]:7.2f} s | read '
            f'{med["read"]:.3f} priors {med["priors"]:.3f} forward '
            f'{med["forward"]:.2f} write {med["write"]:.2f} | overhead '
            f'{1e3 * med["other"]:.1f} ms = '
            f'{100 * med["overhead_of_forward"]:.2f} % of the forward',
            flush=True)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(
                dict(
                    scans=len(scans) - 1,
                    outputs=args.outputs,
                    threads=args.threads,
                    medians=table),
                f,
                indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
