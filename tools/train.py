"""Train an SSC model: ``python tools/train.py CONFIG [options]``.

A thin wrapper of :mod:`sscp_plugin.cli.train` (the ``sscp-train`` console
script of an installed package), which documents every option. The names
below are re-exported for code that loads this script as a module.
"""
import sys

from sscp_plugin.cli.train import (build_runner, console_main,
                                   default_work_dir, main, parse_args,
                                   setup_cfg)

__all__ = [
    'build_runner', 'console_main', 'default_work_dir', 'main', 'parse_args',
    'setup_cfg'
]

if __name__ == '__main__':
    sys.exit(console_main())
