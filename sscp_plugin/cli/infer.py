"""Complete the scene of lidar scans: ``sscp-infer`` (= ``tools/infer.py``).

``sscp-infer CONFIG CHECKPOINT INPUT [INPUT ...] --out-dir DIR [options]``:
INPUT is scan files (.bin .npy .npz .pcd .ply), folders or globs; the exit
status is 0 when every scan was written, 1 otherwise. Options, inputs,
outputs and errors: docs/inference.md.
"""
import argparse
import os
import sys
from typing import List, Optional

__all__ = ['parse_args', 'main', 'console_main']

DEFAULT_SEGMENTOR_CONFIG = 'waffleiron/waffleiron-48-256_semantickitti.py'


def _matrix(text: str):
    import numpy as np
    try:
        if os.path.isfile(text):
            values = np.loadtxt(text, dtype=np.float64).reshape(-1)
        else:
            values = np.array(
                [float(v) for v in text.replace(',', ' ').split()])
    except ValueError as e:
        raise argparse.ArgumentTypeError(f'not a 4x4 matrix: {e}')
    if values.size == 12:
        values = np.concatenate([values, [0, 0, 0, 1]])
    if values.size != 16:
        raise argparse.ArgumentTypeError(
            f'a 4x4 (or 3x4) matrix has 16 (12) numbers, got {values.size}')
    return values.reshape(4, 4)


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    from sscp_plugin.apis.infer_job import VIEWER_MODES
    from sscp_plugin.apis.outputs import DEFAULT_OUTPUTS, OUTPUT_KINDS
    p = argparse.ArgumentParser(
        prog='sscp-infer',
        description='Semantic scene completion of lidar scans (any sensor) '
        'with a trained SSC model')
    p.add_argument('config', help='the model config (as for sscp-test)')
    p.add_argument(
        'checkpoint',
        help="checkpoint: this plugin's, or a released SSC-Priors .pt; "
        "'none' = random weights (smoke tests)")
    p.add_argument('inputs', nargs='+', help='scan files, folders or globs')
    p.add_argument('--out-dir', required=True, help='output folder')
    p.add_argument(
        '--labels',
        help='per-point labels for a semantic-prior model: a file, a folder '
        '(DIR/<stem>.label|.npy|.npz) or a pattern with {stem}, {name} and, '
        "for scans of a SemanticKITTI tree, {seq} {frame} (e.g. "
        "'ROOT/sequences/{seq}/labels/{frame}.label'); default: next to each "
        'scan')
    p.add_argument(
        '--segmentor',
        metavar='CKPT',
        help="label the scans in line with a WaffleIron checkpoint ('none' "
        '= random weights) instead of --labels')
    p.add_argument(
        '--segmentor-config',
        default=DEFAULT_SEGMENTOR_CONFIG,
        help='config of the segmentor (default: %(default)s)')
    p.add_argument(
        '--tta', type=int, default=1, help='segmentor votes (default 1)')
    p.add_argument(
        '--intensity',
        choices=('require', 'zero'),
        default='require',
        help='scans without intensity: refuse them (default) or feed 0')
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        '--sensor-height',
        type=float,
        help='height of a level sensor above the ground, m (SemanticKITTI: '
        '1.73)')
    g.add_argument(
        '--sensor-to-grid',
        type=_matrix,
        help='4x4 (or 3x4) sensor -> velodyne-frame matrix: 16 numbers or a '
        'text file')
    p.add_argument(
        '--z-offset',
        choices=('auto', '0', '1'),
        help="voxel layer shift (default: the config's test dataset)")
    p.add_argument('--device', default=None, help='cpu, cuda, cuda:1, ...')
    p.add_argument('--amp', action='store_true', help='CUDA autocast')
    p.add_argument(
        '--save',
        nargs='*',
        choices=('probs', ),
        default=[],
        help='probs: float16 class probabilities in the .npz')
    p.add_argument(
        '--outputs',
        nargs='+',
        choices=OUTPUT_KINDS,
        default=list(DEFAULT_OUTPUTS),
        help='files per scan (default: %(default)s)')
    p.add_argument(
        '--viewer',
        choices=VIEWER_MODES,
        default='folder',
        help='HTML viewer: one for all scans with a frame slider (folder, '
        'default), one per scan, or none')
    p.add_argument(
        '--overwrite',
        action='store_true',
        help='redo scans whose files exist (default: skip them)')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')
    args = p.parse_args(argv)
    if args.tta < 1:
        p.error('--tta must be >= 1')
    if args.tta > 1 and not args.segmentor:
        p.error('--tta needs --segmentor')
    if args.labels and args.segmentor:
        p.error('give --labels or --segmentor, not both')
    if args.amp and not (args.device or '').startswith('cuda'):
        p.error('--amp is CUDA autocast; use it with --device cuda')
    return args


def main(argv: Optional[List[str]] = None) -> int:
    """Run; return the exit status (0: every scan written)."""
    args = parse_args(argv)
    import torch
    from mmengine.config import Config

    from sscp_plugin.apis import SSCInferencer, infer_scans
    from sscp_plugin.cli.configs import resolve_config
    if (args.device or '').startswith('cuda') and \
            not torch.cuda.is_available():
        raise ValueError(f'--device {args.device}: CUDA is not available '
                         'on this machine (torch '
                         f'{torch.__version__}); use --device cpu')
    none = args.checkpoint.lower() == 'none'
    segmentor = None
    if args.segmentor:
        segmentor = (resolve_config(args.segmentor_config, log=False), None
                     if args.segmentor.lower() == 'none' else args.segmentor)
    z = args.z_offset
    inferencer = SSCInferencer(
        Config.fromfile(resolve_config(args.config)),
        None if none else args.checkpoint,
        device=args.device or 'cpu',
        labels=args.labels,
        segmentor=segmentor,
        tta=args.tta,
        intensity=args.intensity,
        sensor_to_grid=args.sensor_to_grid,
        sensor_height=args.sensor_height,
        z_offset=z if z in (None, 'auto') else int(z),
        amp=args.amp)
    summary = infer_scans(
        inferencer,
        args.inputs,
        args.out_dir,
        outputs=args.outputs,
        save_probs='probs' in args.save,
        viewer=args.viewer,
        overwrite=args.overwrite,
        progress=not args.no_progress)
    print('\n'.join(summary.lines()))
    return 1 if summary.failed else 0


def console_main(argv: Optional[List[str]] = None) -> int:
    """``sscp-infer``: :func:`main`; a checkpoint, config or input that
    cannot be used ends it with one line on stderr and exit 1."""
    from sscp_plugin.fileio import SSCDataError
    from sscp_plugin.utils import CheckpointLoadError
    try:
        return main(argv)
    except (CheckpointLoadError, SSCDataError, ValueError,
            FileNotFoundError) as e:
        print(f'error: {" ".join(str(e).split())}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(console_main())
