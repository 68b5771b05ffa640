"""Our generator's files against the SemanticKITTI release on the real sample.

For every frame of ``semantickitti_mini`` that has a release ``voxels/*.bin``
and its scans (frames 000000 and 000005 of sequences 00-03), the frame is
built with the sample's scans (a 10- or 5-scan window: the sample holds the
first 10 scans only; the release used 71) in the v1.0 layout of the
sample, and compared with the release:

* ``.bin``: identical bytes (the input scan, same rules: must be exact);
* every voxel our window fills lies in the release's ``.occluded`` and
  outside its ``.invalid`` (a fill outside would be a rule error: more scans
  can only add occupancy, so they can only grow ``.occluded`` and shrink
  ``.invalid`` where we fill);
* which share of the release's ``.occluded`` / ``.invalid`` ours
  reproduces (short windows see less, so these are below 1 by design).

Usage::

    python benchmarks/ssc_labels_vs_release.py [--real-root DIR]
"""
import argparse
import os.path as osp
import sys

import numpy as np

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))
DEFAULT_REAL = osp.normpath(
    osp.join(REPO, '..', 'shared', 'data', 'semantickitti_mini'))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--real-root', default=DEFAULT_REAL)
    args = p.parse_args(argv)
    sys.path.insert(0, REPO)
    from sscp_plugin.fileio import layout
    from sscp_plugin.fileio.semantickitti import read_voxel_mask
    from sscp_plugin.ssc_labels import ScanSequence, voxelize_frame
    root = args.real_root
    print('| frame | scans | .bin identical | filled voxels | filled in '
          'release .occluded | filled in release .invalid | release '
          '.occluded reproduced | release .invalid also ours | our .invalid '
          'in release .invalid |')
    print('|---|---:|---|---:|---:|---:|---:|---:|---:|')
    for seq_id in ('00', '01', '02', '03'):
        seq = ScanSequence(root, seq_id)
        for frame in range(0, seq.num_scans, 5):
            release_bin = layout.voxel_path(root, seq_id, frame, 'bin')
            if not osp.isfile(release_bin):
                continue
            res = voxelize_frame(seq, frame)
            files = res.files('v1.0')
            same = np.packbits(
                files['bin'],
                bitorder='big').tobytes() == open(release_bin, 'rb').read()
            rel = {
                k:
                read_voxel_mask(layout.voxel_path(root, seq_id, frame,
                                                  k)).reshape(-1)
                for k in ('occluded', 'invalid')
            }
            filled = files['label'] > 0
            occl, inv = files['occluded'], files['invalid']
            print(
                f'| {seq_id}/{frame:06d} | {len(res.scans)} | '
                f'{"yes" if same else "NO"} | {int(filled.sum()):,} | '
                f'{rel["occluded"][filled].mean():.2%} | '
                f'{int(rel["invalid"][filled].sum())} | '
                f'{(occl & rel["occluded"]).sum() / rel["occluded"].sum():.1%}'
                f' | {(inv & rel["invalid"]).sum() / rel["invalid"].sum():.1%}'
                f' | {(inv & rel["invalid"]).sum() / max(1, inv.sum()):.1%} |')


if __name__ == '__main__':
    main()
