"""Point-level segmentation metric of pseudo-labels (semantic-kitti-api rules).

Scores a segmentor's per-point predictions (the pseudo-labels of the
semantic prior) against the GT point labels, the "point mIoU" column of the
paper's Table 1, with the rules of ``evaluate_semantics.py`` and
``np_ioueval.py``: :func:`point_confusion_matrix` and :func:`point_scores`
per matrix, :func:`evaluate_point_predictions` for a tree (``nproc``
processes), :class:`PointSegMetric` in the Runner; reported values are
percent. The rules: docs/pseudo_labels.md, "Point mIoU of a segmentor".
"""
import os.path as osp
import sys
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from mmengine.evaluator import BaseMetric
from mmengine.logging import print_log

from ..core.label_map import SEMANTIC_KITTI, LabelMap
from ..fileio import SSCDataError, layout, read_point_labels
from ..registry import METRICS
from ..utils.arrays import to_numpy

__all__ = [
    'PointSegMetric', 'point_confusion_matrix', 'point_scores',
    'point_metrics', 'format_point_table', 'list_point_frames',
    'evaluate_point_predictions', 'PointEvalResult', 'DEFAULT_PRED_PATTERN'
]

#: Where a frame's predictions live under the prediction root (same default
#: as ``SemanticKittiSSCDataset.pseudo_label_pattern``).
DEFAULT_PRED_PATTERN = layout.PREDICTION_PATTERN

#: Train ids whose GT points are not scored (``learning_ignore`` of
#: semantic-kitti.yaml is True only for train id 0).
IGNORED_TRAIN_IDS: Tuple[int, ...] = (0, )

FrameTask = Tuple[str, str, str, str]  # seq, frame, gt path, pred path


def _where(where: Optional[str]) -> str:
    return f'{where}: ' if where else ''


def point_confusion_matrix(pred: np.ndarray,
                           gt: np.ndarray,
                           num_classes: int = 20,
                           ignore: Sequence[int] = (0, ),
                           where: Optional[str] = None) -> np.ndarray:
    """Confusion matrix of one scan's points (rows = prediction, cols = GT).

    Points whose ground truth is in ``ignore`` are skipped.

    Args:
        pred: (N,) predicted **train ids** in ``[0, num_classes)``.
        gt: (N,) ground-truth train ids in ``[0, num_classes)``.
        num_classes: Number of train ids including 0 (20 for SemanticKITTI).
        ignore: GT train ids that are not scored (``learning_ignore``).
        where: Name of the frame/file used in error messages.

    Returns:
        np.ndarray: ``(num_classes, num_classes)`` int64 counts.

    Raises:
        ValueError: lengths differ, arrays are not integer 1-D, or ids are
            out of range.

    Examples:
        >>> import numpy as np
        >>> point_confusion_matrix(np.array([1, 2, 2]), np.array([1, 2, 0]),
        ...                        num_classes=3).tolist()
        [[0, 0, 0], [0, 1, 0], [0, 0, 1]]
    """
    pred = np.asarray(pred)
    gt = np.asarray(gt)
    if pred.ndim != 1 or gt.ndim != 1:
        raise ValueError(f'{_where(where)}point labels must be 1-D, got '
                         f'prediction shape {pred.shape} and GT shape '
                         f'{gt.shape}')
    if pred.size != gt.size:
        raise ValueError(f'{_where(where)}{pred.size} predicted labels for '
                         f'{gt.size} ground-truth points')
    for name, arr in (('prediction', pred), ('ground truth', gt)):
        if not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f'{_where(where)}{name} must hold integer train '
                             f'ids, got dtype {arr.dtype}')
        if arr.size and (int(arr.min()) < 0 or int(arr.max()) >= num_classes):
            raise ValueError(
                f'{_where(where)}{name} train ids must lie in '
                f'[0, {num_classes}), got range [{int(arr.min())}, '
                f'{int(arr.max())}]; map raw ids with learning_map first')
    keep = ~np.isin(gt, np.asarray(list(ignore), dtype=np.int64))
    idx = pred[keep].astype(np.int64) * num_classes + gt[keep]
    return np.bincount(
        idx, minlength=num_classes * num_classes).astype(np.int64).reshape(
            num_classes, num_classes)


def point_scores(
    conf: np.ndarray, ignore: Sequence[int] = (0, )) -> Dict[str, Any]:
    """Official point-level scores of a summed confusion matrix (fractions).

    Class IoU is ``tp / (tp + fp + fn + 1e-15)``; ``acc`` is ``getacc``,
    ``sum(tp) / (sum(tp[incl]) + sum(fp[incl]) + 1e-15)``: correct points
    over the scored points predicted as a non-ignored class.

    Args:
        conf: ``(C, C)`` counts, rows = prediction, columns = GT.
        ignore: Ignored train ids (their GT columns are cleared and they are
            left out of the mean).

    Returns:
        dict: ``class_iou`` ((C,) float64, ignored classes NaN), ``miou``
        (mean over the non-ignored classes, absent ones count as 0),
        ``miou_present`` (mean over non-ignored classes with GT points; NaN
        if none), ``acc`` (official ``getacc``), ``gt_counts`` ((C,) int64
        scored GT points per class), ``present`` ((C,) bool) and
        ``num_points`` (scored points).

    Examples:
        >>> import numpy as np
        >>> conf = np.zeros((3, 3), np.int64); conf[1, 1] = 3; conf[2, 1] = 1
        >>> s = point_scores(conf)   # class 2: no GT, 1 false positive
        >>> [round(float(v), 4) for v in s['class_iou'][1:]]
        [0.75, 0.0]
        >>> round(s['miou'], 4)
        0.375
        >>> round(s['miou_present'], 4)
        0.75
        >>> gt = np.array([1, 1, 9, 9, 0])    # car, car, road, road, unlabeled
        >>> pred = np.array([1, 9, 9, 9, 1])  # the unlabeled point is skipped
        >>> s = point_scores(point_confusion_matrix(pred, gt, num_classes=20))
        >>> [round(float(s['class_iou'][i]), 4) for i in (1, 9)]  # 1/2, 2/3
        [0.5, 0.6667]
        >>> round(s['miou_present'], 4), round(s['acc'], 4)
        (0.5833, 0.75)
    """
    conf = np.array(conf, dtype=np.int64)
    if conf.ndim != 2 or conf.shape[0] != conf.shape[1]:
        raise ValueError(f'confusion matrix must be square, got {conf.shape}')
    num_classes = conf.shape[0]
    ignore = [int(i) for i in ignore]
    conf[:, ignore] = 0  # points with ignored GT
    include = np.ones(num_classes, dtype=bool)
    include[ignore] = False
    conf_f = conf.astype(np.float64)
    tp = np.diag(conf_f)
    fp = conf_f.sum(axis=1) - tp
    fn = conf_f.sum(axis=0) - tp
    class_iou = tp / (tp + fp + fn + 1e-15)
    class_iou[~include] = np.nan
    gt_counts = conf.sum(axis=0)
    present = (gt_counts > 0) & include
    acc = tp.sum() / (tp[include].sum() + fp[include].sum() + 1e-15)
    return dict(
        class_iou=class_iou,
        miou=float(class_iou[include].mean()) if include.any() else np.nan,
        miou_present=(float(class_iou[present].mean())
                      if present.any() else float('nan')),
        acc=float(acc),
        gt_counts=gt_counts,
        present=present,
        num_points=int(gt_counts.sum()))


def point_metrics(
    conf: np.ndarray,
    class_names: Sequence[str],
    ignore: Sequence[int] = (0, )) -> Dict[str, float]:
    """Flat metric dict in percent: ``mIoU``, ``mIoU_present``, ``Acc`` and
    ``IoU_<class>`` for every non-ignored class.

    Args:
        conf: Summed ``(C, C)`` confusion matrix (rows = prediction).
        class_names: ``C`` train-id names (index 0 is skipped when ignored).
        ignore: Ignored train ids.

    Returns:
        dict: Metric name -> percent.
    """
    s = point_scores(conf, ignore)
    out = dict(
        mIoU=100.0 * s['miou'],
        mIoU_present=100.0 * s['miou_present'],
        Acc=100.0 * s['acc'])
    for i, name in enumerate(class_names):
        if i not in ignore:
            out[f'IoU_{name}'] = 100.0 * float(s['class_iou'][i])
    return out


def format_point_table(
    metrics: Dict[str, float],
    class_names: Sequence[str],
    gt_counts: Optional[Sequence[int]] = None,
    ignore: Sequence[int] = (0, )
) -> str:
    """Plain-text per-class table, the point-level sibling of
    :func:`~sscp_plugin.evaluation.format_ssc_table`.

    Classes without GT points are marked ``(absent)``; they score 0 in
    ``mIoU`` (official rule) and are left out of ``mIoU (present)``.

    Args:
        metrics: Output of :func:`point_metrics` (percent).
        class_names: Train-id names.
        gt_counts: Optional scored GT points per class.
        ignore: Ignored train ids (not listed).

    Returns:
        str: The table.

    Examples:
        >>> import numpy as np
        >>> conf = np.zeros((3, 3), np.int64); conf[1, 1] = 2
        >>> m = point_metrics(conf, ['unlabeled', 'car', 'road'])
        >>> print(format_point_table(m, ['unlabeled', 'car', 'road'],
        ...                          conf.sum(axis=0)))
        +----------------+--------+----------------+
        | class          |  IoU % |      GT points |
        +----------------+--------+----------------+
        | car            | 100.00 |              2 |
        | road           |   0.00 |     0 (absent) |
        +----------------+--------+----------------+
        | mIoU           |  50.00 |      2 classes |
        | mIoU (present) | 100.00 |      1 classes |
        | Acc            | 100.00 | 2 points total |
        +----------------+--------+----------------+
    """
    rows = [('class', 'IoU %', 'GT points')]
    n_incl = n_present = 0
    for i, name in enumerate(class_names):
        if i in ignore:
            continue
        n_incl += 1
        value = metrics.get(f'IoU_{name}', float('nan'))
        if gt_counts is None:
            count = ''
        else:
            count = f'{int(gt_counts[i]):,}'
            if int(gt_counts[i]) == 0:
                count += ' (absent)'
            else:
                n_present += 1
        rows.append((name, f'{value:.2f}', count))
    total = ''
    if gt_counts is not None:
        scored = sum(
            int(c) for i, c in enumerate(gt_counts) if i not in ignore)
        total = f'{scored:,} points total'
    summary = [
        ('mIoU', f'{metrics.get("mIoU", float("nan")):.2f}',
         f'{n_incl} classes'),
        ('mIoU (present)', f'{metrics.get("mIoU_present", float("nan")):.2f}',
         f'{n_present} classes' if gt_counts is not None else ''),
        ('Acc', f'{metrics.get("Acc", float("nan")):.2f}', total)
    ]
    widths = [max(len(r[c]) for r in rows + summary) for c in range(3)]

    def line(r):
        return ('| ' + r[0].ljust(widths[0]) + ' | ' + r[1].rjust(widths[1]) +
                ' | ' + r[2].rjust(widths[2]) + ' |')

    sep = '+' + '+'.join('-' * (w + 2) for w in widths) + '+'
    out = [sep, line(rows[0]), sep] + [line(r) for r in rows[1:]]
    out += [sep] + [line(r) for r in summary] + [sep]
    return '\n'.join(out)


# --------------------------------------------------------------------------- #
# evaluation over a SemanticKITTI tree
def list_point_frames(
        data_root: str,
        sequences: Sequence[Union[str, int]],
        frames: str = 'all') -> Tuple[List[Tuple[str, str, str]], List[str]]:
    """Frames with ground-truth point labels, in sequence/frame order.

    Args:
        data_root: Root holding ``sequences/XX/labels/NNNNNN.label``.
        sequences: Sequence ids to scan.
        frames: ``'all'`` — every frame with ``labels/*.label`` (how
            segmentors are usually scored, 4071 frames on val 08);
            ``'ssc'`` — only frames that also have ``voxels/*.bin`` (every
            5th scan: the frames whose pseudo-labels feed the SSC prior).

    Returns:
        tuple: ``([(seq, frame, gt_path), ...], [sequences without labels])``.
    """
    if frames not in ('all', 'ssc'):
        raise ValueError(f"frames must be 'all' or 'ssc', got {frames!r}")
    out, without = [], []
    for seq in sequences:
        seq = layout.sequence_id(seq)
        stems = layout.list_sequence_frames(data_root, seq, 'labels')
        if frames == 'ssc':
            vox = set(layout.list_sequence_frames(data_root, seq, 'bin'))
            stems = [s for s in stems if s in vox]
        if not stems:
            without.append(seq)
        out.extend((seq, s, layout.point_label_path(data_root, seq, s))
                   for s in stems)
    return out, without


def _frame_confusion(task: FrameTask, label_map: LabelMap) -> np.ndarray:
    """Confusion matrix of one frame (read, check, map, count)."""
    _, _, gt_path, pred_path = task
    gt_raw = read_point_labels(gt_path)
    pred_raw = read_point_labels(pred_path)
    if pred_raw.size != gt_raw.size:
        raise SSCDataError(
            f'{pred_path}: {pred_raw.size} predicted labels, but the ground '
            f'truth {gt_path} has {gt_raw.size} points; predictions must '
            'cover every point of the scan in file order')
    gt = label_map.raw_to_train(gt_raw, source=gt_path)
    pred = label_map.raw_to_train(pred_raw, source=pred_path)
    return point_confusion_matrix(
        pred,
        gt,
        label_map.num_classes,
        ignore=IGNORED_TRAIN_IDS,
        where=pred_path)


_WORKER_MAP: Optional[LabelMap] = None


def _init_worker(label_map: LabelMap) -> None:
    global _WORKER_MAP
    _WORKER_MAP = label_map


def _worker(task: FrameTask) -> np.ndarray:
    return _frame_confusion(task, _WORKER_MAP)


@dataclass
class PointEvalResult:
    """Outcome of :func:`evaluate_point_predictions`.

    Attributes:
        conf: Summed ``(C, C)`` confusion matrix (rows = prediction).
        metrics: :func:`point_metrics` output (percent).
        class_names: Train-id names (index 0 = unlabeled, not scored).
        sequences: Sequences that were evaluated.
        num_frames: Frames scored.
        missing: Prediction files that were absent (``allow_missing``).
        sequences_without_labels: Requested sequences with no GT labels.
    """

    conf: np.ndarray
    metrics: Dict[str, float]
    class_names: List[str]
    sequences: List[str]
    num_frames: int
    missing: List[str] = field(default_factory=list)
    sequences_without_labels: List[str] = field(default_factory=list)

    @property
    def gt_counts(self) -> np.ndarray:
        """Scored GT points per class."""
        counts = self.conf.sum(axis=0)
        counts[0] = 0
        return counts

    def table(self) -> str:
        """:func:`format_point_table` of this result."""
        return format_point_table(self.metrics, self.class_names,
                                  self.gt_counts)

    def to_dict(self) -> Dict[str, Any]:
        """JSON-serialisable summary (metrics, counts, confusion matrix)."""
        counts = self.gt_counts
        return dict(
            # NaN (nothing scored) is not valid JSON: report it as null
            metrics={
                k: (None if np.isnan(v) else v)
                for k, v in self.metrics.items()
            },
            class_names=self.class_names,
            gt_points=dict(
                zip(self.class_names[1:], (int(c) for c in counts[1:]))),
            absent_classes=[
                n for i, n in enumerate(self.class_names)
                if i and counts[i] == 0
            ],
            num_frames=self.num_frames,
            num_points=int(counts.sum()),
            sequences=self.sequences,
            missing_predictions=self.missing,
            sequences_without_labels=self.sequences_without_labels,
            confusion_matrix=self.conf.tolist(),
            confusion_layout='rows = prediction, columns = ground truth '
            '(train ids); GT unlabeled (0) not scored')


def evaluate_point_predictions(data_root: str,
                               pred_root: str,
                               sequences: Sequence[Union[str, int]],
                               pred_pattern: str = DEFAULT_PRED_PATTERN,
                               label_map: Optional[LabelMap] = None,
                               frames: str = 'all',
                               allow_missing: bool = False,
                               nproc: int = 1,
                               progress: bool = True) -> PointEvalResult:
    """Point mIoU of a prediction tree against a SemanticKITTI label tree.

    Args:
        data_root: Root with ``sequences/XX/labels/NNNNNN.label`` (GT).
        pred_root: Root of the predictions (uint32 raw-id ``.label`` files).
        sequences: Sequences to evaluate (e.g. ``SPLITS['val']``).
        pred_pattern: Prediction path relative to ``pred_root``, formatted
            with ``seq`` and ``frame``.
        label_map: Label map (``learning_map``); SemanticKITTI by default.
        frames: ``'all'`` (every labelled frame) or ``'ssc'`` (frames with
            ``voxels/*.bin`` only); see :func:`list_point_frames`.
        allow_missing: Skip frames whose prediction file is absent and list
            them in the result instead of raising.
        nproc: Worker processes (1 = in-process); each frame is two file
            reads and one ``np.bincount``, and only its confusion matrix
            travels back.
        progress: Show an mmengine progress bar (on stderr).

    Returns:
        PointEvalResult: Scores, counts and bookkeeping.

    Raises:
        FileNotFoundError: no labelled frame in ``sequences``, or (without
            ``allow_missing``) prediction files are absent — the message
            names them.
        SSCDataError: truncated files or point-count mismatches (file named).
        ValueError: raw ids the label map does not know (file named).

    Examples:
        >>> res = evaluate_point_predictions(
        ...     'data/sscp_demo', 'data/sscp_demo', ['08'])  # doctest: +SKIP
        >>> print(res.table())  # doctest: +SKIP
    """
    label_map = label_map or SEMANTIC_KITTI
    seqs = [layout.sequence_id(s) for s in sequences]
    listed, without = list_point_frames(data_root, seqs, frames)
    if not listed:
        raise FileNotFoundError(
            f'no frame with ground-truth point labels '
            f'(sequences/XX/labels/*.label'
            f'{" and voxels/*.bin" if frames == "ssc" else ""}) in sequences '
            f'{seqs} under {data_root}')
    if without:
        print_log(
            f'sequences without labelled frames under {data_root}: '
            f'{without}',
            logger='current',
            level=30)
    tasks: List[FrameTask] = []
    missing: List[str] = []
    for seq, frame, gt_path in listed:
        pred_path = osp.join(pred_root,
                             pred_pattern.format(seq=seq, frame=frame))
        if osp.isfile(pred_path):
            tasks.append((seq, frame, gt_path, pred_path))
        else:
            missing.append(pred_path)
    if missing and not allow_missing:
        shown = '\n  '.join(missing[:5])
        more = f'\n  ... and {len(missing) - 5} more' if len(missing) > 5 \
            else ''
        hint = ('' if frames == 'ssc' else
                "; if only the SSC frames (every 5th scan) have predictions, "
                "use frames='ssc' (--frames ssc)")
        raise FileNotFoundError(
            f'{len(missing)} of {len(listed)} frames have no prediction file '
            f'(pattern {pred_pattern!r} under {pred_root}):\n  {shown}{more}'
            f'\nPass allow_missing=True (--allow-missing) to skip and report '
            f'them{hint}')
    if not tasks:
        raise FileNotFoundError(f'none of the {len(listed)} labelled frames '
                                f'has a prediction under {pred_root}')
    if missing:
        print_log(
            f'{len(missing)} of {len(listed)} frames have no prediction'
            ' file and are not scored',
            logger='current',
            level=30)

    num_classes = label_map.num_classes
    conf = np.zeros((num_classes, num_classes), dtype=np.int64)
    bar = None
    if progress:
        from mmengine.utils import ProgressBar
        bar = ProgressBar(len(tasks), file=sys.stderr)
    if nproc > 1 and len(tasks) > 1:
        from multiprocessing import Pool
        with Pool(min(nproc, len(tasks)), _init_worker, (label_map, )) as pool:
            for c in pool.imap_unordered(_worker, tasks, chunksize=4):
                conf += c
                if bar is not None:
                    bar.update()
    else:
        for task in tasks:
            conf += _frame_confusion(task, label_map)
            if bar is not None:
                bar.update()
    if bar is not None:
        sys.stderr.write('\n')
    names = list(label_map.class_names)
    names[0] = 'unlabeled'
    return PointEvalResult(
        conf=conf,
        metrics=point_metrics(conf, names, IGNORED_TRAIN_IDS),
        class_names=names,
        sequences=sorted({t[0]
                          for t in tasks}),
        num_frames=len(tasks),
        missing=missing,
        sequences_without_labels=without)


@METRICS.register_module()
class PointSegMetric(BaseMetric):
    """Point mIoU of a segmentor during training (semantic-kitti-api rules).

    The in-Runner sibling of :func:`evaluate_point_predictions`: each
    sample's predicted ``point_labels`` (segmentor outputs ``0..C-2``, i.e.
    learning id minus 1, on every point of the scan) are scored against its
    ``gt_labels`` (same coding, ``ignore_index`` on ignored points) with
    :func:`point_confusion_matrix`; only the ``(C, C)`` matrix of each
    sample is kept. Metrics (percent): ``mIoU`` (all 19 classes, absent
    ones count 0, the official rule), ``mIoU_present``, ``Acc`` and
    ``IoU_<class>``.

    Args:
        label_map: The label map (names; default SemanticKITTI) or a
            ``semantic-kitti.yaml``-format path.
        ignore_index: Target of ignored points in ``gt_labels``.
        log_table: Log the per-class table.
        collect_device: mmengine gathering device.
        prefix: Metric name prefix (None: plain names, so ``save_best=
            'mIoU'`` works as for :class:`SSCMetric`).
    """

    default_prefix: Optional[str] = ''

    def __init__(self,
                 label_map: Optional[Union[LabelMap, str]] = None,
                 ignore_index: int = 255,
                 log_table: bool = True,
                 collect_device: str = 'cpu',
                 prefix: Optional[str] = None) -> None:
        super().__init__(collect_device=collect_device, prefix=prefix)
        if isinstance(label_map, str):
            label_map = LabelMap.from_yaml(label_map)
        self.label_map: LabelMap = label_map or SEMANTIC_KITTI
        self.ignore_index = int(ignore_index)
        self.log_table = bool(log_table)

    def process(self, data_batch: Any, data_samples: Sequence) -> None:
        """Reduce each scored sample to its confusion matrix.

        ``data_samples`` are data elements or, from mmengine's
        ``Evaluator``, their ``to_dict()`` (metainfo and data fields in one
        dict).
        """
        c = self.label_map.num_classes
        for sample in data_samples:
            if not isinstance(sample, dict):
                sample = sample.to_dict()
            gt = sample.get('gt_labels')
            if gt is None:
                self.results.append(dict(conf=None))
                continue
            pred = to_numpy(sample['point_labels']).astype(np.int64) + 1
            gt = to_numpy(gt).astype(np.int64)
            gt = np.where(gt == self.ignore_index, 0, gt + 1)
            self.results.append(
                dict(
                    conf=point_confusion_matrix(
                        pred,
                        gt,
                        num_classes=c,
                        where=sample.get('lidar_path'))))

    def compute_metrics(self, results: List[dict]) -> Dict[str, float]:
        """Sum the matrices; empty dict when no sample had labels."""
        confs = [r['conf'] for r in results if r['conf'] is not None]
        if not confs:
            print_log(
                f'PointSegMetric: none of the {len(results)} samples had '
                'ground-truth labels; no scores computed.',
                logger='current',
                level=30)
            return {}
        conf = np.sum(np.stack(confs), axis=0)
        names = self.label_map.class_names
        metrics = point_metrics(conf, names)
        if self.log_table:
            print_log(
                '\n' + format_point_table(metrics, names, conf.sum(axis=0)),
                logger='current')
        return metrics
