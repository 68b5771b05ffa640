"""Engine components (location of the ``sscp`` HOOKS, LOOPS, OPTIMIZERS,
OPTIM_WRAPPERS and PARAM_SCHEDULERS registries).

The SSC recipes need nothing beyond mmengine's built-in loops, hooks,
optimizers and schedulers (``EpochBasedTrainLoop``, ``CheckpointHook``,
``Adam``, ``ExponentialLR``, ``CosineAnnealingLR``); configs reach them from
the ``sscp`` scope through the parent registries. Plugin-specific hooks go
here: :class:`AtomicCheckpointHook` (mmengine's ``CheckpointHook``, safe to
kill at any instant; the default of ``configs/_base_/default_runtime.py``),
:class:`EpochSeedHook`, :class:`SSCVisualizationHook` (studies, which run
whole trainings, are :mod:`sscp_plugin.study`), and the optim wrapper
:func:`AmpOnCudaOptimWrapper` (the release's AMP; fp32 on a CPU);
:class:`SSCRunner` loads checkpoints strictly and by content.
"""
from .checkpoint_hook import AtomicCheckpointHook
from .checkpoint_layouts import (CheckpointMismatchError, checkpoint_layout,
                                 convert_release_checkpoint)
from .hooks import SSCVisualizationHook
from .optim import AmpOnCudaOptimWrapper
from .runner import SSCRunner
from .seed_hook import EpochSeedHook, epoch_seed, seed_everything
from .skipped_frames_hook import SkippedFramesHook

__all__ = [
    'AmpOnCudaOptimWrapper', 'AtomicCheckpointHook', 'EpochSeedHook',
    'epoch_seed', 'seed_everything', 'SSCVisualizationHook',
    'SkippedFramesHook', 'SSCRunner', 'CheckpointMismatchError',
    'checkpoint_layout', 'convert_release_checkpoint'
]
