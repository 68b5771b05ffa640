"""Engine components: the location of the ``sscp`` HOOKS, LOOPS, ... nodes.

The recipes use mmengine's built-in loops, optimizers and schedulers, which
configs reach from the ``sscp`` scope through the parent registries. Our
own: :class:`AtomicCheckpointHook` (the base runtime's checkpoint hook,
safe to kill at any instant), :class:`EpochSeedHook`,
:class:`SkippedFramesHook`, :class:`SSCVisualizationHook`,
:class:`AmpOnCudaOptimWrapper` (the release's AMP; fp32 on a CPU) and
:class:`SSCRunner` (strict checkpoint loading by content); studies are
:mod:`sscp_plugin.study`. See docs/reliability.md#killed-at-any-instant.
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
