"""What ``sscp-train`` and ``sscp-test`` share: the runner options, loading
the config with them, the default work dir, building the Runner
(:class:`~sscp_plugin.engine.SSCRunner` unless the config sets
``runner_type``) and turning a missing config or a refused checkpoint into
one line and exit 1."""
import argparse
import gc
import os
import os.path as osp
import sys
from typing import Callable, List, Optional

from mmengine.config import Config, DictAction
from mmengine.runner import Runner

from sscp_plugin.cli.configs import ConfigNotFoundError, resolve_config
from sscp_plugin.engine import SSCRunner
from sscp_plugin.registry import RUNNERS
from sscp_plugin.utils import CheckpointLoadError, registry_hint


def add_runner_args(parser: argparse.ArgumentParser) -> None:
    """``--cfg-options``, ``--no-strict-load``, ``--launcher`` and
    ``--local-rank``."""
    parser.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config settings, KEY=VALUE pairs (xxx=yyy); lists as '
        'KEY=[a,b] or KEY=a,b, nested lists/tuples as KEY="[(a,b),(c,d)]"')
    parser.add_argument(
        '--no-strict-load',
        action='store_true',
        help='load checkpoints partially (missing / unexpected keys logged, '
        'as plain mmengine does; same as --cfg-options '
        'checkpoint_strict=False); the default refuses a file that does not '
        'fit the model')
    parser.add_argument(
        '--launcher',
        choices=['none', 'pytorch', 'slurm', 'mpi'],
        default='none',
        help='job launcher')
    # torch.distributed.launch passes --local-rank (torchrun sets LOCAL_RANK)
    parser.add_argument('--local_rank', '--local-rank', type=int, default=0)


def parse_runner_args(parser: argparse.ArgumentParser,
                      argv: Optional[List[str]]) -> argparse.Namespace:
    """Parse ``argv`` and export ``LOCAL_RANK`` unless a launcher did."""
    args = parser.parse_args(argv)
    if 'LOCAL_RANK' not in os.environ:
        os.environ['LOCAL_RANK'] = str(args.local_rank)
    return args


def default_work_dir(config: str) -> str:
    """``./work_dirs/<config stem>`` (relative to the current directory)."""
    return osp.join('./work_dirs', osp.splitext(osp.basename(config))[0])


def load_config(args: argparse.Namespace) -> Config:
    """The config of ``args.config`` with ``--launcher``, ``--cfg-options``
    and the work dir applied (CLI > config > :func:`default_work_dir`)."""
    cfg = Config.fromfile(resolve_config(args.config))
    cfg.launcher = args.launcher
    if args.cfg_options is not None:
        cfg.merge_from_dict(args.cfg_options)
    if getattr(args, 'no_strict_load', False):
        cfg.checkpoint_strict = False
    if args.work_dir is not None:
        cfg.work_dir = args.work_dir
    elif cfg.get('work_dir', None) is None:
        cfg.work_dir = default_work_dir(args.config)
    return cfg


def build_runner(cfg: Config) -> Runner:
    """``SSCRunner.from_cfg``, or the sscp registry's ``runner_type``."""
    with registry_hint():
        if cfg.get('runner_type', 'SSCRunner') == 'SSCRunner':
            return SSCRunner.from_cfg(cfg)
        return RUNNERS.build(cfg)


def run_console(main: Callable[[Optional[List[str]]], object],
                argv: Optional[List[str]] = None) -> int:
    """Run a CLI ``main``; a config it cannot find or a checkpoint it cannot
    load ends it with the one-line reason on stderr and exit status 1 (no
    traceback).

    Args:
        main: ``sscp_plugin.cli.{train,test}.main``.
        argv: Arguments (default ``sys.argv[1:]``).

    Returns:
        0, or 1 after a :class:`~sscp_plugin.cli.configs.ConfigNotFoundError`
        or a :class:`~sscp_plugin.utils.CheckpointLoadError`.
    """
    # what the imports built lives until exit: out of the collector's way
    # (mmengine collects at every dataset build, 0.2 s over ~400k objects;
    # the exit; forked dataloader workers would copy the pages it writes).
    # One collection first: no garbage of an in-process caller is kept
    gc.collect()
    gc.freeze()
    try:
        main(argv)
    except (ConfigNotFoundError, CheckpointLoadError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    return 0
