"""Determinism of tools/train.py on CPU.

* ``test_train_adds_epoch_seed_hook`` (fast): tools/train.py adds
  ``EpochSeedHook`` once, keeps a config's own, honours the opt-out.
* ``test_same_seed_same_weights_and_metrics`` (slow): a second run of the
  test run's reference training (fixture ``tiny_reference``,
  tiny_demo.py) with the same seed gives bit-identical weights and
  identical val metrics; it also sets ``randomness.deterministic=True``
  (``torch.use_deterministic_algorithms``), which must work on CPU and
  change nothing there. A run with another seed gives other weights, so
  the comparison can fail.

Every run uses one intra-op thread: CPU results are only bit-identical for
the same thread count (and the same CPU kernels / ISA).
"""
import importlib.util
import os.path as osp

import pytest

from tests.helpers.tiny_demo import (REFERENCE_EPOCHS, differing_tensors,
                                     final_metrics, load_checkpoint,
                                     reference_env, tool, train_losses)
from tests.helpers.toy_plugin import TOOLS, write_toy_files

EPOCHS = REFERENCE_EPOCHS


def _load_train_tool():
    spec = importlib.util.spec_from_file_location(
        'sscp_tools_train_determinism', osp.join(TOOLS, 'train.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_train_adds_epoch_seed_hook(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg_path = write_toy_files(tmp_path)
    train = _load_train_tool()

    def hooks(*argv):
        cfg = train.setup_cfg(train.parse_args([cfg_path, *argv]))
        return [h['type'] for h in cfg.get('custom_hooks', [])]

    # the base runtime lists it (and SkippedFramesHook); train keeps one
    base = ['EpochSeedHook', 'SkippedFramesHook']
    assert hooks() == base
    assert hooks('--resume') == base
    assert hooks('--cfg-options',
                 'reseed_every_epoch=False') == ['SkippedFramesHook']
    # a config that lists the hook itself (any scope spelling) keeps one
    assert hooks('--cfg-options', 'custom_hooks=[]') == ['EpochSeedHook']
    own = tmp_path / 'own_hook.py'
    own.write_text(f'_base_ = [{cfg_path!r}]\ncustom_hooks = ['
                   "dict(type='sscp.EpochSeedHook', seed_workers=False)]\n")
    cfg = train.setup_cfg(train.parse_args([str(own)]))
    assert cfg.custom_hooks == [
        dict(type='sscp.EpochSeedHook', seed_workers=False)
    ]


@pytest.fixture(scope='module')
def runs(tmp_path_factory, tiny_reference):
    tmp = tmp_path_factory.mktemp('determinism')
    cfg, env = tiny_reference['cfg'], reference_env(tmp)
    out = dict(a=tiny_reference['out'])
    work = dict(a=tiny_reference['work_dir'], b=str(tmp / 'b'))
    out['b'] = tool([
        'train.py', cfg, '--work-dir', work['b'], '--cfg-options',
        'randomness.deterministic=True'
    ],
                    tmp,
                    env=env)
    # another seed, the same epochs (validation off: the weights differ)
    work['c'] = str(tmp / 'c')
    out['c'] = tool([
        'train.py', cfg, '--work-dir', work['c'], '--cfg-options',
        'randomness.seed=1', 'train_cfg.val_begin=100'
    ],
                    tmp,
                    env=env)
    return work, out


def _final(work_dir):
    return load_checkpoint(f'{work_dir}/epoch_{EPOCHS}.pth')


@pytest.mark.slow
def test_same_seed_same_weights_and_metrics(runs):
    work, out = runs
    a, b = _final(work['a']), _final(work['b'])
    assert a['meta']['seed'] == b['meta']['seed'] == 0
    assert len(a['state_dict']) > 50
    assert differing_tensors(a['state_dict'], b['state_dict']) == []
    assert train_losses(out['a']) == train_losses(out['b'])
    assert len(train_losses(out['a'])) == 3 * EPOCHS
    metrics = final_metrics(out['a'])
    assert {'IoU', 'mIoU', 'Precision', 'Recall'} <= set(metrics)
    assert final_metrics(out['b']) == metrics


@pytest.mark.slow
def test_other_seed_other_weights(runs):
    work, out = runs
    a = _final(work['a'])['state_dict']
    c = _final(work['c'])
    assert c['meta']['seed'] == 1
    assert len(differing_tensors(a, c['state_dict'])) > len(a) // 2
    assert 'Epoch(val)' not in out['c']
