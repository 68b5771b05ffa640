"""Our generator against the official one's output, file by file.

Build the official ``gen_data`` outside this repository (docs/ssc_labels.md,
"Against the official tool"), run it on a sequence, then::

    python benchmarks/ssc_labels_vs_official.py DATA_ROOT --sequences 00 \\
        --official OFFICIAL_DIR [--stride 5 | --dense] [--window 70]

``OFFICIAL_DIR/XX/NNNNNN.{bin,label,invalid,occluded}`` is what
``gen_data CONFIG DATA_ROOT/sequences/XX OFFICIAL_DIR/XX`` wrote (the v1.1
layout of today's tool). Every frame the official tool wrote is built here
in memory (nothing is written) and compared: identical files per kind and
the number of differing voxels.
"""
import argparse
import os
import os.path as osp
import sys

import numpy as np

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
KINDS = ('bin', 'label', 'invalid', 'occluded')


def _values(raw: bytes, kind: str) -> np.ndarray:
    if kind == 'label':
        return np.frombuffer(raw, np.uint16)
    return np.unpackbits(np.frombuffer(raw, np.uint8))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('data_root')
    p.add_argument('--sequences', nargs='+', required=True)
    p.add_argument('--official', required=True)
    p.add_argument('--window', type=int, default=70)
    args = p.parse_args(argv)
    sys.path.insert(0, REPO)
    from sscp_plugin.ssc_labels import (ScanSequence, VoxelizerRules,
                                        voxelize_frame)
    total = {k: [0, 0, 0] for k in KINDS}  # files, identical, voxels differ
    for seq_id in args.sequences:
        seq = ScanSequence(args.data_root, seq_id,
                           VoxelizerRules(window=args.window))
        off_dir = osp.join(args.official, seq_id)
        frames = sorted({
            int(f.split('.')[0])
            for f in os.listdir(off_dir) if f.endswith('.label')
        })
        for frame in frames:
            ours = voxelize_frame(seq, frame).files('v1.1')
            for kind in KINDS:
                with open(osp.join(off_dir, f'{frame:06d}.{kind}'), 'rb') as f:
                    theirs = _values(f.read(), kind)
                mine = ours[kind].astype(theirs.dtype)
                n_diff = int((theirs != mine).sum())
                total[kind][0] += 1
                total[kind][1] += n_diff == 0
                total[kind][2] += n_diff
    print('| file | frames | identical files | differing voxels |')
    print('|---|---:|---:|---:|')
    for kind, (n, same, diff) in total.items():
        print(f'| .{kind} | {n} | {same} | {diff} |')


if __name__ == '__main__':
    main()
