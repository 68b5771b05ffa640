"""Seconds per frame of the SSC ground-truth generator (tools/make_ssc_labels).

Two windows, each timed per step with 1 worker (accumulate = read, filter
and move the scans; vote; occlusion; invalid; median over the frames) and
as the tool's wall time per frame with ``--workers`` processes:

* **10-scan window**: the real SemanticKITTI sample (frame 000000 of
  sequences 00-03: the frame and its 9 later scans), when present;
* **10-scan and 70-scan windows on a synthetic drive**: the demo simulator
  (HDL-64E, ~120k returns per scan) writing every scan of an 80-scan
  sequence; frames 0, 5, ..., with ``--window 9`` and ``--window 70``.

Numba compilation is excluded (one warm-up frame). Targets (issue 14): at
most 1 s per frame for a 10-scan window and 5 s for a 70-scan window with 2
workers; the official C++ tool needs about 2 s per 10-scan frame on the
project's 2-core machines.

Usage::

    python benchmarks/bench_ssc_labels.py [--workers 2] [--real-root DIR]
"""
import argparse
import os.path as osp
import shutil
import statistics
import sys
import tempfile
import time

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
DEFAULT_REAL = osp.normpath(
    osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'))
STEPS = ('accumulate', 'vote', 'occlusion', 'invalid')


def split_timings(root, sequences, frames, rules):
    """Per-step seconds of every frame, 1 worker, this process."""
    from sscp_plugin.ssc_labels import ScanSequence, voxelize_frame
    rows = []
    for seq_id in sequences:
        seq = ScanSequence(root, seq_id, rules)
        for f in frames:
            t0 = time.perf_counter()
            res = voxelize_frame(seq, f)
            rows.append(
                dict(
                    res.timings,
                    total=time.perf_counter() - t0,
                    scans=len(res.scans)))
    return rows


def tool_wall(root, sequences, frames, rules, workers):
    """Wall seconds per frame of make_ssc_labels (writing included)."""
    from sscp_plugin.ssc_labels import make_ssc_labels
    out = tempfile.mkdtemp(prefix='bench_ssc_labels_')
    try:
        t0 = time.perf_counter()
        summary = make_ssc_labels(
            root,
            sequences,
            out_root=out,
            rules=rules,
            frames=frames,
            workers=workers,
            progress=False)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return wall / max(1, len(summary['written'])), len(summary['written'])


def report(name, rows, per_frame, n_frames, workers):
    med = {
        k: statistics.median(r[k] for r in rows)
        for k in STEPS + ('total', )
    }
    scans = sorted({r['scans'] for r in rows})
    print(f'| {name} | {"/".join(map(str, scans))} | ' +
          ' | '.join(f'{med[k]:.3f}' for k in STEPS) +
          f' | {med["total"]:.2f} | {per_frame:.2f} ({n_frames} frames, '
          f'{workers} workers) |')


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--workers', type=int, default=2)
    p.add_argument('--real-root', default=DEFAULT_REAL)
    p.add_argument(
        '--synthetic-frames',
        type=int,
        default=4,
        help='frames of the synthetic drive per window')
    args = p.parse_args(argv)
    sys.path.insert(0, REPO)
    from sscp_plugin.demo.generate import generate_demo_dataset
    from sscp_plugin.ssc_labels import VoxelizerRules
    print('| window | scans per frame | accumulate s | vote s | '
          'occlusion s | invalid s | 1 worker s/frame | tool s/frame |')
    print('|---|---|---:|---:|---:|---:|---:|---:|')
    warmed = False
    if osp.isdir(osp.join(args.real_root, 'sequences', '00')):
        rules = VoxelizerRules(window=9)
        seqs = ['00', '01', '02', '03']
        split_timings(args.real_root, ['00'], [0], rules)  # numba warm-up
        warmed = True
        rows = split_timings(args.real_root, seqs, [0], rules)
        per_frame, n = tool_wall(args.real_root, seqs, [0], rules,
                                 args.workers)
        report('10 scans, real sample (00-03 frame 0)', rows, per_frame, n,
               args.workers)
    tmp = tempfile.mkdtemp(prefix='bench_ssc_drive_')
    try:
        n_vox = 16  # 80 scans: frames 0 and 5 get full 70-scan windows
        generate_demo_dataset(
            tmp, sequences={'00': n_vox}, write_all_scans=True, progress=False)
        for window in (9, 70):
            rules = VoxelizerRules(window=window)
            frames = [
                5 * i for i in range(args.synthetic_frames)
                if 5 * i + window < 5 * n_vox
            ]
            if not warmed:
                split_timings(tmp, ['00'], [frames[0]], rules)
                warmed = True
            rows = split_timings(tmp, ['00'], frames, rules)
            per_frame, n = tool_wall(tmp, ['00'], frames, rules, args.workers)
            report(f'{window + 1} scans, synthetic drive', rows, per_frame, n,
                   args.workers)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
