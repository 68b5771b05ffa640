"""WaffleIron point segmentor: the source of our per-point semantic prior.

:class:`WaffleIronSegmentor` is the official ``Segmenter`` (embedding,
backbone, 1x1 classification conv; valeoai/WaffleIron, Apache-2.0) as an
mmengine model, with the defaults of ``WaffleIron-48-256__kitti.yaml`` and
exactly the official state-dict keys (``embed.*``, ``waffleiron.*``,
``classif.*``): the released SemanticKITTI checkpoint loads strictly through
:func:`load_official_checkpoint`. The official evaluation (folded norms,
drop path for the votes, summed softmax, fp16 autocast on CUDA) is
:func:`~sscp_plugin.models.waffleiron.tta.tta_predict`.
"""
import os
from collections import OrderedDict
from typing import Dict, List, Mapping, Optional, Sequence, Union

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from mmengine.model import BaseModel
from mmengine.structures import BaseDataElement

from ...fileio import SSCDataError
from ...ops.waffleiron_inputs import (KITTI_DIM_PROJ, KITTI_FOV_XYZ,
                                      KITTI_GRIDS_SIZE, KITTI_INPUT_FEAT,
                                      collate, preprocess_scan)
from ...registry import MODELS, build_in_scope
from ..losses import lovasz_softmax_flat
from .backbone import DropPath, WaffleIronBackbone
from .embedding import PointEmbedding

__all__ = [
    'WaffleIronSegmentor', 'load_official_checkpoint',
    'load_segmentor_checkpoint'
]

_MODULE_PREFIX = 'module.'


@MODELS.register_module()
class WaffleIronSegmentor(BaseModel):
    """WaffleIron semantic segmentation of lidar points.

    The defaults are the official ``WaffleIron-48-256__kitti.yaml``: 5 input
    features (intensity, xyz, radius), planes x-y (250 x 250), x-z and y-z
    (250 x 12) over ``[-50, 50] x [-50, 50] x [-3, 2]`` m, 19 classes (the
    training ids without "unlabeled": output ``c`` is learning id ``c + 1``).

    Args:
        input_channels: Input features per point (``size_input``, 5).
        nb_channels: Token width ``F`` (256).
        depth: Number of layers ``L`` (48).
        grids_size: Grid ``(H, W)`` of each plane.
        dim_proj: Axis projected out on each plane (z, y, x).
        fov_xyz: Field of view ``(min xyz, max xyz)`` in metres.
        drop_path: Drop-path probability (0.2).
        num_classes: Output classes (19).
        which_norm: ``'batchnorm'`` (official config) or ``'layernorm'``.
        input_feat: Point feature names (see ``point_features``).
        num_neighbors: ``K`` of the embedding (16).
        voxel_size: Downsampling voxel in metres (0.1).
        lovasz_weight: Weight of the Lovász term of the training loss
            (official: cross-entropy + 1.0 x Lovász-softmax).
        ignore_index: Label ignored by the loss (255).
        embed_eval_chunk: Points per chunk of the embedding's
            neighbourhood term outside training (memory bound on full
            scans; the result does not change). None: no chunking.
        data_preprocessor: Data preprocessor config or module (default:
            :class:`~sscp_plugin.models.waffleiron.
            WaffleIronDataPreprocessor`, which pads and stacks the packed
            scans of a Runner batch and moves them to the device; it has no
            state, so checkpoints keep the official keys).
        init_cfg: mmengine weight-init config (None: PyTorch's default
            initialisation, as the official).

    Examples:
        >>> model = WaffleIronSegmentor(nb_channels=16, depth=2)
        >>> scan = np.random.default_rng(0).uniform(
        ...     -20, 20, (500, 4)).astype(np.float32)
        >>> scan[:, 2] /= 10
        >>> logits = model.eval().forward_scan(scan)
        >>> logits.shape
        torch.Size([500, 19])
    """

    def __init__(self,
                 input_channels: int = 5,
                 nb_channels: int = 256,
                 depth: int = 48,
                 grids_size: Sequence[Sequence[int]] = KITTI_GRIDS_SIZE,
                 dim_proj: Sequence[int] = KITTI_DIM_PROJ,
                 fov_xyz: Sequence[Sequence[float]] = KITTI_FOV_XYZ,
                 drop_path: float = 0.2,
                 num_classes: int = 19,
                 which_norm: str = 'batchnorm',
                 input_feat: Sequence[str] = KITTI_INPUT_FEAT,
                 num_neighbors: int = 16,
                 voxel_size: float = 0.1,
                 lovasz_weight: float = 1.0,
                 ignore_index: int = 255,
                 embed_eval_chunk: Optional[int] = 32768,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        if data_preprocessor is None:
            data_preprocessor = dict(type='WaffleIronDataPreprocessor')
        if isinstance(data_preprocessor, dict):
            # our scope, so the config needs no 'sscp.' prefix
            data_preprocessor = build_in_scope(MODELS, data_preprocessor)
        super().__init__(
            data_preprocessor=data_preprocessor, init_cfg=init_cfg)
        if len(grids_size) != len(dim_proj):
            raise ValueError(f'WaffleIronSegmentor: {len(grids_size)} grids '
                             f'but {len(dim_proj)} dim_proj entries; give '
                             'one grid per projection plane')
        self.input_channels = int(input_channels)
        self.nb_channels = int(nb_channels)
        self.depth = int(depth)
        self.grids_size = [tuple(int(v) for v in g) for g in grids_size]
        self.dim_proj = [int(d) for d in dim_proj]
        self.fov_xyz = [[float(v) for v in fov_xyz[0]],
                        [float(v) for v in fov_xyz[1]]]
        self.num_classes = int(num_classes)
        self.input_feat = tuple(input_feat)
        self.num_neighbors = int(num_neighbors)
        self.voxel_size = float(voxel_size)
        self.lovasz_weight = float(lovasz_weight)
        self.ignore_index = int(ignore_index)
        self.norms_folded = False
        # the three attributes below are the official checkpoint's
        # top-level names (embed., waffleiron., classif.), in its order
        self.embed = PointEmbedding(
            self.input_channels, self.nb_channels, eval_chunk=embed_eval_chunk)
        self.waffleiron = WaffleIronBackbone(self.nb_channels, self.depth,
                                             self.grids_size, drop_path,
                                             which_norm)
        self.classif = nn.Conv1d(self.nb_channels, self.num_classes, 1)

    # ------------------------------------------------------------------ #
    def forward(self,
                inputs: Dict[str, object],
                data_samples: Optional[list] = None,
                mode: str = 'tensor'):
        """mmengine entry point.

        Args:
            inputs: The network inputs, the keys of the official
                ``Collate`` (build them with
                :func:`~sscp_plugin.ops.waffleiron_inputs.collate`):
                ``feat`` ``[B, C_in, N]``, ``cell_ind`` ``[B, P, N]``,
                ``neighbors_emb`` ``[B, K + 1, N]``, optionally
                ``occupied_cells`` ``[B, N]`` (all ones when absent) and
                ``upsample`` (per-scan indices to the full scan); for
                ``mode='loss'`` also ``labels``: per scan a ``[N_b]`` long
                tensor of train ids ``0..18`` (255 ignored) for its first
                ``N_b`` (real) points.
            data_samples: Optional data elements; ``'predict'`` fills them.
            mode: ``'tensor'`` (logits ``[B, num_classes, N]``),
                ``'predict'`` (see :meth:`predict`) or ``'loss'``.

        Returns:
            Logits, predictions or a loss dict.
        """
        if mode == 'tensor':
            return self._forward(inputs)
        if mode == 'predict':
            return self.predict(inputs, data_samples)
        if mode == 'loss':
            return self.loss(inputs)
        raise ValueError(f'WaffleIronSegmentor: unknown mode {mode!r} '
                         "(use 'tensor', 'predict' or 'loss')")

    def _forward(self, inputs: Mapping[str, object]) -> torch.Tensor:
        feat = inputs['feat']
        self._check_cells(inputs['cell_ind'])
        occupied = inputs.get('occupied_cells')
        if occupied is None:
            occupied = feat.new_ones((feat.shape[0], feat.shape[2]))
        tokens = self.embed(feat, inputs['neighbors_emb'])
        tokens = self.waffleiron(tokens, inputs['cell_ind'], occupied)
        return self.classif(tokens)

    def _check_cells(self, cell_ind: torch.Tensor) -> None:
        # a pipeline built for other planes than the model's would index
        # outside the planes (a deep scatter error) or silently mix cells
        if cell_ind.shape[-2] != len(self.grids_size):
            raise ValueError(
                f'WaffleIronSegmentor: inputs have cells on '
                f'{cell_ind.shape[-2]} planes, the model has '
                f'{len(self.grids_size)} ({self.grids_size}); the pipeline\'s '
                'PackPointSegInputs must use the model\'s dim_proj and '
                'grids_size')
        if cell_ind.numel():
            top = cell_ind.amax(dim=-1).reshape(-1, len(self.grids_size))
            top = top.amax(dim=0).tolist()
            for p, (h, w) in enumerate(self.grids_size):
                if top[p] >= h * w:
                    raise ValueError(
                        f'WaffleIronSegmentor: cell index {top[p]} on plane '
                        f'{p} exceeds its {h} x {w} grid; the pipeline\'s '
                        'PackPointSegInputs must use the model\'s '
                        f'grids_size {self.grids_size} and fov_xyz')

    def loss(self, inputs: Mapping[str, object]) -> Dict[str, torch.Tensor]:
        """Official training loss on the real points of the batch.

        Cross-entropy (ignoring ``ignore_index``) plus ``lovasz_weight``
        times the Lovász-softmax over the classes present, on all scans'
        points together, as the official ``SemSegLoss``.

        Args:
            inputs: Network inputs with ``labels`` (see :meth:`forward`).

        Returns:
            ``dict(loss_ce=..., loss_lovasz=...)``.
        """
        logits = self._forward(inputs)
        labels = inputs['labels']
        scores = torch.cat(
            [logits[b, :, :len(lab)].T for b, lab in enumerate(labels)])
        target = torch.cat([torch.as_tensor(lab).long()
                            for lab in labels]).to(scores.device)
        losses = dict(
            loss_ce=F.cross_entropy(
                scores, target, ignore_index=self.ignore_index))
        valid = target != self.ignore_index
        if self.lovasz_weight > 0 and bool(valid.any()):
            losses['loss_lovasz'] = self.lovasz_weight * lovasz_softmax_flat(
                F.softmax(scores[valid], dim=1), target[valid])
        return losses

    def predict(self,
                inputs: Mapping[str, object],
                data_samples: Optional[list] = None) -> List[BaseDataElement]:
        """Per-point logits and labels of each scan.

        When ``inputs`` has ``upsample``, the outputs are carried to every
        point of the full scan through it (nearest kept point); otherwise
        they are those of the first ``num_points[b]`` network points (all
        points when ``num_points`` is absent).

        Args:
            inputs: Network inputs.
            data_samples: Elements to fill (new ones when None).

        Returns:
            One element per scan with ``point_logits`` ``[N_b, C]`` (float)
            and ``point_labels`` ``[N_b]`` (long, train ids ``0..C-1``;
            add 1 for SemanticKITTI learning ids).
        """
        logits = self._forward(inputs)
        upsample = inputs.get('upsample')
        sizes = inputs.get('num_points')
        if data_samples is None:
            data_samples = [BaseDataElement() for _ in range(len(logits))]
        for b, sample in enumerate(data_samples):
            if upsample is not None:
                out = logits[b][:, upsample[b].to(logits.device)].T
            else:
                n = logits.shape[2] if sizes is None else int(sizes[b])
                out = logits[b, :, :n].T
            sample.point_logits = out
            sample.point_labels = out.argmax(dim=1)
        return data_samples

    # ------------------------------------------------------------------ #
    def preprocess_scan(
            self,
            scan: np.ndarray,
            order: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
        """The official evaluation preprocessing with this model's config.

        Args:
            scan: ``[N, 4]`` ``x, y, z, remission``.
            order: Optional point order of the voxel pick.

        Returns:
            See :func:`~sscp_plugin.ops.waffleiron_inputs.
            preprocess_points`.
        """
        return preprocess_scan(
            scan,
            self.input_feat,
            fov_xyz=self.fov_xyz,
            dim_proj=self.dim_proj,
            grids_size=self.grids_size,
            voxel_size=self.voxel_size,
            num_neighbors=self.num_neighbors,
            order=order)

    @torch.no_grad()
    def forward_scan(self, scan: np.ndarray) -> torch.Tensor:
        """Logits of every point of one raw scan (one pass, no TTA).

        Args:
            scan: ``[N, 4]`` ``x, y, z, remission``.

        Returns:
            ``[N, num_classes]`` float logits on the model's device.
        """
        batch = collate([self.preprocess_scan(scan)])
        device = self.classif.weight.device
        inputs = {
            k: v.to(device)
            for k, v in batch.items() if isinstance(v, torch.Tensor)
        }
        logits = self._forward(inputs)
        return logits[0][:, batch['upsample'][0].to(device)].T

    # ------------------------------------------------------------------ #
    def fold_norms(self) -> 'WaffleIronSegmentor':
        """Fold batch norms and LayerScales into convolutions, for inference.

        The official evaluation's ``compress()``: the outputs are the same
        up to float rounding, with fewer operations. The state dict then
        no longer has the official keys (load checkpoints first) and the
        model can only be used in eval mode. Returns ``self`` in eval
        mode.
        """
        self.embed.fold_norms()
        self.waffleiron.fold_norms()
        self.norms_folded = True
        return self.eval()

    def train(self, mode: bool = True) -> 'WaffleIronSegmentor':
        if mode and self.norms_folded:
            raise RuntimeError('WaffleIronSegmentor: the norms were folded '
                               '(fold_norms) for inference; rebuild the model '
                               'and reload the checkpoint to train it')
        return super().train(mode)

    def set_drop_path(self,
                      active: bool,
                      generator: Optional[torch.Generator] = None) -> None:
        """Switch drop path on or off regardless of the model's mode.

        The official test-time augmentation keeps the model in eval mode
        but with drop path active, so that each vote is made by another
        random sub-network; ``set_drop_path(True)`` after ``eval()``
        reproduces it. ``model.eval()`` / ``train()`` reset the mode.

        Args:
            active: Drop path on (True) or off.
            generator: CPU generator of the drop draws while active (None:
                torch's global one); every DropPath shares it, so the
                draws follow the layer order. Cleared when ``active`` is
                False.
        """
        for m in self.modules():
            if isinstance(m, DropPath):
                m.training = bool(active)
                m.generator = generator if active else None


def _strip_module_prefix(state: Mapping[str, torch.Tensor]) -> OrderedDict:
    return OrderedDict(
        (k[len(_MODULE_PREFIX):] if k.startswith(_MODULE_PREFIX) else k, v)
        for k, v in state.items())


def load_official_checkpoint(model: nn.Module,
                             path_or_dict: Union[str, os.PathLike, Mapping],
                             strict: bool = True,
                             weights_only: bool = True) -> dict:
    """Load an official WaffleIron checkpoint into ``model``.

    Accepts the layout the official trainer writes (``{'net': state_dict,
    'optim': ..., ...}``, e.g. ``ckpt_last.pth``) or a bare state dict;
    the ``module.`` prefix of (Distributed)DataParallel training is
    stripped.

    Args:
        model: A :class:`WaffleIronSegmentor` (or any module with the
            official keys), with norms not folded.
        path_or_dict: Checkpoint file or an already loaded object.
        strict: Require exactly the model's keys. With False, missing and
            unexpected keys are allowed (and returned); shape mismatches
            are always errors.
        weights_only: Unpickle the file with torch's safe loader (numpy
            scalars allowed); set False only for a file you trust that the
            safe loader refuses.

    Returns:
        ``dict(missing_keys=[...], unexpected_keys=[...])``.

    Raises:
        ValueError: the keys or shapes do not match (the message names the
            source, the keys and the shapes).
        CheckpointLoadError: the file cannot be read.
    """
    source = 'checkpoint dict'
    obj = path_or_dict
    if isinstance(path_or_dict, (str, os.PathLike)):
        from ...utils.checkpoint import load_torch_file
        source = os.fspath(path_or_dict)
        obj = load_torch_file(
            source, map_location='cpu', weights_only=weights_only)
    if not isinstance(obj, Mapping):
        raise ValueError(f'{source}: expected a dict, got '
                         f'{type(obj).__name__}')
    if 'net' in obj and isinstance(obj['net'], Mapping):
        obj = obj['net']
    elif not any(isinstance(v, torch.Tensor) for v in obj.values()):
        raise ValueError(f'{source}: no \'net\' state dict and no tensors '
                         f'(keys: {sorted(obj)[:10]})')
    state = _strip_module_prefix(obj)
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    mismatched = [
        f'{k}: checkpoint {tuple(state[k].shape)} vs model '
        f'{tuple(own[k].shape)}' for k in own
        if k in state and tuple(state[k].shape) != tuple(own[k].shape)
    ]
    if mismatched or (strict and (missing or unexpected)):
        name = type(model).__name__
        hint = ''
        if isinstance(model, WaffleIronSegmentor):
            hint = (f' (model: depth={model.depth}, nb_channels='
                    f'{model.nb_channels}, input_channels='
                    f'{model.input_channels}, num_classes='
                    f'{model.num_classes}, grids_size={model.grids_size})')
        parts = []
        found = (('missing keys', missing), ('unexpected keys', unexpected),
                 ('shape mismatches', mismatched))
        for what, keys in found:
            if keys:
                shown = ', '.join(keys[:8])
                more = f', ... ({len(keys)} in all)' if len(keys) > 8 else ''
                parts.append(f'{what}: {shown}{more}')
        raise ValueError(f'{source}: does not match {name}{hint}; ' +
                         '; '.join(parts))
    model.load_state_dict(state, strict=strict)
    return dict(missing_keys=missing, unexpected_keys=unexpected)


def load_segmentor_checkpoint(model: torch.nn.Module,
                              path: str,
                              trust: bool = False) -> str:
    """Load WaffleIron weights, telling the layout from the file's content.

    * ``{'net': state_dict, ...}``: the official trainer's file
      (``ckpt_last.pth``; a ``module.`` prefix is stripped);
    * ``{'state_dict': ..., 'meta': ...}``: an mmengine checkpoint of this
      plugin's model;
    * a bare state dict (tensors at the top level).

    Keys and shapes must match exactly
    (:func:`~sscp_plugin.models.waffleiron.model.load_official_checkpoint`).

    Args:
        model: The segmentor, norms not folded.
        path: Checkpoint file.
        trust: Unpickle with ``weights_only=False`` (only for a file you
            trust: a full mmengine Runner checkpoint holds objects that the
            safe loader refuses). Default: the safe loader.

    Returns:
        ``'official'``, ``'mmengine'`` or ``'state_dict'``.

    Raises:
        SSCDataError: missing, unreadable or unknown file, or weights that
            do not fit the model; the message names the file.
    """
    from ...utils.checkpoint import CheckpointLoadError, load_torch_file
    try:
        obj = load_torch_file(path, map_location='cpu', weights_only=not trust)
    except FileNotFoundError as e:
        raise SSCDataError(str(e)) from e
    except CheckpointLoadError as e:
        if 'refused to unpickle' in str(e):
            raise SSCDataError(
                f'{path}: the safe loader refused its non-weight objects (a '
                'full mmengine Runner checkpoint?); if you trust the file, '
                'load it with trust=True (--trust-checkpoint)') from e
        raise SSCDataError(str(e)) from e
    if isinstance(obj, dict) and isinstance(obj.get('net'), dict):
        state, kind = obj['net'], 'official'
    elif isinstance(obj, dict) and isinstance(obj.get('state_dict'), dict):
        state, kind = obj['state_dict'], 'mmengine'
    elif isinstance(obj, dict) and obj and all(
            isinstance(v, torch.Tensor) for v in obj.values()):
        state, kind = obj, 'state_dict'
    else:
        what = (f'a dict with keys {sorted(map(str, obj))[:10]}' if isinstance(
            obj, dict) else type(obj).__name__)
        raise SSCDataError(
            f'{path}: not a WaffleIron checkpoint: expected the official '
            "{'net': state_dict} layout, an mmengine {'state_dict': ...} "
            f'checkpoint or a bare state dict, got {what}')
    try:
        load_official_checkpoint(model, state)
    except ValueError as e:
        raise SSCDataError(f'{path} ({kind} layout): {e}') from e
    return kind
