"""Evidence quality of the multi-frame visibility prior on the real sample.

Needs a dense GT tree (every frame), built outside the repo::

    python tools/make_ssc_labels.py /work/shared/data/semantickitti_mini \
        --sequences 00 01 02 03 --out /tmp/real_dense --dense --link-inputs
    NUMBA_NUM_THREADS=1 python benchmarks/multi_frame_evidence.py \
        /tmp/real_dense [--json out.json]

Per K and moving policy: coverage (share of valid GT-empty voxels marked
EMPTY) and false-empty (share of EMPTY voxels whose GT is a class 1..19;
movable: GT 1..8); the default one past ray per 0.2 m cell and, for K = 4
and 9, every past ray. Results: docs/multi_frame.md.
"""
import argparse
import json
import time
from collections import defaultdict

import numpy as np

from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.datasets.transforms import (LoadPseudoLabels,
                                             RaycastVisibility,
                                             RaycastVisibilityMultiFrame)
from sscp_plugin.datasets.transforms.loading import (LoadLidarScan,
                                                     LoadSSCTarget)

KS = (0, 1, 2, 4, 9)
POLICIES = ('none', 'semantic', 'labels')
FIELDS = ('gt_empty', 'covered', 'empty', 'false_empty', 'false_movable')


def counts(vis: np.ndarray, gt: np.ndarray) -> dict:
    """The voxel counts behind coverage and false-empty."""
    empty = vis == 1
    gt_empty = gt == 0
    occ = (gt >= 1) & (gt <= 19)
    mov = (gt >= 1) & (gt <= 8)
    return dict(
        gt_empty=int(gt_empty.sum()),
        covered=int((empty & gt_empty).sum()),
        empty=int(empty.sum()),
        false_empty=int((empty & occ).sum()),
        false_movable=int((empty & mov).sum()))


def variants(extra_points=None, radius=None, ray_cells=()):
    """``(name, K, policy, transform)`` of every measured prior."""
    out = [('K=0', 0, '-', RaycastVisibility(mode='ours'))]
    for k in KS[1:]:
        for pol in POLICIES:
            kw = {} if radius is None else dict(moving_radius=radius)
            out.append((f'K={k}', k, pol,
                        RaycastVisibilityMultiFrame(
                            num_past=k, stride=1, moving=pol, **kw)))
    for k in (4, 9):  # the exact rule the ray subset approximates
        out.append((f'K={k}, every past ray', k, 'semantic',
                    RaycastVisibilityMultiFrame(
                        num_past=k, moving='semantic', past_ray_cell=None)))
    for c in ray_cells:  # coarser ray pooling: fewer, cheaper past rays
        out.append((f'K=4, past_ray_cell={c:g}', 4, 'semantic',
                    RaycastVisibilityMultiFrame(
                        num_past=4, moving='semantic', past_ray_cell=c)))
    for n in extra_points or ():
        out.append((f'K=4 max_past_points={n}', 4, 'semantic',
                    RaycastVisibilityMultiFrame(
                        num_past=4, moving='semantic', max_past_points=n)))
    return out


def table(rows, title):
    lines = [
        f'{title}', '', '| prior | moving | frames | coverage | false-empty | '
        'false-empty, movable |', '|---|---|---:|---:|---:|---:|'
    ]
    for name, pol, n, c in rows:
        cov = c['covered'] / max(c['gt_empty'], 1)
        fe = c['false_empty'] / max(c['empty'], 1)
        fm = c['false_movable'] / max(c['empty'], 1)
        lines.append(f'| {name} | {pol} | {n} | {100 * cov:.2f} % | '
                     f'{100 * fe:.3f} % | {100 * fm:.3f} % |')
    return '\n'.join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('data_root', help='dense GT tree (make_ssc_labels.py)')
    ap.add_argument('--sequences', nargs='+', default=['00', '01', '02', '03'])
    ap.add_argument('--max-past-points', type=int, nargs='*', default=[])
    ap.add_argument('--moving-radius', type=int, default=None)
    ap.add_argument('--past-ray-cells', type=float, nargs='*', default=[])
    ap.add_argument(
        '--only-k4',
        action='store_true',
        help='measure K=0 and the K=4 semantic variants only')
    ap.add_argument('--json', help='write the per-frame counts here')
    args = ap.parse_args()
    ds = SemanticKittiSSCDataset(
        data_root=args.data_root,
        sequences=args.sequences,
        z_offset='auto',
        pipeline=[],
        lazy_init=False)
    load = [LoadLidarScan(), LoadSSCTarget(), LoadPseudoLabels(source='gt')]
    vs = variants(args.max_past_points, args.moving_radius,
                  args.past_ray_cells)
    if args.only_k4:
        vs = [v for v in vs if v[1] == 0 or (v[1] == 4 and v[2] == 'semantic')]
    per_frame = []
    t0 = time.perf_counter()
    for i in range(len(ds)):
        r = ds.get_data_info(i)
        for t in load:
            r = t(r)
        gt = np.asarray(r['gt_ssc'])
        row = dict(token=r['token'], frame=int(r['frame_id']), res={})
        for name, k, pol, t in vs:
            out = t(dict(r))
            row['res'][f'{name}|{pol}'] = dict(
                counts(out['visibility'], gt),
                used=int(out.get('num_past_scans', 0)))
        per_frame.append(row)
    dt = time.perf_counter() - t0
    z = ds.get_data_info(0)['z_offset']
    print(f'{len(per_frame)} frames, z_offset={z}, {dt:.0f} s')

    def agg(select):
        rows = []
        for name, k, pol, _ in vs:
            key = f'{name}|{pol}'
            c = defaultdict(int)
            n = 0
            for f in per_frame:
                if select(f, k):
                    n += 1
                    for fld in FIELDS:
                        c[fld] += f['res'][key][fld]
            rows.append((name, pol, n, c))
        return rows

    kmax = max(KS)
    print(
        table(
            agg(lambda f, k: f['frame'] >= kmax),
            f'Frames with a full past for every K (t >= {kmax}):'))
    print()
    print(
        table(
            agg(lambda f, k: f['frame'] >= k),
            'Per K, the frames with a full past for that K (t >= K):'))
    print()
    print(table(agg(lambda f, k: True), 'All frames:'))
    print()
    for k in KS[1:]:
        if f'K={k}|none' not in per_frame[0]['res']:
            continue  # --only-k4
        fewer = sum(1 for f in per_frame
                    if f['res'][f'K={k}|none']['used'] < k)
        print(f'K={k}: {fewer} of {len(per_frame)} frames had fewer than '
              f'{k} past scans')
    if args.json:
        with open(args.json, 'w') as fh:
            json.dump(per_frame, fh, indent=1)


if __name__ == '__main__':
    main()
