"""Voxel class counts of a config's training split, and the class weights.

The published class weights (``class_weights='lmscnet'`` / ``'semcity'``)
derive from SemanticKITTI's train-split counts. On other data (SSCBench,
your own, the demo) the frequencies differ; this tool counts the SSC
targets of the config's ``train_dataloader`` dataset (or another split)
with the training rules (label map, ``.invalid`` voxels ignored) and prints
the counts, the weights of both schemes and the config line to use them::

    model = dict(class_weights=dict(counts=[...], scheme='cube_root'))

Usage::

    python tools/class_frequencies.py CONFIG [--split train|val|test]
        [--max-frames N] [--out counts.json] [--cfg-options K=V ...]

Exit status: 0 on success, 2 on a data or config error (message on
stderr).
"""
import argparse
import json
import sys
from typing import List, Optional

from mmengine.config import Config, DictAction


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Command-line arguments."""
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument('config', help='training config (its dataset is counted)')
    p.add_argument(
        '--split',
        default='train',
        choices=('train', 'val', 'test'),
        help='which dataloader\'s dataset to count (train)')
    p.add_argument(
        '--max-frames',
        type=int,
        default=None,
        help='count only the first N frames')
    p.add_argument(
        '--out',
        default=None,
        help='also write the counts and weights as JSON')
    p.add_argument('--no-progress', action='store_true')
    p.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config keys (as tools/train.py)')
    return p.parse_args(argv)


def _target_loader(pipeline) -> dict:
    """The config's own LoadSSCTarget step (its options), or the default."""
    for step in pipeline or []:
        if str(step.get('type', '')).split('.')[-1] == 'LoadSSCTarget':
            return dict(step, allow_missing=False)
    return dict(type='LoadSSCTarget')


def main(argv: Optional[List[str]] = None) -> int:
    """Count, print, write; returns the exit status."""
    args = parse_args(argv)
    from mmengine.utils import import_modules_from_strings

    from sscp_plugin.cli.demo_data import prepare_demo_data
    from sscp_plugin.core.class_frequencies import weights_from_counts
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.datasets.class_counts import count_ssc_classes
    from sscp_plugin.datasets.prior_stage import (dataset_pipeline,
                                                  without_stage)
    from sscp_plugin.fileio import SSCDataError, atomic_write_bytes
    from sscp_plugin.registry import DATASETS, build_in_scope
    from sscp_plugin.utils import to_plain

    def fail(msg: str) -> int:
        print(f'class_frequencies: error: {msg}', file=sys.stderr)
        return 2

    try:
        cfg = Config.fromfile(args.config)
    except Exception as e:  # noqa: BLE001  (any config error, named)
        return fail(f'{args.config}: cannot read the config: {e}')
    if args.cfg_options:
        cfg.merge_from_dict(args.cfg_options)
    if cfg.get('custom_imports'):
        import_modules_from_strings(**cfg['custom_imports'])
    dl = cfg.get(f'{args.split}_dataloader')
    if not dl or not dl.get('dataset'):
        return fail(f'{args.config} has no {args.split}_dataloader.dataset')
    prepare_demo_data(cfg)
    ds_cfg = to_plain(dl['dataset'])
    while 'pipeline' not in ds_cfg and isinstance(ds_cfg.get('dataset'), dict):
        ds_cfg = ds_cfg['dataset']  # through dataset wrappers
    ds_cfg = without_stage(ds_cfg, [_target_loader(dataset_pipeline(ds_cfg))])
    try:
        dataset = build_in_scope(DATASETS, ds_cfg)
        num_classes = SEMANTIC_KITTI.num_classes
        counts = count_ssc_classes(
            dataset,
            num_classes,
            progress=not args.no_progress,
            max_frames=args.max_frames)
    except (SSCDataError, FileNotFoundError, KeyError, ValueError) as e:
        return fail(str(e).strip('"\''))
    names = SEMANTIC_KITTI.class_names
    cube = weights_from_counts(counts, 'cube_root')
    log = weights_from_counts(counts, 'log_inverse')
    total = int(counts.sum())
    frames = len(dataset) if args.max_frames is None else min(
        len(dataset), args.max_frames)
    print(f'{args.split} split of {args.config}: {frames} frames, '
          f'{total:,} labelled voxels (ignored ones left out)')
    print(f'| {"class":<14} | {"voxels":>13} | {"share %":>8} | '
          f'{"cube root":>9} | {"1/ln f":>7} |')
    print(f'|{"-" * 16}|{"-" * 15}|{"-" * 10}|{"-" * 11}|{"-" * 9}|')
    for i, name in enumerate(names):
        note = '' if counts[i] else '  (absent: largest weight)'
        print(f'| {name:<14} | {int(counts[i]):>13,} | '
              f'{100.0 * counts[i] / max(total, 1):>8.4f} | {cube[i]:>9.3f} | '
              f'{log[i]:>7.4f} |{note}')
    line = ('model = dict(class_weights=dict(counts=' +
            json.dumps([int(c) for c in counts]) + ", scheme='cube_root'))")
    print('\nIn a config (cube-root weights of these counts; '
          "scheme='log_inverse' for LMSCNet's formula):\n" + line)
    if args.out:
        atomic_write_bytes(args.out, (json.dumps(
            dict(
                config=args.config,
                split=args.split,
                frames=frames,
                class_names=list(names),
                counts=[int(c) for c in counts],
                weights_cube_root=[float(w) for w in cube],
                weights_log_inverse=[float(w) for w in log]),
            indent=2) + '\n').encode('utf-8'))
        print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
