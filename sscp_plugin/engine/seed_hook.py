"""Resumable randomness: every train epoch starts from its own seed.

mmengine seeds ``random``, ``numpy`` and ``torch`` once, when the Runner is
built, and the random transforms draw from the global ``np.random`` state,
which no checkpoint stores. :class:`EpochSeedHook` reseeds all three at the
start of every train epoch from ``(seed, epoch, rank)`` (:func:`epoch_seed`)
and hands that seed to mmengine's default ``worker_init_fn``, so an epoch's
draws depend only on what the checkpoint restores (not with
``persistent_workers=True``: a warning). See
docs/reliability.md#resume-an-interrupted-run.
"""
import functools
import logging
import random
from typing import Optional

import numpy as np
import torch
from mmengine.dataset import worker_init_fn as mmengine_worker_init_fn
from mmengine.dist import get_rank
from mmengine.hooks import Hook
from mmengine.logging import print_log

from ..registry import HOOKS

__all__ = ['EpochSeedHook', 'epoch_seed', 'seed_everything']

_SEED_BITS = 0x7FFFFFFF  # 31 bits: + worker offsets stays < 2 ** 32


def epoch_seed(seed: int, epoch: int, rank: int = 0) -> int:
    """Seed of one train epoch on one rank.

    ``numpy.random.SeedSequence`` mixes the three numbers, so neighbouring
    epochs or ranks get unrelated streams (not ``seed + epoch``).

    Args:
        seed: The run's seed (``runner.seed``), >= 0.
        epoch: The epoch about to start (``runner.epoch``, 0-based), >= 0.
        rank: The global rank, >= 0.

    Returns:
        int: A seed in ``[0, 2 ** 31)``.

    Raises:
        ValueError: a negative or non-integer argument.

    Examples:
        >>> epoch_seed(0, 1) == epoch_seed(0, 1)
        True
        >>> epoch_seed(0, 1) != epoch_seed(0, 2) != epoch_seed(1, 1)
        True
    """
    values = []
    for name, v in (('seed', seed), ('epoch', epoch), ('rank', rank)):
        if isinstance(v, bool) or int(v) != v or v < 0:
            raise ValueError(f'epoch_seed: {name} must be an integer >= 0, '
                             f'got {v!r}')
        values.append(int(v))
    state = np.random.SeedSequence(values).generate_state(1, np.uint32)[0]
    return int(state) & _SEED_BITS


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, ``np.random`` and torch (CPU and CUDA).

    Args:
        seed: A seed in ``[0, 2 ** 32)``.

    Examples:
        >>> seed_everything(3); a = np.random.rand()
        >>> seed_everything(3); a == np.random.rand()
        True
    """
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)  # also seeds every CUDA device


@HOOKS.register_module()
class EpochSeedHook(Hook):
    """Reseed ``random`` / ``np.random`` / torch before every train epoch.

    Runs with priority ``VERY_HIGH``, so before any other
    ``before_train_epoch`` hook and before the epoch's data loader iterator
    (and its workers) is created. The seed is
    :func:`epoch_seed` ``(runner.seed, runner.epoch, rank)``; ``runner.seed``
    and ``runner.epoch`` come back from the checkpoint on resume, so a run
    resumed at an epoch boundary sees the same augmentation (and dropout)
    draws as an uninterrupted one. Epoch-based training only
    (``EpochBasedTrainLoop``); an iteration-based loop calls
    ``before_train_epoch`` once.

    ``tools/train.py`` adds this hook to every run unless the config already
    lists it or sets ``reseed_every_epoch = False``.

    Args:
        seed_workers: With ``num_workers > 0``, also hand the epoch's seed to
            mmengine's default ``worker_init_fn`` (a custom
            ``worker_init_fn`` is left alone).

    Examples:
        >>> custom_hooks = [dict(type='EpochSeedHook')]  # in a config
    """

    priority = 'VERY_HIGH'

    def __init__(self, seed_workers: bool = True) -> None:
        self.seed_workers = bool(seed_workers)
        self._warned = False
        self.last_seed: Optional[int] = None

    def before_train_epoch(self, runner) -> None:
        """Reseed the generators (and the worker seeding) for this epoch.

        Args:
            runner: The mmengine Runner (``seed``, ``epoch`` and
                ``train_loop.dataloader`` are read).
        """
        seed = epoch_seed(runner.seed, runner.epoch, get_rank())
        seed_everything(seed)
        self.last_seed = seed
        loader = runner.train_loop.dataloader
        if not self.seed_workers or not getattr(loader, 'num_workers', 0):
            return
        fn = getattr(loader, 'worker_init_fn', None)
        if (isinstance(fn, functools.partial)
                and fn.func is mmengine_worker_init_fn):
            loader.worker_init_fn = functools.partial(
                fn.func, *fn.args, **dict(fn.keywords, seed=seed))
        if getattr(loader, 'persistent_workers', False) and not self._warned:
            self._warned = True
            print_log(
                'EpochSeedHook: the train dataloader has persistent_workers='
                'True, so its workers keep one RNG stream across epochs; '
                'runs are reproducible, but a resumed run draws other '
                'augmentations than an uninterrupted one. Set '
                'train_dataloader.persistent_workers=False (or '
                'num_workers=0) for bit-identical resumes.',
                logger='current',
                level=logging.WARNING)
