"""Collect the result of a study row from its work dir.

A row is finished when the newest training run of its work dir holds a
validation record at the final step of the row's merged config and
``study_row.json`` records neither a failure nor another config (the rules
in full: docs/study.md, "What the study writes and reads").
"""
import json
import os
import os.path as osp
import re
from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

from mmengine.logging import print_log

from .spec import RowPlan, StudySpecError

__all__ = [
    'STATUSES', 'MARKER_FILE', 'LOG_FILE', 'StudyResult', 'find_train_runs',
    'read_scalars', 'last_val_metrics', 'read_marker', 'collect_row'
]

#: Row statuses: ``ok`` (final validation metrics collected), ``failed``
#: (the training exited non-zero), ``unfinished`` (a training run without
#: its final validation: killed, still running, or no val loop), ``missing``
#: (no training run in the work dir), ``stale`` (ran with another merged
#: config than the current one -- ``study_row.json`` has another
#: fingerprint, or the last validation is past the config's final step;
#: checked first, so an old failure with another config is ``stale``).
STATUSES = ('ok', 'failed', 'unfinished', 'missing', 'stale')
MARKER_FILE = 'study_row.json'
LOG_FILE = 'study_train.log'
RUN_DIR_RE = re.compile(r'^\d{8}_\d{6}$')
NOT_METRICS = ('step', 'epoch', 'iter', 'time', 'data_time', 'lr', 'loss')


@dataclass
class StudyResult:
    """The outcome of one row (what the table, CSV and chart show).

    Args:
        backbone: Backbone name.
        variant: Variant name.
        baseline: Whether this is the backbone's baseline row.
        status: One of :data:`STATUSES`.
        metrics: ``IoU``, ``mIoU``, ``Precision``, ``Recall``,
            ``IoU_<class>`` in percent (empty unless ``status == 'ok'``).
        step: Step (epoch) of the validation the metrics come from.
        work_dir: The row's work dir.
        log: The training log (``study_train.log`` or mmengine's log).
        config: The row's config file.
        wall_s: Wall time of the study's run of the row, seconds.
        message: Why the row is not ``ok`` (or a note).
        seed: The run's seed in a seed sweep (None otherwise and for the
            means of :func:`~.report.aggregate_seeds`).
        seed_values: For the means of :func:`~.report.aggregate_seeds`: the
            per-seed values ``{metric: [v_seed0, ...]}`` and ``'seeds'``.

    Examples:
        >>> r = StudyResult('LMSCNet-SS', 'baseline', True,
        ...                 metrics=dict(IoU=55.6, mIoU=16.6))
        >>> r.ok
        True
    """

    backbone: str
    variant: str
    baseline: bool = False
    status: str = 'ok'
    metrics: Dict[str, float] = field(default_factory=dict)
    step: Optional[int] = None
    work_dir: Optional[str] = None
    log: Optional[str] = None
    config: Optional[str] = None
    wall_s: Optional[float] = None
    message: str = ''
    seed: Optional[int] = None
    seed_values: Dict[str, list] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise StudySpecError(
                f'{self.backbone} / {self.variant}: unknown status '
                f'{self.status!r}; expected one of {STATUSES}')

    @property
    def ok(self) -> bool:
        """Whether the row has its final metrics."""
        return self.status == 'ok'


def find_train_runs(work_dir: str) -> List[str]:
    """Training runs of a work dir, oldest first.

    A training run is a ``<YYYYmmdd_HHMMSS>`` directory (mmengine's run
    timestamp) with ``vis_data/scalars.json``; tools/test.py runs write no
    ``scalars.json``.

    Args:
        work_dir: An mmengine work dir.

    Returns:
        list[str]: Paths of the run directories (empty if none).
    """
    if not osp.isdir(work_dir):
        return []
    runs = [
        osp.join(work_dir, d) for d in sorted(os.listdir(work_dir))
        if RUN_DIR_RE.match(d)
    ]
    return [
        r for r in runs if osp.isfile(osp.join(r, 'vis_data', 'scalars.json'))
    ]


def read_scalars(path: str) -> List[dict]:
    """Records of an mmengine ``scalars.json`` (one JSON object a line).

    A truncated last line (a run killed while writing) is skipped.

    Args:
        path: The file.

    Returns:
        list[dict]: The records in file order.

    Raises:
        StudySpecError: a line other than the last is not a JSON object.
    """
    with open(path, encoding='utf-8') as f:
        lines = [ln for ln in f.read().splitlines() if ln.strip()]
    records = []
    for i, line in enumerate(lines):
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict):
                raise ValueError('not a JSON object')
        except ValueError as e:
            if i == len(lines) - 1:
                print_log(
                    f'{path}: skipping the truncated last line '
                    f'{line[:60]!r}',
                    logger='current')
                break
            raise StudySpecError(f'{path}: line {i + 1} is not a JSON '
                                 f'object ({e}): {line[:80]!r}') from e
        records.append(rec)
    return records


def _metric_prefix(rec: Mapping) -> Optional[str]:
    if 'mIoU' in rec:
        return ''
    found = [
        k[:-len('mIoU')] for k in rec
        if isinstance(k, str) and k.endswith('/mIoU')
    ]
    return found[0] if len(found) == 1 else None


def last_val_metrics(
    records: Sequence[Mapping]
) -> Optional[Tuple[Optional[int], Dict[str, float]]]:
    """The last validation record of a run.

    Validation records are those with ``mIoU`` (or one ``<prefix>/mIoU``,
    the prefix is removed); training records carry ``loss``/``lr``.

    Args:
        records: :func:`read_scalars` output.

    Returns:
        tuple or None: ``(step, metrics)`` with the numeric metric entries
        (``IoU``, ``mIoU``, ``Precision``, ``Recall``, ``IoU_<class>`` ...),
        or None when the run has no validation record.
    """
    for rec in reversed(records):
        prefix = _metric_prefix(rec)
        if prefix is None:
            continue
        metrics = {}
        for key, value in rec.items():
            if prefix and not key.startswith(prefix):
                continue
            name = key[len(prefix):]
            if name in NOT_METRICS or not isinstance(value, (int, float)) \
                    or isinstance(value, bool):
                continue
            metrics[name] = float(value)
        step = rec.get('step')
        return (int(step) if isinstance(step, (int, float)) else None, metrics)
    return None


def read_marker(work_dir: str) -> Optional[dict]:
    """``study_row.json`` of a work dir (None: absent or not a JSON object)."""
    path = osp.join(work_dir, MARKER_FILE)
    if not osp.isfile(path):
        return None
    try:
        with open(path, encoding='utf-8') as f:
            marker = json.load(f)
        return marker if isinstance(marker, dict) else None
    except ValueError:
        print_log(f'{path}: not valid JSON; ignored', logger='current')
        return None


def collect_row(plan: RowPlan) -> StudyResult:
    """Collect a row's result from its work dir (see the module docstring).

    Args:
        plan: The row and its merged config (:func:`~.spec.plan_row`).

    Returns:
        StudyResult: ``ok`` with the final validation metrics, or another
        status with a message.

    Examples:
        >>> plan = plan_row(spec, spec.rows[0])  # doctest: +SKIP
        >>> collect_row(plan).metrics['mIoU']  # doctest: +SKIP
        11.27
    """
    row = plan.row
    res = StudyResult(
        backbone=row.backbone,
        variant=row.variant,
        baseline=row.baseline,
        status='missing',
        work_dir=row.work_dir,
        config=row.config,
        seed=row.seed)
    marker = read_marker(row.work_dir)
    if marker:
        res.log = marker.get('log')
        res.wall_s = marker.get('wall_s')
        if marker.get('fingerprint') not in (None, plan.fingerprint):
            res.status = 'stale'
            res.message = ('ran with another merged config (the config '
                           'file or the cfg_options changed since); rerun')
            return res
        code = marker.get('returncode')
        if code not in (None, 0):
            res.status = 'failed'
            res.message = f'tools/train.py exited with code {code}'
            return res
    runs = find_train_runs(row.work_dir)
    if not runs:
        res.message = f'no training run in {row.work_dir}'
        return res
    run = runs[-1]
    if res.log is None:
        mm_log = osp.join(run, osp.basename(run) + '.log')
        res.log = mm_log if osp.isfile(mm_log) else None
    found = last_val_metrics(
        read_scalars(osp.join(run, 'vis_data', 'scalars.json')))
    res.status = 'unfinished'
    if found is None:
        res.message = f'{run}: no validation record yet'
        return res
    step, metrics = found
    if plan.final_step is not None and step != plan.final_step:
        res.step = step
        if step > plan.final_step:  # trained with a longer schedule
            res.status = 'stale'
            res.message = (f'{run}: last validation at step {step}, past '
                           f'the final step {plan.final_step} of the '
                           'current config (another schedule)')
        else:
            res.message = (f'{run}: last validation at step {step}, the '
                           f'final one is step {plan.final_step}')
        return res
    missing = [k for k in ('IoU', 'mIoU') if k not in metrics]
    if missing:
        res.message = f'{run}: the validation record has no {missing}'
        return res
    res.status, res.step, res.metrics = 'ok', step, metrics
    return res
