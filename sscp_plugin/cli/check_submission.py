"""Check a SemanticKITTI SSC submission (folder or zip) before uploading.

Usage (``sscp-check-submission`` = ``python tools/check_submission.py``)::

    sscp-check-submission PATH [--data-root DIR] [--split test]
        [--sequences 11 12 ...] [--no-values] [--max-items N]

The server's rules and every value (:func:`sscp_plugin.evaluation.
submission.check_submission`); prints the report, exit 0 if accepted, else 1.
"""
import argparse
import sys
from typing import List, Optional

from sscp_plugin.evaluation.submission import (SubmissionError,
                                               SubmissionReport,
                                               check_submission)
from sscp_plugin.fileio import SPLITS

__all__ = ['console_main', 'main', 'parse_args']


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(
        description='Check a SemanticKITTI semantic scene completion '
        'submission (a folder holding sequences/ or a .zip) against the '
        "benchmark server's rules")
    parser.add_argument('path', help='submission folder or .zip')
    parser.add_argument(
        '--data-root',
        help='dataset tree (sequences/XX/voxels/*.bin) to list the expected '
        'frames from; without it only the files present are checked')
    parser.add_argument(
        '--split',
        default='test',
        choices=sorted(SPLITS),
        help='split whose sequences are checked (default: test = 11-21)')
    parser.add_argument(
        '--sequences', nargs='+', help='check these sequences instead')
    parser.add_argument(
        '--no-values',
        action='store_true',
        help='skip reading the files (sizes and names only)')
    parser.add_argument(
        '--max-items',
        type=int,
        default=10,
        help='list at most N entries per kind of problem')
    return parser.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> SubmissionReport:
    """Check and print the report; return it."""
    args = parse_args(argv)
    report = check_submission(
        args.path,
        data_root=args.data_root,
        split=None if args.sequences else args.split,
        sequences=args.sequences,
        check_values=not args.no_values)
    print(report.summary(max_items=args.max_items))
    return report


def console_main(argv: Optional[List[str]] = None) -> int:
    """The ``sscp-check-submission`` console script: 0 if the submission is
    accepted, 1 otherwise (the report says why; a path or argument that
    cannot be checked at all: one line on stderr)."""
    try:
        report = main(argv)
    except (SubmissionError, ValueError) as e:
        print(f'error: {e}', file=sys.stderr)
        return 1
    return 0 if report.ok else 1


if __name__ == '__main__':
    sys.exit(console_main())
