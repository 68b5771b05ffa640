"""What freezing the start-up heap saves a ``sscp-train`` / ``sscp-test`` run.

``sscp_plugin.cli.common.run_console`` calls ``gc.freeze()`` before the
CLI's main: the ~400k objects that importing torch, mmengine and the plugin
built are never garbage, and each full collection walks all of them
(mmengine's ``BaseDataset`` collects once per dataset build; the interpreter
collects at exit; a forked dataloader worker that collects writes to every
page of them). Timed here, each in fresh interpreters that import what
``tools/train.py`` imports, frozen vs not, alternating:

* one ``gc.collect()`` (median of 5 per interpreter);
* the interpreter's exit (from the end of the script to the process end).

Usage::

    python benchmarks/bench_cli_heap.py            # 5 interpreters each
    python benchmarks/bench_cli_heap.py --runs 9
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CHILD = r'''
import gc, json, statistics, sys, time
import sscp_plugin.cli.train  # what tools/train.py imports
if sys.argv[1] == 'frozen':
    gc.freeze()
times = []
for _ in range(5):
    t = time.perf_counter()
    gc.collect()
    times.append(time.perf_counter() - t)
print(json.dumps(dict(collect=statistics.median(times),
                      objects=len(gc.get_objects()),
                      frozen=gc.get_freeze_count(), end=time.time())))
sys.stdout.flush()
'''


def run_once(mode: str) -> dict:
    proc = subprocess.run([sys.executable, '-c', CHILD, mode],
                          capture_output=True,
                          text=True,
                          check=True,
                          env=dict(os.environ, OMP_NUM_THREADS='1'))
    done = time.time()
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    info['exit'] = done - info.pop('end')
    return info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--runs', type=int, default=5)
    args = parser.parse_args()
    results = {'not frozen': [], 'frozen': []}
    for _ in range(args.runs):  # alternate: a drifting machine hits both
        results['not frozen'].append(run_once('plain'))
        results['frozen'].append(run_once('frozen'))
    print(f'{args.runs} interpreters each (median), '
          f'python {sys.version.split()[0]}')
    print(
        '| heap | objects a collection walks | frozen | gc.collect() | exit |')
    print('|---|---|---|---|---|')
    for name, rows in results.items():
        med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
        print(f'| {name} | {med["objects"]:,.0f} | {med["frozen"]:,.0f} | '
              f'{med["collect"] * 1e3:.1f} ms | {med["exit"]:.2f} s |')


if __name__ == '__main__':
    main()
