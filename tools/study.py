"""Run a study (backbone x prior variant) and write its paper-style table.

Usage::

    python tools/study.py STUDY_CFG [--collect-only] [--rerun] [--jobs N]
        [--work-root DIR] [--out-dir DIR] [--cfg-options KEY=VALUE ...]
        [--heartbeat SECONDS] [--dry-run]

``STUDY_CFG`` is a Python file with ``study = dict(name=..., rows=[...])``
(format: docs/study.md; code: :mod:`sscp_plugin.study`; example:
``configs/studies/study_demo.py``). Every row that is not finished yet runs as
``python tools/train.py CONFIG --work-dir <work_root>/<name>`` in its own
process (output in ``<work_dir>/study_train.log``); finished rows are
collected, not rerun (``--rerun`` reruns them; ``--collect-only`` runs
nothing). Then ``<out_dir>/study.md``, ``study.csv`` and ``teaser.png`` are
written (``out_dir`` defaults to the work root). A study with
``seeds=[...]`` runs every row once per seed and reports mean ± std and the
paired per-seed Δ (``configs/studies/study_demo.py``); with ``--jobs N``
each run gets ``OMP_NUM_THREADS = cpus // N`` unless it is set.

``--cfg-options`` apply to every row's config after the study's and the
rows' own ``cfg_options`` (e.g. a quick cut-down run:
``--cfg-options train_cfg.max_epochs=1``); a changed option makes finished
rows *stale*, so they run again.

Exit status: 0 when every row has its final metrics, 1 when a row failed or
has no result (the table marks it, the log path is listed), 2 for an
invalid study file, 130 when interrupted (Ctrl-C stops the running rows).
"""
import argparse
import logging
import os.path as osp
import sys
from typing import List, Optional

from mmengine.config import DictAction
from mmengine.logging import print_log

from sscp_plugin.study import (StudySpecError, load_study, run_study,
                               write_study_outputs)

TRAIN_SCRIPT = osp.join(osp.dirname(osp.abspath(__file__)), 'train.py')


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(
        description='Run a study of configs (backbone x prior variant) and '
        'write study.md / study.csv / teaser.png')
    parser.add_argument('study', help='study file (study = dict(...))')
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        '--collect-only',
        action='store_true',
        help='run nothing; collect the finished work dirs')
    mode.add_argument(
        '--rerun',
        action='store_true',
        help='run finished rows again (their work dirs are '
        'moved aside to <work_dir>.prev-<time>)')
    mode.add_argument(
        '--dry-run', action='store_true', help='only say which rows would run')
    parser.add_argument(
        '--jobs',
        type=int,
        default=1,
        help='rows run at the same time (default 1)')
    parser.add_argument('--work-root', help='override study.work_root')
    parser.add_argument(
        '--out-dir',
        help='where study.md/.csv and '
        'teaser.png go (default: the work root)')
    parser.add_argument(
        '--cfg-options',
        nargs='+',
        action=DictAction,
        help='KEY=VALUE options for every row config (after the study\'s '
        'and the row\'s cfg_options)')
    parser.add_argument(
        '--heartbeat',
        type=float,
        default=60.0,
        help='seconds between progress lines of a running '
        'row (0: none; default 60)')
    return parser.parse_args(argv)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit status (0 all rows ok, 1 some not, 2
    invalid study, 130 interrupted)."""
    args = parse_args(argv)
    try:
        spec = load_study(
            args.study, work_root=args.work_root, out_dir=args.out_dir)
        if args.jobs < 1:
            raise StudySpecError(f'--jobs must be >= 1, got {args.jobs}')
        results = run_study(
            spec,
            TRAIN_SCRIPT,
            extra_options=args.cfg_options,
            collect_only=args.collect_only,
            rerun=args.rerun,
            jobs=args.jobs,
            heartbeat=args.heartbeat,
            dry_run=args.dry_run)
    except StudySpecError as e:
        print_log(
            f'invalid study: {e}', logger='current', level=logging.WARNING)
        return 2
    except KeyboardInterrupt:
        print_log(
            'interrupted: the running rows were stopped and are '
            'recorded as failed; finished rows are kept (run the same '
            'command again to continue)',
            logger='current',
            level=logging.WARNING)
        return 130
    if args.dry_run:
        return 0
    notes = []
    if args.cfg_options:
        notes.append(f'Command-line cfg_options for every row: '
                     f'`{dict(args.cfg_options)}`.')
    paths = write_study_outputs(
        results,
        spec.out_dir,
        title=spec.title,
        metric=spec.teaser_metric,
        variants=spec.teaser_variants,
        notes=notes)
    with open(paths['md'], encoding='utf-8') as f:
        print_log('\n' + f.read(), logger='current')
    print_log(
        f'wrote {paths["md"]}, {paths["csv"]}, {paths["png"]}',
        logger='current')
    bad = [r for r in results if not r.ok]
    if bad:
        print_log(
            f'{len(bad)} of {len(results)} rows have no result: ' +
            '; '.join(f'{r.backbone} / {r.variant}' +
                      ('' if r.seed is None else f' / seed {r.seed}') +
                      f': {r.status}' + (f' (log: {r.log})' if r.log else '')
                      for r in bad),
            logger='current',
            level=logging.WARNING)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
