"""SemCity-AE wrapper: the triplane autoencoder repurposed as an SSC network.

:class:`SemCityAE` embeds the prior's integer states (baseline: 2 states,
occupied / unknown). Training decodes query voxels drawn from the
**target** grid (:func:`sample_training_queries` as SemCity's dataset, or
:func:`.release.sample_release_queries`); inference decodes **every voxel**,
chunk by chunk (:func:`dense_voxel_coords`). Loss: class-weighted CE at the
queries + Lovász-softmax with SemCity's dense-grid value. The release's
options (``RELEASE_MODEL_OPTIONS`` of :mod:`.release`) and the deviations:
docs/fidelity.md#semcity-ae-tab-1-fj-tab-2-df-tab-3-the-paper-the-release-ours.
"""
import math
from typing import Dict, List, Optional, Sequence, Tuple, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ...core.label_map import IGNORE_INDEX
from ...registry import MODELS
from ...structures import SSCDataSample
from ..losses import (class_weight_tensor, lovasz_softmax,
                      weighted_cross_entropy)
from ..ssc_model import BaseSSCModel
from .backbone import QUERY_COORDS, SemCityTriplaneAE, normalize_voxel_coords
from .release import release_class_weights, sample_release_queries

__all__ = [
    'SemCityAE', 'sample_training_queries', 'near_surface_free_mask',
    'dense_voxel_coords', 'TRAIN_QUERIES'
]

#: Training-query samplers of :class:`SemCityAE` (``train_queries``).
TRAIN_QUERIES = ('semcity', 'release')
#: ``class_weights`` name of the release's CE weights (empty = 7).
_RELEASE_WEIGHTS = 'ssc_priors_release'


def _ball_kernel(radius: float, device: torch.device) -> torch.Tensor:
    """``[1, 1, k, k, k]`` indicator of the offsets with norm ``<= radius``."""
    r = int(math.floor(radius))
    ax = torch.arange(-r, r + 1, device=device, dtype=torch.float32)
    d2 = ax[:, None, None]**2 + ax[None, :, None]**2 + ax[None, None]**2
    return (d2 <= radius * radius + 1e-6).float()[None, None]


def near_surface_free_mask(target: torch.Tensor,
                           trunc: float = 2.0) -> torch.Tensor:
    """Free voxels within Euclidean distance ``trunc`` of a non-free voxel.

    SemCity's truncated distance field: for every free (label 0) voxel, the
    distance to the nearest non-free voxel (occupied *or* ignored/unknown,
    i.e. label != 0); a voxel is "near" when that distance is ``<= trunc``.
    Computed with a 3D convolution of the non-free mask with a ball kernel
    (exact for voxel-centre Euclidean distances), no scipy.

    Args:
        target: uint8 ``[X, Y, Z]`` or ``[B, X, Y, Z]`` labels.
        trunc: Truncation distance in voxels (2).

    Returns:
        Bool mask of the same shape.

    Examples:
        >>> t = torch.zeros(7, 1, 1, dtype=torch.uint8); t[3] = 5
        >>> near_surface_free_mask(t, 2.0)[:, 0, 0].int().tolist()
        [0, 1, 1, 0, 1, 1, 0]
    """
    squeeze = target.dim() == 3
    t = target[None] if squeeze else target
    nonfree = (t != 0).float()[:, None]  # [B, 1, X, Y, Z]
    kernel = _ball_kernel(trunc, t.device)
    r = kernel.shape[-1] // 2
    hit = F.conv3d(nonfree, kernel, padding=r)[:, 0] > 0.5
    near = hit & (t == 0)
    return near[0] if squeeze else near


def _randperm(n: int, generator: Optional[torch.Generator],
              device: torch.device) -> torch.Tensor:
    """A random permutation of ``0..n-1`` on ``device``."""
    if generator is None:
        return torch.randperm(n, device=device)
    return torch.randperm(
        n, generator=generator, device=generator.device).to(device)


def sample_training_queries(
    target: torch.Tensor,
    num_queries: Optional[int],
    trunc: float = 2.0,
    num_classes: int = 20,
    ignore_index: int = IGNORE_INDEX,
    generator: Optional[torch.Generator] = None
) -> Tuple[torch.Tensor, torch.Tensor, int]:
    """Draw SemCity's training queries from one target grid.

    Order of the result: every occupied voxel (labels ``1..C-1``), the
    near-surface free voxels (:func:`near_surface_free_mask`), random
    far-free voxels to fill up to ``num_queries``, then — if the grid has
    too few non-ignored voxels — occupied voxels repeated cyclically until
    there are exactly ``num_queries`` (as SemCity does). Ignored voxels
    (255) are never queried. Departures from SemCity's truncation: occupied
    voxels are always all kept (even beyond the cap), and when occupied +
    near-free exceed the cap a *random* subset of near-free voxels fills it
    (SemCity keeps the first ones in class order).

    Args:
        target: uint8 ``[X, Y, Z]`` SSC labels (0 empty, 1..19, 255 ignore).
        num_queries: Cap (SemCity: 400,000); None = every non-ignored voxel.
        trunc: TDF truncation for "near" free voxels (2 voxels).
        num_classes: Number of classes (labels ``>= num_classes`` other than
            ``ignore_index`` are an error).
        ignore_index: Never-queried label.
        generator: Optional RNG for reproducible draws.

    Returns:
        ``(coords long [N, 3], labels long [N], num_unique)`` on
        ``target``'s device; the first ``num_unique`` rows are distinct
        voxels, the rest repeats.

    Examples:
        >>> t = torch.zeros(8, 8, 4, dtype=torch.uint8); t[2, 3, 1] = 7
        >>> c, l, n = sample_training_queries(t, 50)
        >>> c.shape[0], int(l[0]), c[0].tolist(), n
        (50, 7, [2, 3, 1], 50)
    """
    if target.dim() != 3:
        raise ValueError('sample_training_queries: target must be [X, Y, Z],'
                         f' got {tuple(target.shape)}')
    t = target.long()
    bad = (t >= num_classes) & (t != ignore_index)
    if bool(bad.any()):
        raise ValueError('sample_training_queries: target holds labels '
                         f'{torch.unique(t[bad]).tolist()} (valid: 0..'
                         f'{num_classes - 1} and {ignore_index})')
    flat = t.reshape(-1)
    dev = t.device
    occ = torch.nonzero((flat > 0) & (flat != ignore_index)).squeeze(1)
    near_mask = near_surface_free_mask(target, trunc).reshape(-1)
    near = torch.nonzero(near_mask).squeeze(1)
    if num_queries is None:
        far = torch.nonzero((flat == 0) & ~near_mask).squeeze(1)
        idx = torch.cat([occ, near, far])
        num_unique = idx.numel()
    else:
        num_queries = int(num_queries)
        if num_queries < 1:
            raise ValueError('sample_training_queries: num_queries must be '
                             f'>= 1 or None, got {num_queries}')
        room = num_queries - occ.numel()
        if near.numel() > max(room, 0):
            near = near[_randperm(near.numel(), generator, dev)[:max(room, 0)]]
        room -= near.numel()
        parts = [occ, near]
        if room > 0:
            far = torch.nonzero((flat == 0) & ~near_mask).squeeze(1)
            if far.numel() > room:
                far = far[_randperm(far.numel(), generator, dev)[:room]]
            parts.append(far)
            room -= far.numel()
        idx = torch.cat(parts)
        num_unique = idx.numel()
        if room > 0 and num_unique > 0:
            pool = occ if occ.numel() else idx
            reps = pool.repeat(math.ceil(room / pool.numel()))[:room]
            idx = torch.cat([idx, reps])
    dims = t.shape
    coords = torch.stack([
        idx // (dims[1] * dims[2]), (idx // dims[2]) % dims[1], idx % dims[2]
    ],
                         dim=1)
    return coords, flat[idx], int(num_unique)


def dense_voxel_coords(dims: Sequence[int],
                       start: int = 0,
                       stop: Optional[int] = None,
                       device: Optional[torch.device] = None) -> torch.Tensor:
    """Indices ``[N, 3]`` of the voxels ``start..stop`` in flat (x-major,
    z fastest) order — the chunks of a dense query over the grid.

    Args:
        dims: Grid dims ``(X, Y, Z)``.
        start: First flat index.
        stop: One past the last flat index (default: all voxels).
        device: Device of the result.

    Returns:
        Long ``[stop - start, 3]`` (x, y, z).

    Examples:
        >>> dense_voxel_coords((2, 2, 2), 5, 7).tolist()
        [[1, 0, 1], [1, 1, 0]]
    """
    x, y, z = (int(d) for d in dims)
    stop = x * y * z if stop is None else stop
    idx = torch.arange(start, stop, device=device)
    return torch.stack([idx // (y * z), (idx // z) % y, idx % z], dim=1)


@MODELS.register_module()
class SemCityAE(BaseSSCModel):
    """SemCity's triplane autoencoder as an SSC network with an input prior.

    The SSC-Priors release's network, queries and loss are options (all off
    by default; ``RELEASE_MODEL_OPTIONS`` of :mod:`.release` sets them, and
    its checkpoints load only into a model built so): ``scene_head=True``,
    ``query_coords='release'``, ``train_queries='release'``,
    ``class_weights='ssc_priors_release'``, ``num_states=21``.

    Args:
        num_states: Embedding entries = prior states (2 vanilla; 21 for
            every input of the release coding, whose state id is the
            embedding row: 0 empty, 1..19, 20 = its 255).
        num_classes: Output classes (20).
        feat_channels: Encoder / plane width (16).
        up_channels: Decoder plane width (64).
        mlp_hidden: MLP width (256).
        mlp_layers: MLP hidden layers (4).
        pos_freqs: Positional-encoding frequencies (6).
        padding_mode: Padding of the encoder's 3D convs ('replicate').
        scene_head: Add the release encoder's last conv (5×5×3, no norm):
            824,468 parameters with 21 states instead of 805,252.
        query_coords: ``'voxel_centre'`` (``2 (i + 0.5) / n - 1``) or
            ``'release'`` (``2 i / (n - 1) - 1``, clamped), for training and
            dense inference (:func:`normalize_voxel_coords`).
        train_queries: ``'semcity'`` (:func:`sample_training_queries`:
            occupied, near-surface free, far free, no 255) or ``'release'``
            (:func:`sample_release_queries`: class voxels, random empty
            ones up to the cap, every 255 voxel; torch's global RNG, so a
            seed gives the release's queries).
        num_train_queries: Training queries per frame (SemCity: 400,000;
            None = every non-ignored voxel). Keep it small for CPU runs.
            With ``'release'`` queries the 255 voxels come on top.
        tdf_trunc: Distance (voxels) of the near-surface free queries (2;
            ``'semcity'`` queries only).
        class_weights: CE weights: ``'semcity'`` (``(max/f)^(1/3)``),
            ``'ssc_priors_release'`` (the release's counts, empty 7.0), a
            name, a list, or None.
        ce_weight: Multiplier of the CE loss.
        lovasz_weight: Multiplier of the Lovász loss (0 disables it).
        lovasz_unqueried_as_empty: Reproduce SemCity's dense Lovász (its
            grid filled only at the queries; non-queried voxels: zero
            probabilities, label empty) exactly: Lovász over the distinct
            query voxels plus, for class 0, ``X·Y·Z - n_distinct`` virtual
            maximal-error empty voxels per frame
            (:func:`~sscp_plugin.models.losses.lovasz_softmax_flat`; queried
            255 voxels are dropped, not counted as unqueried empties); False
            = Lovász over the queries only.
        inference_chunk: Voxels decoded per chunk at inference.
        ignore_index: Never-queried target label (255).
        data_preprocessor: Preprocessor config (default
            ``SSCDataPreprocessor(one_hot=False, num_states=num_states)``:
            the embedding takes indices).
        init_cfg: mmengine weight-init config.

    Examples:
        >>> model = SemCityAE(num_states=21, num_train_queries=64)
        >>> sum(p.numel() for p in model.parameters())
        805252
        >>> from sscp_plugin.models.semcity_ae.release import (
        ...     RELEASE_MODEL_OPTIONS)
        >>> release = SemCityAE(**RELEASE_MODEL_OPTIONS)
        >>> sum(p.numel() for p in release.parameters())
        824468
    """

    default_one_hot = False

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 feat_channels: int = 16,
                 up_channels: int = 64,
                 mlp_hidden: int = 256,
                 mlp_layers: int = 4,
                 pos_freqs: int = 6,
                 padding_mode: str = 'replicate',
                 scene_head: bool = False,
                 query_coords: str = 'voxel_centre',
                 train_queries: str = 'semcity',
                 num_train_queries: Optional[int] = 400_000,
                 tdf_trunc: float = 2.0,
                 class_weights: Union[None, str, Sequence[float]] = 'semcity',
                 ce_weight: float = 1.0,
                 lovasz_weight: float = 1.0,
                 lovasz_unqueried_as_empty: bool = True,
                 inference_chunk: int = 2**18,
                 ignore_index: int = IGNORE_INDEX,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(num_states, num_classes, ignore_index,
                         data_preprocessor, init_cfg)
        if query_coords not in QUERY_COORDS:
            raise ValueError(f'SemCityAE: query_coords must be one of '
                             f'{QUERY_COORDS}, got {query_coords!r}')
        if train_queries not in TRAIN_QUERIES:
            raise ValueError(f'SemCityAE: train_queries must be one of '
                             f'{TRAIN_QUERIES}, got {train_queries!r}')
        self.backbone = SemCityTriplaneAE(
            self.num_states,
            self.num_classes,
            feat_channels,
            up_channels,
            mlp_hidden,
            mlp_layers,
            pos_freqs,
            padding_mode=padding_mode,
            scene_head=bool(scene_head))
        self.query_coords = query_coords
        self.train_queries = train_queries
        if num_train_queries is not None and int(num_train_queries) < 1:
            raise ValueError('SemCityAE: num_train_queries must be >= 1 or '
                             f'None, got {num_train_queries}')
        if int(inference_chunk) < 1:
            raise ValueError('SemCityAE: inference_chunk must be >= 1')
        self.num_train_queries = num_train_queries
        self.tdf_trunc = float(tdf_trunc)
        if class_weights == _RELEASE_WEIGHTS:
            if self.num_classes != 20:
                raise ValueError("SemCityAE: class_weights='ssc_priors_"
                                 "release' has 20 weights, num_classes is "
                                 f'{self.num_classes}')
            class_weights = release_class_weights().tolist()
        weight = class_weight_tensor(class_weights, self.num_classes)
        self.register_buffer('class_weight', weight, persistent=False)
        self.ce_weight = float(ce_weight)
        self.lovasz_weight = float(lovasz_weight)
        self.lovasz_unqueried_as_empty = bool(lovasz_unqueried_as_empty)
        self.inference_chunk = int(inference_chunk)

    # ------------------------------------------------------------------ #
    def _dense_decode(self, planes: Sequence[torch.Tensor],
                      dims: Sequence[int], b: int,
                      reduce_argmax: bool) -> torch.Tensor:
        """Decode all voxels of sample ``b`` chunk by chunk.

        Args:
            planes: Decoder planes of the batch (from ``backbone.encode``).
            dims: Grid dims ``(X, Y, Z)``.
            b: Sample index in the batch.
            reduce_argmax: Keep only the argmax label of each chunk.

        Returns:
            uint8 ``[X, Y, Z]`` labels, or logits ``[C, X, Y, Z]``.
        """
        total = int(dims[0]) * int(dims[1]) * int(dims[2])
        planes_b = tuple(p[b:b + 1] for p in planes)
        device = planes_b[0].device
        outs = []
        for start in range(0, total, self.inference_chunk):
            stop = min(start + self.inference_chunk, total)
            coords = dense_voxel_coords(dims, start, stop, device)
            query = normalize_voxel_coords(coords, dims,
                                           self.query_coords)[None]
            logits = self.backbone.decode(planes_b, query)[0]  # [n, C]
            outs.append(
                logits.argmax(-1).to(torch.uint8) if reduce_argmax else logits)
        out = torch.cat(outs, 0)
        if reduce_argmax:
            return out.view(*dims)
        return out.t().reshape(self.num_classes, *dims)

    def _forward(self, inputs: dict) -> torch.Tensor:
        """Dense logits ``[B, num_classes, X, Y, Z]`` (all voxels queried)."""
        index = self._prior_index(inputs)
        planes = self.backbone.encode(index)
        dims = tuple(index.shape[1:])
        return torch.stack([
            self._dense_decode(planes, dims, b, False)
            for b in range(index.shape[0])
        ])

    def predict_labels(self, inputs: dict) -> torch.Tensor:
        """Dense argmax labels uint8 ``[B, X, Y, Z]``, chunked (the full
        logits volume is never held)."""
        index = self._prior_index(inputs)
        planes = self.backbone.encode(index)
        dims = tuple(index.shape[1:])
        return torch.stack([
            self._dense_decode(planes, dims, b, True)
            for b in range(index.shape[0])
        ])

    def _sample_queries(
            self,
            target: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, int]:
        """Training queries of one ``[X, Y, Z]`` target (``train_queries``);
        the first ``n_unique`` rows are distinct voxels."""
        if self.train_queries == 'release':
            return sample_release_queries(target, self.num_train_queries,
                                          self.num_classes, self.ignore_index)
        return sample_training_queries(target, self.num_train_queries,
                                       self.tdf_trunc, self.num_classes,
                                       self.ignore_index)

    def loss(self, inputs: dict,
             data_samples: List[SSCDataSample]) -> Dict[str, torch.Tensor]:
        """CE + Lovász at training queries drawn from each ``gt_ssc``.

        Args:
            inputs: Preprocessed inputs.
            data_samples: Samples with ``gt_ssc``.

        Returns:
            ``dict(loss_ce=..., loss_lovasz=...)`` (no Lovász key when
            ``lovasz_weight == 0``).
        """
        index = self._prior_index(inputs)
        dims = tuple(index.shape[1:])
        targets = self._stack_targets(data_samples, dims, index.device)
        planes = self.backbone.encode(index)
        all_logits, all_labels, uniq_logits, uniq_labels = [], [], [], []
        num_unqueried = 0
        for b in range(index.shape[0]):
            coords, labels, n_unique = self._sample_queries(targets[b])
            query = normalize_voxel_coords(coords, dims,
                                           self.query_coords)[None]
            logits = self.backbone.decode(
                tuple(p[b:b + 1] for p in planes), query)[0]
            all_logits.append(logits)
            all_labels.append(labels)
            uniq_logits.append(logits[:n_unique])
            uniq_labels.append(labels[:n_unique])
            num_unqueried += math.prod(dims) - n_unique
        logits = torch.cat(all_logits)
        labels = torch.cat(all_labels)
        losses = dict(loss_ce=self.ce_weight * weighted_cross_entropy(
            logits, labels, self.class_weight, self.ignore_index))
        if self.lovasz_weight:
            probs = F.softmax(torch.cat(uniq_logits).float(), dim=-1)
            # queried 255 voxels (release queries) are dropped here and are
            # not among the unqueried virtual empties
            losses['loss_lovasz'] = self.lovasz_weight * lovasz_softmax(
                probs,
                torch.cat(uniq_labels),
                'present',
                ignore_index=self.ignore_index,
                num_unqueried_empty=num_unqueried
                if self.lovasz_unqueried_as_empty else 0)
        return losses
