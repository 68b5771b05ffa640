#!/usr/bin/env python
"""Point-level mIoU of a segmentor's predictions (pseudo-labels) vs GT labels.

Scores ``PRED_ROOT/sequences/XX/predictions/NNNNNN.label`` (uint32 raw ids,
the SemanticKITTI prediction layout; see tools/convert_predictions.py for
Pointcept / OpenPCSeg / mmdet3d outputs) against
``DATA_ROOT/sequences/XX/labels/NNNNNN.label`` with the semantic-kitti-api
rules (GT-unlabeled points skipped, 19 classes, rows = prediction) — the
point mIoU column of the paper's Table 1.

Examples::

    python tools/eval_pseudo_labels.py data/sscp_demo data/sscp_demo \\
        --split val
    python tools/eval_pseudo_labels.py /data/kitti/dataset /preds/waffleiron \\
        --split val --nproc 8 --out work_dirs/wi_val.json
    # only the SSC frames (every 5th scan) have predictions:
    python tools/eval_pseudo_labels.py /data/kitti/dataset /preds --frames ssc

Exit status: 0 on success, 2 on a data error (message on stderr).
"""
import argparse
import json
import sys

from sscp_plugin.evaluation.point_metric import (DEFAULT_PRED_PATTERN,
                                                 evaluate_point_predictions)
from sscp_plugin.fileio.layout import SPLITS


def parse_args(argv=None) -> argparse.Namespace:
    """Command-line arguments."""
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument('data_root', help='root holding sequences/XX/labels/')
    p.add_argument(
        'pred_root',
        help='root holding the predictions '
        '(sequences/XX/predictions/*.label by default)')
    p.add_argument(
        '--split',
        default='val',
        choices=sorted(SPLITS),
        help='official split (default: val = sequence 08)')
    p.add_argument(
        '--sequences',
        nargs='+',
        help='explicit sequence ids '
        '(overrides --split)')
    p.add_argument(
        '--frames',
        default='all',
        choices=['all', 'ssc'],
        help="'all': every frame with labels/*.label (default); "
        "'ssc': only frames with voxels/*.bin (every 5th scan)")
    p.add_argument(
        '--pred-pattern',
        default=DEFAULT_PRED_PATTERN,
        help='prediction path under PRED_ROOT, formatted with '
        '{seq} and {frame} (default: %(default)s)')
    p.add_argument(
        '--allow-missing',
        action='store_true',
        help='skip frames without a prediction file and report '
        'how many (default: error naming them)')
    p.add_argument(
        '--label-config',
        help='semantic-kitti.yaml-format label '
        'config (default: SemanticKITTI)')
    p.add_argument(
        '--nproc', type=int, default=1, help='worker processes (default: 1)')
    p.add_argument(
        '--out', help='also write the results as JSON here '
        '(atomic write)')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')
    return p.parse_args(argv)


def main(argv=None) -> int:
    """Run the evaluation; return the exit status."""
    args = parse_args(argv)
    from sscp_plugin.core.label_map import SEMANTIC_KITTI, LabelMap
    from sscp_plugin.fileio import SSCDataError, atomic_write_bytes
    sequences = args.sequences or SPLITS[args.split]
    try:
        label_map = (
            LabelMap.from_yaml(args.label_config)
            if args.label_config else SEMANTIC_KITTI)
        res = evaluate_point_predictions(
            args.data_root,
            args.pred_root,
            sequences,
            pred_pattern=args.pred_pattern,
            label_map=label_map,
            frames=args.frames,
            allow_missing=args.allow_missing,
            nproc=args.nproc,
            progress=not args.no_progress)
    except (FileNotFoundError, SSCDataError, ValueError, KeyError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    split = '' if args.sequences else f'split {args.split!r}, '
    header = (f'Point-level results of {args.pred_root} ({split}sequences '
              f'{" ".join(res.sequences)}, frames={args.frames}): '
              f'{res.num_frames} frames')
    if res.missing:
        header += f', {len(res.missing)} frames without predictions skipped'
    print(header)
    print(res.table())
    absent = res.to_dict()['absent_classes']
    if absent:
        many = len(absent) > 1
        print(f'note: {len(absent)} class{"es" if many else ""} '
              f'({", ".join(absent)}) {"have" if many else "has"} no GT '
              f'points here: scored 0 in mIoU (official rule), left out of '
              'mIoU (present)')
    if args.out:
        out = dict(
            res.to_dict(),
            data_root=args.data_root,
            pred_root=args.pred_root,
            frames=args.frames,
            pred_pattern=args.pred_pattern)
        atomic_write_bytes(args.out, json.dumps(out, indent=2).encode())
        print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
