"""A checkpoint hook whose work dir stays resumable if killed at any instant.

mmengine 0.10.7's ``CheckpointHook`` removes the oldest checkpoint
(``max_keep_ckpts``) and the previous best file (``save_best``) before it
writes their successors, and writes ``last_checkpoint`` with a plain
``open()``: a SIGKILL in those windows leaves a work dir that ``--resume``
cannot use, or one without its best checkpoint.
:class:`AtomicCheckpointHook` orders every step write new, then point, then
prune; why and how it is tested: docs/reliability.md#killed-at-any-instant.
"""
import os.path as osp
from typing import List

from mmengine.dist import is_main_process
from mmengine.hooks import CheckpointHook

from ..fileio import atomic_write_bytes
from ..registry import HOOKS

__all__ = ['AtomicCheckpointHook']


@HOOKS.register_module()
class AtomicCheckpointHook(CheckpointHook):
    """mmengine's ``CheckpointHook``, crash-safe: write new, then prune.

    Takes every argument of :class:`mmengine.hooks.CheckpointHook`
    (``interval``, ``max_keep_ckpts``, ``save_best``, ``rule``, ...) and
    keeps its files, names and message-hub entries (``keep_ckpt_ids``,
    ``best_ckpt``, ``best_score``); only the order of the file operations
    differs (docs/reliability.md#killed-at-any-instant). Local paths
    only are made atomic: for other backends the ``.pth`` goes through the
    backend as in mmengine and the pointer is written as mmengine writes it.

    Examples:
        >>> hook = AtomicCheckpointHook(interval=1, max_keep_ckpts=1)
        >>> hook.max_keep_ckpts
        1
    """

    # ------------------------------------------------------------------ #
    def _remove(self, path: str) -> None:
        if self.file_backend.isfile(path):
            self.file_backend.remove(path)
        elif self.file_backend.isdir(path):  # deepspeed checkpoints
            self.file_backend.rmtree(path)

    def _write_pointer(self, runner) -> None:
        save_file = osp.join(runner.work_dir, 'last_checkpoint')
        atomic_write_bytes(save_file, str(self.last_ckpt).encode('utf-8'))

    def _save_checkpoint_with_step(self, runner, step, meta):
        """Save ``filename_tmpl.format(step)``, point to it, then prune."""
        stale: List[str] = []
        if self.max_keep_ckpts > 0 and not (len(self.keep_ckpt_ids) > 0 and
                                            self.keep_ckpt_ids[-1] == step):
            # the ids are recorded before the save, as mmengine does, so the
            # new checkpoint's message hub lists what will be kept (the
            # deque has maxlen=max_keep_ckpts: never append to a full one)
            ids = list(self.keep_ckpt_ids) + [step]
            while len(ids) > self.max_keep_ckpts:
                old = ids.pop(0)
                if old != step:
                    stale.append(
                        self.file_backend.join_path(
                            self.out_dir, self.filename_tmpl.format(old)))
            self.keep_ckpt_ids.clear()
            self.keep_ckpt_ids.extend(ids)
            runner.message_hub.update_info('keep_ckpt_ids',
                                           list(self.keep_ckpt_ids))

        ckpt_filename = self.filename_tmpl.format(step)
        self.last_ckpt = self.file_backend.join_path(self.out_dir,
                                                     ckpt_filename)
        runner.message_hub.update_info('last_ckpt', self.last_ckpt)
        runner.save_checkpoint(
            self.out_dir,
            ckpt_filename,
            self.file_client_args,
            save_optimizer=self.save_optimizer,
            save_param_scheduler=self.save_param_scheduler,
            meta=meta,
            by_epoch=self.by_epoch,
            backend_args=self.backend_args,
            **self.args)
        if not is_main_process():
            return
        self._write_pointer(runner)
        for path in stale:  # only now: the pointer names a complete file
            self._remove(path)

    def _save_best_checkpoint(self, runner, metrics) -> None:
        """mmengine's best-checkpoint logic, removing the old best last."""
        if not self.save_best:
            return
        if self.by_epoch:
            ckpt_filename = self.filename_tmpl.format(runner.epoch)
            cur_type, cur_time = 'epoch', runner.epoch
        else:
            ckpt_filename = self.filename_tmpl.format(runner.iter)
            cur_type, cur_time = 'iter', runner.iter
        meta = dict(epoch=runner.epoch, iter=runner.iter)
        if 'auto' in self.key_indicators:
            self._init_rule(self.rules, [list(metrics.keys())[0]])

        replaced: List[str] = []
        updated = False
        single = len(self.key_indicators) == 1
        for key_indicator, rule in zip(self.key_indicators, self.rules):
            key_score = metrics[key_indicator]
            if single:
                score_key, ckpt_key = 'best_score', 'best_ckpt'
                old_path = self.best_ckpt_path
            else:
                score_key = f'best_score_{key_indicator}'
                ckpt_key = f'best_ckpt_{key_indicator}'
                old_path = self.best_ckpt_path_dict[key_indicator]
            best_score = (
                runner.message_hub.get_info(score_key)
                if score_key in runner.message_hub.runtime_info else
                self.init_value_map[rule])
            if key_score is None or not self.is_better_than[key_indicator](
                    key_score, best_score):
                continue
            updated = True
            runner.message_hub.update_info(score_key, key_score)
            name = f'best_{key_indicator}_{ckpt_filename}'.replace('/', '_')
            new_path = self.file_backend.join_path(self.out_dir, name)
            if single:
                self.best_ckpt_path = new_path
            else:
                self.best_ckpt_path_dict[key_indicator] = new_path
            runner.message_hub.update_info(ckpt_key, new_path)
            runner.save_checkpoint(
                self.out_dir,
                filename=name,
                file_client_args=self.file_client_args,
                save_optimizer=False,
                save_param_scheduler=False,
                meta=meta,
                by_epoch=False,
                backend_args=self.backend_args)
            if old_path and old_path != new_path:
                replaced.append(old_path)
            runner.logger.info(
                f'The best checkpoint with {key_score:0.4f} {key_indicator} '
                f'at {cur_time} {cur_type} is saved to {name}.')

        # as mmengine: save the step checkpoint again so that its message
        # hub names the new best file (a resumed run then prunes the right
        # one) -- and only after that remove the replaced best files
        if updated and self.last_ckpt is not None:
            self._save_checkpoint_with_step(runner, cur_time, meta)
        if is_main_process():
            for path in replaced:
                self._remove(path)
                runner.logger.info(
                    f'The previous best checkpoint {path} is removed')
