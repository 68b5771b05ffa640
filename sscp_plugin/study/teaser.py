"""The study's teaser chart: grouped bars of the baseline vs the prior
variants per backbone (what it shows: docs/study.md, "Outputs")."""
import io
import textwrap
from typing import Any, List, Optional, Sequence, Tuple

from ..fileio import atomic_write_bytes
from .collect import StudyResult
from .report import (aggregate_seeds, format_delta, format_value, is_finite,
                     mean_std, order_results)
from .spec import StudySpecError

__all__ = ['teaser_groups', 'plot_teaser']


def teaser_groups(
        ordered: Sequence[StudyResult], variants: Any,
        metric: str) -> List[Tuple[str, List[Tuple[str, StudyResult]]]]:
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
            done = [
                r for r in others if r.ok and is_finite(r.metrics.get(metric))
            ]
            others = ([max(done, key=lambda r: r.metrics[metric])]
                      if done else others[:1])
        elif isinstance(variants, (list, tuple)):
            others = [r for r in others if r.variant in variants]
        groups.append(
            (backbone, [('baseline', r) for r in base] + [(r.variant, r)
                                                          for r in others]))
    return groups


def plot_teaser(results: Sequence[StudyResult],
                path: str,
                metric: str = 'mIoU',
                variants: Any = 'each',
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
    labels = list(dict.fromkeys(lab for _, bars in groups for lab, _ in bars))
    palette = [
        '#4c72b0', '#dd8452', '#55a868', '#c44e52', '#8172b3', '#937860',
        '#da8bc3', '#8c8c8c', '#ccb974', '#64b5cd'
    ]
    colors = {
        lab:
        ('#9e9e9e' if lab == 'baseline' else palette[(i - 1) % len(palette)])
        for i, lab in enumerate(labels)
    }
    if variants == 'best':
        colors = {
            lab: ('#9e9e9e' if lab == 'baseline' else '#4c72b0')
            for lab in labels
        }
    width_per = max(len(bars) for _, bars in groups) if groups else 1
    fig = Figure(
        figsize=(max(4.5, 1.6 + 1.1 * width_per * len(groups)), 4.2), dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    bar_w = 0.8 / width_per
    top = max([
        r.metrics.get(metric, 0.0) + max(r.seed_values.get(metric) or [0.0]) -
        min(r.seed_values.get(metric) or [0.0]) for _, bars in groups
        for _, r in bars if r.ok
    ] + [1.0])
    legend_done = set()
    for g, (backbone, bars) in enumerate(groups):
        base = next((r for lab, r in bars if lab == 'baseline'), None)
        x0 = g - 0.4 + bar_w / 2 + (width_per - len(bars)) * bar_w / 2
        for j, (lab, r) in enumerate(bars):
            x = x0 + j * bar_w
            legend_label = ('best prior variant' if variants == 'best'
                            and lab != 'baseline' else lab)
            if not r.ok or not is_finite(r.metrics.get(metric)):
                ax.text(
                    x,
                    top * 0.02,
                    f'{r.variant}: {r.status}',
                    rotation=90,
                    ha='center',
                    va='bottom',
                    fontsize=7,
                    color='#c44e52')
                continue
            value = r.metrics[metric]
            spread = r.seed_values.get(metric) or []
            std = mean_std(spread)[1] if len(spread) > 1 else None
            ax.bar(
                x,
                value,
                bar_w * 0.92,
                color=colors[lab],
                label=(legend_label
                       if legend_label not in legend_done else None))
            if std is not None:
                ax.errorbar(
                    x,
                    value,
                    yerr=std,
                    color='#333333',
                    capsize=3,
                    linewidth=0.8)
            legend_done.add(legend_label)
            text = format_value(value)
            if lab != 'baseline' and base is not None and base.ok:
                text += ('\n(' +
                         format_delta(value, base.metrics.get(metric)) + ')')
            if variants == 'best' and lab != 'baseline':
                text += f'\n{r.variant}'
            label_y = value + (std or 0.0)  # above the error bar
            ax.text(
                x,
                label_y + top * 0.01,
                text,
                ha='center',
                va='bottom',
                fontsize=7)
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([b for b, _ in groups])
    ax.set_ylabel(f'{metric} (%)')
    ax.set_ylim(0, top * 1.3)
    ax.set_xlim(-0.6, len(groups) - 0.4)
    ax.spines['top'].set_visible(False)
    ax.spines['right'].set_visible(False)
    if legend_done:
        ax.legend(
            fontsize=7,
            frameon=False,
            loc='upper left',
            ncol=min(4, len(legend_done)))
    if title:  # wrapped to the figure width (~11 characters per inch)
        width = int(fig.get_figwidth() * 11)
        ax.set_title(
            '\n'.join(textwrap.wrap(title, max(width, 30))), fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format='png')
    atomic_write_bytes(path, buf.getvalue())
    return path
