"""Studies: run a set of configs (backbone x prior variant) and tabulate them.

A *study* is a Python config file (read with :class:`mmengine.config.Config`)
with one top-level ``study`` dict::

    study = dict(
        name='demo',                        # required
        title='Demo study (synthetic data)',  # heading of study.md
        work_root='work_dirs/study_demo',   # default work_dirs/study_<name>
        out_dir=None,                       # default: work_root
        cfg_options={'train_cfg.max_epochs': 1},  # every run (optional)
        train_args=[],                      # extra tools/train.py arguments
        teaser=dict(metric='mIoU', variants='each'),  # or 'best' / [names]
        seeds=None,                         # e.g. [0, 1, 2]: a seed sweep
        rows=[
            dict(backbone='LMSCNet-SS', variant='baseline', baseline=True,
                 config='configs/demo/lmscnet-ss_baseline_demo.py'),
            dict(backbone='LMSCNet-SS', variant='+sem+vis',
                 config='configs/demo/lmscnet-ss_prior_demo.py',
                 cfg_options=None,          # this row only (optional)
                 name=None,                 # work dir name, default cfg stem
                 work_dir=None),            # default <work_root>/<name>
        ])

Every backbone needs exactly one ``baseline=True`` row; the Δ columns of
the table are relative to it. ``cfg_options`` use the semantics of
``tools/train.py --cfg-options`` (:meth:`Config.merge_from_dict`: dotted
keys, list indices, lists replaced whole) but may hold any Python value
(dicts, pipelines); the precedence is study < row < command line.

**Seed sweeps.** With ``seeds=[s0, s1, ...]`` every row runs once per seed
(seed-major: all rows of one seed, then the next seed; ``randomness.seed``
is set after the row's options, and setting it in ``cfg_options`` as well
is an error), in work dirs ``<name>_seed<s>``
(``<work_dir>/seed<s>`` for rows with an explicit ``work_dir``). The main
table of ``study.md`` then shows the mean ± sample standard deviation over
the seeds of each variant, the Δ of the means, and the paired Δ mIoU of
every seed (the variant's run minus the baseline's run with the same seed:
the spread of the gap itself, not of the two means); a table of the single
runs follows. The chart shows the means with the standard deviation as
error bars.

**Runs.** A row runs as ``python tools/train.py CONFIG --work-dir WORK_DIR``
in a subprocess whose output goes to ``WORK_DIR/study_train.log``. Without
cfg_options CONFIG is the row's config file; with them the merged config is
written to ``<work_root>/configs/<name>.py`` and that file runs. Before a
run the study writes ``WORK_DIR/study_row.json`` (the command, the
fingerprint = SHA-256 of the merged config) and updates it with the exit
code and the wall time afterwards. An existing, non-empty work dir is moved
aside to ``WORK_DIR.prev-<YYYYmmdd_HHMMSS>`` first (never deleted).

**Finished.** A row is finished when the newest *training* run of its work
dir — the newest ``WORK_DIR/<YYYYmmdd_HHMMSS>/vis_data/scalars.json``
(tools/test.py writes none) — holds a validation record (a line with
``mIoU``) at the final step of the row's merged config (``step ==
train_cfg.max_epochs`` for epoch-based loops; mmengine's LoggerHook logs
validation metrics by epoch) and ``study_row.json``, if present, records
neither a non-zero exit code nor another fingerprint. Where the final step
cannot be derived (iteration-based loops that log metrics by epoch) the
last validation record counts. The fingerprint covers the merged config, not
the code: after a code change, ``--rerun``. Work dirs trained outside a
study (no ``study_row.json``) are checked by the final step only; point a
row's ``work_dir`` at one to collect it. The metrics of a row are those of
that last validation record: ``IoU``, ``mIoU``, ``Precision``, ``Recall``
and ``IoU_<class>`` (:class:`~sscp_plugin.evaluation.SSCMetric`).

**Outputs** (all written atomically): ``study.md`` (paper-style table
Backbone | Variant | IoU | Δ | mIoU | Δ, one decimal, Δ = difference of the
shown values to the backbone's baseline row, signed; then per-class IoU),
``study.csv`` (full precision, Δ of the unrounded values, per-class IoU,
status, paths) and ``teaser.png`` (grouped bars of the baseline vs the
prior variants per backbone, values annotated).
"""
import csv
import datetime
import hashlib
import io
import json
import math
import os
import os.path as osp
import re
import statistics
import subprocess
import sys
import textwrap
import time
from dataclasses import dataclass, field
from typing import (Any, Callable, Dict, IO, List, Mapping, Optional,
                    Sequence, Tuple, Union)

from mmengine.config import Config
from mmengine.logging import print_log

from ..fileio import atomic_write_bytes

__all__ = [
    'StudySpecError', 'StudyRow', 'StudySpec', 'StudyResult', 'RowPlan',
    'STATUSES', 'load_study', 'parse_study', 'plan_row', 'expected_final_step',
    'config_fingerprint', 'find_train_runs', 'read_scalars',
    'last_val_metrics', 'collect_row', 'order_results', 'format_value',
    'format_delta', 'build_study_table', 'teaser_groups',
    'format_study_markdown', 'aggregate_seeds', 'build_seed_table',
    'write_study_csv', 'read_study_csv', 'plot_teaser', 'write_study_outputs',
    'run_study', 'MARKER_FILE', 'LOG_FILE'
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
SUMMARY_METRICS = ('IoU', 'mIoU', 'Precision', 'Recall')
STUDY_KEYS = ('name', 'title', 'work_root', 'out_dir', 'rows', 'cfg_options',
              'train_args', 'teaser', 'seeds')
SEED_KEY = 'randomness.seed'
ROW_KEYS = ('backbone', 'variant', 'config', 'baseline', 'cfg_options',
            'name', 'work_dir')
TEASER_KEYS = ('metric', 'variants')
NOT_METRICS = ('step', 'epoch', 'iter', 'time', 'data_time', 'lr', 'loss')
DASH = '\u2013'  # en dash: the baseline row's Δ


class StudySpecError(ValueError):
    """A study spec (or a result set for a table) is invalid."""


@dataclass
class StudyRow:
    """One row of a study (a validated ``study.rows`` entry).

    Args:
        backbone: Backbone name (table group), e.g. ``'LMSCNet-SS'``.
        variant: Prior variant, e.g. ``'baseline'``, ``'+sem+vis'``.
        config: Absolute path of the training config.
        baseline: Whether this is the backbone's baseline row.
        cfg_options: Options of this row (merged after the study's).
        name: Work dir name (unique in the study).
        work_dir: Absolute work dir of the run.
        seed: ``randomness.seed`` of the run in a seed sweep (else None).
    """

    backbone: str
    variant: str
    config: str
    baseline: bool = False
    cfg_options: Dict[str, Any] = field(default_factory=dict)
    name: str = ''
    work_dir: str = ''
    seed: Optional[int] = None

    @property
    def label(self) -> str:
        """``'<backbone> / <variant>'`` (``+ ' / seed <s>'`` in a sweep)."""
        label = f'{self.backbone} / {self.variant}'
        return label if self.seed is None else f'{label} / seed {self.seed}'


@dataclass
class StudySpec:
    """A validated study (see the module docstring for the file format).

    Args:
        name: Study name.
        title: Heading of ``study.md``.
        work_root: Absolute root of the rows' default work dirs.
        out_dir: Absolute output dir of study.md/.csv and teaser.png.
        rows: The rows, in file order.
        cfg_options: Options applied to every run.
        train_args: Extra ``tools/train.py`` arguments for every run.
        teaser_metric: ``'mIoU'`` or ``'IoU'``.
        teaser_variants: ``'each'``, ``'best'`` or a list of variant names.
        source: The study file (None for a dict).
        seeds: The seeds of a seed sweep (None: one run per row).
    """

    name: str
    title: str
    work_root: str
    out_dir: str
    rows: List[StudyRow]
    cfg_options: Dict[str, Any] = field(default_factory=dict)
    train_args: List[str] = field(default_factory=list)
    teaser_metric: str = 'mIoU'
    teaser_variants: Union[str, List[str]] = 'each'
    source: Optional[str] = None
    seeds: Optional[List[int]] = None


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
            means of :func:`aggregate_seeds`).
        seed_values: For the means of :func:`aggregate_seeds`: the per-seed
            values ``{metric: [v_seed0, ...]}`` and ``'seeds'``.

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


@dataclass
class RowPlan:
    """A row with its merged config (what :func:`run_study` runs).

    Args:
        row: The study row.
        cfg: Merged config (row config + study/row/extra options).
        options: The merged options (empty: run the config file as is).
        fingerprint: :func:`config_fingerprint` of ``cfg``.
        final_step: :func:`expected_final_step` of ``cfg``.
    """

    row: StudyRow
    cfg: Config
    options: Dict[str, Any]
    fingerprint: str
    final_step: Optional[int]


# --------------------------------------------------------------------------- #
# spec
def _plain(value: Any) -> Any:
    """ConfigDict/tuple trees -> plain dicts/lists (for JSON, merging)."""
    if hasattr(value, 'to_dict'):
        value = value.to_dict()
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_plain(v) for v in value)
    return value


def _check_keys(where: str, value: Any, allowed: Sequence[str]) -> dict:
    if not isinstance(value, Mapping):
        raise StudySpecError(f'{where} must be a dict, got '
                             f'{type(value).__name__}: {value!r}')
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        raise StudySpecError(f'{where}: unknown key(s) {unknown}; allowed: '
                             f'{list(allowed)}')
    return dict(value)


def _check_str(where: str, value: Any, allow_empty: bool = False) -> str:
    if not isinstance(value, str) or (not allow_empty and not value.strip()):
        raise StudySpecError(f'{where} must be a non-empty string, got '
                             f'{value!r}')
    return value


def _check_options(where: str, value: Any) -> Dict[str, Any]:
    if value is None:
        return {}
    value = _plain(value)
    if not isinstance(value, dict):
        raise StudySpecError(f'{where} must be a dict of config options '
                             f"(like {{'train_cfg.max_epochs': 1}}), got "
                             f'{value!r}')
    for key in value:
        if not isinstance(key, str) or not key:
            raise StudySpecError(f'{where}: option keys must be non-empty '
                                 f'strings, got {key!r}')
    return value


def _resolve_config(where: str, path: Any, base_dir: Optional[str]) -> str:
    path = _check_str(f'{where}.config', path)
    tried = [osp.abspath(path)]
    if not osp.isabs(path) and base_dir:
        tried.append(osp.abspath(osp.join(base_dir, path)))
    for candidate in tried:
        if osp.isfile(candidate):
            return candidate
    raise StudySpecError(f'{where}.config: config file {path!r} not found '
                         f'(tried {", ".join(tried)})')


def parse_study(study: Mapping, source: Optional[str] = None,
                work_root: Optional[str] = None,
                out_dir: Optional[str] = None) -> StudySpec:
    """Validate a ``study`` dict.

    Relative paths (``config``, ``work_root``, ``work_dir``, ``out_dir``)
    are relative to the current directory, like ``tools/train.py``'s; a
    ``config`` not found there is also looked up next to ``source``.

    Args:
        study: The ``study`` dict of a study file.
        source: Path of the study file (for messages and config lookup).
        work_root: Override of ``study.work_root``.
        out_dir: Override of ``study.out_dir``.

    Returns:
        StudySpec: The validated study.

    Raises:
        StudySpecError: unknown keys, wrong types, a missing config file,
            duplicate work dir names or variants, a backbone without (or
            with several) baseline rows.

    Examples:
        >>> spec = parse_study(dict(name='s', rows=[dict(
        ...     backbone='B', variant='baseline', baseline=True,
        ...     config=__file__)]))
        >>> spec.rows[0].name, spec.teaser_metric
        ('study', 'mIoU')
    """
    where = f'study ({source})' if source else 'study'
    study = _check_keys(where, _plain(study), STUDY_KEYS)
    if 'name' not in study:
        raise StudySpecError(f'{where}: missing key `name`')
    name = _check_str(f'{where}.name', study['name'])
    if not re.match(r'^[\w.+-]+$', name):
        raise StudySpecError(f'{where}.name {name!r}: use letters, digits '
                             "and '_.+-' only (it names the work root)")
    title = _check_str(f'{where}.title',
                       study.get('title') or f'Study: {name}')
    root = work_root or study.get('work_root') or osp.join(
        'work_dirs', f'study_{name}')
    root = osp.abspath(_check_str(f'{where}.work_root', root))
    out = osp.abspath(_check_str(f'{where}.out_dir',
                                 out_dir or study.get('out_dir') or root))
    options = _check_options(f'{where}.cfg_options', study.get('cfg_options'))
    train_args = study.get('train_args') or []
    if (not isinstance(train_args, (list, tuple))
            or not all(isinstance(a, str) for a in train_args)):
        raise StudySpecError(f'{where}.train_args must be a list of strings, '
                             f'got {train_args!r}')
    for arg in train_args:
        if arg.split('=')[0] in ('--work-dir', '--cfg-options'):
            raise StudySpecError(
                f'{where}.train_args: {arg!r} is set by the study (use '
                '`work_root`/`work_dir` and `cfg_options`)')
    teaser = _check_keys(f'{where}.teaser', study.get('teaser') or {},
                         TEASER_KEYS)
    metric = teaser.get('metric', 'mIoU')
    if metric not in ('mIoU', 'IoU'):
        raise StudySpecError(f"{where}.teaser.metric must be 'mIoU' or "
                             f"'IoU', got {metric!r}")
    variants = teaser.get('variants', 'each')
    if not (variants in ('each', 'best') or (
            isinstance(variants, (list, tuple)) and variants
            and all(isinstance(v, str) for v in variants))):
        raise StudySpecError(f"{where}.teaser.variants must be 'each', "
                             "'best' or a list of variant names, got "
                             f'{variants!r}')

    raw_rows = study.get('rows')
    if not isinstance(raw_rows, (list, tuple)) or not raw_rows:
        raise StudySpecError(f'{where}.rows must be a non-empty list of '
                             f'dicts, got {raw_rows!r}')
    base_dir = osp.dirname(osp.abspath(source)) if source else None
    rows: List[StudyRow] = []
    for i, raw in enumerate(raw_rows):
        rwhere = f'{where}.rows[{i}]'
        if isinstance(raw, Mapping) and 'backbone' in raw:
            rwhere += f" ({raw['backbone']} / {raw.get('variant', '?')})"
        raw = _check_keys(rwhere, raw, ROW_KEYS)
        for key in ('backbone', 'config'):
            if key not in raw:
                raise StudySpecError(f'{rwhere}: missing key `{key}`')
        backbone = _check_str(f'{rwhere}.backbone', raw['backbone'])
        is_base = raw.get('baseline', False)
        if not isinstance(is_base, bool):
            raise StudySpecError(f'{rwhere}.baseline must be True or False, '
                                 f'got {is_base!r}')
        if 'variant' not in raw and not is_base:
            raise StudySpecError(f'{rwhere}: missing key `variant`')
        variant = _check_str(f'{rwhere}.variant',
                             raw.get('variant', 'baseline'))
        rwhere = f'{where}.rows[{i}] ({backbone} / {variant})'
        config = _resolve_config(rwhere, raw['config'], base_dir)
        row_name = raw.get('name') or osp.splitext(osp.basename(config))[0]
        row_name = _check_str(f'{rwhere}.name', row_name)
        if osp.basename(row_name) != row_name or row_name in ('.', '..'):
            raise StudySpecError(f'{rwhere}.name {row_name!r} must be a plain '
                                 'directory name')
        if row_name == 'configs' and not raw.get('work_dir'):
            raise StudySpecError(f"{rwhere}.name 'configs' is taken: the "
                                 'study writes merged configs into '
                                 '<work_root>/configs/; set another `name`')
        work_dir = osp.abspath(raw.get('work_dir')
                               or osp.join(root, row_name))
        rows.append(StudyRow(
            backbone=backbone, variant=variant, config=config,
            baseline=is_base,
            cfg_options=_check_options(f'{rwhere}.cfg_options',
                                       raw.get('cfg_options')),
            name=row_name, work_dir=work_dir))

    seen: Dict[str, int] = {}
    for i, row in enumerate(rows):
        for key, what in ((row.work_dir, 'work dir'),
                          ((row.backbone, row.variant), 'backbone/variant')):
            if key in seen:
                hint = (' (set `name` or `work_dir` on one of them)'
                        if what == 'work dir' else '')
                raise StudySpecError(
                    f'{where}: rows[{seen[key]}] and rows[{i}] have the same '
                    f'{what} {key!r}{hint}')
            seen[key] = i
    _check_baselines(rows, where)
    seeds = _check_seeds(f'{where}.seeds', study.get('seeds'))
    if seeds is not None:
        if SEED_KEY in options:
            raise StudySpecError(f'{where}: `seeds` and cfg_options '
                                 f'{SEED_KEY!r} both set the seed; keep one')
        # seed-major: a baseline and its variants of one seed run first
        rows = [_seeded_row(row, seed, f'{where}.rows[{i}] ({row.label})')
                for seed in seeds for i, row in enumerate(rows)]
    return StudySpec(name=name, title=title, work_root=root, out_dir=out,
                     rows=rows, cfg_options=options, seeds=seeds,
                     train_args=list(train_args), teaser_metric=metric,
                     teaser_variants=(list(variants) if isinstance(
                         variants, (list, tuple)) else variants),
                     source=osp.abspath(source) if source else None)


def _check_seeds(where: str, value: Any) -> Optional[List[int]]:
    """None, or a non-empty list of distinct non-negative ints."""
    if value is None:
        return None
    if (not isinstance(value, (list, tuple)) or not value or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0
            for v in value)):
        raise StudySpecError(f'{where} must be a non-empty list of '
                             f'non-negative ints, got {value!r}')
    if len(set(value)) != len(value):
        raise StudySpecError(f'{where} has repeated seeds: {list(value)}')
    return list(value)


def _seeded_row(row: StudyRow, seed: int, where: str) -> StudyRow:
    """The run of ``row`` with ``randomness.seed = seed``."""
    if SEED_KEY in row.cfg_options:
        raise StudySpecError(f'{where}: cfg_options set {SEED_KEY!r} in a '
                             'seed sweep (`seeds` sets it for every run)')
    default_dir = osp.join(osp.dirname(row.work_dir), row.name)
    work_dir = (osp.join(osp.dirname(row.work_dir), f'{row.name}_seed{seed}')
                if row.work_dir == default_dir
                else osp.join(row.work_dir, f'seed{seed}'))
    return StudyRow(backbone=row.backbone, variant=row.variant,
                    config=row.config, baseline=row.baseline,
                    cfg_options={**row.cfg_options, SEED_KEY: seed},
                    name=f'{row.name}_seed{seed}', work_dir=work_dir,
                    seed=seed)


def _check_baselines(rows: Sequence[Any], where: str) -> None:
    """Exactly one ``baseline`` variant per backbone (and seed)."""
    backbones = list(dict.fromkeys((r.backbone, r.seed) for r in rows))
    for backbone, seed in backbones:
        base = [r.variant for r in rows
                if (r.backbone, r.seed) == (backbone, seed) and r.baseline]
        what = (f'backbone {backbone!r}' if seed is None
                else f'backbone {backbone!r} (seed {seed})')
        if not base:
            raise StudySpecError(
                f'{where}: {what} has no baseline row (set '
                '`baseline=True` on the row the Δ columns compare to)')
        if len(base) > 1:
            raise StudySpecError(f'{where}: {what} has '
                                 f'{len(base)} baseline rows {base}; exactly '
                                 'one is allowed')


def load_study(path: str, work_root: Optional[str] = None,
               out_dir: Optional[str] = None) -> StudySpec:
    """Read and validate a study file (a Python config with ``study``).

    Args:
        path: The study file.
        work_root: Override of ``study.work_root``.
        out_dir: Override of ``study.out_dir``.

    Returns:
        StudySpec: The validated study.

    Raises:
        StudySpecError: the file is missing, does not parse, has no
            ``study`` dict, or the spec is invalid (:func:`parse_study`).

    Examples:
        >>> spec = load_study('configs/demo/study_demo.py')  # doctest: +SKIP
        >>> [r.label for r in spec.rows][:1]  # doctest: +SKIP
        ['LMSCNet-SS / baseline']
    """
    if not osp.isfile(path):
        raise StudySpecError(f'study file {path!r} not found')
    try:
        cfg = Config.fromfile(path, import_custom_modules=False)
    except Exception as e:  # syntax errors, bad _base_, ...
        raise StudySpecError(f'study file {path}: cannot be read as an '
                             f'mmengine config: {e}') from e
    if 'study' not in cfg:
        raise StudySpecError(f'study file {path}: no top-level `study = '
                             'dict(name=..., rows=[...])`')
    return parse_study(cfg.study, source=path, work_root=work_root,
                       out_dir=out_dir)


# --------------------------------------------------------------------------- #
# configs
def expected_final_step(cfg: Mapping) -> Optional[int]:
    """Step of the final validation record in ``vis_data/scalars.json``.

    mmengine's ``LoggerHook`` writes validation metrics with ``step = epoch``
    (``log_metric_by_epoch=True``, the default) or ``step = iteration``.
    Epoch-based loops validate after the last epoch, iteration-based ones
    after the last iteration.

    Args:
        cfg: A training config.

    Returns:
        int or None: ``max_epochs`` (epoch-based, metrics by epoch),
        ``max_iters`` (iteration-based, metrics by iteration), else None
        (cannot be derived from the config).

    Examples:
        >>> expected_final_step(dict(train_cfg=dict(max_epochs=40)))
        40
    """
    train_cfg = cfg.get('train_cfg') or {}
    hooks = cfg.get('default_hooks') or {}
    logger = hooks.get('logger') or {}
    by_epoch = logger.get('log_metric_by_epoch', True)
    if train_cfg.get('max_epochs') is not None:
        return int(train_cfg['max_epochs']) if by_epoch else None
    if train_cfg.get('max_iters') is not None and not by_epoch:
        return int(train_cfg['max_iters'])
    return None


def config_fingerprint(cfg: Union[Config, Mapping]) -> str:
    """SHA-256 of a config's content (canonical JSON, sorted keys).

    Args:
        cfg: A config or dict.

    Returns:
        str: 64 hex digits; equal for equal content.
    """
    text = json.dumps(_plain(cfg), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode('utf-8')).hexdigest()


def plan_row(spec: StudySpec, row: StudyRow,
             extra_options: Optional[Mapping] = None) -> RowPlan:
    """Merge a row's config with the study, row and extra options.

    Args:
        spec: The study.
        row: One of its rows.
        extra_options: Options from the command line (applied last).

    Returns:
        RowPlan: The merged config, its fingerprint and final step.

    Raises:
        StudySpecError: the config cannot be loaded, an option cannot be
            merged, or the config has no validation (val_dataloader,
            val_cfg, val_evaluator) to take the metrics from.
    """
    where = f'{row.label} ({row.config})'
    try:
        cfg = Config.fromfile(row.config, import_custom_modules=False)
    except Exception as e:
        raise StudySpecError(f'{where}: cannot load the config: {e}') from e
    options: Dict[str, Any] = {}
    for opts in (spec.cfg_options, row.cfg_options, extra_options or {}):
        options.update(_plain(dict(opts)))
    try:
        # one merge per source keeps the precedence when keys overlap at
        # different depths ('a' vs 'a.b')
        for opts in (spec.cfg_options, row.cfg_options, extra_options or {}):
            if opts:
                cfg.merge_from_dict(_plain(dict(opts)))
    except Exception as e:
        raise StudySpecError(f'{where}: cannot apply cfg_options {options}: '
                             f'{e}') from e
    missing = [k for k in ('val_dataloader', 'val_cfg', 'val_evaluator')
               if not cfg.get(k)]
    if missing:
        raise StudySpecError(f'{where}: the config has no {missing}; a study '
                             'row needs a validation to take IoU/mIoU from')
    return RowPlan(row=row, cfg=cfg, options=options,
                   fingerprint=config_fingerprint(cfg),
                   final_step=expected_final_step(cfg))


# --------------------------------------------------------------------------- #
# collection from work dirs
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
    runs = [osp.join(work_dir, d) for d in sorted(os.listdir(work_dir))
            if RUN_DIR_RE.match(d)]
    return [r for r in runs
            if osp.isfile(osp.join(r, 'vis_data', 'scalars.json'))]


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
                print_log(f'{path}: skipping the truncated last line '
                          f'{line[:60]!r}', logger='current')
                break
            raise StudySpecError(f'{path}: line {i + 1} is not a JSON '
                                 f'object ({e}): {line[:80]!r}') from e
        records.append(rec)
    return records


def _metric_prefix(rec: Mapping) -> Optional[str]:
    if 'mIoU' in rec:
        return ''
    found = [k[:-len('mIoU')] for k in rec
             if isinstance(k, str) and k.endswith('/mIoU')]
    return found[0] if len(found) == 1 else None


def last_val_metrics(records: Sequence[Mapping]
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
        return (int(step) if isinstance(step, (int, float)) else None,
                metrics)
    return None


def _read_marker(work_dir: str) -> Optional[dict]:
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
    """Collect a row's result from its work dir (see "Finished" above).

    Args:
        plan: The row and its merged config (:func:`plan_row`).

    Returns:
        StudyResult: ``ok`` with the final validation metrics, or another
        status with a message.

    Examples:
        >>> plan = plan_row(spec, spec.rows[0])  # doctest: +SKIP
        >>> collect_row(plan).metrics['mIoU']  # doctest: +SKIP
        11.27
    """
    row = plan.row
    res = StudyResult(backbone=row.backbone, variant=row.variant,
                      baseline=row.baseline, status='missing',
                      work_dir=row.work_dir, config=row.config,
                      seed=row.seed)
    marker = _read_marker(row.work_dir)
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
    found = last_val_metrics(read_scalars(
        osp.join(run, 'vis_data', 'scalars.json')))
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


# --------------------------------------------------------------------------- #
# table, CSV, chart
def order_results(results: Sequence[StudyResult]) -> List[StudyResult]:
    """Group by backbone (first appearance), then seed, baseline row first.

    Raises:
        StudySpecError: a backbone has no or several baseline rows (per
            seed).
    """
    _check_baselines(results, 'results')
    order = list(dict.fromkeys(r.backbone for r in results))
    out: List[StudyResult] = []
    for backbone in order:
        group = [r for r in results if r.backbone == backbone]
        for seed in dict.fromkeys(r.seed for r in group):
            runs = [r for r in group if r.seed == seed]
            out += [r for r in runs if r.baseline]
            out += [r for r in runs if not r.baseline]
    return out


def _finite(value: Optional[float]) -> bool:
    return value is not None and math.isfinite(value)


def format_value(value: Optional[float]) -> str:
    """One decimal (``'n/a'`` for None/NaN).

    Examples:
        >>> format_value(16.649), format_value(float('nan'))
        ('16.6', 'n/a')
    """
    return f'{value:.1f}' if _finite(value) else 'n/a'


def format_delta(value: Optional[float], base: Optional[float]) -> str:
    """Signed difference of the one-decimal values, as in the paper.

    The difference is taken between the *shown* values, so a reader can
    check it in the table (55.64 -> 55.6 and 56.86 -> 56.9 give +1.3).

    Examples:
        >>> format_delta(56.86, 55.64), format_delta(55.1, 55.6)
        ('+1.3', '-0.5')
        >>> format_delta(55.6, 55.6)
        '+0.0'
    """
    if not (_finite(value) and _finite(base)):
        return 'n/a'
    diff = round(float(format_value(value)) - float(format_value(base)), 1)
    return f'{diff:+.1f}' if diff != 0 else '+0.0'


def _baselines(results: Sequence[StudyResult]
               ) -> Dict[Tuple[str, Optional[int]], StudyResult]:
    """``{(backbone, seed): baseline result}``."""
    return {(r.backbone, r.seed): r for r in results if r.baseline}


def _variant_label(r: StudyResult) -> str:
    return r.variant if r.seed is None else f'{r.variant} (seed {r.seed})'


def _md_cell(text: str) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def build_study_table(results: Sequence[StudyResult]) -> str:
    """The paper-style Markdown table of a study.

    ``Backbone | Variant | IoU | Δ | mIoU | Δ``; values in % with one
    decimal, Δ = :func:`format_delta` to the backbone's baseline row
    (``–`` on the baseline row, ``n/a`` when the baseline has no result);
    a row without result shows its status (``failed``, ...) instead of the
    values.

    Args:
        results: One result per row (any order; grouped by
            :func:`order_results`).

    Returns:
        str: The table (no trailing newline).

    Raises:
        StudySpecError: a backbone has no or several baseline rows.

    Examples:
        >>> print(build_study_table([
        ...     StudyResult('B', 'baseline', True,
        ...                 metrics=dict(IoU=50.0, mIoU=10.0)),
        ...     StudyResult('B', '+sem', metrics=dict(IoU=50.5, mIoU=12.5))]))
        | Backbone | Variant | IoU | Δ | mIoU | Δ |
        |:---|:---|---:|---:|---:|---:|
        | B | baseline | 50.0 | – | 10.0 | – |
        | B | +sem | 50.5 | +0.5 | 12.5 | +2.5 |
    """
    ordered = order_results(results)
    base = _baselines(ordered)
    lines = ['| Backbone | Variant | IoU | \u0394 | mIoU | \u0394 |',
             '|:---|:---|---:|---:|---:|---:|']
    for r in ordered:
        cells = [_md_cell(r.backbone), _md_cell(_variant_label(r))]
        b = base[(r.backbone, r.seed)]
        for key in ('IoU', 'mIoU'):
            if not r.ok:
                cells += [r.status, '']
                continue
            cells.append(format_value(r.metrics.get(key)))
            if r.baseline:
                cells.append(DASH)
            elif not b.ok:
                cells.append('n/a')
            else:
                cells.append(format_delta(r.metrics.get(key),
                                          b.metrics.get(key)))
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _mean_std(values: Sequence[float]) -> Tuple[float, float]:
    """Mean and sample standard deviation (0 for one value)."""
    return (statistics.fmean(values),
            statistics.stdev(values) if len(values) > 1 else 0.0)


def aggregate_seeds(results: Sequence[StudyResult]) -> List[StudyResult]:
    """One result per (backbone, variant): the means over its seeds.

    A group is ``ok`` when every one of its runs is; its metrics are then
    the means of the metrics all runs have, and ``seed_values`` holds the
    per-seed values (``'seeds'``: the seeds, then one list per metric, in
    seed order). Otherwise the group takes the status of its first run
    without result and says which seeds are missing. Results without seed
    pass through unchanged.

    Args:
        results: One result per run.

    Returns:
        list[StudyResult]: In :func:`order_results` order, ``seed`` None.

    Examples:
        >>> runs = [StudyResult('B', 'baseline', True, seed=s,
        ...                     metrics=dict(IoU=50.0 + s, mIoU=10.0 + s))
        ...         for s in (0, 2)]
        >>> mean = aggregate_seeds(runs)[0]
        >>> mean.metrics['mIoU'], mean.seed_values['mIoU']
        (11.0, [10.0, 12.0])
    """
    ordered = order_results(results)
    out: List[StudyResult] = []
    for key in dict.fromkeys((r.backbone, r.variant) for r in ordered):
        runs = [r for r in ordered if (r.backbone, r.variant) == key]
        if len(runs) == 1 and runs[0].seed is None:
            out.append(runs[0])
            continue
        first = runs[0]
        res = StudyResult(backbone=first.backbone, variant=first.variant,
                          baseline=first.baseline, config=first.config)
        bad = [r for r in runs if not r.ok]
        if bad:
            res.status = bad[0].status
            res.message = (f'{len(bad)} of {len(runs)} seeds without a '
                           'result: ' + ', '.join(
                               f'seed {r.seed} {r.status}' for r in bad))
            res.log = bad[0].log
            out.append(res)
            continue
        keys = [k for k in runs[0].metrics
                if all(_finite(r.metrics.get(k)) for r in runs)]
        res.metrics = {k: _mean_std([r.metrics[k] for r in runs])[0]
                       for k in keys}
        res.seed_values = {'seeds': [r.seed for r in runs]}
        res.seed_values.update(
            {k: [r.metrics[k] for r in runs] for k in keys})
        walls = [r.wall_s for r in runs if r.wall_s is not None]
        res.wall_s = sum(walls) if walls else None
        out.append(res)
    return out


def _paired_deltas(runs: Sequence[StudyResult], key: str
                   ) -> List[Tuple[int, Optional[float]]]:
    """``[(seed, (run value, same-seed baseline value) or None)]``."""
    base = _baselines(runs)
    out = []
    for r in runs:
        if r.baseline or r.seed is None:
            continue
        b = base.get((r.backbone, r.seed))
        v = r.metrics.get(key) if r.ok else None
        bv = b.metrics.get(key) if b is not None and b.ok else None
        out.append((r.seed, (v, bv) if _finite(v) and _finite(bv)
                    else None))
    return out


def build_seed_table(results: Sequence[StudyResult]) -> str:
    """The main table of a seed sweep: means ± std over the seeds.

    ``Backbone | Variant | seeds | IoU | Δ | mIoU | Δ | Δ mIoU per seed``;
    values ``mean ± sample std`` with one decimal, Δ = difference of the
    shown means to the baseline's, and the paired per-seed Δ mIoU (run
    minus the baseline run of the same seed, of the shown one-decimal
    values as in the single-run table).

    Args:
        results: One result per run (with ``seed`` set).

    Returns:
        str: The table (no trailing newline).

    Examples:
        >>> runs = [StudyResult('B', v, v == 'baseline', seed=s,
        ...                     metrics=dict(IoU=50.0, mIoU=m))
        ...         for v, s, m in (('baseline', 0, 10.0), ('baseline', 1, 12.0),
        ...                         ('+sem', 0, 16.0), ('+sem', 1, 17.0))]
        >>> print(build_seed_table(runs).splitlines()[-1])
        | B | +sem | 2 | 50.0 ± 0.0 | +0.0 | 16.5 ± 0.7 | +5.5 | +6.0, +5.0 |
    """
    ordered = order_results(results)
    means = aggregate_seeds(ordered)
    base = {r.backbone: r for r in means if r.baseline}
    lines = ['| Backbone | Variant | seeds | IoU | \u0394 | mIoU | \u0394 | '
             '\u0394 mIoU per seed |',
             '|:---|:---|---:|---:|---:|---:|---:|:---|']
    for m in means:
        runs = [r for r in ordered
                if (r.backbone, r.variant) == (m.backbone, m.variant)]
        cells = [_md_cell(m.backbone), _md_cell(m.variant), str(len(runs))]
        b = base.get(m.backbone)
        for key in ('IoU', 'mIoU'):
            if not m.ok:
                cells += [m.status, '']
                continue
            mean = m.metrics.get(key)
            std = _mean_std(m.seed_values[key])[1] if key in \
                m.seed_values else None
            cells.append(format_value(mean) + (
                f' \u00b1 {std:.1f}' if std is not None else ''))
            if m.baseline:
                cells.append(DASH)
            elif b is None or not b.ok:
                cells.append('n/a')
            else:
                cells.append(format_delta(mean, b.metrics.get(key)))
        cells.append(DASH if m.baseline else ', '.join(
            (format_delta(*d) if d is not None else f'n/a (seed {s})')
            for s, d in _paired_deltas(
                [r for r in ordered if r.backbone == m.backbone
                 and (r.baseline or r.variant == m.variant)], 'mIoU')))
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _class_keys(results: Sequence[StudyResult]) -> List[str]:
    keys: Dict[str, None] = {}
    for r in results:
        for k in r.metrics:
            if k.startswith('IoU_'):
                keys.setdefault(k, None)
    return list(keys)


def _display_path(path: Optional[str]) -> str:
    if not path:
        return ''
    rel = osp.relpath(path)
    return rel if not rel.startswith('..') else path


def format_study_markdown(results: Sequence[StudyResult],
                          title: str = 'Study',
                          notes: Sequence[str] = ()) -> str:
    """The whole ``study.md``: title, main table, notes, per-class table.

    Args:
        results: One result per row.
        title: The heading.
        notes: Extra lines under the main table.

    Returns:
        str: Markdown text ending with a newline.
    """
    ordered = order_results(results)
    sweep = any(r.seed is not None for r in ordered)
    if sweep:
        seeds = list(dict.fromkeys(r.seed for r in ordered
                                   if r.seed is not None))
        out = [f'# {title}', '', build_seed_table(ordered), '',
               f'Mean \u00b1 sample std over seeds {seeds} of IoU / mIoU '
               'in % from the last (final) validation of each run; '
               '\u0394 = difference of the means shown to the baseline\'s; '
               '\u0394 mIoU per seed = each run minus the baseline run with '
               'the same seed, in seed order.',
               '', '## Single runs', '', build_study_table(ordered), '',
               '\u0394 = difference to the baseline run of the same seed.']
    else:
        out = [f'# {title}', '', build_study_table(ordered), '',
               'IoU / mIoU in % from the last (final) validation of each '
               'run; \u0394 = difference to the backbone\'s baseline row '
               '(of the values shown).']
    for note in notes:
        out += ['', note]
    bad = [r for r in ordered if not r.ok]
    if bad:
        out += ['', 'Rows without a result:', '']
        for r in bad:
            text = f'- {r.backbone} / {_variant_label(r)}: **{r.status}**'
            if r.message:
                text += f' \u2014 {r.message}'
            if r.log:
                text += f'; log: `{_display_path(r.log)}`'
            out.append(text)
    classes = _class_keys(ordered)
    good = [r for r in (aggregate_seeds(ordered) if sweep else ordered)
            if r.ok]
    if classes and good:
        out += ['', '## Per-class IoU (%)' + (' (means over the seeds)'
                                             if sweep else ''), '',
                '| Backbone | Variant | ' + ' | '.join(
                    k[len('IoU_'):] for k in classes) + ' |',
                '|:---|:---|' + '---:|' * len(classes)]
        for r in good:
            out.append('| ' + ' | '.join(
                [_md_cell(r.backbone), _md_cell(r.variant)]
                + [format_value(r.metrics.get(k)) for k in classes]) + ' |')
    return '\n'.join(out) + '\n'


CSV_HEAD = ('backbone', 'variant', 'baseline', 'status', 'IoU', 'delta_IoU',
            'mIoU', 'delta_mIoU', 'Precision', 'Recall')
CSV_TAIL = ('seed', 'step', 'wall_s', 'work_dir', 'log', 'config',
            'message')


def _num(value: Optional[float]) -> str:
    return repr(float(value)) if value is not None else ''


def write_study_csv(results: Sequence[StudyResult], path: str) -> str:
    """Write all numbers of a study as CSV (atomically).

    Columns: ``backbone, variant, baseline (1/0), status, IoU, delta_IoU,
    mIoU, delta_mIoU, Precision, Recall, IoU_<class>..., seed, step, wall_s,
    work_dir, log, config, message`` (one line per run; in a seed sweep the
    deltas are to the baseline run of the same seed). Numbers at full precision (``repr``);
    the deltas are those of the unrounded values (empty on baseline rows
    and where a value is missing).

    Args:
        results: One result per row.
        path: Output file.

    Returns:
        str: ``path``.

    Examples:
        >>> import tempfile, os.path as osp
        >>> path = osp.join(tempfile.mkdtemp(), 'study.csv')
        >>> rows = [StudyResult('B', 'baseline', True,
        ...                     metrics=dict(IoU=50.0, mIoU=10.0))]
        >>> read_study_csv(write_study_csv(rows, path)) == rows
        True
    """
    ordered = order_results(results)
    base = _baselines(ordered)
    classes = _class_keys(ordered)
    extra = [k for r in ordered for k in r.metrics
             if k not in SUMMARY_METRICS and k not in classes]
    extra = list(dict.fromkeys(extra))
    header = list(CSV_HEAD) + classes + extra + list(CSV_TAIL)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(header)
    for r in ordered:
        b = base[(r.backbone, r.seed)]
        row: Dict[str, str] = dict(
            backbone=r.backbone, variant=r.variant,
            baseline='1' if r.baseline else '0', status=r.status,
            seed='' if r.seed is None else str(r.seed),
            step='' if r.step is None else str(r.step),
            wall_s=_num(r.wall_s), work_dir=r.work_dir or '',
            log=r.log or '', config=r.config or '', message=r.message)
        for key, value in r.metrics.items():
            row[key] = _num(value)
        for key in ('IoU', 'mIoU'):
            v, bv = r.metrics.get(key), b.metrics.get(key)
            row[f'delta_{key}'] = ('' if r.baseline or v is None or bv is None
                                   else _num(v - bv))
        writer.writerow([row.get(k, '') for k in header])
    atomic_write_bytes(path, buf.getvalue().encode('utf-8'))
    return path


def read_study_csv(path: str) -> List[StudyResult]:
    """Read a :func:`write_study_csv` file back.

    Args:
        path: The CSV file.

    Returns:
        list[StudyResult]: The rows (deltas are derived, not read).

    Raises:
        StudySpecError: the file lacks the study columns or a number does
            not parse.
    """
    with open(path, encoding='utf-8', newline='') as f:
        reader = csv.DictReader(f)
        missing = [k for k in CSV_HEAD if k not in (reader.fieldnames or [])]
        if missing:
            raise StudySpecError(f'{path}: not a study CSV (no columns '
                                 f'{missing})')
        fixed = (set(CSV_HEAD) - set(SUMMARY_METRICS)) | set(CSV_TAIL)
        out = []
        for i, rec in enumerate(reader, 2):
            try:
                metrics = {k: float(v) for k, v in rec.items()
                           if k not in fixed and v not in ('', None)}
                step = int(rec['step']) if rec.get('step') else None
                seed = int(rec['seed']) if rec.get('seed') else None
                wall = float(rec['wall_s']) if rec.get('wall_s') else None
            except ValueError as e:
                raise StudySpecError(f'{path}: line {i}: {e}') from e
            out.append(StudyResult(
                backbone=rec['backbone'], variant=rec['variant'],
                baseline=rec['baseline'] == '1', status=rec['status'],
                metrics=metrics, step=step, wall_s=wall,
                work_dir=rec.get('work_dir') or None,
                log=rec.get('log') or None,
                config=rec.get('config') or None,
                message=rec.get('message') or '', seed=seed))
    return out


def teaser_groups(ordered: Sequence[StudyResult], variants: Any, metric: str
                 ) -> List[Tuple[str, List[Tuple[str, StudyResult]]]]:
    """The bars of :func:`plot_teaser`, grouped by backbone.

    Args:
        ordered: Results in :func:`order_results` order.
        variants: ``'each'``, ``'best'`` (the finished variant with the
            highest ``metric``) or a list of variant names.
        metric: ``'mIoU'`` or ``'IoU'``.

    Returns:
        list: ``(backbone, [(label, result), ...])`` per backbone, the
        baseline first (label ``'baseline'``, else the variant name).
    """
    groups = []
    for backbone in dict.fromkeys(r.backbone for r in ordered):
        group = [r for r in ordered if r.backbone == backbone]
        base = [r for r in group if r.baseline]
        others = [r for r in group if not r.baseline]
        if variants == 'best':
            done = [r for r in others
                    if r.ok and _finite(r.metrics.get(metric))]
            others = ([max(done, key=lambda r: r.metrics[metric])] if done
                      else others[:1])
        elif isinstance(variants, (list, tuple)):
            others = [r for r in others if r.variant in variants]
        groups.append((backbone, [('baseline', r) for r in base]
                       + [(r.variant, r) for r in others]))
    return groups


def plot_teaser(results: Sequence[StudyResult], path: str,
                metric: str = 'mIoU', variants: Any = 'each',
                title: Optional[str] = None) -> str:
    """Grouped bar chart: baseline vs prior variants per backbone (PNG).

    Matplotlib's Agg canvas is used directly (no pyplot, no global backend
    change). Each bar is annotated with its value (one decimal) and, for
    the variants, the Δ to the baseline; rows without result are marked
    with their status on the axis. The runs of a seed sweep are shown as
    their means (:func:`aggregate_seeds`) with the sample standard
    deviation as error bars.

    Args:
        results: One result per row.
        path: Output PNG (written atomically).
        metric: ``'mIoU'`` or ``'IoU'``.
        variants: ``'each'`` (every variant), ``'best'`` (the best finished
            variant per backbone) or a list of variant names.
        title: Figure title.

    Returns:
        str: ``path``.

    Examples:
        >>> import tempfile, os.path as osp
        >>> rows = [StudyResult('B', 'baseline', True,
        ...                     metrics=dict(IoU=50.0, mIoU=10.0)),
        ...         StudyResult('B', '+sem', metrics=dict(IoU=51., mIoU=13.))]
        >>> path = plot_teaser(rows, osp.join(tempfile.mkdtemp(), 't.png'))
        >>> osp.getsize(path) > 0
        True
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if metric not in ('mIoU', 'IoU'):
        raise StudySpecError(f"teaser metric must be 'mIoU' or 'IoU', got "
                             f'{metric!r}')
    if any(r.seed is not None for r in results):
        results = aggregate_seeds(results)
    groups = teaser_groups(order_results(results), variants, metric)
    labels = list(dict.fromkeys(lab for _, bars in groups
                                for lab, _ in bars))
    palette = ['#4c72b0', '#dd8452', '#55a868', '#c44e52', '#8172b3',
               '#937860', '#da8bc3', '#8c8c8c', '#ccb974', '#64b5cd']
    colors = {lab: ('#9e9e9e' if lab == 'baseline' else
                    palette[(i - 1) % len(palette)])
              for i, lab in enumerate(labels)}
    if variants == 'best':
        colors = {lab: ('#9e9e9e' if lab == 'baseline' else '#4c72b0')
                  for lab in labels}
    width_per = max(len(bars) for _, bars in groups) if groups else 1
    fig = Figure(figsize=(max(4.5, 1.6 + 1.1 * width_per * len(groups)), 4.2),
                 dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    bar_w = 0.8 / width_per
    top = max([r.metrics.get(metric, 0.0) + max(
        r.seed_values.get(metric) or [0.0]) - min(
        r.seed_values.get(metric) or [0.0]) for _, bars in groups
               for _, r in bars if r.ok] + [1.0])
    legend_done = set()
    for g, (backbone, bars) in enumerate(groups):
        base = next((r for lab, r in bars if lab == 'baseline'), None)
        x0 = g - 0.4 + bar_w / 2 + (width_per - len(bars)) * bar_w / 2
        for j, (lab, r) in enumerate(bars):
            x = x0 + j * bar_w
            legend_label = ('best prior variant' if variants == 'best'
                            and lab != 'baseline' else lab)
            if not r.ok or not _finite(r.metrics.get(metric)):
                ax.text(x, top * 0.02, f'{r.variant}: {r.status}',
                        rotation=90, ha='center',
                        va='bottom', fontsize=7, color='#c44e52')
                continue
            value = r.metrics[metric]
            spread = r.seed_values.get(metric) or []
            std = _mean_std(spread)[1] if len(spread) > 1 else None
            ax.bar(x, value, bar_w * 0.92, color=colors[lab],
                   label=(legend_label if legend_label not in legend_done
                          else None))
            if std is not None:
                ax.errorbar(x, value, yerr=std, color='#333333',
                            capsize=3, linewidth=0.8)
            legend_done.add(legend_label)
            text = format_value(value)
            if lab != 'baseline' and base is not None and base.ok:
                text += ('\n(' + format_delta(value, base.metrics.get(metric))
                         + ')')
            if variants == 'best' and lab != 'baseline':
                text += f'\n{r.variant}'
            label_y = value + (std or 0.0)  # above the error bar
            ax.text(x, label_y + top * 0.01, text, ha='center',
                    va='bottom', fontsize=7)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([b for b, _ in groups])
    ax.set_ylabel(f'{metric} (%)')
    ax.set_ylim(0, top * 1.3)
    ax.set_xlim(-0.6, len(groups) - 0.4)
    ax.spines['top'].set_visible(False)
    ax.spines['right'].set_visible(False)
    if legend_done:
        ax.legend(fontsize=7, frameon=False, loc='upper left',
                  ncol=min(4, len(legend_done)))
    if title:  # wrapped to the figure width (~11 characters per inch)
        width = int(fig.get_figwidth() * 11)
        ax.set_title('\n'.join(textwrap.wrap(title, max(width, 30))),
                     fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format='png')
    atomic_write_bytes(path, buf.getvalue())
    return path


def write_study_outputs(results: Sequence[StudyResult], out_dir: str,
                        title: str = 'Study', metric: str = 'mIoU',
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
    paths = dict(md=osp.join(out_dir, 'study.md'),
                 csv=osp.join(out_dir, 'study.csv'),
                 png=osp.join(out_dir, 'teaser.png'))
    atomic_write_bytes(paths['md'], format_study_markdown(
        results, title, notes).encode('utf-8'))
    write_study_csv(results, paths['csv'])
    plot_teaser(results, paths['png'], metric, variants, title)
    return paths


# --------------------------------------------------------------------------- #
# running
def _fmt_time(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f'{h}h{m:02d}m{s:02d}s' if h else (f'{m}m{s:02d}s' if m
                                               else f'{s}s')


def _now() -> str:
    return datetime.datetime.now().isoformat(timespec='seconds')


def _write_marker(work_dir: str, marker: dict) -> None:
    atomic_write_bytes(osp.join(work_dir, MARKER_FILE),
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
    return text + (f'; log: {_display_path(res.log)}' if res.log else '')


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


def run_study(spec: StudySpec, train_script: str,
              extra_options: Optional[Mapping] = None,
              collect_only: bool = False, rerun: bool = False,
              jobs: int = 1, heartbeat: float = 60.0, dry_run: bool = False,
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
        >>> spec = load_study('configs/demo/study_demo.py')  # doctest: +SKIP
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
                    f'{_display_path(plan.row.work_dir)}')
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
                f'{_display_path(moved)}')
        os.makedirs(row.work_dir, exist_ok=True)
        config = row.config
        if plan.options:
            config = osp.join(spec.work_root, 'configs', f'{row.name}.py')
            atomic_write_bytes(config, plan.cfg.pretty_text.encode('utf-8'))
        cmd = [python, train_script, config, '--work-dir', row.work_dir]
        cmd += list(spec.train_args)
        log_path = osp.join(row.work_dir, LOG_FILE)
        marker = dict(study=spec.name, study_file=spec.source,
                      backbone=row.backbone, variant=row.variant,
                      config=row.config, run_config=config,
                      cfg_options=plan.options, fingerprint=plan.fingerprint,
                      command=cmd, cwd=os.getcwd(), log=log_path,
                      started=_now(), status='running', returncode=None,
                      wall_s=None)
        _write_marker(row.work_dir, json.loads(json.dumps(
            marker, default=repr)))
        log_file = open(log_path, 'wb')
        log_file.write(f'# {_now()} study {spec.name}: '
                       f'{subprocess.list2cmdline(cmd)}\n'.encode())
        log_file.flush()
        proc = subprocess.Popen(cmd, stdout=log_file,
                                stderr=subprocess.STDOUT, env=run_env)
        now = time.time()
        running.append(_Job(i, plan, proc, log_file, log_path, marker, now,
                            now))
        log(f'{tag}: started -> {_display_path(row.work_dir)} '
            f'(log: {_display_path(log_path)})')

    def finish(job: _Job, code: int) -> None:
        job.log_file.close()
        wall = time.time() - job.start
        job.marker.update(status='finished' if code == 0 else 'failed',
                          returncode=code, wall_s=wall, ended=_now())
        _write_marker(job.plan.row.work_dir, json.loads(json.dumps(
            job.marker, default=repr)))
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
