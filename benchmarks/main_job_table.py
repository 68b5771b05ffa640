"""The Markdown table of ``benchmarks/main_job_table.sh``'s runs.

Reads ``OUT/table.tsv`` (one line per run: variant, seed, threads, wall
seconds, log file) and each log's final validation line, and prints, per
thread count and seed, the baseline and main-job IoU / mIoU, the mIoU gain
and both wall times, then the mean +- std over seeds.

Usage::

    python benchmarks/main_job_table.py work_dirs/main_job_table
"""
import argparse
import csv
import os.path as osp
import re
import statistics
import sys
from typing import Dict, Tuple

_VAL = re.compile(r'Epoch\(val\).*?IoU: ([\d.]+).*?mIoU: ([\d.]+)')


def final_metrics(log: str) -> Tuple[float, float]:
    """(IoU, mIoU) of the last ``Epoch(val)`` line of a training log."""
    found = None
    with open(log, errors='replace') as f:
        for line in f:
            m = _VAL.search(line)
            if m:
                found = float(m.group(1)), float(m.group(2))
    if found is None:
        raise SystemExit(f'{log}: no final Epoch(val) line (run failed or '
                         'still running?)')
    return found


def _mean_std(values) -> str:
    if len(values) < 2:
        return f'{values[0]:.1f}'
    return f'{statistics.mean(values):.1f} ± {statistics.stdev(values):.1f}'


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('out', help='the directory main_job_table.sh wrote')
    args = p.parse_args()
    table = osp.join(args.out, 'table.tsv')
    if not osp.isfile(table):
        sys.exit(f'{table}: not found (run benchmarks/main_job_table.sh)')
    runs: Dict[Tuple[str, int, int], dict] = {}
    with open(table) as f:
        for row in csv.DictReader(f, delimiter='\t'):
            iou, miou = final_metrics(row['log'])
            runs[row['variant'], int(row['seed']), int(row['threads'])] = \
                dict(wall=float(row['wall_s']), iou=iou, miou=miou)
    print('| threads | seed | baseline IoU / mIoU | main job IoU / mIoU | '
          'Δ mIoU | wall baseline / main job |')
    print('|---:|---:|---:|---:|---:|---:|')
    summary = []
    for threads in sorted({k[2] for k in runs}, reverse=True):
        gains, walls = [], []
        for seed in sorted({k[1] for k in runs if k[2] == threads}):
            b = runs.get(('baseline', seed, threads))
            m = runs.get(('prior', seed, threads))
            if not (b and m):
                continue
            gain = m['miou'] - b['miou']
            gains.append(gain)
            walls.append(m['wall'])
            print(f'| {threads} | {seed} | {b["iou"]:.1f} / {b["miou"]:.1f} '
                  f'| {m["iou"]:.1f} / {m["miou"]:.1f} | {gain:+.1f} | '
                  f'{b["wall"] / 60:.1f} / {m["wall"] / 60:.1f} min |')
        if gains:
            held = sum(g >= 5 for g in gains)
            summary.append(
                f'{threads} thread(s): Δ mIoU {_mean_std(gains)} '
                f'(≥ 5 on {held} of {len(gains)} seeds); main job wall '
                f'{min(walls) / 60:.1f}–{max(walls) / 60:.1f} min')
    print()
    for line in summary:
        print(f'- {line}')


if __name__ == '__main__':
    main()
