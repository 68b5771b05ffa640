"""Semantic scene completion metric (official SemanticKITTI rules).

:class:`SSCMetric` scores completions as ``evaluate_completion.py`` of the
semantic-kitti-api does: voxels whose target is 255 (ignored raw classes and
``.invalid`` voxels) are not scored, a 20x20 confusion matrix (rows =
prediction, columns = ground truth, no class ignored) is summed
(:func:`ssc_confusion_matrix`), and :func:`ssc_scores` gives the completion
IoU, precision, recall, class IoU and mIoU (the 19 semantic classes), all
reported in percent. See docs/semantickitti.md#training-testing-submission.
"""
import logging
import os.path as osp
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np
import torch
from mmengine.evaluator import BaseMetric
from mmengine.logging import print_log
from mmengine.structures import BaseDataElement

from ..core.label_map import IGNORE_INDEX, SEMANTIC_KITTI, LabelMap
from ..registry import METRICS
from .submission import SubmissionWriter, sample_token

__all__ = [
    'SSCMetric', 'ssc_confusion_matrix', 'ssc_scores', 'format_ssc_table'
]

ArrayLike = Union[np.ndarray, torch.Tensor]


def _describe(where: Optional[str]) -> str:
    return f'{where}: ' if where else ''


def ssc_confusion_matrix(pred: ArrayLike,
                         gt: ArrayLike,
                         num_classes: int = 20,
                         ignore_index: int = IGNORE_INDEX,
                         where: Optional[str] = None) -> np.ndarray:
    """Confusion matrix of one SSC volume (rows = prediction, cols = GT).

    Voxels whose ground truth equals ``ignore_index`` are skipped. CUDA
    tensors are counted on their device (``torch.bincount``), numpy arrays
    and CPU tensors with ``np.bincount`` (zero-copy); no Python loop over
    voxels.

    Args:
        pred: Predicted train ids ``[x, y, z]`` in ``[0, num_classes)``.
        gt: Target ``[x, y, z]`` in ``[0, num_classes)`` or ``ignore_index``.
        num_classes: Number of classes including empty (20).
        ignore_index: Target value that is not scored.
        where: Name of the sample (token/file) used in error messages.

    Returns:
        np.ndarray: ``(num_classes, num_classes)`` int64 counts.

    Raises:
        ValueError: shapes differ or values are out of range.

    Examples:
        >>> import numpy as np
        >>> conf = ssc_confusion_matrix(np.array([0, 1, 1]),
        ...                             np.array([0, 1, 255]), num_classes=3)
        >>> conf.tolist()
        [[1, 0, 0], [0, 1, 0], [0, 0, 0]]
    """
    if tuple(pred.shape) != tuple(gt.shape):
        raise ValueError(f'{_describe(where)}pred_ssc has shape '
                         f'{tuple(pred.shape)} but gt_ssc has shape '
                         f'{tuple(gt.shape)}; both must be the same [x, y, z]'
                         ' grid')
    on_device = any(
        isinstance(a, torch.Tensor) and a.device.type != 'cpu'
        for a in (pred, gt))
    if on_device:  # count where the tensors live (GPU), copy 400 numbers
        return _confusion_torch(pred, gt, num_classes, ignore_index, where)
    if isinstance(pred, torch.Tensor):
        pred = pred.detach().numpy()
    if isinstance(gt, torch.Tensor):
        gt = gt.detach().numpy()
    pred_a = np.asarray(pred)
    gt_a = np.asarray(gt)
    for name, arr in (('pred_ssc', pred_a), ('gt_ssc', gt_a)):
        if not (np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_):
            raise ValueError(f'{_describe(where)}{name} must be an integer '
                             f'label grid, got dtype {arr.dtype}')
    pred_a = pred_a.reshape(-1)
    gt_a = gt_a.reshape(-1)
    _check_range_numpy(pred_a, gt_a, num_classes, ignore_index, where)
    keep = gt_a != ignore_index
    idx = pred_a[keep].astype(np.int64) * num_classes + gt_a[keep]
    return np.bincount(
        idx, minlength=num_classes * num_classes).astype(np.int64).reshape(
            num_classes, num_classes)


def _confusion_torch(pred: ArrayLike, gt: ArrayLike, num_classes: int,
                     ignore_index: int, where: Optional[str]) -> np.ndarray:
    """:func:`ssc_confusion_matrix` with ``torch.bincount`` on the tensors'
    device (used for CUDA tensors; CPU tensors take the numpy path)."""
    pred_t = torch.as_tensor(pred)
    gt_t = torch.as_tensor(gt, device=pred_t.device)
    if pred_t.is_floating_point() or gt_t.is_floating_point():
        raise ValueError(f'{_describe(where)}pred_ssc and gt_ssc must be '
                         f'integer label grids, got {pred_t.dtype} and '
                         f'{gt_t.dtype}')
    pred_t = pred_t.reshape(-1).long()
    gt_t = gt_t.reshape(-1).long()
    _check_range_torch(pred_t, gt_t, num_classes, ignore_index, where)
    keep = gt_t != ignore_index
    idx = pred_t[keep] * num_classes + gt_t[keep]
    conf = torch.bincount(idx, minlength=num_classes * num_classes)
    return conf.cpu().numpy().astype(np.int64).reshape(num_classes,
                                                       num_classes)


def _check_range_numpy(pred: np.ndarray, gt: np.ndarray, num_classes: int,
                       ignore_index: int, where: Optional[str]) -> None:
    if pred.size == 0:
        return
    lo, hi = int(pred.min()), int(pred.max())
    if lo < 0 or hi >= num_classes:
        raise ValueError(
            f'{_describe(where)}pred_ssc values must lie in [0, {num_classes})'
            f' (0 empty, 1..{num_classes - 1} classes), got range [{lo}, {hi}]'
            '; a model must predict train ids, not raw ids or ignore values')
    bad = (gt >= num_classes) & (gt != ignore_index)
    if gt.min() < 0 or bad.any():
        vals = np.unique(gt[bad | (gt < 0)])[:10].tolist()
        raise ValueError(
            f'{_describe(where)}gt_ssc values must be in '
            f'[0, {num_classes}) or {ignore_index} (ignore), found {vals}')


def _check_range_torch(pred: torch.Tensor, gt: torch.Tensor, num_classes: int,
                       ignore_index: int, where: Optional[str]) -> None:
    if pred.numel() == 0:
        return
    lo, hi = int(pred.min()), int(pred.max())
    if lo < 0 or hi >= num_classes:
        raise ValueError(
            f'{_describe(where)}pred_ssc values must lie in [0, {num_classes})'
            f' (0 empty, 1..{num_classes - 1} classes), got range [{lo}, {hi}]'
            '; a model must predict train ids, not raw ids or ignore values')
    bad = ((gt >= num_classes) & (gt != ignore_index)) | (gt < 0)
    if bool(bad.any()):
        vals = torch.unique(gt[bad])[:10].tolist()
        raise ValueError(
            f'{_describe(where)}gt_ssc values must be in '
            f'[0, {num_classes}) or {ignore_index} (ignore), found {vals}')


def ssc_scores(conf: np.ndarray) -> Dict[str, Any]:
    """Scores of a summed confusion matrix, official formulas, as fractions.

    Class IoU ``tp / (tp + fp + fn + 1e-15)`` (a class absent from both
    prediction and target scores 0), ``miou = mean(class_iou[1:])``;
    completion ``IoU = sum(conf[1:, 1:]) / (sum(conf) - conf[0, 0])``,
    ``precision = sum(conf[1:, 1:]) / (sum(conf[1:, :]) + eps)``, ``recall =
    sum(conf[1:, 1:]) / (sum(conf[:, 1:]) + eps)``, ``eps`` the float32 eps.

    Args:
        conf: ``(C, C)`` confusion matrix, rows = prediction, cols = GT.

    Returns:
        dict: ``iou_completion``, ``precision``, ``recall`` (floats; the
        completion IoU is NaN when nothing but correctly-empty voxels was
        scored, as in the official script), ``class_iou`` ((C,) float64) and
        ``miou`` (mean of ``class_iou[1:]``).

    Examples:
        >>> import numpy as np
        >>> s = ssc_scores(np.array([[5, 1], [2, 2]]))
        >>> round(s['iou_completion'], 4), round(s['miou'], 4)
        (0.4, 0.4)
    """
    conf = np.asarray(conf, dtype=np.float64)
    tp = np.diag(conf)
    fp = conf.sum(axis=1) - tp
    fn = conf.sum(axis=0) - tp
    class_iou = tp / (tp + fp + fn + 1e-15)
    eps = float(np.finfo(np.float32).eps)
    occ_tp = conf[1:, 1:].sum()
    with np.errstate(invalid='ignore', divide='ignore'):
        completion = occ_tp / (conf.sum() - conf[0, 0])
    return dict(
        iou_completion=float(completion),
        precision=float(occ_tp / (conf[1:, :].sum() + eps)),
        recall=float(occ_tp / (conf[:, 1:].sum() + eps)),
        class_iou=class_iou,
        miou=float(class_iou[1:].mean()))


def format_ssc_table(metrics: Dict[str, float],
                     class_names: Sequence[str],
                     gt_counts: Optional[Sequence[int]] = None) -> str:
    """Plain-text table of SSC metrics (no third-party table library).

    Args:
        metrics: Output of :meth:`SSCMetric.compute_metrics` (percent).
        class_names: Class names; index 0 (empty) is listed under the
            completion scores, not as a semantic class.
        gt_counts: Optional number of scored GT voxels per class.

    Returns:
        str: The table, one row per class, then IoU / Precision / Recall /
        mIoU.
    """
    rows = [('class', 'IoU %', 'GT voxels')]
    for i, name in enumerate(class_names[1:], 1):
        value = metrics.get(f'IoU_{name}', float('nan'))
        count = '' if gt_counts is None else f'{int(gt_counts[i]):,}'
        rows.append((name, f'{value:.2f}', count))
    summary = [(key, f'{metrics.get(key, float("nan")):.2f}', '')
               for key in ('mIoU', 'IoU', 'Precision', 'Recall')]
    if gt_counts is not None:
        summary[1] = ('IoU', summary[1][1],
                      f'{int(sum(gt_counts[1:])):,} occ.')
    widths = [max(len(r[c]) for r in rows + summary) for c in range(3)]

    def line(r):
        return ('| ' + r[0].ljust(widths[0]) + ' | ' + r[1].rjust(widths[1]) +
                ' | ' + r[2].rjust(widths[2]) + ' |')

    sep = '+' + '+'.join('-' * (w + 2) for w in widths) + '+'
    out = [sep, line(rows[0]), sep] + [line(r) for r in rows[1:]]
    out += [sep] + [line(r) for r in summary] + [sep]
    return '\n'.join(out)


@METRICS.register_module()
class SSCMetric(BaseMetric):
    """Semantic scene completion metric (SemanticKITTI official rules).

    ``process`` reduces every sample to a ``(C, C)`` int64 confusion matrix
    (3.2 kB for C = 20) and appends **one entry per sample** to
    ``self.results``; volumes are never kept. mmengine's ``evaluate(size)``
    gathers the per-rank lists in sampler order and truncates them to the
    dataset size, which drops the samples the distributed sampler padded, so
    the summed matrix counts every frame exactly once on any number of
    ranks.

    Each data sample is a dict (mmengine hands metrics ``to_dict()`` of the
    model's data samples) or a :class:`~mmengine.structures.BaseDataElement`
    with ``pred_ssc`` (numpy or torch, ``[x, y, z]``, 0 empty, 1..19) and,
    when known, ``gt_ssc`` (0 empty, 1..19, 255 ignore — invalid voxels are
    already 255). Samples without ``gt_ssc`` (the test split) are only
    written (``submission_dir``) and the metric reports that no labels were
    available instead of failing.

    Args:
        submission_dir: If set, also write every prediction as
            ``DIR/sequences/XX/predictions/NNNNNN.label`` (uint16 raw ids via
            ``learning_map_inv``), the layout the official evaluator and
            validator expect. Needs ``sequence``/``frame_id`` (or ``token``)
            in the data samples' metainfo.
        class_names: Names of train ids 0..C-1 (0 = empty). Defaults to the
            dataset's ``classes`` meta, else SemanticKITTI's.
        label_map: :class:`LabelMap` or a ``semantic-kitti.yaml``-format path
            used by the submission writer (SemanticKITTI by default).
        ignore_index: Target value that is not scored (255).
        log_table: Print the per-class table through the current logger.
        collect_device: ``'cpu'`` or ``'gpu'`` (mmengine).
        prefix: Prefix of the metric names. None (default) gives the plain
            names ``mIoU``, ``IoU``, ... that ``save_best='mIoU'`` expects.
        collect_dir: mmengine's collect directory for ``collect_device='cpu'``.

    Examples:
        >>> import numpy as np
        >>> metric = SSCMetric(log_table=False)
        >>> gt = np.zeros((4, 4, 2), np.uint8); gt[0] = 1; gt[3] = 255
        >>> metric.process(None, [dict(pred_ssc=gt.clip(0, 1), gt_ssc=gt)])
        >>> res = metric.compute_metrics(metric.results)
        >>> round(res['IoU'], 6), round(res['IoU_car'], 6)
        (100.0, 100.0)
    """

    default_prefix: Optional[str] = ''

    def __init__(self,
                 submission_dir: Optional[str] = None,
                 class_names: Optional[Sequence[str]] = None,
                 label_map: Optional[Union[LabelMap, str]] = None,
                 ignore_index: int = IGNORE_INDEX,
                 log_table: bool = True,
                 collect_device: str = 'cpu',
                 prefix: Optional[str] = None,
                 collect_dir: Optional[str] = None) -> None:
        super().__init__(
            collect_device=collect_device,
            prefix=prefix,
            collect_dir=collect_dir)
        if isinstance(label_map, str):
            label_map = LabelMap.from_yaml(label_map)
        self.label_map: LabelMap = label_map or SEMANTIC_KITTI
        self._class_names = list(class_names) if class_names else None
        self.ignore_index = int(ignore_index)
        self.log_table = log_table
        self.submission_dir = submission_dir
        self.writer: Optional[SubmissionWriter] = (
            SubmissionWriter(submission_dir, self.label_map)
            if submission_dir else None)

    # ------------------------------------------------------------------ #
    @property
    def class_names(self) -> List[str]:
        """Train-id class names (index 0 = empty)."""
        if self._class_names:
            return self._class_names
        meta = self.dataset_meta or {}
        if meta.get('classes'):
            return list(meta['classes'])
        return self.label_map.class_names

    @property
    def num_classes(self) -> int:
        """Number of classes including empty."""
        return len(self.class_names)

    # ------------------------------------------------------------------ #
    def process(self, data_batch: Any, data_samples: Sequence[Any]) -> None:
        """Reduce each sample to a confusion matrix; write it if asked.

        Args:
            data_batch: The data batch (unused).
            data_samples: Model outputs, dicts or data elements with
                ``pred_ssc`` and optionally ``gt_ssc`` and metainfo.

        Raises:
            KeyError: a sample has no ``pred_ssc``.
            ValueError: shapes or values of ``pred_ssc``/``gt_ssc`` are wrong.
        """
        for sample in data_samples:
            if isinstance(sample, BaseDataElement):
                sample = sample.to_dict()
            token = sample_token(sample)
            if 'pred_ssc' not in sample:
                raise KeyError(
                    f'SSCMetric: data sample {token} has no `pred_ssc` (keys: '
                    f'{sorted(sample)}); the model must return data samples '
                    "with `pred_ssc` in 'predict' mode")
            pred = sample['pred_ssc']
            if self.writer is not None:
                self.writer.write(sample)
            gt = sample.get('gt_ssc')
            conf = None
            if gt is not None:
                conf = ssc_confusion_matrix(
                    pred, gt, self.num_classes, self.ignore_index, where=token)
            # One entry per sample keeps mmengine's truncation to the dataset
            # size (which drops DDP padding) correct. Never None: mmengine's
            # collect_results drops None entries.
            self.results.append(dict(token=token, conf=conf))

    def compute_metrics(self, results: List[dict]) -> Dict[str, float]:
        """Sum the per-sample matrices and compute the official scores.

        Args:
            results: The per-sample entries gathered from all ranks.

        Returns:
            dict: ``IoU``, ``Precision``, ``Recall``, ``mIoU`` and
            ``IoU_<class>`` for each of the 19 classes, in percent; an empty
            dict when no sample had ground truth.
        """
        confs = [r['conf'] for r in results if r.get('conf') is not None]
        n_no_gt = len(results) - len(confs)
        where = (' Predictions were written to '
                 f'{osp.abspath(self.submission_dir)}.'
                 if self.submission_dir else
                 ' Set `submission_dir` (tools/test.py --submission-dir DIR) '
                 'to write them.')
        if not confs:
            print_log(
                f'SSCMetric: no ground-truth labels were available for '
                f'the {len(results)} evaluated samples (test split?); '
                f'no scores computed.{where}',
                logger='current',
                level=logging.WARNING)
            return {}
        if n_no_gt:
            print_log(
                f'SSCMetric: {n_no_gt} of {len(results)} samples had no '
                'ground truth and are not scored.',
                logger='current',
                level=logging.WARNING)
        conf = np.sum(np.stack(confs), axis=0)
        scores = ssc_scores(conf)
        names = self.class_names
        metrics: Dict[str, float] = dict(
            IoU=100.0 * scores['iou_completion'],
            Precision=100.0 * scores['precision'],
            Recall=100.0 * scores['recall'],
            mIoU=100.0 * scores['miou'])
        for i, name in enumerate(names[1:], 1):
            metrics[f'IoU_{name}'] = 100.0 * float(scores['class_iou'][i])
        if self.log_table:
            print_log(
                f'SSC results over {len(confs)} samples:\n' +
                format_ssc_table(metrics, names, conf.sum(axis=0)),
                logger='current')
        if self.writer is not None:
            print_log(
                f'SSCMetric: wrote predictions under '
                f'{osp.abspath(self.submission_dir)}',
                logger='current')
        return metrics
