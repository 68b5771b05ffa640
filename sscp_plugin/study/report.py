"""Study tables: the paper-style Markdown table, the seed-sweep table
(mean ± std, paired per-seed Δ) and the full-precision CSV.

What the outputs show: docs/study.md ("Outputs").
"""
import csv
import io
import math
import os.path as osp
import statistics
from typing import Dict, List, Optional, Sequence, Tuple

from ..fileio import atomic_write_bytes
from .collect import StudyResult
from .spec import StudySpecError, check_baselines

__all__ = [
    'SUMMARY_METRICS', 'CSV_HEAD', 'CSV_TAIL', 'order_results', 'is_finite',
    'format_value', 'format_delta', 'build_study_table', 'mean_std',
    'aggregate_seeds', 'build_seed_table', 'display_path',
    'format_study_markdown', 'write_study_csv', 'read_study_csv'
]

SUMMARY_METRICS = ('IoU', 'mIoU', 'Precision', 'Recall')
DASH = '\u2013'  # en dash: the baseline row's Δ


def order_results(results: Sequence[StudyResult]) -> List[StudyResult]:
    """Group by backbone (first appearance), then seed, baseline row first.

    Raises:
        StudySpecError: a backbone has no or several baseline rows (per
            seed).
    """
    check_baselines(results, 'results')
    order = list(dict.fromkeys(r.backbone for r in results))
    out: List[StudyResult] = []
    for backbone in order:
        group = [r for r in results if r.backbone == backbone]
        for seed in dict.fromkeys(r.seed for r in group):
            runs = [r for r in group if r.seed == seed]
            out += [r for r in runs if r.baseline]
            out += [r for r in runs if not r.baseline]
    return out


def is_finite(value: Optional[float]) -> bool:
    """Whether ``value`` is a number other than NaN/inf (None: False)."""
    return value is not None and math.isfinite(value)


def format_value(value: Optional[float]) -> str:
    """One decimal (``'n/a'`` for None/NaN).

    Examples:
        >>> format_value(16.649), format_value(float('nan'))
        ('16.6', 'n/a')
    """
    return f'{value:.1f}' if is_finite(value) else 'n/a'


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
    if not (is_finite(value) and is_finite(base)):
        return 'n/a'
    diff = round(float(format_value(value)) - float(format_value(base)), 1)
    return f'{diff:+.1f}' if diff != 0 else '+0.0'


def _baselines(
    results: Sequence[StudyResult]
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
    lines = [
        '| Backbone | Variant | IoU | \u0394 | mIoU | \u0394 |',
        '|:---|:---|---:|---:|---:|---:|'
    ]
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
                cells.append(
                    format_delta(r.metrics.get(key), b.metrics.get(key)))
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def mean_std(values: Sequence[float]) -> Tuple[float, float]:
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
        res = StudyResult(
            backbone=first.backbone,
            variant=first.variant,
            baseline=first.baseline,
            config=first.config)
        bad = [r for r in runs if not r.ok]
        if bad:
            res.status = bad[0].status
            res.message = (f'{len(bad)} of {len(runs)} seeds without a '
                           'result: ' + ', '.join(f'seed {r.seed} {r.status}'
                                                  for r in bad))
            res.log = bad[0].log
            out.append(res)
            continue
        keys = [
            k for k in runs[0].metrics if all(
                is_finite(r.metrics.get(k)) for r in runs)
        ]
        res.metrics = {
            k: mean_std([r.metrics[k] for r in runs])[0]
            for k in keys
        }
        res.seed_values = {'seeds': [r.seed for r in runs]}
        res.seed_values.update({k: [r.metrics[k] for r in runs] for k in keys})
        walls = [r.wall_s for r in runs if r.wall_s is not None]
        res.wall_s = sum(walls) if walls else None
        out.append(res)
    return out


def _paired_deltas(runs: Sequence[StudyResult],
                   key: str) -> List[Tuple[int, Optional[float]]]:
    """``[(seed, (run value, same-seed baseline value) or None)]``."""
    base = _baselines(runs)
    out = []
    for r in runs:
        if r.baseline or r.seed is None:
            continue
        b = base.get((r.backbone, r.seed))
        v = r.metrics.get(key) if r.ok else None
        bv = b.metrics.get(key) if b is not None and b.ok else None
        out.append(
            (r.seed, (v, bv) if is_finite(v) and is_finite(bv) else None))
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
        ...         for v, s, m in (('baseline', 0, 10.0),
        ...                         ('baseline', 1, 12.0),
        ...                         ('+sem', 0, 16.0), ('+sem', 1, 17.0))]
        >>> print(build_seed_table(runs).splitlines()[-1])
        | B | +sem | 2 | 50.0 ± 0.0 | +0.0 | 16.5 ± 0.7 | +5.5 | +6.0, +5.0 |
    """
    ordered = order_results(results)
    means = aggregate_seeds(ordered)
    base = {r.backbone: r for r in means if r.baseline}
    lines = [
        '| Backbone | Variant | seeds | IoU | \u0394 | mIoU | \u0394 | '
        '\u0394 mIoU per seed |', '|:---|:---|---:|---:|---:|---:|---:|:---|'
    ]
    for m in means:
        runs = [
            r for r in ordered
            if (r.backbone, r.variant) == (m.backbone, m.variant)
        ]
        cells = [_md_cell(m.backbone), _md_cell(m.variant), str(len(runs))]
        b = base.get(m.backbone)
        for key in ('IoU', 'mIoU'):
            if not m.ok:
                cells += [m.status, '']
                continue
            mean = m.metrics.get(key)
            std = mean_std(m.seed_values[key])[1] if key in \
                m.seed_values else None
            cells.append(
                format_value(mean) +
                (f' \u00b1 {std:.1f}' if std is not None else ''))
            if m.baseline:
                cells.append(DASH)
            elif b is None or not b.ok:
                cells.append('n/a')
            else:
                cells.append(format_delta(mean, b.metrics.get(key)))
        cells.append(DASH if m.baseline else ', '.join(
            (format_delta(*d) if d is not None else f'n/a (seed {s})')
            for s, d in _paired_deltas([
                r for r in ordered if r.backbone == m.backbone and (
                    r.baseline or r.variant == m.variant)
            ], 'mIoU')))
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


def _class_keys(results: Sequence[StudyResult]) -> List[str]:
    keys: Dict[str, None] = {}
    for r in results:
        for k in r.metrics:
            if k.startswith('IoU_'):
                keys.setdefault(k, None)
    return list(keys)


def display_path(path: Optional[str]) -> str:
    """``path`` relative to the current directory when below it."""
    if not path:
        return ''
    rel = osp.relpath(path)
    return rel if not rel.startswith('..') else path


def format_study_markdown(
    results: Sequence[StudyResult],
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
        seeds = list(
            dict.fromkeys(r.seed for r in ordered if r.seed is not None))
        out = [
            f'# {title}', '',
            build_seed_table(ordered), '',
            f'Mean \u00b1 sample std over seeds {seeds} of IoU / mIoU '
            'in % from the last (final) validation of each run; '
            '\u0394 = difference of the means shown to the baseline\'s; '
            '\u0394 mIoU per seed = each run minus the baseline run with '
            'the same seed, in seed order.', '', '## Single runs', '',
            build_study_table(ordered), '',
            '\u0394 = difference to the baseline run of the same seed.'
        ]
    else:
        out = [
            f'# {title}', '',
            build_study_table(ordered), '',
            'IoU / mIoU in % from the last (final) validation of each '
            'run; \u0394 = difference to the backbone\'s baseline row '
            '(of the values shown).'
        ]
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
                text += f'; log: `{display_path(r.log)}`'
            out.append(text)
    classes = _class_keys(ordered)
    good = [
        r for r in (aggregate_seeds(ordered) if sweep else ordered) if r.ok
    ]
    if classes and good:
        out += [
            '', '## Per-class IoU (%)' +
            (' (means over the seeds)' if sweep else ''), '',
            '| Backbone | Variant | ' + ' | '.join(k[len('IoU_'):]
                                                   for k in classes) + ' |',
            '|:---|:---|' + '---:|' * len(classes)
        ]
        for r in good:
            out.append(
                '| ' +
                ' | '.join([_md_cell(r.backbone),
                            _md_cell(r.variant)] +
                           [format_value(r.metrics.get(k))
                            for k in classes]) + ' |')
    return '\n'.join(out) + '\n'


CSV_HEAD = ('backbone', 'variant', 'baseline', 'status', 'IoU', 'delta_IoU',
            'mIoU', 'delta_mIoU', 'Precision', 'Recall')
CSV_TAIL = ('seed', 'step', 'wall_s', 'work_dir', 'log', 'config', 'message')


def _num(value: Optional[float]) -> str:
    return repr(float(value)) if value is not None else ''


def write_study_csv(results: Sequence[StudyResult], path: str) -> str:
    """Write all numbers of a study as CSV (atomically).

    Columns: ``backbone, variant, baseline (1/0), status, IoU, delta_IoU,
    mIoU, delta_mIoU, Precision, Recall, IoU_<class>..., seed, step, wall_s,
    work_dir, log, config, message`` (one line per run; in a seed sweep the
    deltas are to the baseline run of the same seed). Numbers at full
    precision (``repr``); the deltas are those of the unrounded values
    (empty on baseline rows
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
    extra = [
        k for r in ordered for k in r.metrics
        if k not in SUMMARY_METRICS and k not in classes
    ]
    extra = list(dict.fromkeys(extra))
    header = list(CSV_HEAD) + classes + extra + list(CSV_TAIL)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator='\n')
    writer.writerow(header)
    for r in ordered:
        b = base[(r.backbone, r.seed)]
        row: Dict[str, str] = dict(
            backbone=r.backbone,
            variant=r.variant,
            baseline='1' if r.baseline else '0',
            status=r.status,
            seed='' if r.seed is None else str(r.seed),
            step='' if r.step is None else str(r.step),
            wall_s=_num(r.wall_s),
            work_dir=r.work_dir or '',
            log=r.log or '',
            config=r.config or '',
            message=r.message)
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
                metrics = {
                    k: float(v)
                    for k, v in rec.items()
                    if k not in fixed and v not in ('', None)
                }
                step = int(rec['step']) if rec.get('step') else None
                seed = int(rec['seed']) if rec.get('seed') else None
                wall = float(rec['wall_s']) if rec.get('wall_s') else None
            except ValueError as e:
                raise StudySpecError(f'{path}: line {i}: {e}') from e
            out.append(
                StudyResult(
                    backbone=rec['backbone'],
                    variant=rec['variant'],
                    baseline=rec['baseline'] == '1',
                    status=rec['status'],
                    metrics=metrics,
                    step=step,
                    wall_s=wall,
                    work_dir=rec.get('work_dir') or None,
                    log=rec.get('log') or None,
                    config=rec.get('config') or None,
                    message=rec.get('message') or '',
                    seed=seed))
    return out
