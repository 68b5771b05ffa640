#!/usr/bin/env python
"""Validate a SemanticKITTI-format SSC tree and detect its voxel z offset.

Example::

    python tools/check_dataset.py data/semantickitti/dataset --split val
    python tools/check_dataset.py data/sscp_demo --sequences 00 08
"""
import argparse
import json
import sys

from sscp_plugin.datasets.check import check_dataset, format_report


def parse_args(argv=None):
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument('data_root', help='root holding sequences/')
    p.add_argument(
        '--split',
        nargs='+',
        default=['train', 'val', 'test'],
        choices=['train', 'val', 'test'],
        help='official splits')
    p.add_argument(
        '--sequences',
        nargs='+',
        help='explicit sequence ids '
        '(overrides --split)')
    p.add_argument(
        '--pseudo-label-root',
        help='also check '
        'sequences/XX/predictions/*.label under this root')
    p.add_argument(
        '--deep-frames',
        type=int,
        default=3,
        help='frames per sequence whose values are read '
        '(label ids, z offset); 0 = sizes only')
    p.add_argument(
        '--label-config',
        help='semantic-kitti.yaml-format label '
        'config (default: SemanticKITTI)')
    p.add_argument('--json', help='also write the report as JSON here')
    p.add_argument('--no-progress', action='store_true')
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from sscp_plugin.core.label_map import SEMANTIC_KITTI, LabelMap
    label_map = (
        LabelMap.from_yaml(args.label_config)
        if args.label_config else SEMANTIC_KITTI)
    try:
        reports = check_dataset(
            args.data_root,
            splits=args.split,
            sequences=args.sequences,
            pseudo_label_root=args.pseudo_label_root,
            deep_frames=args.deep_frames,
            label_map=label_map,
            progress=not args.no_progress)
    except FileNotFoundError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    print(format_report(reports))
    if args.json:
        from dataclasses import asdict

        from sscp_plugin.fileio import atomic_write_bytes
        out = {
            s: [dict(asdict(r), z_offset=r.z_offset) for r in rs]
            for s, rs in reports.items()
        }
        atomic_write_bytes(args.json, json.dumps(out, indent=2).encode())
    n_err = sum(len(r.errors) for rs in reports.values() for r in rs)
    return 1 if n_err else 0


if __name__ == '__main__':
    sys.exit(main())
