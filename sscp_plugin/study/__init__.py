"""Studies: run a set of configs (backbone x prior variant x seed) and
tabulate them as the paper's table and teaser chart.

``tools/study.py`` is the command line; the study file format and the
outputs are described in docs/study.md. Modules: :mod:`.spec` (loading and
validating a study file), :mod:`.collect` (reading finished runs),
:mod:`.report` (Markdown / CSV tables), :mod:`.teaser` (the chart) and
:mod:`.run` (running the rows).
"""
from .collect import LOG_FILE, MARKER_FILE, STATUSES, StudyResult, collect_row
from .report import (aggregate_seeds, build_seed_table, build_study_table,
                     format_study_markdown, read_study_csv, write_study_csv)
from .run import run_study, write_study_outputs
from .spec import (RowPlan, StudyRow, StudySpec, StudySpecError, load_study,
                   parse_study, plan_row)
from .teaser import plot_teaser

__all__ = [
    'StudyResult', 'StudyRow', 'StudySpec', 'StudySpecError', 'RowPlan',
    'STATUSES', 'MARKER_FILE', 'LOG_FILE', 'load_study', 'parse_study',
    'plan_row', 'collect_row', 'run_study', 'write_study_outputs',
    'build_study_table', 'build_seed_table', 'aggregate_seeds',
    'format_study_markdown', 'write_study_csv', 'read_study_csv', 'plot_teaser'
]
