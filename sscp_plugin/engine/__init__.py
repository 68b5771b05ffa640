"""Engine components (location of the ``sscp`` HOOKS, LOOPS, OPTIMIZERS,
OPTIM_WRAPPERS and PARAM_SCHEDULERS registries).

The SSC recipes need nothing beyond mmengine's built-in loops, hooks,
optimizers and schedulers (``EpochBasedTrainLoop``, ``CheckpointHook``,
``Adam``, ``ExponentialLR``, ``CosineAnnealingLR``); configs reach them from
the ``sscp`` scope through the parent registries. Plugin-specific hooks go
here.
"""
from .hooks import SSCVisualizationHook
from .seed_hook import EpochSeedHook, epoch_seed, seed_everything
from .study import StudyResult, load_study, run_study, write_study_outputs

__all__ = ['EpochSeedHook', 'epoch_seed', 'seed_everything',
           'SSCVisualizationHook', 'StudyResult', 'load_study', 'run_study',
           'write_study_outputs']
