"""Study specs: load and validate a study file, plan the config of a row.

The file format (keys, defaults, seed sweeps, precedence of the options)
is described in docs/study.md.
"""
import difflib
import hashlib
import json
import os.path as osp
import re
from dataclasses import InitVar, dataclass, field, fields, replace
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

from mmengine.config import Config

from ..utils.config import to_plain

__all__ = [
    'StudySpecError', 'StudyRow', 'StudySpec', 'RowPlan', 'STUDY_KEYS',
    'TEASER_KEYS', 'SEED_KEY', 'load_study', 'parse_study', 'check_baselines',
    'expected_final_step', 'config_fingerprint', 'plan_row'
]

STUDY_KEYS = ('name', 'title', 'work_root', 'out_dir', 'rows', 'cfg_options',
              'train_args', 'teaser', 'seeds')
TEASER_KEYS = ('metric', 'variants')
SEED_KEY = 'randomness.seed'


class StudySpecError(ValueError):
    """A study spec (or a result set for a table) is invalid."""


# --------------------------------------------------------------------------- #
# value checks (``where`` names the entry in messages: file, row, key)
def _check_keys(where: str, value: Any, allowed: Sequence[str]) -> dict:
    if not isinstance(value, Mapping):
        raise StudySpecError(f'{where} must be a dict, got '
                             f'{type(value).__name__}: {value!r}')
    unknown = sorted(set(value) - set(allowed), key=str)
    if unknown:
        close = [
            m for k in unknown
            for m in difflib.get_close_matches(str(k), allowed, 1)
        ]
        hint = (f' (did you mean {", ".join(repr(m) for m in close)}?)'
                if close else '')
        raise StudySpecError(f'{where}: unknown key(s) {unknown}{hint}; '
                             f'allowed: {list(allowed)}')
    return dict(value)


def _check_str(where: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise StudySpecError(f'{where} must be a non-empty string, got '
                             f'{value!r}')
    return value


def _check_options(where: str, value: Any) -> Dict[str, Any]:
    if value is None:
        return {}
    value = to_plain(value)
    if not isinstance(value, dict):
        raise StudySpecError(f'{where} must be a dict of config options '
                             f"(like {{'train_cfg.max_epochs': 1}}), got "
                             f'{value!r}')
    for key in value:
        if not isinstance(key, str) or not key:
            raise StudySpecError(f'{where}: option keys must be non-empty '
                                 f'strings, got {key!r}')
    return value


def _resolve_config(where: str, path: str, base_dir: Optional[str]) -> str:
    tried = [osp.abspath(path)]
    if not osp.isabs(path) and base_dir:
        tried.append(osp.abspath(osp.join(base_dir, path)))
    for candidate in tried:
        if osp.isfile(candidate):
            return candidate
    raise StudySpecError(f'{where}.config: config file {path!r} not found '
                         f'(tried {", ".join(tried)})')


# --------------------------------------------------------------------------- #
@dataclass
class StudyRow:
    """One row of a study; the constructor validates the values.

    :meth:`from_spec` builds a row from a ``study.rows`` entry of a study
    file (unknown keys are errors; paths are resolved).

    Args:
        backbone: Backbone name (table group), e.g. ``'LMSCNet-SS'``.
        variant: Prior variant, e.g. ``'baseline'``, ``'+sem+vis'``.
        config: The training config (absolute after :meth:`from_spec`).
        baseline: Whether this is the backbone's baseline row.
        cfg_options: Options of this row (merged after the study's).
        name: Work dir name (unique in the study).
        work_dir: Work dir of the run (absolute after :meth:`from_spec`).
        seed: ``randomness.seed`` of the run in a seed sweep (else None;
            set by the sweep, not a key of the study file).
        where: Where the row comes from, for error messages (not stored).

    Raises:
        StudySpecError: a value of the wrong type (the message starts with
            ``where`` and names the key).

    Examples:
        >>> StudyRow('B', '+sem', 'b.py').label
        'B / +sem'
    """

    backbone: str
    variant: str
    config: str
    baseline: bool = False
    cfg_options: Optional[Dict[str, Any]] = field(default_factory=dict)
    name: Optional[str] = ''
    work_dir: Optional[str] = ''
    seed: Optional[int] = field(default=None, metadata=dict(spec=False))
    where: InitVar[str] = 'study row'

    def __post_init__(self, where: str) -> None:
        for key in ('backbone', 'variant', 'config'):
            _check_str(f'{where}.{key}', getattr(self, key))
        if not isinstance(self.baseline, bool):
            raise StudySpecError(f'{where}.baseline must be True or False, '
                                 f'got {self.baseline!r}')
        self.cfg_options = _check_options(f'{where}.cfg_options',
                                          self.cfg_options)
        for key in ('name', 'work_dir'):  # None: the default
            value = getattr(self, key)
            if value is None:
                setattr(self, key, '')
            elif not isinstance(value, str):
                raise StudySpecError(f'{where}.{key} must be a string, got '
                                     f'{value!r}')
        if self.seed is not None and (not isinstance(self.seed, int)
                                      or isinstance(self.seed, bool)
                                      or self.seed < 0):
            raise StudySpecError(f'{where}.seed must be a non-negative int, '
                                 f'got {self.seed!r}')

    @classmethod
    def spec_keys(cls) -> List[str]:
        """The keys a ``study.rows`` entry may have."""
        return [f.name for f in fields(cls) if f.metadata.get('spec', True)]

    @classmethod
    def from_spec(cls,
                  raw: Any,
                  where: str,
                  work_root: str,
                  base_dir: Optional[str] = None) -> 'StudyRow':
        """Validate a ``study.rows`` entry and resolve its paths.

        Args:
            raw: The entry (a dict with :meth:`spec_keys` keys).
            where: Its place for messages, e.g. ``'study (s.py).rows[1]'``.
            work_root: Absolute work root (default work dir parent).
            base_dir: Directory of the study file: a ``config`` not found
                relative to the current directory is looked up there.

        Returns:
            StudyRow: With absolute ``config`` and ``work_dir`` and a
            ``name`` (default: the config file's stem).

        Raises:
            StudySpecError: unknown or missing keys, wrong types, a missing
                config file, a name that is not a plain directory name.
        """
        base_where = where
        if isinstance(raw, Mapping) and 'backbone' in raw:
            where += f" ({raw['backbone']} / {raw.get('variant', '?')})"
        raw = _check_keys(where, to_plain(raw), cls.spec_keys())
        for key in ('backbone', 'config'):
            if key not in raw:
                raise StudySpecError(f'{where}: missing key `{key}`')
        if 'variant' not in raw:
            if raw.get('baseline', False) is not True:
                raise StudySpecError(f'{where}: missing key `variant`')
            raw['variant'] = 'baseline'  # a baseline row may omit it
            where = f"{base_where} ({raw['backbone']} / baseline)"
        row = cls(**raw, where=where)
        where = f'{base_where} ({row.backbone} / {row.variant})'
        config = _resolve_config(where, row.config, base_dir)
        name = row.name or osp.splitext(osp.basename(config))[0]
        if osp.basename(name) != name or name in ('.', '..'):
            raise StudySpecError(f'{where}.name {name!r} must be a plain '
                                 'directory name')
        if name == 'configs' and not row.work_dir:
            raise StudySpecError(f"{where}.name 'configs' is taken: the "
                                 'study writes merged configs into '
                                 '<work_root>/configs/; set another `name`')
        work_dir = osp.abspath(row.work_dir or osp.join(work_root, name))
        return replace(
            row, config=config, name=name, work_dir=work_dir, where=where)

    @property
    def label(self) -> str:
        """``'<backbone> / <variant>'`` (``+ ' / seed <s>'`` in a sweep)."""
        label = f'{self.backbone} / {self.variant}'
        return label if self.seed is None else f'{label} / seed {self.seed}'


@dataclass
class StudySpec:
    """A validated study (file format: docs/study.md).

    Args:
        name: Study name.
        title: Heading of ``study.md``.
        work_root: Absolute root of the rows' default work dirs.
        out_dir: Absolute output dir of study.md/.csv and teaser.png.
        rows: The rows, in file order (seed-major in a seed sweep).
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
class RowPlan:
    """A row with its merged config (what :func:`~.run.run_study` runs).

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
def parse_study(study: Mapping,
                source: Optional[str] = None,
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
        ('spec', 'mIoU')
    """
    where = f'study ({source})' if source else 'study'
    study = _check_keys(where, to_plain(study), STUDY_KEYS)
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
    out = osp.abspath(
        _check_str(f'{where}.out_dir', out_dir or study.get('out_dir')
                   or root))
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
    teaser = _check_keys(f'{where}.teaser',
                         study.get('teaser') or {}, TEASER_KEYS)
    metric = teaser.get('metric', 'mIoU')
    if metric not in ('mIoU', 'IoU'):
        raise StudySpecError(f"{where}.teaser.metric must be 'mIoU' or "
                             f"'IoU', got {metric!r}")
    variants = teaser.get('variants', 'each')
    if not (variants in ('each', 'best') or
            (isinstance(variants, (list, tuple)) and variants
             and all(isinstance(v, str) for v in variants))):
        raise StudySpecError(f"{where}.teaser.variants must be 'each', "
                             "'best' or a list of variant names, got "
                             f'{variants!r}')

    raw_rows = study.get('rows')
    if not isinstance(raw_rows, (list, tuple)) or not raw_rows:
        raise StudySpecError(f'{where}.rows must be a non-empty list of '
                             f'dicts, got {raw_rows!r}')
    base_dir = osp.dirname(osp.abspath(source)) if source else None
    rows = [
        StudyRow.from_spec(raw, f'{where}.rows[{i}]', root, base_dir)
        for i, raw in enumerate(raw_rows)
    ]

    seen: Dict[Any, int] = {}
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
    check_baselines(rows, where)
    seeds = _check_seeds(f'{where}.seeds', study.get('seeds'))
    if seeds is not None:
        if SEED_KEY in options:
            raise StudySpecError(f'{where}: `seeds` and cfg_options '
                                 f'{SEED_KEY!r} both set the seed; keep one')
        # seed-major: a baseline and its variants of one seed run first
        rows = [
            _seeded_row(row, seed, f'{where}.rows[{i}] ({row.label})')
            for seed in seeds for i, row in enumerate(rows)
        ]
    return StudySpec(
        name=name,
        title=title,
        work_root=root,
        out_dir=out,
        rows=rows,
        cfg_options=options,
        seeds=seeds,
        train_args=list(train_args),
        teaser_metric=metric,
        teaser_variants=(list(variants) if isinstance(variants,
                                                      (list,
                                                       tuple)) else variants),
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
    work_dir = (
        osp.join(osp.dirname(row.work_dir), f'{row.name}_seed{seed}') if
        row.work_dir == default_dir else osp.join(row.work_dir, f'seed{seed}'))
    return StudyRow(
        backbone=row.backbone,
        variant=row.variant,
        config=row.config,
        baseline=row.baseline,
        cfg_options={
            **row.cfg_options, SEED_KEY: seed
        },
        name=f'{row.name}_seed{seed}',
        work_dir=work_dir,
        seed=seed,
        where=where)


def check_baselines(rows: Sequence[Any], where: str) -> None:
    """Check: exactly one ``baseline`` variant per backbone (and seed).

    Args:
        rows: Study rows or results (``backbone``, ``seed``, ``baseline``,
            ``variant``).
        where: Prefix of the messages.

    Raises:
        StudySpecError: a backbone without or with several baseline rows.
    """
    backbones = list(dict.fromkeys((r.backbone, r.seed) for r in rows))
    for backbone, seed in backbones:
        base = [
            r.variant for r in rows
            if (r.backbone, r.seed) == (backbone, seed) and r.baseline
        ]
        what = (f'backbone {backbone!r}'
                if seed is None else f'backbone {backbone!r} (seed {seed})')
        if not base:
            raise StudySpecError(
                f'{where}: {what} has no baseline row (set '
                '`baseline=True` on the row the Δ columns compare to)')
        if len(base) > 1:
            raise StudySpecError(f'{where}: {what} has '
                                 f'{len(base)} baseline rows {base}; exactly '
                                 'one is allowed')


def load_study(path: str,
               work_root: Optional[str] = None,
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
        >>> spec = load_study(  # doctest: +SKIP
        ...     'configs/studies/study_demo.py')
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
    return parse_study(
        cfg.study, source=path, work_root=work_root, out_dir=out_dir)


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
    text = json.dumps(to_plain(cfg), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode('utf-8')).hexdigest()


def plan_row(spec: StudySpec,
             row: StudyRow,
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
        options.update(to_plain(dict(opts)))
    try:
        # one merge per source keeps the precedence when keys overlap at
        # different depths ('a' vs 'a.b')
        for opts in (spec.cfg_options, row.cfg_options, extra_options or {}):
            if opts:
                cfg.merge_from_dict(to_plain(dict(opts)))
    except Exception as e:
        raise StudySpecError(f'{where}: cannot apply cfg_options {options}: '
                             f'{e}') from e
    missing = [
        k for k in ('val_dataloader', 'val_cfg', 'val_evaluator')
        if not cfg.get(k)
    ]
    if missing:
        raise StudySpecError(f'{where}: the config has no {missing}; a study '
                             'row needs a validation to take IoU/mIoU from')
    return RowPlan(
        row=row,
        cfg=cfg,
        options=options,
        fingerprint=config_fingerprint(cfg),
        final_step=expected_final_step(cfg))
