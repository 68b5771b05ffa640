#!/usr/bin/env python
"""Build SemanticKITTI SSC ground truth from labelled scan sequences.

Usage::

    python tools/make_ssc_labels.py DATA_ROOT --sequences 00 01 ...
        [--out OUT_ROOT] [--window 70] [--stride 5] [--dense]
        [--workers N] [--layout v1.1|v1.0] [--frames 0 5 ...]
        [--overwrite] [--link-inputs] [--no-progress]

DATA_ROOT holds ``sequences/XX/{velodyne,labels}/``, ``poses.txt`` and
``calib.txt`` (with ``Tr``). For every selected frame the tool writes
``OUT_ROOT/sequences/XX/voxels/NNNNNN.{bin,label,invalid,occluded}`` in the
release formats by the rules of SemanticKITTI's own generator (window of 70
later scans, every 5th frame, 2.5-70 m, ego-car box dropped, majority vote,
occlusion and invalid by voxel traversal; :mod:`sscp_plugin.ssc_labels`,
docs/ssc_labels.md). ``OUT_ROOT`` defaults to DATA_ROOT; frames whose four
files exist are skipped (a rerun resumes), a frame with only some of them
is refused unless ``--overwrite``.

Exit status: 0 on success, 2 for bad input (the message names the file).
"""
import argparse
import sys
import time
from typing import List, Optional


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    p = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('data_root', help='folder that holds sequences/')
    p.add_argument(
        '--sequences', nargs='+', required=True, help='sequence ids')
    p.add_argument(
        '--out', default=None, help='output root (default: DATA_ROOT)')
    p.add_argument(
        '--window',
        type=int,
        default=70,
        help='later scans accumulated per frame (default 70)')
    p.add_argument(
        '--stride',
        type=int,
        default=5,
        help='a target every N-th frame (default 5)')
    p.add_argument(
        '--dense', action='store_true', help='every frame (--stride 1)')
    p.add_argument(
        '--frames',
        type=int,
        nargs='+',
        default=None,
        help='only these frame indices (overrides --stride)')
    p.add_argument(
        '--workers', type=int, default=1, help='processes (default 1)')
    p.add_argument(
        '--layout',
        choices=('v1.1', 'v1.0'),
        default='v1.1',
        help='v1.1 (today\'s release, default) or v1.0 (the old release, '
        'shifted one element up)')
    p.add_argument(
        '--overwrite',
        action='store_true',
        help='rewrite frames that already have voxels/ files')
    p.add_argument(
        '--link-inputs',
        action='store_true',
        help='symlink velodyne/, labels/, poses.txt, calib.txt into --out '
        'so that it is a complete tree to train on')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')
    return p.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    args = parse_args(argv)
    from sscp_plugin.fileio import SSCDataError
    from sscp_plugin.ssc_labels import VoxelizerRules, make_ssc_labels
    try:
        rules = VoxelizerRules(
            window=args.window, stride=1 if args.dense else args.stride)
    except ValueError as e:
        print(f'make_ssc_labels: {e}', file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        summary = make_ssc_labels(
            args.data_root,
            args.sequences,
            out_root=args.out,
            rules=rules,
            layout_name=args.layout,
            frames=args.frames,
            workers=args.workers,
            overwrite=args.overwrite,
            progress=not args.no_progress,
            link_inputs=args.link_inputs)
    except SSCDataError as e:
        print(f'make_ssc_labels: {e}', file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    n = len(summary['written'])
    print(f'written {n} frame(s) to {args.out or args.data_root} '
          f'(layout {args.layout}) in {wall:.1f} s' +
          (f' ({wall / n:.2f} s/frame)' if n else ''))
    for key, what in (('skipped_existing', 'complete, skipped'),
                      ('skipped_unlabelled',
                       'skipped: no labelled point in the window')):
        if summary[key]:
            print(f'{len(summary[key])} frame(s) {what}: '
                  f'{", ".join(summary[key][:5])}' +
                  (' ...' if len(summary[key]) > 5 else ''))
    return 0


if __name__ == '__main__':
    sys.exit(main())
