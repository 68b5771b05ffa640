#!/usr/bin/env python
"""Convert segmentor outputs into the SemanticKITTI prediction tree.

Writes OUT/sequences/XX/predictions/NNNNNN.label (uint32 raw ids, atomic
writes), the layout LoadPseudoLabels and tools/eval_pseudo_labels.py read,
from:

  pointcept  SRC = exp/.../result/ with <seq>_<frame>_pred.npy
             (ids 0..18, car = 0; --id-space zero_based)
  openpcseg  SRC = infer.py output with <10-digit index>.npy
             (ids 0..19, 0 = unlabeled; --id-space learning_map); the index
             is mapped through --frame-list, or the sorted scans of
             --data-root's --split/--sequences
  mmdet3d    SRC = preds/ of LidarSeg3DInferencer (<frame>.json with
             {"pts_semantic_mask": [...]}; give --sequence), or one JSON list
             of entries with "lidar_path" (ids 0..18, car = 0, 19 = unlabeled)

Give --data-root whenever you can: every file's length is then checked
against its scan, and the id space against the GT labels of the first frame
that has them (an off-by-one id space would shift every class).

Examples::

    python tools/convert_predictions.py pointcept \\
        exp/semantic_kitti/spunet/result preds/spunet \\
        --data-root data/semantickitti/dataset
    python tools/convert_predictions.py openpcseg output/infer \\
        preds/minkunet --data-root data/semantickitti/dataset --split val
    python tools/convert_predictions.py mmdet3d outputs/preds \\
        preds/cylinder3d --sequence 08 \\
        --data-root data/semantickitti/dataset

Exit status: 0 on success, 2 on a data error (message on stderr).
"""
import argparse
import sys

from sscp_plugin.fileio.converters import (DEFAULT_ID_SPACE, ID_SPACES,
                                           convert_mmdet3d, convert_openpcseg,
                                           convert_pointcept)
from sscp_plugin.fileio.layout import SPLITS


def _common(p: argparse.ArgumentParser, fmt: str) -> None:
    p.add_argument('src', help='source file or directory')
    p.add_argument(
        'out',
        help='root of the prediction tree to write '
        '(OUT/sequences/XX/predictions/)')
    p.add_argument(
        '--data-root',
        help='SemanticKITTI root: check lengths '
        'against the scans and the id space against GT labels')
    p.add_argument(
        '--id-space',
        choices=sorted(ID_SPACES),
        default=DEFAULT_ID_SPACE[fmt],
        help='ids the source stores (default: %(default)s): ' +
        '; '.join(f'{k}: {v}' for k, v in ID_SPACES.items()))
    p.add_argument(
        '--no-id-check',
        action='store_true',
        help='do not check the id space against GT labels')
    p.add_argument(
        '--label-config',
        help='semantic-kitti.yaml-format label '
        'config (default: SemanticKITTI)')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')


def parse_args(argv=None) -> argparse.Namespace:
    """Command-line arguments."""
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(
        dest='format', required=True, metavar='{pointcept,openpcseg,mmdet3d}')
    pc = sub.add_parser('pointcept', help='Pointcept <seq>_<frame>_pred.npy')
    _common(pc, 'pointcept')
    op = sub.add_parser('openpcseg', help='OpenPCSeg <index>.npy')
    _common(op, 'openpcseg')
    op.add_argument(
        '--frame-list',
        help='text file: the frame of each '
        'running index, one per line ("08 000005")')
    op.add_argument(
        '--split',
        default=None,
        choices=sorted(SPLITS),
        help='split the inference ran on (index order from '
        '--data-root); default val')
    op.add_argument(
        '--sequences',
        nargs='+',
        help='sequences the inference ran on (overrides --split)')
    op.add_argument('--sequence', help='sequence of bare <frame>.npy names')
    md = sub.add_parser('mmdet3d', help='mmdet3d JSON segmentation outputs')
    _common(md, 'mmdet3d')
    md.add_argument(
        '--sequence',
        help='sequence of bare <frame>.json names '
        '(the inferencer names files after the scan only)')
    return p.parse_args(argv)


def main(argv=None) -> int:
    """Run the conversion; return the exit status."""
    args = parse_args(argv)
    from sscp_plugin.core.label_map import SEMANTIC_KITTI, LabelMap
    from sscp_plugin.fileio import SSCDataError
    common = dict(
        data_root=args.data_root,
        id_space=args.id_space,
        check_ids=not args.no_id_check,
        progress=not args.no_progress)
    try:
        common['label_map'] = (
            LabelMap.from_yaml(args.label_config)
            if args.label_config else SEMANTIC_KITTI)
        if args.format == 'pointcept':
            report = convert_pointcept(args.src, args.out, **common)
        elif args.format == 'openpcseg':
            sequences = args.sequences or SPLITS[args.split or 'val']
            report = convert_openpcseg(
                args.src,
                args.out,
                sequences=sequences,
                frame_list=args.frame_list,
                sequence=args.sequence,
                **common)
        else:
            report = convert_mmdet3d(
                args.src, args.out, sequence=args.sequence, **common)
    except (SSCDataError, ValueError, OSError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    print(report.summary())
    return 0


if __name__ == '__main__':
    sys.exit(main())
