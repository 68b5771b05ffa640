"""Speed of the K=4 multi-frame visibility prior vs the single-frame prior.

Usage::

    NUMBA_NUM_THREADS=2 python benchmarks/bench_multi_frame.py \
        [DATA_ROOT] [--iters 5] [--max-past-points 60000 40000] \
        [--past-ray-cells 0.3 0.4]

Median wall time per frame of ``RaycastVisibility(mode='ours')`` and of
``RaycastVisibilityMultiFrame(num_past=4)`` (reading and moving the past
scans included; the default one ray per 0.2 m cell of a past scan, and
every past ray) on the real sample's frames with voxels (000005 of every
sequence), after a warm-up, interleaved. The K=4 rows are *cold*: the
transform's past-scan cache is cleared before every call, so all K scans
are read. The *stream* rows run frames 4..9 of every sequence in order, as
a val/test pass does (K-1 of the K past scans come from the cache), with
the single-frame prior timed on the same frames. Results:
docs/multi_frame.md.
"""
import argparse
import os
import platform
import time

import numba
import numpy as np

from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.datasets.transforms import (LoadPseudoLabels,
                                             RaycastVisibility,
                                             RaycastVisibilityMultiFrame)
from sscp_plugin.datasets.transforms.loading import LoadLidarScan
from sscp_plugin.fileio import layout, read_scan

DEFAULT_ROOT = '/work/shared/data/semantickitti_mini'


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('data_root', nargs='?', default=DEFAULT_ROOT)
    ap.add_argument('--sequences', nargs='+', default=['00', '01', '02', '03'])
    ap.add_argument('--iters', type=int, default=5)
    ap.add_argument('--max-past-points', type=int, nargs='*', default=[])
    ap.add_argument('--past-ray-cells', type=float, nargs='*', default=[])
    args = ap.parse_args()
    ds = SemanticKittiSSCDataset(
        data_root=args.data_root,
        sequences=args.sequences,
        z_offset='auto',
        pipeline=[])
    frames = []
    for i in range(len(ds)):
        r = ds.get_data_info(i)
        if r['lidar_path'] and 4 <= int(r['frame_id']) <= 9:
            for t in (LoadLidarScan(), LoadPseudoLabels(source='gt')):
                r = t(r)
            frames.append(r)
    variants = [('single frame (RaycastVisibility)', RaycastVisibility()),
                ('K=4, moving=semantic',
                 RaycastVisibilityMultiFrame(num_past=4, moving='semantic')),
                ('K=4, moving=labels',
                 RaycastVisibilityMultiFrame(num_past=4, moving='labels')),
                ('K=4, moving=semantic, every past return casts a ray '
                 '(past_ray_cell=None)',
                 RaycastVisibilityMultiFrame(
                     num_past=4, moving='semantic', past_ray_cell=None))]
    for c in args.past_ray_cells:
        variants.append((f'K=4, moving=semantic, past_ray_cell={c:g}',
                         RaycastVisibilityMultiFrame(
                             num_past=4, moving='semantic', past_ray_cell=c)))
    for n in args.max_past_points:
        variants.append((f'K=4, moving=semantic, max_past_points={n}',
                         RaycastVisibilityMultiFrame(
                             num_past=4, moving='semantic',
                             max_past_points=n)))
    for _, t in variants:  # warm-up: numba compile / load, pose caches
        t(dict(frames[0]))
    times = {name: [] for name, _ in variants}
    for _ in range(args.iters):
        for r in frames:
            for name, t in variants:  # interleaved: same machine load
                if hasattr(t, 'clear_cache'):
                    t.clear_cache()  # cold: every past scan read
                t0 = time.perf_counter()
                t(dict(r))
                times[name].append(time.perf_counter() - t0)
    # stream order: frames 4..9 of each sequence, the scan cache warm
    stream = []
    for seq in args.sequences:
        for ti in range(4, 10):
            r = dict(
                points=read_scan(layout.scan_path(args.data_root, seq, ti)),
                sequence=seq,
                frame_id=f'{ti:06d}',
                lidar_path=layout.scan_path(args.data_root, seq, ti),
                pts_semantic_mask_path=layout.point_label_path(
                    args.data_root, seq, ti),
                z_offset=frames[0]['z_offset'])
            stream.append(LoadPseudoLabels(source='gt')(r))
    s_single = ('stream: single frame', variants[0][1])
    s_multi = ('stream: K=4, moving=semantic (scan cache warm)',
               variants[1][1])
    for name, _ in (s_single, s_multi):
        times[name] = []
    for _ in range(args.iters):
        s_multi[1].clear_cache()
        for r in stream:
            for name, t in (s_single, s_multi):
                t0 = time.perf_counter()
                t(dict(r))
                times[name].append(time.perf_counter() - t0)
    print(f'{platform.processor() or platform.machine()}, '
          f'{os.cpu_count()} CPUs, numba threads {numba.get_num_threads()}, '
          f'{len(frames)} frames x {args.iters} iterations, z_offset '
          f'{frames[0]["z_offset"]}')
    base = np.median(times[variants[0][0]])
    print('| prior | median (ms) | ratio |\n|---|---:|---:|')
    for name, _ in variants:
        med = np.median(times[name])
        print(f'| {name} | {1e3 * med:.1f} | {med / base:.2f}x |')
    base = np.median(times[s_single[0]])
    for name, _ in (s_single, s_multi):
        med = np.median(times[name])
        print(f'| {name} | {1e3 * med:.1f} | {med / base:.2f}x |')


if __name__ == '__main__':
    main()
