"""Common loss / predict plumbing of the SSC model wrappers.

Everything outside a wrapper is in the canonical ``[x, y, z]`` layout: the
prior ``[B, X, Y, Z]`` (index) or ``[B, S, X, Y, Z]`` (one-hot), the targets
``gt_ssc`` ``[X, Y, Z]`` per data sample, the logits ``[B, C, X, Y, Z]`` of
``mode='tensor'`` and the ``pred_ssc`` ``[X, Y, Z]`` of ``mode='predict'``.
A backbone's own layout (LMSCNet's BEV with height channels, SemCity's
queries) is dealt with inside its wrapper only. :class:`GridSSCModel` adds
the metric voxel grid of the models that read the raw scan.
"""
from abc import abstractmethod
from typing import Dict, List, Optional, Sequence, Union

import numpy as np
import torch
import torch.nn as nn
from mmengine.model import BaseModel

from ..core.grid import VoxelGrid
from ..core.label_map import IGNORE_INDEX
from ..registry import MODELS, build_in_scope
from ..structures import SSCDataSample
from .data_preprocessor import SSCDataPreprocessor, one_hot_prior
from .utils import grid_of_batch

__all__ = ['BaseSSCModel', 'GridSSCModel']

_PREPROCESSOR_TYPES = ('SSCDataPreprocessor', 'sscp.SSCDataPreprocessor')


class BaseSSCModel(BaseModel):
    """Base class of the SSC wrappers (mmengine :class:`BaseModel`).

    Subclasses implement :meth:`loss` and :meth:`_forward` (dense logits);
    they may override :meth:`predict_labels` (e.g. to take the argmax chunk
    by chunk). ``forward(inputs, data_samples, mode)`` dispatches:

    * ``'loss'``: a dict of scalar losses (keys contain ``'loss'``);
    * ``'predict'``: the input data samples (new :class:`SSCDataSample`
      objects when none are given), each with ``pred_ssc`` uint8
      ``[X, Y, Z]`` (0 empty, 1..19) and its ``gt_ssc`` / metainfo kept;
    * ``'tensor'``: logits ``[B, num_classes, X, Y, Z]``.

    ``num_states`` is checked here, where the config enters, and only here:
    the data preprocessor defaults to :class:`SSCDataPreprocessor` with this
    model's ``num_states`` (a config that sets a different
    ``data_preprocessor.num_states`` is rejected), and data encoded with a
    different number of states is rejected by the preprocessor. Backbones
    and the input helpers trust both.

    Args:
        num_states: Number S of prior states the input layer is built for
            (2 vanilla, 3 visibility, 21 semantics and/or visibility).
        num_classes: Output classes (20: empty + 19).
        ignore_index: Target label excluded from losses (255).
        data_preprocessor: Config or module of the preprocessor.
        init_cfg: mmengine weight-init config.
    """

    #: Whether the default preprocessor expands the prior to one-hot.
    default_one_hot: bool = True

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 ignore_index: int = IGNORE_INDEX,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        name = type(self).__name__
        if not isinstance(num_states, (int, np.integer)) or num_states < 2:
            raise ValueError(f'{name}: num_states must be an int >= 2 (2 '
                             'vanilla occupied/unknown, 3 visibility, 21 '
                             f'semantics), got {num_states!r}')
        if not isinstance(num_classes, (int, np.integer)) or num_classes < 2:
            raise ValueError(f'{name}: num_classes must be an int >= 2, got '
                             f'{num_classes!r}')
        num_states, num_classes = int(num_states), int(num_classes)
        super().__init__(
            data_preprocessor=self._build_preprocessor(data_preprocessor,
                                                       num_states),
            init_cfg=init_cfg)
        self.num_states = num_states
        self.num_classes = num_classes
        self.ignore_index = int(ignore_index)

    @classmethod
    def _build_preprocessor(cls, cfg: Optional[Union[dict, nn.Module]],
                            num_states: int) -> nn.Module:
        name = cls.__name__
        if cfg is None:
            cfg = dict(type='SSCDataPreprocessor')
        if isinstance(cfg, nn.Module):
            module_states = getattr(cfg, 'num_states', None)
            if module_states is not None and module_states != num_states:
                raise ValueError(
                    f'{name}: model num_states={num_states} but its data '
                    f'preprocessor was built with num_states={module_states};'
                    ' make them equal (or leave the preprocessor\'s unset)')
            return cfg
        if not isinstance(cfg, dict):
            raise TypeError(f'{name}: data_preprocessor must be a dict or an '
                            f'nn.Module, got {type(cfg).__name__}')
        cfg = dict(cfg)
        cfg.setdefault('type', 'SSCDataPreprocessor')
        if cfg['type'] in _PREPROCESSOR_TYPES or \
                cfg['type'] is SSCDataPreprocessor:
            cfg.setdefault('one_hot', cls.default_one_hot)
            if cfg.get('num_states') is None:
                cfg['num_states'] = num_states
            elif cfg['num_states'] != num_states:
                raise ValueError(
                    f'{name}: model num_states={num_states} but '
                    f'data_preprocessor.num_states={cfg["num_states"]}; set '
                    'both to the number of states of the prior the pipeline '
                    'produces (or drop data_preprocessor.num_states)')
        return build_in_scope(MODELS, cfg)

    # ------------------------------------------------------------------ #
    # input helpers: ``inputs`` is what SSCDataPreprocessor made (it checked
    # the states against num_states), so they are read, not re-validated.
    def _prior_index(self, inputs: dict) -> torch.Tensor:
        """The index-encoded prior ``[B, X, Y, Z]`` (long) from ``inputs``."""
        return inputs['prior_index'].long()

    def _prior_one_hot(self, inputs: dict) -> torch.Tensor:
        """The float one-hot prior ``[B, S, X, Y, Z]`` from ``inputs``."""
        prior = inputs.get('prior')
        if prior is not None and prior.is_floating_point():
            return prior
        return one_hot_prior(inputs['prior_index'], self.num_states)

    @staticmethod
    def _grid_shape(inputs: dict) -> tuple:
        return tuple(inputs['prior_index'].shape[-3:])

    def _stack_targets(self, data_samples: Optional[Sequence],
                       shape: Sequence[int],
                       device: torch.device) -> torch.Tensor:
        """Stack the samples' ``gt_ssc`` to a uint8 ``[B, X, Y, Z]`` tensor."""
        name = type(self).__name__
        if not data_samples:
            raise ValueError(f"{name}: mode='loss' needs data samples with "
                             'gt_ssc')
        targets = []
        for i, sample in enumerate(data_samples):
            token = sample.metainfo.get('token', i)
            if 'gt_ssc' not in sample:
                raise KeyError(f"{name}: data sample {token!r} has no gt_ssc "
                               "(mode='loss' needs SSC targets; the test "
                               'split has none)')
            gt = sample.gt_ssc
            if isinstance(gt, np.ndarray):
                gt = torch.from_numpy(np.ascontiguousarray(gt))
            if tuple(gt.shape) != tuple(shape):
                raise ValueError(f'{name}: gt_ssc of sample {token!r} has '
                                 f'shape {tuple(gt.shape)}, the prior grid '
                                 f'is {tuple(shape)}')
            targets.append(gt.to(device))
        return torch.stack(targets)

    # ------------------------------------------------------------------ #
    def forward(
        self,
        inputs: dict,
        data_samples: Optional[List[SSCDataSample]] = None,
        mode: str = 'tensor'
    ) -> Union[Dict[str, torch.Tensor], list, torch.Tensor]:
        """Dispatch to :meth:`loss`, :meth:`predict` or :meth:`_forward`.

        Args:
            inputs: ``dict(prior=..., prior_index=..., points=...)`` from
                :class:`SSCDataPreprocessor`.
            data_samples: Per-frame :class:`SSCDataSample` (``gt_ssc``
                needed for ``'loss'``).
            mode: ``'loss'``, ``'predict'`` or ``'tensor'``.

        Returns:
            Loss dict, list of data samples or logits ``[B, C, X, Y, Z]``.
        """
        if not isinstance(inputs, dict):
            raise TypeError(f'{type(self).__name__}: inputs must be the dict '
                            'made by SSCDataPreprocessor, got '
                            f'{type(inputs).__name__}')
        if mode == 'loss':
            return self.loss(inputs, data_samples)
        if mode == 'predict':
            return self.predict(inputs, data_samples)
        if mode == 'tensor':
            return self._forward(inputs)
        raise ValueError(f"{type(self).__name__}: mode must be 'loss', "
                         f"'predict' or 'tensor', got {mode!r}")

    @abstractmethod
    def loss(self, inputs: dict,
             data_samples: List[SSCDataSample]) -> Dict[str, torch.Tensor]:
        """Losses of a batch (see subclasses)."""

    @abstractmethod
    def _forward(self, inputs: dict) -> torch.Tensor:
        """Dense logits ``[B, num_classes, X, Y, Z]``."""

    def predict_labels(self, inputs: dict) -> torch.Tensor:
        """Predicted labels uint8 ``[B, X, Y, Z]`` (argmax of the logits)."""
        return self._forward(inputs).argmax(1).to(torch.uint8)

    def predict(self,
                inputs: dict,
                data_samples: Optional[List[SSCDataSample]] = None
                ) -> List[SSCDataSample]:
        """Attach ``pred_ssc`` (uint8 ``[X, Y, Z]``) to each data sample.

        Args:
            inputs: Preprocessed inputs.
            data_samples: Input samples (kept, with their ``gt_ssc`` and
                metainfo), or None to create fresh ones.

        Returns:
            One :class:`SSCDataSample` per frame.
        """
        labels = self.predict_labels(inputs)
        if data_samples is None:
            data_samples = [SSCDataSample() for _ in range(labels.shape[0])]
        if len(data_samples) != labels.shape[0]:
            raise ValueError(f'{type(self).__name__}: {labels.shape[0]} '
                             f'frames but {len(data_samples)} data samples')
        for sample, pred in zip(data_samples, labels):
            sample.pred_ssc = pred
        return list(data_samples)


class GridSSCModel(BaseSSCModel):
    """An SSC wrapper built for one metric voxel grid (SSA-SC, JS3C-Net).

    These models voxelize the raw scan themselves, so they need the grid's
    metric geometry, not only its dims. :meth:`forward` takes the batch's
    grid from the data samples' ``z_offset`` metainfo (set by the dataset)
    when present, else ``grid``; subclasses pass ``self._batch_grid`` to
    their backbone.

    Args:
        num_states: See :class:`BaseSSCModel`.
        num_classes: See :class:`BaseSSCModel`.
        grid: Voxel grid (``VoxelGrid`` or a dict of its fields; default
            the SemanticKITTI 256×256×32 grid at 0.2 m). Its dims must match
            the prior's.
        ignore_index: See :class:`BaseSSCModel`.
        data_preprocessor: See :class:`BaseSSCModel`.
        init_cfg: See :class:`BaseSSCModel`.
    """

    def __init__(self,
                 num_states: int,
                 num_classes: int = 20,
                 grid: Union[None, dict, VoxelGrid] = None,
                 ignore_index: int = IGNORE_INDEX,
                 data_preprocessor: Optional[Union[dict, nn.Module]] = None,
                 init_cfg: Optional[dict] = None) -> None:
        super().__init__(num_states, num_classes, ignore_index,
                         data_preprocessor, init_cfg)
        self.grid = VoxelGrid.coerce(grid, type(self).__name__)
        self._batch_grid: Optional[VoxelGrid] = None

    def forward(self,
                inputs: dict,
                data_samples: Optional[List[SSCDataSample]] = None,
                mode: str = 'tensor'):
        """See :meth:`BaseSSCModel.forward`; also picks the batch's grid
        (``z_offset`` metainfo of ``data_samples``)."""
        self._batch_grid = grid_of_batch(self.grid, data_samples,
                                         type(self).__name__)
        try:
            return super().forward(inputs, data_samples, mode)
        finally:
            self._batch_grid = None

    def _check_grid(self, inputs: dict) -> None:
        """The prior grid must have the dims the layers were built for."""
        shape = self._grid_shape(inputs)
        if shape != tuple(self.grid.dims):
            raise ValueError(
                f'{type(self).__name__}: the model was built for a '
                f'{self.grid.dims} grid (model.grid), but the prior grid is '
                f'{shape}')
