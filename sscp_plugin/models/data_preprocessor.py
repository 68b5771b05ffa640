"""Collate SSC samples and expand the index-encoded prior on the device.

:class:`SSCDataPreprocessor` takes the frames of ``PackSSCInputs``
(``inputs=dict(prior=uint8 [X, Y, Z], points=(N, 4))`` and an
``SSCDataSample`` carrying ``num_states``) in any shape mmengine's collate
functions produce, moves the small uint8 prior to the model's device and
only then expands it, so the float one-hot volume never crosses the PCIe
bus. It checks what spans frames or meets the model (the number of states,
state ids, shapes that differ within a batch); each frame's own fields are
validated by ``PackSSCInputs``.
"""
from typing import Any, Dict, List, Mapping, Optional, Sequence, Union

import torch
from mmengine.dataset import pseudo_collate
from mmengine.model import BaseDataPreprocessor

from ..registry import MODELS
from ..structures import SSCDataSample

__all__ = ['SSCDataPreprocessor', 'one_hot_prior']


def one_hot_prior(prior: torch.Tensor,
                  num_states: int,
                  dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Expand an index-encoded prior ``[B, X, Y, Z]`` to ``[B, S, X, Y, Z]``.

    Channel ``s`` of the result is 1 exactly where ``prior == s``.

    Args:
        prior: Integer tensor of state ids in ``[0, num_states)``.
        num_states: Number of states S (the channel count of the result).
        dtype: Floating dtype of the result.

    Returns:
        The one-hot tensor on ``prior``'s device.

    Raises:
        ValueError: If ``prior`` holds a state id outside ``[0, S)``.

    Examples:
        >>> p = torch.tensor([[[[0, 2]]]], dtype=torch.uint8)  # [1, 1, 1, 2]
        >>> one_hot_prior(p, 3)[0, :, 0, 0, :].tolist()
        [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]
    """
    if prior.dim() != 4:
        raise ValueError(f'one_hot_prior: expected a [B, X, Y, Z] prior, got '
                         f'shape {tuple(prior.shape)}')
    index = prior.long()
    if index.numel():
        lo, hi = int(index.min()), int(index.max())
        if lo < 0 or hi >= num_states:
            raise ValueError(
                f'one_hot_prior: the prior holds state ids in [{lo}, {hi}] '
                f'but num_states={num_states} (valid ids 0..'
                f'{num_states - 1}); the prior encoding and num_states '
                'disagree')
    return _scatter_one_hot(index, num_states, dtype)


def _scatter_one_hot(index: torch.Tensor,
                     num_states: int,
                     dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """:func:`one_hot_prior` of state ids known to lie in ``[0, S)``."""
    # scatter straight into the float result: F.one_hot would materialise
    # an int64 [B, X, Y, Z, S] volume (8x the memory) first.
    out = torch.zeros(
        (index.shape[0], num_states) + tuple(index.shape[1:]),
        dtype=dtype,
        device=index.device)
    return out.scatter_(1, index.long().unsqueeze(1), 1)


def _sample_name(samples: Optional[Sequence], i: int) -> str:
    """``'sample i (token ...)'`` for error messages."""
    if samples is not None and i < len(samples):
        meta = getattr(samples[i], 'metainfo', None) or {}
        if 'token' in meta:
            return f'sample {i} (token {meta["token"]!r})'
    return f'sample {i}'


@MODELS.register_module()
class SSCDataPreprocessor(BaseDataPreprocessor):
    """Collate SSC frames, move them to the device, one-hot the prior.

    Output (what the SSC models' ``forward`` receives)::

        dict(inputs=dict(prior=...,        # float [B, S, X, Y, Z] (one_hot)
                                           # or the index tensor (not one_hot)
                         prior_index=...,  # uint8 [B, X, Y, Z], on device
                         points=[...]),    # per-frame (N_i, 4), if present
             data_samples=[SSCDataSample, ...])  # on device, gt_ssc kept
                                                 # per sample [X, Y, Z]

    The one-hot channel order is the state id: channel ``s`` is 1 where
    ``prior_index == s`` (with semantics: classes 1..19 are states 0..18,
    EMPTY 19, UNKNOWN 20; vanilla: OCCUPIED 0, UNKNOWN 1).

    ``S`` is the ``num_states`` metainfo of the data samples. If this
    preprocessor was configured with ``num_states`` (the SSC models fill it
    in from their own ``num_states``), a different value in the data is a
    clear :class:`ValueError` instead of a shape error deep in a conv.

    Accepted batches: ``pseudo_collate`` (mmengine's default,
    ``dict(inputs=dict(prior=[t0, ...], points=[p0, ...]), data_samples=[s0,
    ...])``), ``default_collate`` (``prior`` stacked to ``[B, X, Y, Z]``), a
    list of per-frame input dicts under ``inputs``, or an uncollated list of
    ``dict(inputs=..., data_samples=...)`` items.

    Args:
        one_hot: Expand the prior to float one-hot channels (LMSCNet-SS).
            SemCity-AE embeds the indices and sets this to False.
        num_states: The number of prior states the model was built for, or
            None to accept whatever the data says.
        non_blocking: Forwarded to :class:`BaseDataPreprocessor`.

    Examples:
        >>> pre = SSCDataPreprocessor(one_hot=True, num_states=3)
        >>> s = SSCDataSample(metainfo=dict(num_states=3, token='00/000000'))
        >>> batch = dict(inputs=dict(prior=[torch.zeros(8, 8, 4,
        ...                                             dtype=torch.uint8)]),
        ...              data_samples=[s])
        >>> out = pre(batch)
        >>> tuple(out['inputs']['prior'].shape)
        (1, 3, 8, 8, 4)
    """

    def __init__(self,
                 one_hot: bool = True,
                 num_states: Optional[int] = None,
                 non_blocking: bool = False) -> None:
        super().__init__(non_blocking=non_blocking)
        self.one_hot = bool(one_hot)
        # validated where the config enters (BaseSSCModel, which fills it in)
        self.num_states = None if num_states is None else int(num_states)

    # ------------------------------------------------------------------ #
    def _normalise(self, data: Union[dict, list, tuple]) -> dict:
        """Any collate output → ``dict(inputs=dict, data_samples=list)``."""
        if isinstance(data, (list, tuple)):
            if not data:
                raise ValueError('SSCDataPreprocessor: empty batch')
            if not all(isinstance(d, Mapping) and 'inputs' in d for d in data):
                raise TypeError(
                    'SSCDataPreprocessor: a list batch must hold dict(inputs='
                    '..., data_samples=...) items (one per frame)')
            data = pseudo_collate(list(data))
        if not isinstance(data, Mapping) or 'inputs' not in data:
            raise TypeError('SSCDataPreprocessor: expected a dict with an '
                            f"'inputs' key, got {type(data).__name__}")
        inputs = data['inputs']
        if isinstance(inputs, (list, tuple)):
            if not all(isinstance(i, Mapping) for i in inputs):
                raise TypeError('SSCDataPreprocessor: inputs must be a dict '
                                'or a list of per-frame dicts')
            inputs = {
                k: [i.get(k) for i in inputs]
                for k in dict.fromkeys(k for i in inputs for k in i)
            }
        elif not isinstance(inputs, Mapping):
            raise TypeError("SSCDataPreprocessor: 'inputs' must be a dict "
                            f'(prior=..., points=...), got '
                            f'{type(inputs).__name__}')
        samples = data.get('data_samples')
        if isinstance(samples, SSCDataSample):
            samples = [samples]
        return dict(
            inputs=dict(inputs),
            data_samples=None if samples is None else list(samples))

    def _stack_prior(self, prior: Any,
                     samples: Optional[List]) -> torch.Tensor:
        """Per-frame ``[X, Y, Z]`` priors (or a batch) → ``[B, X, Y, Z]``.

        The frames are what :class:`~sscp_plugin.datasets.PackSSCInputs`
        made (uint8 ``[X, Y, Z]`` index grids); only what spans frames is
        checked here.
        """
        if prior is None:
            raise KeyError("SSCDataPreprocessor: inputs have no 'prior' "
                           '(the pack transform must put the index-encoded '
                           'prior volume under inputs.prior)')
        if isinstance(prior, (list, tuple)):
            for i, p in enumerate(prior):
                if p is None:
                    raise KeyError(f"SSCDataPreprocessor: "
                                   f"{_sample_name(samples, i)} has no "
                                   "'prior'")
            items = [torch.as_tensor(p) for p in prior]
            shapes = {tuple(t.shape) for t in items}
            if len(shapes) != 1:
                raise ValueError('SSCDataPreprocessor: priors of one batch '
                                 f'have different shapes {sorted(shapes)}')
            return torch.stack(items)
        prior = torch.as_tensor(prior)
        return prior[None] if prior.dim() == 3 else prior

    def _resolve_num_states(self, samples: Optional[List],
                            prior: torch.Tensor) -> int:
        """S from the samples' metainfo, checked against ``num_states``."""
        found = {}
        for i, s in enumerate(samples or []):
            meta = getattr(s, 'metainfo', None) or {}
            if meta.get('num_states') is not None:
                found.setdefault(int(meta['num_states']), i)
        if len(found) > 1:
            desc = ', '.join(f'{n} ({_sample_name(samples, i)})'
                             for n, i in found.items())
            raise ValueError('SSCDataPreprocessor: the frames of one batch '
                             f'disagree on num_states: {desc}')
        data_states = next(iter(found), None)
        if (data_states is not None and self.num_states is not None
                and data_states != self.num_states):
            raise ValueError(
                f'SSCDataPreprocessor: the data encodes the prior with '
                f'num_states={data_states} but the model was configured with '
                f'num_states={self.num_states}. Set model.num_states='
                f'{data_states} in the config (the input layer is sized from '
                'it), or change the pipeline prior to produce '
                f'{self.num_states} states.')
        num_states = data_states if data_states is not None \
            else self.num_states
        if num_states is None:
            raise ValueError(
                'SSCDataPreprocessor: cannot tell the number of prior '
                "states: the data samples have no 'num_states' metainfo and "
                'the preprocessor has no num_states; set '
                'model.data_preprocessor.num_states (or model.num_states)')
        hi = int(prior.max()) if prior.numel() else 0
        if hi >= num_states:
            b = int((prior.flatten(1).amax(1) >= num_states).nonzero()[0])
            raise ValueError(
                f'SSCDataPreprocessor: prior of {_sample_name(samples, b)} '
                f'holds state id {hi} but num_states={num_states} (valid '
                f'0..{num_states - 1})')
        return num_states

    # ------------------------------------------------------------------ #
    def forward(self,
                data: Union[dict, list, tuple],
                training: bool = False) -> Dict[str, Any]:
        """Collate, cast to the device and (optionally) one-hot the prior.

        Args:
            data: A collated batch (any shape the class docstring lists).
            training: Unused (no batch augmentation here).

        Returns:
            ``dict(inputs=dict(prior, prior_index, [points]),
            data_samples=list or None)``.
        """
        data = self._normalise(data)
        inputs, samples = data['inputs'], data['data_samples']
        prior = self._stack_prior(inputs.get('prior'), samples)
        num_states = self._resolve_num_states(samples, prior)
        prior_index = prior.to(self.device, non_blocking=self._non_blocking)
        out_inputs = dict(prior_index=prior_index)
        # ids were checked against num_states above
        out_inputs['prior'] = (
            _scatter_one_hot(prior_index, num_states)
            if self.one_hot else prior_index)
        for key, value in inputs.items():  # points etc.: just cast
            if key != 'prior':
                out_inputs.setdefault(key, self.cast_data(value))
        if samples is not None:
            samples = [self.cast_data(s) for s in samples]
        return dict(inputs=out_inputs, data_samples=samples)

    def __repr__(self) -> str:
        return (f'{type(self).__name__}(one_hot={self.one_hot}, '
                f'num_states={self.num_states})')
