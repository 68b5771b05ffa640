"""Test an SSC checkpoint: ``python tools/test.py CONFIG CHECKPOINT
[options]``.

A thin wrapper of :mod:`sscp_plugin.cli.test` (the ``sscp-test`` console
script of an installed package), which documents every option. The names
below are re-exported for code that loads this script as a module.
"""
import sys

from sscp_plugin.cli.test import (_set_show_dir, _set_submission_dir,
                                  build_runner, console_main, default_work_dir,
                                  main, parse_args, setup_cfg)

__all__ = [
    '_set_show_dir', '_set_submission_dir', 'build_runner', 'console_main',
    'default_work_dir', 'main', 'parse_args', 'setup_cfg'
]

if __name__ == '__main__':
    sys.exit(console_main())
