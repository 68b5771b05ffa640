"""Emulated lidar segmentor: GT point labels corrupted by confusion noise.

Stands in for WaffleIron-style pseudo-labels on the demo data: spatially
coherent chunks of segments (:func:`draw_segments`, :func:`predict`) switch
to a plausible confused class, and one noise scale is bisected
(:func:`calibrate_alpha`) to hit a target point mIoU (default 0.70).
Predictions are train ids 1..19. The noise model:
docs/demo_recipe.md#the-demo-data.
"""
from dataclasses import dataclass
from typing import Dict, List, Sequence, Tuple

import numpy as np

__all__ = [
    'DIFFICULTY', 'CONFUSIONS', 'SegmentDraws', 'draw_segments', 'predict',
    'point_miou', 'calibrate_alpha'
]

NUM_CLASSES = 20  # train ids 0..19 of SemanticKITTI

#: Relative noise rate per train id (1 car ... 19 traffic-sign).
DIFFICULTY: Dict[int, float] = {
    1: 0.10,
    2: 1.00,
    3: 0.60,
    4: 0.60,
    5: 0.90,
    6: 0.50,
    7: 0.30,
    8: 1.50,
    9: 0.10,
    10: 1.00,
    11: 0.40,
    12: 1.50,
    13: 0.15,
    14: 0.70,
    15: 0.20,
    16: 0.60,
    17: 0.50,
    18: 0.60,
    19: 0.90,
}

#: Plausible confusions ``{train id: ((target, weight), ...)}``.
CONFUSIONS: Dict[int, Tuple[Tuple[int, float], ...]] = {
    1: ((4, 0.4), (5, 0.6)),
    2: ((3, 0.4), (7, 0.4), (18, 0.2)),
    3: ((2, 0.5), (8, 0.5)),
    4: ((5, 0.6), (1, 0.4)),
    5: ((4, 0.5), (1, 0.5)),
    6: ((7, 0.5), (18, 0.3), (16, 0.2)),
    7: ((2, 0.5), (6, 0.5)),
    8: ((3, 0.6), (7, 0.4)),
    9: ((10, 0.6), (11, 0.4)),
    10: ((9, 0.6), (11, 0.4)),
    11: ((9, 0.4), (10, 0.3), (17, 0.3)),
    12: ((11, 0.5), (17, 0.3), (9, 0.2)),
    13: ((14, 0.7), (15, 0.3)),
    14: ((13, 0.5), (15, 0.5)),
    15: ((17, 0.4), (16, 0.3), (13, 0.3)),
    16: ((15, 0.6), (18, 0.4)),
    17: ((15, 0.5), (11, 0.5)),
    18: ((16, 0.5), (19, 0.5)),
    19: ((18, 0.6), (13, 0.4)),
}

#: What points of train id 0 (other-object, other-structure, unlabeled) get.
UNLABELED_SUBSTITUTES: Tuple[Tuple[int, float],
                             ...] = ((13, 0.35), (14, 0.25), (18, 0.2),
                                     (1, 0.1), (15, 0.1))


@dataclass
class SegmentDraws:
    """The random draws of one scan (fixed, so ``alpha`` can be tuned).

    Attributes:
        gt: (N,) GT train ids.
        segment: (N,) segment index of each point (0..S-1).
        rank: (N,) position in [0, 1) of the point along its segment's
            random direction.
        seg_class: (S,) GT train id of each segment.
        seg_u: (S,) uniform draw of each segment.
        seg_target: (S,) confused train id of each segment (1..19).
    """

    gt: np.ndarray
    segment: np.ndarray
    rank: np.ndarray
    seg_class: np.ndarray
    seg_u: np.ndarray
    seg_target: np.ndarray


def _choice_table(
    table: Dict[int, Sequence[Tuple[int, float]]]
) -> Tuple[np.ndarray, np.ndarray]:
    """Per-class cumulative weights (C, K) and targets (C, K)."""
    k = max(len(v) for v in table.values())
    cum = np.ones((NUM_CLASSES, k))
    tgt = np.ones((NUM_CLASSES, k), dtype=np.int64)
    for c, items in table.items():
        w = np.array([it[1] for it in items], dtype=np.float64)
        cum[c, :len(items)] = np.cumsum(w / w.sum())
        tgt[c, :len(items)] = [it[0] for it in items]
        tgt[c, len(items):] = items[-1][0]
    return cum, tgt


_CONF_TABLE = dict(CONFUSIONS)
_CONF_TABLE[0] = UNLABELED_SUBSTITUTES
_CUM, _TGT = _choice_table(_CONF_TABLE)
_DIFF = np.array([0.0] + [DIFFICULTY[c] for c in range(1, NUM_CLASSES)])


def draw_segments(gt: np.ndarray,
                  points: np.ndarray,
                  instance: np.ndarray,
                  rng: np.random.Generator,
                  tile: float = 2.0) -> SegmentDraws:
    """Group a scan's points into segments and draw their noise.

    Args:
        gt: (N,) GT train ids 0..19.
        points: (N, 3) coordinates (any fixed frame).
        instance: (N,) object ids (0 for ground).
        rng: Random generator.
        tile: Edge of the spatial tiles that split large segments (metres).

    Returns:
        SegmentDraws: The draws.
    """
    gt = np.asarray(gt, dtype=np.int64)
    if gt.size and (gt.min() < 0 or gt.max() >= NUM_CLASSES):
        raise ValueError(f'gt train ids must lie in [0, {NUM_CLASSES}), got '
                         f'[{gt.min()}, {gt.max()}]')
    pts = np.asarray(points, dtype=np.float64)[:, :3]
    t = np.floor(pts / tile).astype(np.int64) + 512
    t = np.clip(t, 0, 1023)
    key = ((gt * 65536 + np.asarray(instance, dtype=np.int64)) << 30) | \
        (t[:, 0] << 20) | (t[:, 1] << 10) | t[:, 2]
    _, seg = np.unique(key, return_inverse=True)
    seg = seg.reshape(-1)
    n_seg = int(seg.max()) + 1 if seg.size else 0
    seg_class = np.zeros(n_seg, dtype=np.int64)
    seg_class[seg] = gt
    seg_u = rng.random(n_seg)
    pick = rng.random(n_seg)
    col = (pick[:, None] > _CUM[seg_class]).sum(axis=1)
    col = np.minimum(col, _CUM.shape[1] - 1)
    seg_target = _TGT[seg_class, col]
    direction = rng.normal(size=(n_seg, 3))
    proj = (pts * direction[seg]).sum(axis=1)
    order = np.lexsort((proj, seg))
    counts = np.bincount(seg, minlength=n_seg)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.empty(gt.size, dtype=np.float64)
    pos = np.arange(gt.size) - np.repeat(starts, counts)
    rank[order] = (pos + 0.5) / np.repeat(counts, counts)
    return SegmentDraws(
        gt=gt.astype(np.uint8),
        segment=seg.astype(np.int32),
        rank=rank.astype(np.float32),
        seg_class=seg_class.astype(np.uint8),
        seg_u=seg_u.astype(np.float32),
        seg_target=seg_target.astype(np.uint8))


def predict(draws: SegmentDraws, alpha: float) -> np.ndarray:
    """Predicted train ids (1..19) of a scan for noise scale ``alpha``."""
    rate = np.minimum(0.95, alpha * _DIFF)
    frac = np.minimum(1.0, 2.0 * rate[draws.seg_class] * draws.seg_u)
    flip = draws.rank < frac[draws.segment]
    pred = np.where(flip, draws.seg_target[draws.segment], draws.gt)
    unl = draws.gt == 0
    pred[unl] = draws.seg_target[draws.segment[unl]]
    return pred.astype(np.int64)


def confusion(gt: np.ndarray,
              pred: np.ndarray,
              num_classes: int = NUM_CLASSES) -> np.ndarray:
    """(C, C) confusion counts, rows = GT, columns = prediction."""
    return np.bincount(
        np.asarray(gt, np.int64) * num_classes + np.asarray(pred, np.int64),
        minlength=num_classes**2).reshape(num_classes, num_classes)


def miou_from_confusion(conf: np.ndarray) -> Tuple[float, np.ndarray]:
    """mIoU over classes 1..C-1 present in the GT (row 0 = unlabeled skipped).

    Returns:
        tuple: ``(miou, iou)`` with ``iou`` (C-1,) and NaN for absent classes.
    """
    conf = conf[1:, :]  # GT unlabeled points are not scored
    tp = np.diag(conf[:, 1:]).astype(np.float64)
    gt_n = conf.sum(axis=1)
    pred_n = conf[:, 1:].sum(axis=0)
    union = gt_n + pred_n - tp
    iou = np.where(gt_n > 0, tp / np.maximum(union, 1), np.nan)
    present = gt_n > 0
    miou = float(iou[present].mean()) if present.any() else float('nan')
    return miou, iou


def point_miou(gt: np.ndarray,
               pred: np.ndarray,
               num_classes: int = NUM_CLASSES) -> Tuple[float, np.ndarray]:
    """Point mIoU of train-id predictions over the classes present in ``gt``.

    GT points of train id 0 are not scored.

    Returns:
        tuple: ``(miou, per-class iou)`` for classes 1..num_classes-1.

    Examples:
        >>> gt = np.array([1, 1, 9, 9]); pred = np.array([1, 4, 9, 9])
        >>> round(point_miou(gt, pred)[0], 3)  # car 0.5, road 1, no GT truck
        0.75
    """
    return miou_from_confusion(confusion(gt, pred, num_classes))


def calibrate_alpha(draws: List[SegmentDraws],
                    target: float,
                    tol: float = 0.002,
                    max_iter: int = 40) -> Tuple[float, float]:
    """Bisection on ``alpha`` so the pooled point mIoU is close to ``target``.

    Args:
        draws: Draws of every scan (the mIoU is computed over all of them).
        target: Wanted mIoU in (0, 1].
        tol: Stop when the mIoU is this close to the target.
        max_iter: Maximum bisection steps.

    Returns:
        tuple: ``(alpha, miou)`` of the closest value found.
    """
    if not 0.0 < target <= 1.0:
        raise ValueError(f'segmentor mIoU target must be in (0, 1], got '
                         f'{target}')

    def measure(alpha: float) -> float:
        conf = np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64)
        for d in draws:
            conf += confusion(d.gt, predict(d, alpha))
        return miou_from_confusion(conf)[0]

    lo, hi = 0.0, 0.95 / float(_DIFF[1:].min()) * 2
    best = (0.0, measure(0.0))
    if best[1] <= target + tol:
        return best
    m_hi = measure(hi)
    if m_hi >= target:
        return hi, m_hi
    best = min(best, (hi, m_hi), key=lambda b: abs(b[1] - target))
    for _ in range(max_iter):
        mid = 0.5 * (lo + hi)
        m = measure(mid)
        if abs(m - target) < abs(best[1] - target):
            best = (mid, m)
        if abs(m - target) <= tol:
            break
        if m > target:
            lo = mid
        else:
            hi = mid
    return best
