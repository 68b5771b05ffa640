#!/usr/bin/env python
"""Render SSC frames headless: scan | prior | prediction | GT in one PNG.

The frame is loaded through the config's dataset and pipeline, so the prior
is exactly what the model sees. The prediction comes from a file, a
prediction tree, or a checkpoint run on the fly::

    # GT and prior only
    python tools/visualize.py configs/demo/lmscnet-ss_prior_demo.py --index 0
    # a prediction tree written by tools/test.py --submission-dir DIR
    python tools/visualize.py CONFIG --token 08/000000 --pred DIR
    # a single SemanticKITTI voxel .label file (uint16 raw ids) or .npy
    python tools/visualize.py CONFIG --index 3 \\
        --pred DIR/sequences/08/predictions/000015.label
    # predict with a checkpoint (CPU is fine for one frame)
    python tools/visualize.py CONFIG --index 0 \\
        --checkpoint work_dirs/x/epoch_40.pth \\
        --out docs/images/demo_08_000000.png --ply work_dirs/vis/ply

``--out`` is a ``.png`` file (one frame) or a directory (default
``work_dirs/vis``; files ``<seq>_<frame>.png``). ``--backend auto`` (the
default) uses open3d's offscreen renderer when it works here and the
matplotlib bird's-eye view otherwise, saying why.
"""
import argparse
import os.path as osp
import sys
from typing import List, Optional

import numpy as np
from mmengine.config import Config, DictAction
from mmengine.logging import print_log
from mmengine.utils import ProgressBar

from sscp_plugin.cli.demo_data import prepare_demo_data
from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.evaluation.submission import (sample_sequence_frame,
                                               submission_path)
from sscp_plugin.fileio import SSCDataError, read_voxel_labels
from sscp_plugin.registry import DATASETS, MODELS, build_in_scope
from sscp_plugin.utils import apply_checkpoint_cfg, registry_hint
from sscp_plugin.visualization import BACKENDS, PANEL_NAMES, SSCLocalVisualizer
from sscp_plugin.visualization.ply import PLY_MODES


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        'config',
        help='config file (its <split>_dataloader '
        'dataset and pipeline are used)')
    p.add_argument(
        '--split',
        default='val',
        choices=['train', 'val', 'test'],
        help='which <split>_dataloader of the config to load '
        '(default: val)')
    sel = p.add_mutually_exclusive_group()
    sel.add_argument(
        '--index', type=int, nargs='+', help='dataset indices (default: 0)')
    sel.add_argument(
        '--token', nargs='+', help="frame tokens such as '08/000000'")
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        '--pred',
        help='prediction: a voxel .label file (uint16 '
        'raw ids, as tools/test.py --submission-dir writes), a '
        '.npy of train ids, or a root holding sequences/XX/'
        'predictions/NNNNNN.label')
    src.add_argument(
        '--checkpoint',
        help='predict with this checkpoint '
        '(the config\'s model, on CPU)')
    p.add_argument(
        '--out',
        default='work_dirs/vis',
        help='output .png (one frame) or directory')
    p.add_argument('--ply', help='also export .ply files into this directory')
    p.add_argument(
        '--ply-mode',
        default='points',
        choices=PLY_MODES,
        help='voxel centres (points) or cube surfaces (cubes)')
    p.add_argument('--backend', default='auto', choices=BACKENDS)
    p.add_argument(
        '--panels',
        nargs='+',
        default=list(PANEL_NAMES),
        choices=PANEL_NAMES,
        help='panels to draw')
    p.add_argument(
        '--panel-size',
        type=int,
        nargs=2,
        default=(480, 400),
        metavar=('W', 'H'),
        help='pixels per panel')
    p.add_argument(
        '--show-unscored',
        action='store_true',
        help='also draw predicted voxels where the GT is 255 '
        '(hidden by default: the metric does not score them)')
    p.add_argument(
        '--no-side-view',
        action='store_true',
        help='matplotlib backend: BEV only, no x-z slice')
    p.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config settings, KEY=VALUE pairs')
    return p.parse_args(argv)


# --------------------------------------------------------------------------- #
def build_dataset(cfg: Config, split: str):
    """The config's ``<split>_dataloader.dataset`` (demo data prepared)."""
    key = f'{split}_dataloader'
    if cfg.get(key, None) is None or 'dataset' not in cfg[key]:
        raise KeyError(f'the config has no {key}.dataset; pick another '
                       '--split')
    prepare_demo_data(cfg)
    with registry_hint():
        return build_in_scope(DATASETS, cfg[key]['dataset'])


def find_indices(dataset, indices: Optional[List[int]],
                 tokens: Optional[List[str]]) -> List[int]:
    """Dataset indices of ``--index`` or ``--token`` (default ``[0]``)."""
    n = len(dataset)
    if tokens:
        lookup = {dataset.get_data_info(i).get('token'): i for i in range(n)}
        missing = [t for t in tokens if t not in lookup]
        if missing:
            known = list(lookup)[:5]
            raise KeyError(f'tokens {missing} are not in the dataset '
                           f'({n} frames, e.g. {known})')
        return [lookup[t] for t in tokens]
    indices = indices or [0]
    bad = [i for i in indices if not -n <= i < n]
    if bad:
        raise IndexError(f'indices {bad} are out of range: the dataset has '
                         f'{n} frames')
    return [i % n for i in indices]


def read_prediction(path: str,
                    sample,
                    dims,
                    label_map=SEMANTIC_KITTI) -> np.ndarray:
    """Train-id grid of ``sample`` from ``--pred`` (file or tree).

    Files are in the scan's own frame (SubmissionWriter un-flips); a sample
    flipped by the pipeline gets the same flips applied.

    Raises:
        SSCDataError: missing file, wrong size or unknown ids (naming it).
    """
    meta = dict(sample.metainfo)
    if osp.isdir(path):
        seq, frame = sample_sequence_frame(meta)
        path = submission_path(path, seq, frame)
    if not osp.isfile(path):
        raise SSCDataError(f'{path}: prediction file not found')
    if path.endswith('.npy'):
        try:
            pred = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as e:
            raise SSCDataError(f'{path}: not a valid .npy ({e})') from e
        if tuple(pred.shape) != tuple(dims):
            raise SSCDataError(f'{path}: prediction shape {pred.shape} '
                               f'differs from the grid {tuple(dims)}')
        if pred.dtype.kind not in 'iu' or pred.size and (
                pred.min() < 0 or pred.max() >= label_map.num_classes):
            raise SSCDataError(f'{path}: a .npy prediction must hold train '
                               f'ids 0..{label_map.num_classes - 1}')
        pred = pred.astype(np.uint8)
    else:
        raw = read_voxel_labels(path, dims)
        try:
            pred = label_map.raw_to_train(raw, source=path).astype(np.uint8)
        except ValueError as e:
            raise SSCDataError(str(e)) from e
    if meta.get('flip_x'):
        pred = pred[::-1]
    if meta.get('flip_y'):
        pred = pred[:, ::-1]
    return np.ascontiguousarray(pred)


def build_model(cfg: Config, checkpoint: str):
    """The config's model with ``checkpoint`` loaded, in eval mode (CPU)."""
    from mmengine.runner import load_checkpoint
    apply_checkpoint_cfg(cfg)
    with registry_hint():
        model = build_in_scope(MODELS, cfg.model)
    load_checkpoint(
        model, checkpoint, map_location='cpu', strict=True, logger='current')
    return model.eval()


def predict(model, item: dict):
    """Run ``model.test_step`` on one packed item; returns its sample."""
    import torch
    from mmengine.dataset import pseudo_collate
    with torch.no_grad():
        return model.test_step(pseudo_collate([item]))[0]


def output_path(out: str, sample, n_frames: int) -> str:
    """``out`` itself for a ``.png``, else ``out/<seq>_<frame>.png``."""
    if out.lower().endswith('.png'):
        if n_frames > 1:
            raise ValueError(f'--out {out} is a file but {n_frames} frames '
                             'were asked for; give a directory')
        return out
    seq, frame = sample_sequence_frame(dict(sample.metainfo))
    return osp.join(out, f'{seq}_{frame}.png')


def main(argv: Optional[List[str]] = None) -> List[str]:
    """Entry point; returns the PNG paths written."""
    args = parse_args(argv)
    cfg = Config.fromfile(args.config)
    if args.cfg_options:
        cfg.merge_from_dict(args.cfg_options)
    dataset = build_dataset(cfg, args.split)
    indices = find_indices(dataset, args.index, args.token)
    model = build_model(cfg, args.checkpoint) if args.checkpoint else None
    label_map = getattr(dataset, 'label_map', SEMANTIC_KITTI)
    vis = SSCLocalVisualizer(
        name=f'sscp_visualize_tool_{id(args)}',
        backend=args.backend,
        panel_size=args.panel_size,
        side_view=not args.no_side_view,
        panels=args.panels,
        ply_mode=args.ply_mode,
        hide_unscored=not args.show_unscored)
    vis.dataset_meta = dict(dataset.metainfo)
    written = []
    bar = ProgressBar(len(indices)) if len(indices) > 1 else None
    for idx in indices:
        item = dataset[idx]
        sample = item['data_samples']
        if model is not None:
            sample = predict(model, item)
        elif args.pred:
            dims = tuple(item['inputs']['prior'].shape) \
                if 'prior' in item['inputs'] else (256, 256, 32)
            sample.pred_ssc = read_prediction(args.pred, sample, dims,
                                              label_map)
        path = output_path(args.out, sample, len(indices))
        vis.draw_sample(
            item['inputs'], sample, out_file=path, ply_dir=args.ply)
        written.append(path)
        if bar is not None:
            bar.update()
    if bar is not None:
        print()
    for path in written:
        print_log(f'wrote {path}', logger='current')
    if args.ply:
        print_log(f'wrote .ply files to {args.ply}', logger='current')
    return written


if __name__ == '__main__':
    try:
        main()
    except (SSCDataError, KeyError, IndexError, ValueError, RuntimeError) as e:
        print(f'error: {e}', file=sys.stderr)
        sys.exit(2)
