"""AtomicCheckpointHook: write new, point to it, then prune (in-process).

The order of the file operations of a toy Runner's checkpointing, traced by
wrapping ``os.replace`` / ``os.remove``, for our hook and for mmengine's
stock ``CheckpointHook`` (whose order is the fault: it removes the old
checkpoint or best file before it writes the new one). The kill-anywhere
test (``test_kill_anywhere.py``, slow) kills a real training at the first
of each kind of these instants (at all with ``SSCP_KILL_ALL_EVENTS=1``).
"""
import os
import os.path as osp

import pytest
import torch
from mmengine.hooks import CheckpointHook

from sscp_plugin.engine import AtomicCheckpointHook
from sscp_plugin.registry import HOOKS
from tests.test_utils.test_checkpoint import make_runner


@pytest.fixture
def trace(monkeypatch):
    ops = []
    real_replace, real_remove = os.replace, os.remove

    def replace(src, dst, *a, **k):
        real_replace(src, dst, *a, **k)
        ops.append(('replace', osp.basename(os.fspath(dst))))

    def remove(path, *a, **k):
        ops.append(('remove', osp.basename(os.fspath(path))))
        real_remove(path, *a, **k)

    monkeypatch.setattr(os, 'replace', replace)
    monkeypatch.setattr(os, 'remove', remove)
    return ops


def _train(work_dir, hook_type, max_epochs=3):
    runner, _ = make_runner(work_dir, max_epochs=max_epochs)
    runner.cfg.default_hooks = None
    hook = [h for h in runner.hooks if 'CheckpointHook' in type(h).__name__]
    assert len(hook) == 1
    runner._hooks.remove(hook[0])
    kind = dict(
        AtomicCheckpointHook=AtomicCheckpointHook,
        CheckpointHook=CheckpointHook)[hook_type]
    new = kind(interval=1, max_keep_ckpts=1)
    runner.register_hook(new, priority='VERY_LOW')
    runner.train()
    return runner, new


def _index(ops, op):
    return ops.index(op) if op in ops else None


def test_registered_and_default_runtime_uses_it():
    from mmengine.config import Config
    assert HOOKS.get('AtomicCheckpointHook') is AtomicCheckpointHook
    repo = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
    cfg = Config.fromfile(
        osp.join(repo, 'configs', 'demo', 'lmscnet-ss_prior_demo.py'))
    assert cfg.default_hooks.checkpoint.type == 'AtomicCheckpointHook'
    assert cfg.custom_hooks == [
        dict(type='EpochSeedHook'),
        dict(type='SkippedFramesHook')
    ]


def test_prune_comes_after_the_new_checkpoint_and_pointer(tmp_path, trace):
    _train(tmp_path / 'ours', 'AtomicCheckpointHook')
    for n in (2, 3):
        new = _index(trace, ('replace', f'epoch_{n}.pth'))
        gone = _index(trace, ('remove', f'epoch_{n - 1}.pth'))
        assert new is not None and gone is not None, trace
        pointers = [
            i for i, op in enumerate(trace)
            if op == ('replace', 'last_checkpoint') and new < i < gone
        ]
        assert pointers, trace  # the pointer moved on before the prune
    files = sorted(
        p for p in os.listdir(tmp_path / 'ours') if p.endswith('.pth'))
    assert files == ['epoch_3.pth']
    pointer = (tmp_path / 'ours' / 'last_checkpoint').read_text()
    assert pointer.endswith('epoch_3.pth')
    ckpt = torch.load(pointer, map_location='cpu', weights_only=False)
    assert ckpt['message_hub']['runtime_info']['keep_ckpt_ids'] == [3]


def test_stock_hook_prunes_first(tmp_path, trace):
    _train(tmp_path / 'stock', 'CheckpointHook')
    new = _index(trace, ('replace', 'epoch_2.pth'))
    gone = _index(trace, ('remove', 'epoch_1.pth'))
    assert gone < new  # the window the atomic hook closes


@pytest.mark.parametrize('hook_type, new_first',
                         [('AtomicCheckpointHook', True),
                          ('CheckpointHook', False)])
def test_best_file_replaced_after_the_new_one_exists(tmp_path, trace,
                                                     hook_type, new_first):
    runner, hook = _train(tmp_path / hook_type, hook_type, max_epochs=1)
    hook.save_best, hook.rules = ['acc'], ['greater']
    hook.key_indicators = ['acc']
    hook.is_better_than = {'acc': lambda a, b: a > b}
    hook.best_ckpt_path = None
    hook._save_best_checkpoint(runner, {'acc': 0.5})
    assert osp.isfile(tmp_path / hook_type / 'best_acc_epoch_1.pth')
    runner.train_loop._epoch = 2  # a later epoch improves the score
    del trace[:]
    hook._save_best_checkpoint(runner, {'acc': 0.9})
    new = _index(trace, ('replace', 'best_acc_epoch_2.pth'))
    gone = _index(trace, ('remove', 'best_acc_epoch_1.pth'))
    assert new is not None and gone is not None, trace
    assert (new < gone) == new_first, trace
    left = sorted(
        p for p in os.listdir(tmp_path / hook_type) if p.startswith('best_'))
    assert left == ['best_acc_epoch_2.pth']
    info = runner.message_hub.runtime_info
    assert info['best_score'] == 0.9
    assert info['best_ckpt'].endswith('best_acc_epoch_2.pth')
