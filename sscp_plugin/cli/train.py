"""Train an SSC model with mmengine's Runner.

``sscp-train CONFIG`` (= ``tools/train.py``, ``python -m
sscp_plugin.cli.train``; multi-GPU: ``tools/dist_train.sh`` or ``torchrun
... -m sscp_plugin.cli.train CONFIG --launcher pytorch``, gloo without CUDA;
SLURM: ``--launcher slurm``). CONFIG resolves as in
:mod:`sscp_plugin.cli.configs`; the work dir defaults to
``./work_dirs/<config stem>``. Resuming, per-epoch reseeding and
multi-process runs: docs/reliability.md#resume-an-interrupted-run.
"""
import argparse
import logging
import sys
from typing import List, Optional

from mmengine.config import Config
from mmengine.device import get_device
from mmengine.logging import print_log
from mmengine.runner import Runner

from sscp_plugin.cli.common import (add_runner_args, build_runner,
                                    default_work_dir, load_config,
                                    parse_runner_args, run_console)
from sscp_plugin.cli.demo_data import prepare_demo_data
from sscp_plugin.utils import (add_epoch_seed_hook, apply_checkpoint_cfg,
                               registry_hint, setup_cpu_distributed)

__all__ = [
    'build_runner', 'console_main', 'default_work_dir', 'main', 'parse_args',
    'setup_cfg'
]


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description='Train an SSC model')
    parser.add_argument('config', help='train config file path')
    parser.add_argument('--work-dir', help='the dir to save logs and models')
    parser.add_argument(
        '--amp',
        action='store_true',
        default=False,
        help='enable automatic mixed precision training')
    parser.add_argument(
        '--auto-scale-lr',
        action='store_true',
        help='scale the lr by the real batch size '
        '(auto_scale_lr.base_batch_size in the config)')
    parser.add_argument(
        '--resume',
        nargs='?',
        type=str,
        const='auto',
        help='resume from the given checkpoint; without a path, from the '
        'latest checkpoint in the work dir')
    add_runner_args(parser)
    return parse_runner_args(parser, argv)


def setup_cfg(args: argparse.Namespace) -> Config:
    """Load the config and apply the command-line options.

    Args:
        args: Parsed arguments (:func:`parse_args`).

    Returns:
        Config: ready for ``Runner.from_cfg``.
    """
    cfg = load_config(args)

    if args.amp:
        if get_device() == 'cpu':
            raise ValueError('--amp needs an accelerator: mmengine\'s '
                             'AmpOptimWrapper supports CUDA/NPU/MLU/MUSA '
                             'only; drop --amp to train on the CPU')
        optim_wrapper = cfg.optim_wrapper.get('type', 'OptimWrapper')
        if optim_wrapper in ('AmpOptimWrapper', 'AmpOnCudaOptimWrapper'):
            print_log(
                'AMP training is already enabled in the config.',
                logger='current',
                level=logging.WARNING)
        else:
            if optim_wrapper != 'OptimWrapper':
                raise ValueError('--amp only supports `OptimWrapper`, the '
                                 f'config uses {optim_wrapper!r}')
            cfg.optim_wrapper.type = 'AmpOptimWrapper'
            cfg.optim_wrapper.loss_scale = 'dynamic'

    if args.auto_scale_lr:
        if ('auto_scale_lr' in cfg and 'base_batch_size' in cfg.auto_scale_lr):
            cfg.auto_scale_lr.enable = True
        else:
            raise RuntimeError('--auto-scale-lr needs `auto_scale_lr = '
                               'dict(enable=False, base_batch_size=N)` in the '
                               'config')

    if args.resume == 'auto':
        cfg.resume = True
        cfg.load_from = None
    elif args.resume is not None:
        cfg.resume = True
        cfg.load_from = args.resume
    # per-epoch reseeding: a resumed run draws the same augmentations as an
    # uninterrupted one (opt out: --cfg-options reseed_every_epoch=False)
    add_epoch_seed_hook(cfg)
    return cfg


def main(argv: Optional[List[str]] = None) -> Runner:
    """Entry point; returns the runner after training."""
    args = parse_args(argv)
    cfg = setup_cfg(args)
    apply_checkpoint_cfg(cfg)
    setup_cpu_distributed(cfg)  # --launcher pytorch|slurm without CUDA: gloo
    prepare_demo_data(cfg)
    runner = build_runner(cfg)
    with registry_hint():  # datasets and loops are built lazily in train()
        runner.train()
    return runner


def console_main() -> int:
    """The ``sscp-train`` console script: :func:`main` with an exit code: 0, or
    1 with a one-line reason on stderr when a checkpoint cannot be loaded
    (a console script exits with what it returns)."""
    return run_console(main)


if __name__ == '__main__':
    sys.exit(console_main())
