"""Evaluate an SSC checkpoint with mmengine's Runner (and write submissions).

``sscp-test CONFIG CHECKPOINT`` (= ``tools/test.py``, ``python -m
sscp_plugin.cli.test``; multi-GPU: ``tools/dist_test.sh``). CONFIG resolves
as ``sscp-train``'s; CHECKPOINT is a plugin checkpoint or a released
SSC-Priors ``.pt``, loaded strictly (``--no-strict-load``: a partial load).
``--submission-dir`` / ``--submission-zip`` write and check a benchmark
submission, ``--show-dir`` saves a picture per sample. See
docs/semantickitti.md#training-testing-submission, docs/visualization.md.
"""
import argparse
import sys
from typing import Any, List, Optional

from mmengine.config import Config
from mmengine.dist import is_main_process
from mmengine.logging import print_log

from sscp_plugin.cli.common import (add_runner_args, build_runner,
                                    default_work_dir, load_config,
                                    parse_runner_args, run_console)
from sscp_plugin.cli.demo_data import prepare_demo_data
from sscp_plugin.datasets.prior_stage import dataset_pipeline
from sscp_plugin.evaluation.submission import (SubmissionError,
                                               check_submission,
                                               write_submission_zip)
from sscp_plugin.utils import (apply_checkpoint_cfg, registry_hint,
                               setup_cpu_distributed)

METRIC_TYPES = ('SSCMetric', 'sscp.SSCMetric')
VIS_HOOK_TYPES = ('SSCVisualizationHook', 'sscp.SSCVisualizationHook')

__all__ = [
    'build_runner', 'check_single_frame_submission', 'console_main',
    'default_work_dir', 'finish_submission', 'multi_frame_steps', 'main',
    'parse_args', 'setup_cfg'
]


def parse_args(argv: Optional[List[str]] = None) -> argparse.Namespace:
    """Parse the command line (``argv`` defaults to ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description='Test (and evaluate) an '
                                     'SSC model')
    parser.add_argument('config', help='test config file path')
    parser.add_argument('checkpoint', help='checkpoint file')
    parser.add_argument('--work-dir', help='the dir to save logs and metrics')
    parser.add_argument(
        '--submission-dir',
        help='write predictions as DIR/sequences/XX/predictions/NNNNNN.label '
        '(uint16 raw ids, official SemanticKITTI layout)')
    parser.add_argument(
        '--submission-zip',
        nargs='?',
        const='',
        metavar='ZIP',
        help='with --submission-dir: after the test, check the folder '
        'against every frame of the test split and zip it for the benchmark '
        'server (default ZIP: <submission-dir>.zip); nothing is zipped if the '
        'check fails (exit 1)')
    parser.add_argument(
        '--show-dir',
        help='save a picture (scan | prior | prediction | GT) of every test '
        'sample to DIR/<seq>_<frame>.png (SSCVisualizationHook)')
    parser.add_argument(
        '--show-interval',
        type=int,
        default=1,
        help='with --show-dir: draw every N-th sample')
    parser.add_argument(
        '--allow-multi-frame',
        action='store_true',
        help='write --submission-dir although the config builds a multi-frame'
        ' prior from past scans (the benchmark rule is one scan per '
        'prediction: such results are a separate track)')
    add_runner_args(parser)
    args = parse_runner_args(parser, argv)
    if args.submission_zip is not None:
        if not args.submission_dir:
            parser.error('--submission-zip needs --submission-dir DIR (the '
                         'folder the predictions are written to and zipped '
                         'from)')
        if not args.submission_zip:
            args.submission_zip = args.submission_dir.rstrip('/\\') + '.zip'
        if not args.submission_zip.endswith('.zip'):
            parser.error(f'--submission-zip {args.submission_zip}: the name '
                         'must end with .zip (the server refuses others)')
    return args


def _set_submission_dir(cfg: Config, out_dir: str) -> None:
    """Point every SSCMetric of ``test_evaluator`` at ``out_dir`` (adding
    one if the evaluator has none)."""
    evaluator = cfg.get('test_evaluator', None)
    if evaluator is None:
        cfg.test_evaluator = dict(type='SSCMetric', submission_dir=out_dir)
        return
    if isinstance(evaluator, (list, tuple)):
        metrics = list(evaluator)
    elif 'metrics' in evaluator:  # dict(type='Evaluator', metrics=...)
        metrics = evaluator['metrics']
        metrics = metrics if isinstance(metrics, (list, tuple)) else [metrics]
    else:
        metrics = [evaluator]
    found = False
    for metric in metrics:
        if metric.get('type') in METRIC_TYPES:
            metric['submission_dir'] = out_dir
            found = True
    if not found:
        extra = dict(type='SSCMetric', submission_dir=out_dir)
        if isinstance(evaluator, (list, tuple)):
            cfg.test_evaluator = list(evaluator) + [extra]
        elif 'metrics' in evaluator:
            evaluator['metrics'] = metrics + [extra]
        else:
            cfg.test_evaluator = [evaluator, extra]


def _set_show_dir(cfg: Config, out_dir: str, interval: int = 1) -> None:
    """Point the config's SSCVisualizationHook at ``out_dir`` (adding one
    to ``custom_hooks`` if it has none)."""
    hooks = list(cfg.get('custom_hooks', None) or [])
    found = [h for h in hooks if h.get('type') in VIS_HOOK_TYPES]
    for hook in found:
        hook['out_dir'] = out_dir
        hook['interval'] = interval
    if not found:
        hooks.append(
            dict(
                type='SSCVisualizationHook',
                out_dir=out_dir,
                interval=interval))
    cfg.custom_hooks = hooks
    print_log(
        f'--show-dir: SSCVisualizationHook writes pictures (every '
        f'{interval} sample(s)) to {out_dir}',
        logger='current')


def setup_cfg(args: argparse.Namespace) -> Config:
    """Load the config and apply the command-line options.

    Args:
        args: Parsed arguments (:func:`parse_args`).

    Returns:
        Config: ready for ``Runner.from_cfg``.
    """
    cfg = load_config(args)

    cfg.load_from = args.checkpoint
    cfg.resume = False
    if args.submission_dir:
        _set_submission_dir(cfg, args.submission_dir)
    if args.show_dir:
        _set_show_dir(cfg, args.show_dir, args.show_interval)
    return cfg


MULTI_FRAME_TYPES = ('RaycastVisibilityMultiFrame', )


def multi_frame_steps(cfg: Any) -> List[str]:
    """The test pipeline's steps that read past scans (``num_past > 0``),
    as ``'Type(num_past=K)'``; nested transform lists (``CachedPriors``)
    included."""
    loader = cfg.get('test_dataloader') or {}
    dataset = loader.get('dataset') or {}
    found = []

    def visit(steps):
        for step in steps or ():
            if not isinstance(step, dict):
                continue
            name = str(step.get('type', '')).split('.')[-1]
            if name in MULTI_FRAME_TYPES and step.get('num_past', 0):
                found.append(f'{name}(num_past={step["num_past"]})')
            visit(step.get('transforms'))

    visit(dataset_pipeline(dataset))
    return found


def check_single_frame_submission(cfg: Any, allow: bool = False) -> None:
    """Refuse a submission from a config that reads past scans.

    Raises:
        SubmissionError: the test pipeline has a multi-frame step and
            ``allow`` is False.
    """
    steps = multi_frame_steps(cfg)
    if steps and not allow:
        raise SubmissionError(
            f'the config builds a multi-frame prior ({", ".join(steps)}): '
            "SemanticKITTI's benchmark takes one scan per prediction, so "
            'multi-frame results are a separate (val) track; pass '
            '--allow-multi-frame to write the submission anyway (and say so '
            'in its description.txt)')


def _unwrap_dataset(dataset: Any) -> Any:
    """The innermost dataset of wrappers (``.dataset``)."""
    while not hasattr(dataset, 'data_root') and hasattr(dataset, 'dataset'):
        dataset = dataset.dataset
    return dataset


def submission_target(runner: Any) -> dict:
    """``data_root``, ``split`` and ``sequences`` of the runner's test
    dataset (built by ``runner.test()``), for :func:`check_submission`;
    ``data_root`` is ``None`` for a dataset without a SemanticKITTI tree."""
    loader = getattr(runner, 'test_dataloader', None)
    dataset = _unwrap_dataset(getattr(loader, 'dataset', None))
    root = getattr(dataset, 'data_root', None) or None
    sequences = getattr(dataset, 'sequences', None)
    return dict(
        data_root=root,
        split=getattr(dataset, 'split', None),
        sequences=list(sequences) if sequences else None)


def finish_submission(submission_dir: str,
                      zip_path: str,
                      data_root: Optional[str] = None,
                      split: Optional[str] = 'test',
                      sequences: Optional[List[str]] = None) -> str:
    """Check a written submission folder, log the report, then zip it.

    Args:
        submission_dir: The ``--submission-dir`` folder.
        zip_path: The archive to write.
        data_root: Dataset tree the expected frames are listed from.
        split: Split of the expected frames (if no ``sequences``).
        sequences: Sequence ids of the expected frames.

    Returns:
        str: ``zip_path``.

    Raises:
        SubmissionError: the check failed (nothing written; the message is
            one line, the report is logged above it).
    """
    report = check_submission(
        submission_dir, data_root=data_root, split=split, sequences=sequences)
    print_log(report.summary(), logger='current')
    if not report.ok:
        raise SubmissionError(
            f'submission check failed ({report.problems()}): {zip_path} not '
            'written (report above; sscp-check-submission re-checks)')
    path, size = write_submission_zip(submission_dir, zip_path)
    print_log(
        f'submission zip: {path} ({size:,} bytes, {size / 2**20:.1f} MiB)',
        logger='current')
    return path


def main(argv: Optional[List[str]] = None) -> dict:
    """Entry point; returns the test metrics."""
    args = parse_args(argv)
    cfg = setup_cfg(args)
    if args.submission_dir:
        check_single_frame_submission(cfg, args.allow_multi_frame)
    apply_checkpoint_cfg(cfg)
    setup_cpu_distributed(cfg)  # --launcher pytorch without CUDA: gloo
    prepare_demo_data(cfg)
    runner = build_runner(cfg)
    with registry_hint():  # the test loop and dataset are built lazily
        metrics = runner.test()
    if args.submission_zip is not None and is_main_process():
        finish_submission(args.submission_dir, args.submission_zip,
                          **submission_target(runner))
    return metrics


def console_main() -> int:
    """The ``sscp-test`` console script: :func:`main` with an exit code: 0, or
    1 with a one-line reason on stderr when a checkpoint cannot be loaded or
    a ``--submission-zip`` check fails (a console script exits with what it
    returns)."""
    try:
        return run_console(main)
    except SubmissionError as e:
        print(f'error: {e}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(console_main())
