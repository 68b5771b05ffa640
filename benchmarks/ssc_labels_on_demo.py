"""The demo's ground truth built the SemanticKITTI way, against its own.

The demo generator writes SSC targets from its procedural world (every voxel
of every object, invalid where no ray of the drive could see). This script
simulates the demo's val sequence 08 with every scan written
(``write_all_scans=True``: 40 scans, 8 frames with voxels), builds the
targets again with ``tools/make_ssc_labels.py``'s library from those scans,
point labels and poses (window 70, clamped at the sequence end), and
compares per frame:

* ``.bin`` IoU (the same scan under the two generators' input rules);
* voxels valid in the demo's GT that the tool also calls valid;
* occupancy (label not 0 / 255) among the demo-valid voxels: counts and IoU;
* the raw label where both are occupied;
* tool-occupied voxels the demo calls invalid (must be 0: a return marks a
  voxel that a ray saw).

Usage::

    python benchmarks/ssc_labels_on_demo.py [--workers 2]
"""
import argparse
import os.path as osp
import shutil
import sys
import tempfile
import time

REPO = osp.dirname(osp.dirname(osp.abspath(__file__)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--workers', type=int, default=2)
    args = p.parse_args(argv)
    sys.path.insert(0, REPO)
    from sscp_plugin.demo.generate import generate_demo_dataset
    from sscp_plugin.fileio import layout
    from sscp_plugin.fileio.semantickitti import (read_voxel_labels,
                                                  read_voxel_mask)
    from sscp_plugin.ssc_labels import make_ssc_labels
    tmp = tempfile.mkdtemp(prefix='ssc_labels_demo_')
    try:
        demo, tool = osp.join(tmp, 'demo'), osp.join(tmp, 'tool')
        generate_demo_dataset(
            demo, sequences={'08': 8}, write_all_scans=True, progress=False)
        t0 = time.perf_counter()
        summary = make_ssc_labels(
            demo, ['08'], out_root=tool, workers=args.workers, progress=False)
        wall = time.perf_counter() - t0
        print(f'tool: {len(summary["written"])} frames in {wall:.1f} s '
              f'({args.workers} workers)\n')
        print('| frame | scans | .bin IoU | demo-valid also valid in tool '
              '| occupied (demo / tool, demo-valid voxels) | occupancy IoU '
              '| same label where both occupied | tool-occupied in demo '
              'invalid |')
        print('|---|---:|---:|---:|---:|---:|---:|---:|')
        for name in summary['written']:
            seq, frame = name.split('/')
            n_scans = min(40, int(frame) + 71) - int(frame)

            def read(root, kind):
                path = layout.voxel_path(root, seq, frame, kind)
                if kind == 'label':
                    return read_voxel_labels(path)
                return read_voxel_mask(path)

            la, lb = read(demo, 'label'), read(tool, 'label')
            ia, ib = read(demo, 'invalid'), read(tool, 'invalid')
            ba, bb = read(demo, 'bin'), read(tool, 'bin')
            valid = ~ia & (la != 255)
            oa = valid & (la > 0)
            ob = valid & (lb > 0)
            both = oa & ob
            print(f'| {name} | {n_scans} | '
                  f'{(ba & bb).sum() / max(1, (ba | bb).sum()):.3f} | '
                  f'{(valid & ~ib).sum() / valid.sum():.1%} | '
                  f'{int(oa.sum()):,} / {int(ob.sum()):,} | '
                  f'{both.sum() / max(1, (oa | ob).sum()):.3f} | '
                  f'{(la[both] == lb[both]).mean():.1%} | '
                  f'{int(((lb > 0) & ia).sum())} |')
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
