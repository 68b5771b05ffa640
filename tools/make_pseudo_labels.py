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
import hashlib
import json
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


def _file_digest(path: str) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def _init_dist(args: argparse.Namespace):
    """``(rank, world_size, owned)``: sets up the process group for
    ``--launcher pytorch`` (``owned``: this call created it)."""
    import torch
    from mmengine.dist import get_dist_info
    if args.launcher == 'none':
        return 0, 1, False
    import torch.distributed as dist
    missing = [
        k for k in ('RANK', 'WORLD_SIZE', 'MASTER_ADDR', 'MASTER_PORT')
        if k not in os.environ
    ]
    if missing:
        raise ValueError(f'--launcher pytorch needs the torchrun environment; '
                         f'{missing} are not set (start it with torchrun)')
    owned = not dist.is_initialized()
    if owned:
        if args.device == 'cuda':
            # mmengine's init_dist always sets a CUDA device, so CPU runs
            # (gloo) set the group up here; CUDA runs do the same with nccl
            torch.cuda.set_device(int(os.environ.get('LOCAL_RANK', 0)))
        dist.init_process_group(
            backend='nccl' if args.device == 'cuda' else 'gloo')
    rank, world = get_dist_info()
    return rank, world, owned


def run(args: argparse.Namespace) -> int:
    """The tool's work; raises the data errors that :func:`main` reports."""
    import torch
    from mmengine.config import Config

    from sscp_plugin.cli.configs import resolve_config
    from sscp_plugin.fileio import SSCDataError

    if args.device == 'cuda' and not torch.cuda.is_available():
        raise ValueError('--device cuda, but CUDA is not available')
    config = resolve_config(args.config, log=False)
    cfg = Config.fromfile(config)
    if args.cfg_options:
        cfg.merge_from_dict(args.cfg_options)
    if 'model' not in cfg:
        raise SSCDataError(f'{config}: the config has no `model`')
    rank, world, owned = _init_dist(args)
    try:
        return _run(args, cfg, config, rank, world)
    finally:
        if owned:
            import torch.distributed as dist
            dist.destroy_process_group()


def _run(args: argparse.Namespace, cfg, config: str, rank: int,
         world: int) -> int:
    """:func:`run` once the process group (if any) is up."""
    import torch
    from mmengine.dist import all_reduce, barrier

    from sscp_plugin.apis.pseudo_label_job import (OutputLock, check_manifest,
                                                   list_scan_frames,
                                                   make_pseudo_labels,
                                                   remove_stale_temps,
                                                   write_manifest)
    from sscp_plugin.evaluation.point_metric import evaluate_point_predictions
    from sscp_plugin.fileio import SSCDataError
    from sscp_plugin.fileio.layout import SPLITS, sequence_id
    from sscp_plugin.models.waffleiron import (WaffleIronSegmentor,
                                               load_segmentor_checkpoint)
    from sscp_plugin.registry import MODELS, build_in_scope
    from sscp_plugin.utils.config import to_plain

    model_cfg = to_plain(cfg.model)
    if args.split:
        sequences = sorted({s for name in args.split for s in SPLITS[name]})
    else:
        sequences = [sequence_id(s) for s in args.sequences]
    out_root = args.out or osp.join('work_dirs', 'pseudo_labels',
                                    osp.splitext(osp.basename(args.config))[0])
    frames = list_scan_frames(args.data_root, sequences, args.frames,
                              args.max_frames)

    # the model: the same weights on every rank (random init is seeded)
    torch.manual_seed(args.seed)
    model = build_in_scope(MODELS, model_cfg)
    if not isinstance(model, WaffleIronSegmentor):
        raise SSCDataError(f'{config}: model type {model_cfg.get("type")!r} '
                           'is not WaffleIronSegmentor')
    random_init = args.checkpoint.lower() == 'none'
    if random_init:
        layout_name, digest = 'random init', None
        if rank == 0:
            print(
                f'{PROG}: --checkpoint none: random weights (PyTorch '
                f'default init, seed {args.seed}); for smoke tests only, '
                'the labels are meaningless',
                file=sys.stderr)
    else:
        layout_name = load_segmentor_checkpoint(model, args.checkpoint,
                                                args.trust_checkpoint)
        digest = _file_digest(args.checkpoint)
    device = torch.device('cpu')
    if args.device == 'cuda':
        device = torch.device('cuda', torch.cuda.current_device())
    model.to(device).fold_norms()  # as the official evaluation does

    # what decides the outputs; a rerun with other values is refused
    tta = args.tta > 1
    settings = json.loads(
        json.dumps(
            dict(
                model=model_cfg,
                checkpoint_sha256=digest,
                random_init_seed=args.seed if random_init else None,
                num_votes=args.tta,
                seed=args.seed if tta else None,
                batch_size=args.batch_size if tta else None,
                amp=args.amp)))
    if not args.overwrite:
        check_manifest(out_root, settings)
    ckpt_path = 'none' if random_init else osp.abspath(args.checkpoint)
    barrier()
    if rank == 0:
        write_manifest(
            out_root, settings,
            dict(
                config=osp.abspath(config),
                checkpoint=ckpt_path,
                checkpoint_layout=layout_name,
                data_root=osp.abspath(args.data_root),
                torch=torch.__version__,
                device=str(device)))
        with OutputLock(out_root) as lock:
            # only while no other run writes here: its temps are live
            stale = remove_stale_temps(out_root,
                                       sequences) if lock.exclusive else 0
        if stale:
            print(f'removed {stale} temp file(s) of an interrupted run')
    barrier()
    summary = make_pseudo_labels(
        model,
        args.data_root,
        out_root,
        frames,
        num_votes=args.tta,
        seed=args.seed,
        batch_size=args.batch_size,
        probs=args.probs,
        overwrite=args.overwrite,
        amp=args.amp,
        rank=rank,
        world_size=world,
        progress=not args.no_progress and rank == 0,
        clean_temps=False)
    mine = (len(summary.written), len(summary.skipped), len(summary.replaced),
            summary.seconds)
    counts = torch.tensor(mine, dtype=torch.float64)
    # sums over the ranks (mmengine moves it to nccl's device and back;
    # no-op without a group)
    all_reduce(counts)
    barrier()
    if rank != 0:
        return 0
    written, skipped, replaced, seconds = counts.tolist()
    speed = f', {seconds / written:.2f} s per scan' if written else ''
    print(f'{PROG}: {int(written)} frame(s) written, {int(skipped)} '
          f'complete and skipped, {int(replaced)} incomplete rewritten; '
          f'{len(frames)} frames, votes {args.tta}, checkpoint '
          f'{layout_name}{speed}; outputs under {out_root}')
    if args.no_eval:
        return 0
    try:
        res = evaluate_point_predictions(
            args.data_root,
            out_root,
            sequences,
            frames=args.frames,
            allow_missing=True,
            progress=False)
    except FileNotFoundError:
        print(f'{PROG}: no GT point labels (labels/*.label) with predictions '
              f'in sequences {" ".join(sequences)}: not scored')
        return 0
    print(f'Point-level results of {out_root} (sequences '
          f'{" ".join(res.sequences)}, frames={args.frames}): '
          f'{res.num_frames} frames with GT labels and predictions')
    print(res.table())
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    """Run the tool; return the exit status."""
    args = parse_args(argv)
    from sscp_plugin.fileio import SSCDataError
    if 'LOCAL_RANK' not in os.environ:
        os.environ['LOCAL_RANK'] = str(args.local_rank)
    try:
        return run(args)
    except (SSCDataError, FileNotFoundError, ValueError) as e:
        print(f'{PROG}: {_one_line(e)}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
