"""Report the frames ``skip_bad_frames`` skipped, once per epoch."""
import logging

from mmengine.hooks import Hook
from mmengine.logging import print_log

from ..registry import HOOKS

__all__ = ['SkippedFramesHook']


@HOOKS.register_module()
class SkippedFramesHook(Hook):
    """Log how many bad frames the training set skipped in each epoch.

    Reads (and resets) the ``skipped_frames`` counter of the training
    dataset (:class:`~sscp_plugin.datasets.SemanticKittiSSCDataset` with
    ``skip_bad_frames=True``; shared with forked data-loader workers). Does
    nothing for datasets without one or when nothing was skipped. Listed in
    ``configs/_base_/default_runtime.py``.
    """

    priority = 'LOW'

    def after_train_epoch(self, runner) -> None:
        dataset = getattr(runner.train_dataloader, 'dataset', None)
        counter = getattr(dataset, 'skipped_frames', None)
        if counter is None:
            return
        with counter.get_lock():
            n, counter.value = counter.value, 0
        if n:
            print_log(
                f'skip_bad_frames: {n} bad frame(s) skipped in epoch '
                f'{runner.epoch + 1} (each logged with its file above); fix '
                'or remove them, the run trained on other frames in their '
                'place',
                logger='current',
                level=logging.WARNING)
