#!/usr/bin/env python
"""WaffleIron pseudo-labels of SemanticKITTI scans, inside the plugin.

Usage::

    python tools/make_pseudo_labels.py CONFIG --checkpoint CKPT \\
        --data-root ROOT (--split train val ... | --sequences 00 08 ...)
        [--frames all|ssc] [--max-frames N] [--tta N] [--batch-size K]
        [--seed S] [--out PRED_ROOT] [--probs] [--overwrite]
        [--device cpu|cuda] [--amp] [--launcher none|pytorch]
        [--trust-checkpoint] [--cfg-options K=V ...] [--no-eval]
        [--no-progress]

CONFIG holds a ``WaffleIronSegmentor`` ``model``
(``configs/waffleiron/waffleiron-48-256_semantickitti.py``: the official
SemanticKITTI model). CKPT is the official trainer's file
(``{'net': state_dict}``, ``module.`` prefix allowed), an mmengine
checkpoint (``{'state_dict': ...}``) or a bare state dict -- told apart by
content -- or ``none``: random weights, for smoke tests only.

For every scan ``ROOT/sequences/XX/velodyne/NNNNNN.bin`` the tool writes
``PRED_ROOT/sequences/XX/predictions/NNNNNN.label`` (uint32 raw ids, what
``LoadPseudoLabels(source='label')`` reads) and, with ``--probs``,
``PRED_ROOT/sequences/XX/probs/NNNNNN.npy`` (``(N, 19)`` float32, the
summed softmax of the votes; ``LoadPseudoLabels(source='probs')``).
``--tta N`` (N > 1) runs N votes with the official test-time augmentation
and drop path (``sscp_plugin.models.waffleiron.tta``); frame seeds derive
from ``--seed``, so a run is reproducible. Files are written atomically:
a rerun skips the frames already complete (``--overwrite`` recomputes
them), and ``PRED_ROOT/make_pseudo_labels.json`` records the settings so
that a rerun with other ones is refused instead of mixing outputs. At the
end the point mIoU of PRED_ROOT is printed for the frames with GT labels
(``tools/eval_pseudo_labels.py``'s metric).

``--launcher pytorch`` (under torchrun) splits the frames over the ranks
(gloo on CPU, nccl on CUDA).

Exit status: 0 on success, 2 for bad input (one line naming the file).
"""
import argparse
import os
import os.path as osp
import sys
from typing import List, Optional

PROG = 'make_pseudo_labels'


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    from mmengine.config import DictAction

    from sscp_plugin.fileio.layout import SPLITS
    p = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('config', help='config with a WaffleIronSegmentor model')
    p.add_argument(
        '--checkpoint',
        required=True,
        help="official {'net': ...}, mmengine {'state_dict': ...} or bare "
        "state dict; 'none' = random weights (smoke tests only)")
    p.add_argument(
        '--data-root', required=True, help='folder that holds sequences/')
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument(
        '--split',
        nargs='+',
        choices=sorted(SPLITS),
        help='official split(s): train, val, test, trainval')
    which.add_argument('--sequences', nargs='+', help='sequence ids')
    p.add_argument(
        '--frames',
        default='all',
        choices=('all', 'ssc'),
        help="'all': every scan (default); 'ssc': only the scans with a "
        'voxels/*.bin (every 5th, those the SSC prior reads)')
    p.add_argument(
        '--max-frames',
        type=int,
        default=None,
        help='only the first N frames of the selection')
    p.add_argument(
        '--tta',
        type=int,
        default=1,
        help='votes per scan; N > 1 = official test-time augmentation '
        '(default 1: one plain forward)')
    p.add_argument(
        '--batch-size',
        type=int,
        default=1,
        help='votes per forward (the official --batch_size; default 1)')
    p.add_argument(
        '--seed', type=int, default=0, help='seed of the votes (default 0)')
    p.add_argument(
        '--out',
        default=None,
        help='prediction root (default: work_dirs/pseudo_labels/<config '
        'name>)')
    p.add_argument(
        '--probs',
        action='store_true',
        help='also write sequences/XX/probs/NNNNNN.npy (N, 19) float32')
    p.add_argument(
        '--overwrite',
        action='store_true',
        help='recompute frames that already have outputs')
    p.add_argument(
        '--device',
        default='cpu',
        choices=('cpu', 'cuda'),
        help='device (default cpu)')
    p.add_argument(
        '--amp',
        action='store_true',
        help='CUDA autocast float16, as the official evaluation')
    p.add_argument(
        '--launcher',
        default='none',
        choices=('none', 'pytorch'),
        help='pytorch: split the frames over torchrun ranks')
    p.add_argument(
        '--trust-checkpoint',
        action='store_true',
        help='unpickle CKPT fully (a full mmengine Runner checkpoint needs '
        'it); only for files you trust')
    p.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config settings, KEY=VALUE pairs')
    p.add_argument(
        '--no-eval', action='store_true', help='skip the final point mIoU')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')
    # torch.distributed.launch passes --local-rank (torchrun sets LOCAL_RANK)
    p.add_argument(
        '--local_rank', '--local-rank', type=int, default=0, help=None)
    args = p.parse_args(argv)
    for name in ('tta', 'batch_size'):
        if getattr(args, name) < 1:
            p.error(f'--{name.replace("_", "-")} must be >= 1')
    if args.max_frames is not None and args.max_frames < 1:
        p.error('--max-frames must be >= 1')
    if args.amp and args.device != 'cuda':
        p.error('--amp is CUDA autocast (float16, as the official '
                'evaluation); use it with --device cuda')
    return args


def _one_line(err: BaseException) -> str:
    return ' '.join(str(err).split())


def main(argv: Optional[List[str]] = None) -> int:
    """Run the tool; return the exit status."""
    args = parse_args(argv)
    from sscp_plugin.fileio import SSCDataError
    if 'LOCAL_RANK' not in os.environ:
        os.environ['LOCAL_RANK'] = str(args.local_rank)
    from sscp_plugin.apis.pseudo_label_job import run_pseudo_label_job
    from sscp_plugin.cli.configs import resolve_config
    from sscp_plugin.fileio.layout import SPLITS
    sequences = args.sequences
    if args.split:
        sequences = sorted(set().union(*(SPLITS[n] for n in args.split)))
    out_root = args.out or osp.join('work_dirs', 'pseudo_labels',
                                    osp.splitext(osp.basename(args.config))[0])
    try:
        return run_pseudo_label_job(
            resolve_config(args.config, log=False),
            args.checkpoint,
            args.data_root,
            sequences,
            out_root,
            frames=args.frames,
            max_frames=args.max_frames,
            num_votes=args.tta,
            batch_size=args.batch_size,
            seed=args.seed,
            probs=args.probs,
            overwrite=args.overwrite,
            device=args.device,
            amp=args.amp,
            launcher=args.launcher,
            trust_checkpoint=args.trust_checkpoint,
            cfg_options=args.cfg_options,
            evaluate=not args.no_eval,
            progress=not args.no_progress)
    except (SSCDataError, FileNotFoundError, ValueError) as e:
        print(f'{PROG}: {_one_line(e)}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
