"""Test-time augmentation (TTA) of WaffleIron, as the official evaluation.

:func:`tta_predict` does for one scan what ``eval_kitti.py --num_votes N``
of valeoai/WaffleIron does (facts read from its code; the implementation is
ours): ``N = 1`` is the plain forward, ``N > 1`` sums the softmax of ``N``
votes, each with a random rotation, feature rotation, flip and scale
(:func:`draw_augmentation`, :func:`augment_points`) and a random drop-path
sub-network. One seeded CPU generator makes every draw, so a seed gives the
same votes on any device. The steps and how they were checked:
docs/pseudo_labels.md#waffleiron-pseudo-labels-inside-the-plugin.
"""
import math
from dataclasses import dataclass
from typing import NamedTuple, Optional, Tuple

import numpy as np
import torch

from ...core.label_map import SEMANTIC_KITTI, LabelMap
from ...ops.waffleiron_inputs import (collate, point_features,
                                      preprocess_points, rotate_columns)

__all__ = [
    'TTA_ROTATION_RANGE', 'TTA_FLIP_PROB', 'TTA_SCALE_RANGE',
    'TTA_FEATURE_XY_COLUMNS', 'Augmentation', 'draw_augmentation',
    'augment_points', 'VoteResult', 'tta_predict'
]

#: Half-range of both rotation angles (radians): ``theta ~ U(-pi, pi)``.
TTA_ROTATION_RANGE = math.pi
#: Probability that the x-or-y flip applies.
TTA_FLIP_PROB = 2.0 / 3.0
#: Half-range of the coordinate scale: ``s ~ U(1 - 0.1, 1 + 0.1)``.
TTA_SCALE_RANGE = 0.1
#: Columns of the point-feature array that the second rotation turns (the
#: official ``Rotation(dim=6)``): the feature x, y of the KITTI features.
TTA_FEATURE_XY_COLUMNS = (4, 5)
#: Feature lists for which columns 4, 5 are the feature x, y (intensity
#: first, then xyz): the official configs'.
_FEATURE_PREFIX = ('intensity', 'xyz')


@dataclass(frozen=True)
class Augmentation:
    """The random parameters of one test-time vote.

    Attributes:
        theta_xyz: Rotation angle of the coordinates (columns 0, 1), in
            radians (a float32 value).
        theta_feat: Rotation angle of the feature x, y (columns 4, 5).
        flip_axis: Coordinate column whose sign is flipped (0 = x,
            1 = y), or None for no flip.
        scale: Factor of the coordinates (columns 0-2).
    """

    theta_xyz: float
    theta_feat: float
    flip_axis: Optional[int]
    scale: float


def _angle(generator: torch.Generator) -> float:
    # float32 arithmetic, as the official (2 * torch.rand(1)[0] - 1) * pi
    u = torch.rand(1, generator=generator)[0]
    return float((2 * u - 1) * TTA_ROTATION_RANGE)


def draw_augmentation(generator: torch.Generator) -> Augmentation:
    """Draw one vote's augmentation (the official calls, in its order).

    The official ``Rotation(dim=2)``, ``Rotation(dim=6)``,
    ``RandomApply(FlipXY, prob=2/3)`` and ``Scale(dims=(0, 1, 2),
    range=0.1)`` of ``utils/transforms.py``: ``rand`` for each angle,
    ``rand`` for the flip gate, ``randint(2)`` for the axis only when the
    flip applies, ``rand`` for the scale; the forward's drop-path draws
    follow.

    Args:
        generator: CPU generator all draws come from.

    Returns:
        The vote's :class:`Augmentation`.
    """
    theta_xyz = _angle(generator)
    theta_feat = _angle(generator)
    flip_axis = None
    # the comparison runs in float32 like the official torch.rand(1) < p
    if bool(torch.rand(1, generator=generator) < TTA_FLIP_PROB):
        flip_axis = int(torch.randint(2, (1, ), generator=generator)[0])
    # a Python float, as the official torch.rand(1).item()
    u = torch.rand(1, generator=generator).item()
    scale = 1 + (2 * u - 1) * TTA_SCALE_RANGE
    return Augmentation(theta_xyz, theta_feat, flip_axis, scale)


def augment_points(
        points: np.ndarray,
        aug: Augmentation,
        feature_xy: Tuple[int, int] = TTA_FEATURE_XY_COLUMNS) -> np.ndarray:
    """Apply one vote's augmentation to a point-feature array.

    Args:
        points: ``[N, 3 + F]`` from :func:`point_features` (not modified).
        aug: The vote's parameters.
        feature_xy: Columns of the second rotation (official: 4, 5).

    Returns:
        The augmented copy (same dtype).

    Raises:
        ValueError: ``points`` has no columns ``feature_xy``.
    """
    if points.ndim != 2 or points.shape[1] <= max(feature_xy):
        raise ValueError(f'augment_points: expected [N, >{max(feature_xy)}] '
                         f'point features, got shape {points.shape}')
    out = np.array(points, copy=True)
    rotate_columns(out, (0, 1), aug.theta_xyz)
    rotate_columns(out, feature_xy, aug.theta_feat)
    if aug.flip_axis is not None:
        out[:, aug.flip_axis] *= -1.0
    # a Python float scale keeps the product in float32, as the official
    out[:, :3] *= aug.scale
    return out


class VoteResult(NamedTuple):
    """Per-point outputs of :func:`tta_predict` for one scan.

    Attributes:
        scores: ``[N, C]`` float32, the summed softmax of the votes (each
            row sums to ``num_votes`` up to rounding).
        labels: ``[N]`` int64 learning ids ``1..C`` (``argmax + 1``).
        raw_labels: ``[N]`` uint32 raw SemanticKITTI ids
            (``learning_map_inv`` of ``labels``), the ``.label`` format.
        num_votes: Number of votes summed.
    """

    scores: np.ndarray
    labels: np.ndarray
    raw_labels: np.ndarray
    num_votes: int


def _check_tta_features(model) -> None:
    feats = tuple(model.input_feat)
    if feats[:2] != _FEATURE_PREFIX:
        raise ValueError(
            f'tta_predict: the official test-time rotation of the features '
            f'turns columns {TTA_FEATURE_XY_COLUMNS} of the point array, '
            f'the feature x, y only when the features start with '
            f'{_FEATURE_PREFIX}; this model has input_feat={feats}')


@torch.no_grad()
def tta_predict(model,
                scan: np.ndarray,
                num_votes: int = 1,
                seed: Optional[int] = None,
                generator: Optional[torch.Generator] = None,
                batch_size: int = 1,
                amp: bool = False,
                label_map: Optional[LabelMap] = None) -> VoteResult:
    """Scores and labels of every point of a scan, with optional TTA.

    ``num_votes = 1``: one plain evaluation forward. ``num_votes > 1``:
    that many votes with the official test-time augmentation and drop path
    (docs/pseudo_labels.md; read from ``eval_kitti.py``: votes l. 59,
    113-116, drop path l. 109-116, sum l. 141-146, labels l. 152-159; and
    ``datasets/pc_dataset.py``: augmentation l. 88-97, after the features
    l. 160 and before the voxel pick l. 164-167, upsampling target the whole
    augmented scan l. 188). Fold the norms first
    (:meth:`~sscp_plugin.models.waffleiron.model.WaffleIronSegmentor.
    fold_norms`), as the official evaluation does; the model is left in
    eval mode with drop path off.

    Args:
        model: A :class:`~sscp_plugin.models.waffleiron.model.
            WaffleIronSegmentor`.
        scan: ``[N, 4]`` float32 ``x, y, z, remission``.
        num_votes: Number of votes.
        seed: Seed of the generator built when ``generator`` is None
            (default 0).
        generator: CPU ``torch.Generator`` for every draw (augmentations
            and drop path); advanced by the call.
        batch_size: Votes per forward (the official ``--batch_size``:
            padded into one batch; a different value draws the drop path
            differently, so the votes change).
        amp: CUDA autocast (float16) around the forward, as the official
            evaluation runs; needs the model on a CUDA device.
        label_map: Map of learning ids to raw ids (SemanticKITTI's).

    Returns:
        :class:`VoteResult`.

    Raises:
        ValueError: bad arguments, a feature list the official rotation
            does not fit, or a scan too small for the neighbourhoods.
    """
    num_votes, batch_size = int(num_votes), int(batch_size)
    if num_votes < 1 or batch_size < 1:
        raise ValueError(f'tta_predict: num_votes ({num_votes}) and '
                         f'batch_size ({batch_size}) must be >= 1')
    if generator is not None and seed is not None:
        raise ValueError('tta_predict: give seed or generator, not both')
    label_map = label_map or SEMANTIC_KITTI
    if label_map.num_classes - 1 != model.num_classes:
        raise ValueError(f'tta_predict: the model has {model.num_classes} '
                         f'classes, the label map {label_map.num_classes - 1}'
                         ' learning ids besides 0')
    device = model.classif.weight.device
    if amp and device.type != 'cuda':
        raise ValueError('tta_predict: amp is CUDA autocast (float16, as the '
                         f'official evaluation); the model is on {device}')
    tta = num_votes > 1
    if tta:
        _check_tta_features(model)
        if generator is None:
            seed = 0 if seed is None else int(seed)
            generator = torch.Generator().manual_seed(seed)
        elif generator.device.type != 'cpu':
            raise ValueError('tta_predict: the generator must be a CPU one '
                             f'(got {generator.device})')
    points = point_features(np.asarray(scan), model.input_feat)
    geometry = dict(
        fov_xyz=model.fov_xyz,
        dim_proj=model.dim_proj,
        grids_size=model.grids_size,
        voxel_size=model.voxel_size,
        num_neighbors=model.num_neighbors)
    model.eval()
    scores = None
    try:
        if tta:
            model.set_drop_path(True, generator=generator)
        done = 0
        while done < num_votes:
            k = min(batch_size, num_votes - done)
            # all augmentations of a batch first, then its forward: the
            # official order (the loader builds the batch, then the net)
            samples = [
                preprocess_points(
                    augment_points(points, draw_augmentation(generator))
                    if tta else points, **geometry) for _ in range(k)
            ]
            batch = collate(samples)
            inputs = {
                key: value.to(device)
                for key, value in batch.items()
                if isinstance(value, torch.Tensor)
            }
            with torch.autocast('cuda', dtype=torch.float16, enabled=amp):
                logits = model(inputs, mode='tensor')
            for b in range(k):
                up = batch['upsample'][b].to(device)
                # softmax in float32, as autocast does for the official
                vote = torch.softmax(logits[b][:, up].T.float(), dim=1)
                scores = vote if scores is None else scores + vote
            done += k
    finally:
        if tta:
            model.set_drop_path(False)
    labels = (scores.argmax(dim=1) + 1).cpu().numpy().astype(np.int64)
    raw = label_map.train_to_raw(labels).astype(np.uint32)
    return VoteResult(scores.cpu().numpy(), labels, raw, num_votes)
