"""How much the baselines' two possible occupancy sources differ.

The LMSCNet / SSA-SC originals read their input occupancy from the release's
``voxels/NNNNNN.bin``; our configs voxelize the frame's own scan
(``velodyne/NNNNNN.bin``) with the grid rule every prior uses. This prints,
per frame with both files, the occupied voxels of each source, the voxels
only one of them has and their IoU (z offset detected per frame, as the
dataset does).

    python benchmarks/occupancy_source.py [DATA_ROOT]

DATA_ROOT holds ``sequences/`` (default ``../shared/data/semantickitti_mini``).
"""
import argparse
import glob
import os.path as osp

import numpy as np

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, detect_z_offset
from sscp_plugin.fileio.semantickitti import read_scan, read_voxel_mask


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument(
        'data_root', nargs='?', default='../shared/data/semantickitti_mini')
    root = parser.parse_args().data_root
    rows = []
    for vox in sorted(
            glob.glob(osp.join(root, 'sequences', '*', 'voxels', '*.bin'))):
        seq_dir = osp.dirname(osp.dirname(vox))
        scan_path = osp.join(seq_dir, 'velodyne', osp.basename(vox))
        if not osp.exists(scan_path):
            continue
        points = read_scan(scan_path)
        official = read_voxel_mask(vox)
        ious = detect_z_offset(points, official)
        off = max(ious, key=ious.get)
        ours = SEMANTIC_KITTI_GRID.with_z_offset(off).voxelize(points)
        rows.append(
            (f'{osp.basename(seq_dir)}/{osp.basename(vox)[:6]}', off,
             int(ours.sum()), int(official.sum()), int(
                 (ours & ~official).sum()), int(
                     (official & ~ours).sum()), ious[off]))
    print('| frame | z offset | scan voxels | .bin voxels | scan only | '
          '.bin only | IoU |')
    print('|---|---|---|---|---|---|---|')
    for r in rows:
        print(f'| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]} | {r[5]} | '
              f'{r[6]:.4f} |')
    if rows:
        a = np.array([r[2:6] for r in rows], dtype=np.int64).sum(0)
        print(f'| all {len(rows)} | | {a[0]} | {a[1]} | {a[2]} | {a[3]} | '
              f'{(a[0] - a[2]) / (a[0] + a[3]):.4f} |')


if __name__ == '__main__':
    main()
