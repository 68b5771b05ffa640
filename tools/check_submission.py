"""Check a SemanticKITTI SSC submission: ``python tools/check_submission.py
PATH [--data-root DIR] [--split test] [--sequences ...]``.

A thin wrapper of :mod:`sscp_plugin.cli.check_submission` (the
``sscp-check-submission`` console script), which documents every option.
"""
import sys

from sscp_plugin.cli.check_submission import console_main, main, parse_args

__all__ = ['console_main', 'main', 'parse_args']

if __name__ == '__main__':
    sys.exit(console_main())
