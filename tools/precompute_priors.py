#!/usr/bin/env python
"""Precompute the prior grids of a config's splits into a priors cache.

Usage::

    python tools/precompute_priors.py CONFIG [--split train val test | all]
        [--cache-dir DIR] [--workers N] [--out-config PATH]
        [--cfg-options KEY=VALUE ...] [--no-progress]

For each selected dataloader (``train`` -> ``train_dataloader``, ...) the
dataset is built from the config, its prior stage (``dataset.prior``; in a
plain pipeline without one: its ``LoadPseudoLabels`` / ``RaycastVisibility``
/ ``BuildPriorTensor``, or an existing ``CachedPriors``) is taken, and every
frame's prior is computed once in worker processes (with a progress bar)
and written atomically to ``DIR/<settings key>/sequences/XX/NNNNNN-<source
key>.npz``. Valid entries are skipped, stale or corrupt ones rewritten (see
:mod:`sscp_plugin.datasets.transforms.cached_priors` for the keys). Frames
shared by several dataloaders (val and test are often the same sequence)
are computed once.

The cache lives beside the data (``<data_root>/priors_cache``) unless
``--cache-dir`` is given or the config's ``prior.cache`` (``CachedPriors``)
names one. To read it, the prior stage needs ``cache=dict(root=DIR)``: the
tool prints the config lines that set it (a child config of CONFIG), or
writes them to ``--out-config``.

Exit status: 0 on success, 1 when there is nothing to compute (no prior
transforms in the selected pipelines) or some frames failed, 2 for a config
that cannot be cached.
"""
import argparse
import sys
from typing import List, Optional

from mmengine.config import Config, DictAction

# sscp_plugin itself (torch, numba: seconds) is imported in main(), after
# the arguments are parsed, so that --help answers at once.

SPLITS = ('train', 'val', 'test')  # = sscp_plugin.apis.precompute_job's


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    p = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('config', help='config file path')
    p.add_argument(
        '--split',
        nargs='+',
        default=['all'],
        choices=list(SPLITS) + ['all'],
        help='dataloaders to precompute (default: all)')
    p.add_argument(
        '--cache-dir',
        help='cache root (default: the config\'s '
        'CachedPriors cache_root, else <data_root>/priors_cache)')
    p.add_argument(
        '--workers',
        type=int,
        default=None,
        help='worker processes (default: CPU count, at most 8)')
    p.add_argument(
        '--out-config',
        help='write a child config of CONFIG '
        'that reads the cache to this path')
    p.add_argument(
        '--no-progress', action='store_true', help='no progress bar')
    p.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='override config settings, KEY=VALUE pairs')
    return p.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit status."""
    args = parse_args(argv)
    from mmengine.utils import import_modules_from_strings

    import sscp_plugin  # noqa: F401  (registries)
    from sscp_plugin.apis.precompute_job import precompute_priors
    from sscp_plugin.cli.demo_data import prepare_demo_data
    cfg = Config.fromfile(args.config)
    if args.cfg_options:
        cfg.merge_from_dict(args.cfg_options)
    if cfg.get('custom_imports'):
        import_modules_from_strings(**cfg['custom_imports'])
    prepare_demo_data(cfg)
    return precompute_priors(
        cfg,
        args.config,
        splits=SPLITS if 'all' in args.split else args.split,
        cache_dir=args.cache_dir,
        workers=args.workers,
        progress=not args.no_progress,
        out_config=args.out_config,
        cfg_options=args.cfg_options)


if __name__ == '__main__':
    sys.exit(main())
