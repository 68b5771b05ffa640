"""Run the rows of a study as ``tools/train.py`` subprocesses and write
the study's outputs.

How a row runs, what is recorded and when a row counts as finished:
docs/study.md ("What the study writes and reads").
"""
import datetime
import json
import os
import os.path as osp
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import IO, Any, Callable, Dict, List, Mapping, Optional, Sequence

from mmengine.logging import print_log

from ..fileio import atomic_write_bytes
from .collect import LOG_FILE, MARKER_FILE, StudyResult, collect_row
from .report import (display_path, format_study_markdown, format_value,
                     write_study_csv)
from .spec import RowPlan, StudySpec, StudySpecError, plan_row
from .teaser import plot_teaser

__all__ = ['run_study', 'write_study_outputs']


def write_study_outputs(
    results: Sequence[StudyResult],
    out_dir: str,
    title: str = 'Study',
    metric: str = 'mIoU',
    variants: Any = 'each',
    notes: Sequence[str] = ()) -> Dict[str, str]:
    """Write ``study.md``, ``study.csv`` and ``teaser.png`` into ``out_dir``.

    Args:
        results: One result per row.
        out_dir: Output directory (created).
        title: Heading of study.md (and the chart title).
        metric: Teaser metric.
        variants: Teaser variants (see :func:`plot_teaser`).
        notes: Extra lines of study.md.

    Returns:
        dict: ``{'md': path, 'csv': path, 'png': path}``.
    """
    os.makedirs(out_dir, exist_ok=True)
    paths = dict(
        md=osp.join(out_dir, 'study.md'),
        csv=osp.join(out_dir, 'study.csv'),
        png=osp.join(out_dir, 'teaser.png'))
    atomic_write_bytes(
        paths['md'],
        format_study_markdown(results, title, notes).encode('utf-8'))
    write_study_csv(results, paths['csv'])
    plot_teaser(results, paths['png'], metric, variants, title)
    return paths


# --------------------------------------------------------------------------- #
# running
def _fmt_time(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f'{h}h{m:02d}m{s:02d}s' if h else (
        f'{m}m{s:02d}s' if m else f'{s}s')


def _now() -> str:
    return datetime.datetime.now().isoformat(timespec='seconds')


def _write_marker(work_dir: str, marker: dict) -> None:
    atomic_write_bytes(
        osp.join(work_dir, MARKER_FILE),
        (json.dumps(marker, indent=2) + '\n').encode())


def _move_aside(work_dir: str) -> Optional[str]:
    if not osp.isdir(work_dir) or not os.listdir(work_dir):
        return None
    stamp = datetime.datetime.now().strftime('%Y%m%d_%H%M%S')
    target, n = f'{work_dir}.prev-{stamp}', 1
    while osp.exists(target):
        n += 1
        target = f'{work_dir}.prev-{stamp}-{n}'
    os.replace(work_dir, target)
    return target


def _last_log_line(path: str, width: int = 110) -> str:
    try:
        with open(path, 'rb') as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 8192))
            lines = f.read().decode('utf-8', 'replace').splitlines()
    except OSError:
        return ''
    lines = [ln.strip() for ln in lines if ln.strip()]
    # prefer the logger's lines ('<date> <time> - mmengine - INFO - Epoch(
    # train) [..]') over warnings / tracebacks printed in between
    logged = [ln for ln in lines if ' - mmengine - ' in ln]
    text = (logged or lines or [''])[-1]
    text = text.split(' - INFO - ')[-1]
    return text if len(text) <= width else text[:width - 3] + '...'


def _summary(res: StudyResult) -> str:
    if res.ok:
        return (f"IoU {format_value(res.metrics.get('IoU'))}, "
                f"mIoU {format_value(res.metrics.get('mIoU'))}")
    text = res.status + (f' ({res.message})' if res.message else '')
    return text + (f'; log: {display_path(res.log)}' if res.log else '')


@dataclass
class _Job:
    index: int
    plan: RowPlan
    proc: subprocess.Popen
    log_file: IO[bytes]
    log: str
    marker: dict
    start: float
    last_beat: float


def run_study(spec: StudySpec,
              train_script: str,
              extra_options: Optional[Mapping] = None,
              collect_only: bool = False,
              rerun: bool = False,
              jobs: int = 1,
              heartbeat: float = 60.0,
              dry_run: bool = False,
              python: str = sys.executable,
              env: Optional[Mapping[str, str]] = None,
              log: Callable[[str], None] = None) -> List[StudyResult]:
    """Run (or collect) every row of a study; return the results.

    Rows that are finished (:func:`collect_row` gives ``ok``) are skipped
    unless ``rerun``; the others run as ``python train_script CONFIG
    --work-dir WORK_DIR [train_args]`` subprocesses, at most ``jobs`` at a
    time, each logging to ``WORK_DIR/study_train.log``. A failing row does
    not stop the study. One line per row when it starts and ends (with the
    elapsed time), and a heartbeat with the last log line of each running
    row every ``heartbeat`` seconds.

    Args:
        spec: The study.
        train_script: Path of ``tools/train.py``.
        extra_options: Options applied last to every row (command line).
        collect_only: Only collect; run nothing.
        rerun: Run finished rows again (their work dirs are moved aside).
        jobs: Number of concurrent runs.
        heartbeat: Seconds between progress lines of running rows
            (<= 0: none).
        dry_run: Print what would run; run nothing.
        python: Interpreter of the runs.
        env: Environment of the runs (default: this process's). With
            ``jobs > 1`` and no ``OMP_NUM_THREADS`` in it, every run gets
            ``OMP_NUM_THREADS = max(1, cpus // jobs)`` so that concurrent
            runs do not oversubscribe the cores.
        log: Message sink (default: mmengine's ``print_log``).

    Returns:
        list[StudyResult]: One per row, in spec order.

    Raises:
        StudySpecError: a row's config cannot be planned (:func:`plan_row`).

    Examples:
        >>> spec = load_study(  # doctest: +SKIP
        ...     'configs/studies/study_demo.py')
        >>> results = run_study(spec, 'tools/train.py',  # doctest: +SKIP
        ...                     extra_options={'train_cfg.max_epochs': 1})
        >>> write_study_outputs(results, spec.out_dir)  # doctest: +SKIP
    """
    if log is None:

        def log(msg: str) -> None:
            print_log(msg, logger='current')

    if jobs < 1:
        raise StudySpecError(f'jobs must be >= 1, got {jobs}')
    plans = [plan_row(spec, row, extra_options) for row in spec.rows]
    n = len(plans)
    run_env = dict(os.environ if env is None else env)
    if jobs > 1 and 'OMP_NUM_THREADS' not in run_env:
        threads = max(1, (os.cpu_count() or 1) // jobs)
        run_env['OMP_NUM_THREADS'] = str(threads)
        log(f'{jobs} rows at a time: OMP_NUM_THREADS={threads} for each '
            '(set it to override)')
    results: List[Optional[StudyResult]] = [None] * n
    todo: List[int] = []
    for i, plan in enumerate(plans):
        res = collect_row(plan)
        tag = f'[{i + 1}/{n}] {plan.row.label}'
        if collect_only:
            results[i] = res
            log(f'{tag}: {_summary(res)}')
        elif res.ok and not rerun:
            results[i] = res
            log(f'{tag}: finished earlier ({_summary(res)}), skipped')
        else:
            todo.append(i)
            if dry_run:
                results[i] = res
                log(f'{tag}: would run ({res.status}) -> '
                    f'{display_path(plan.row.work_dir)}')
    if collect_only or dry_run or not todo:
        return [r for r in results if r is not None]

    study_start = time.time()
    pending = list(todo)
    running: List[_Job] = []

    def start(i: int) -> None:
        plan = plans[i]
        row = plan.row
        moved = _move_aside(row.work_dir)
        tag = f'[{i + 1}/{n}] {row.label}'
        if moved:
            log(f'{tag}: moved the previous work dir aside to '
                f'{display_path(moved)}')
        os.makedirs(row.work_dir, exist_ok=True)
        config = row.config
        if plan.options:
            config = osp.join(spec.work_root, 'configs', f'{row.name}.py')
            atomic_write_bytes(config, plan.cfg.pretty_text.encode('utf-8'))
        cmd = [python, train_script, config, '--work-dir', row.work_dir]
        cmd += list(spec.train_args)
        log_path = osp.join(row.work_dir, LOG_FILE)
        marker = dict(
            study=spec.name,
            study_file=spec.source,
            backbone=row.backbone,
            variant=row.variant,
            config=row.config,
            run_config=config,
            cfg_options=plan.options,
            fingerprint=plan.fingerprint,
            command=cmd,
            cwd=os.getcwd(),
            log=log_path,
            started=_now(),
            status='running',
            returncode=None,
            wall_s=None)
        _write_marker(row.work_dir,
                      json.loads(json.dumps(marker, default=repr)))
        log_file = open(log_path, 'wb')
        log_file.write(f'# {_now()} study {spec.name}: '
                       f'{subprocess.list2cmdline(cmd)}\n'.encode())
        log_file.flush()
        proc = subprocess.Popen(
            cmd, stdout=log_file, stderr=subprocess.STDOUT, env=run_env)
        now = time.time()
        running.append(
            _Job(i, plan, proc, log_file, log_path, marker, now, now))
        log(f'{tag}: started -> {display_path(row.work_dir)} '
            f'(log: {display_path(log_path)})')

    def finish(job: _Job, code: int) -> None:
        job.log_file.close()
        wall = time.time() - job.start
        job.marker.update(
            status='finished' if code == 0 else 'failed',
            returncode=code,
            wall_s=wall,
            ended=_now())
        _write_marker(job.plan.row.work_dir,
                      json.loads(json.dumps(job.marker, default=repr)))
        res = collect_row(job.plan)
        res.wall_s = wall
        results[job.index] = res
        done = sum(r is not None for r in results)
        log(f'[{job.index + 1}/{n}] {job.plan.row.label}: '
            f"{'done' if res.ok else 'FAILED' if code else res.status} in "
            f'{_fmt_time(wall)}: {_summary(res)} ({done}/{n} rows, study '
            f'{_fmt_time(time.time() - study_start)})')

    try:
        while pending or running:
            while pending and len(running) < jobs:
                start(pending.pop(0))
            time.sleep(0.2)
            now = time.time()
            for job in list(running):
                code = job.proc.poll()
                if code is not None:
                    running.remove(job)
                    finish(job, code)
                elif heartbeat > 0 and now - job.last_beat >= heartbeat:
                    job.last_beat = now
                    log(f'[{job.index + 1}/{n}] {job.plan.row.label}: '
                        f'running {_fmt_time(now - job.start)} | '
                        f'{_last_log_line(job.log)}')
    except BaseException:  # Ctrl-C: stop the runs we started, record them
        for job in running:
            job.proc.terminate()
        for job in running:
            try:
                code = job.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                job.proc.kill()
                code = job.proc.wait()
            finish(job, code)
        raise
    return [r for r in results if r is not None]
