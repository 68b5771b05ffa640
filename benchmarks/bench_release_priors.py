"""Time the SSC-Priors release's input grid, ours and (optionally) theirs.

For each of the release's four inputs (semantics none | labels x visibility
none | dense) over the scans of a SemanticKITTI tree (default: the real
sample), the median wall time per scan of

* ours: ``RaycastVisibility(mode='release')`` (dense only) +
  ``BuildPriorTensor(coding='release')`` on loaded points and labels;
* with ``--official DIR`` (a checkout of astra-vision/SSC-Priors @a6690b3,
  kept outside this repository): its ``priors.build_input`` on the same
  arrays, and the number of differing voxels (ours mapped to its values).

Usage::

    python benchmarks/bench_release_priors.py [--root SAMPLE] [--threads 2]
        [--official /path/to/SSC-Priors] [--codegen host|avx2|NAME]
"""
import argparse
import os
import os.path as osp
import statistics
import sys
import time

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
INPUTS = [('none', 'none'), ('none', 'dense'), ('labels', 'none'),
          ('labels', 'dense')]


def parse_args() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument(
        '--root',
        default=osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'),
        help='tree with sequences/XX/{velodyne,labels}/')
    p.add_argument('--threads', type=int, default=2)
    p.add_argument('--official', help='SSC-Priors checkout (outside)')
    p.add_argument('--codegen', default='host')
    return p.parse_args()


def _scans(root: str):
    seq_root = osp.join(root, 'sequences')
    for seq in sorted(os.listdir(seq_root)):
        vel = osp.join(seq_root, seq, 'velodyne')
        for name in sorted(os.listdir(vel)):
            frame = name[:-4]
            yield (seq, frame, osp.join(vel, name),
                   osp.join(seq_root, seq, 'labels', f'{frame}.label'))


def main() -> None:
    args = parse_args()
    sys.path.insert(0, REPO)
    from benchmarks.bench_priors import set_codegen
    target = set_codegen(args.codegen)
    import numpy as np
    import torch

    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.datasets.transforms import (BuildPriorTensor,
                                                 RaycastVisibility)
    from sscp_plugin.ops.release_priors import release_values
    torch.set_num_threads(args.threads)
    official = None
    if args.official:
        sys.path.insert(0, osp.abspath(args.official))
        import priors as official  # noqa: F811 (their module, outside)
    vis = RaycastVisibility(mode='release', num_threads=args.threads)
    builders = {
        (s, v):
        BuildPriorTensor(
            semantic=s != 'none', visibility=v == 'dense', coding='release')
        for s, v in INPUTS
    }
    ours, theirs, diff = ({k: [] for k in INPUTS} for _ in range(3))
    scans = list(_scans(args.root))
    for i, (seq, frame, scan, label) in enumerate(scans):
        pts = np.fromfile(scan, np.float32).reshape(-1, 4)
        raw = np.fromfile(label, np.uint32) & 0xFFFF
        train = SEMANTIC_KITTI.raw_to_train(raw).astype(np.int64)
        for sem, v in INPUTS:
            res = dict(points=pts, token=f'{seq}/{frame}')
            if sem != 'none':
                res['pts_semantic_mask'] = train
            t0 = time.perf_counter()
            if v == 'dense':
                res = vis(res)
            prior = builders[(sem, v)](res)['prior']
            ours[(sem, v)].append(time.perf_counter() - t0)
            if official is not None:
                lab = (
                    np.ones(len(pts), np.int32) if sem == 'none' else np.where(
                        train == 0, 255, train).astype(np.int32))
                t0 = time.perf_counter()
                grid = official.build_input(pts[:, :3], lab, v)
                theirs[(sem, v)].append(time.perf_counter() - t0)
                diff[(sem,
                      v)].append(int((release_values(prior) != grid).sum()))
        print(f'\r{i + 1}/{len(scans)} scans', end='', file=sys.stderr)
    print(file=sys.stderr)
    print(f'{len(scans)} scans of {args.root}, {args.threads} threads, '
          f'numba target {target}; median (first scan = warm-up excluded)')
    head = '| semantics | visibility | ours (ms) |'
    if official is not None:
        head += ' release (ms) | ratio | differing voxels |'
    print(head)
    print('|' + '---|' * (head.count('|') - 1))
    for key in INPUTS:
        m = statistics.median(ours[key][1:]) * 1e3
        row = f'| {key[0]} | {key[1]} | {m:.1f} |'
        if official is not None:
            r = statistics.median(theirs[key][1:]) * 1e3
            row += f' {r:.0f} | {r / m:.0f}x | {sum(diff[key])} |'
        print(row)


if __name__ == '__main__':
    main()
