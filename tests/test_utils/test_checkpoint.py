"""Checkpoint save -> resume / load_from under torch >= 2.6 (mmengine
0.10.7)."""
import copy
import os
import os.path as osp
import pickle

import pytest
import torch
import torch.nn as nn
from mmengine.hooks import Hook
from mmengine.model import BaseModel
from mmengine.runner import Runner
from mmengine.runner.checkpoint import CheckpointLoader, _load_checkpoint
from torch.utils.data import Dataset

import sscp_plugin  # noqa: F401  (activates the loader)
from sscp_plugin.utils import (WEIGHTS_ONLY_ENV, CheckpointLoadError,
                               apply_checkpoint_cfg)
from sscp_plugin.utils import checkpoint as ckpt_mod
from sscp_plugin.utils import (get_weights_only, load_external_weights,
                               set_weights_only)

TORCH_GE_26 = tuple(int(v) for v in torch.__version__.split('.')[:2]) >= (2, 6)


class ToyModel(BaseModel):

    def __init__(self):
        super().__init__()
        with torch.random.fork_rng():  # same initial weights in every run
            torch.manual_seed(0)
            self.lin = nn.Linear(3, 2)

    def forward(self, inputs, data_samples=None, mode='tensor'):
        x = torch.stack(inputs)
        out = self.lin(x)
        if mode == 'loss':
            return dict(loss=((out - torch.stack(data_samples))**2).mean())
        return out


class ToyDataset(Dataset):

    def __len__(self):
        return 8

    def __getitem__(self, i):
        g = torch.Generator().manual_seed(i)
        return dict(
            inputs=torch.rand(3, generator=g),
            data_samples=torch.rand(2, generator=g))


class RecordHook(Hook):
    """Snapshot of the runner state when training (re)starts and ends;
    optionally stops training after ``stop_after`` epochs (an interrupted
    run)."""

    def __init__(self, stop_after=None):
        self.start = self.end = None
        self.stop_after = stop_after

    def after_train_epoch(self, runner):
        if self.stop_after is not None and runner.epoch + 1 >= self.stop_after:
            runner.train_loop.stop_training = True

    def _snap(self, runner):
        return dict(
            epoch=runner.epoch,
            iter=runner.iter,
            state=copy.deepcopy(runner.model.state_dict()),
            lr=runner.optim_wrapper.get_lr()['lr'][0])

    def before_train(self, runner):
        self.start = self._snap(runner)

    def after_train(self, runner):
        self.end = self._snap(runner)


def make_runner(work_dir, max_epochs=3, stop_after=None, **kwargs):
    hook = RecordHook(stop_after)
    runner = Runner(
        model=ToyModel(),
        work_dir=str(work_dir),
        train_dataloader=dict(
            dataset=ToyDataset(),
            batch_size=2,
            num_workers=0,
            sampler=dict(type='DefaultSampler', shuffle=True)),
        optim_wrapper=dict(optimizer=dict(type='Adam', lr=0.01)),
        param_scheduler=dict(type='ExponentialLR', gamma=0.5, by_epoch=True),
        train_cfg=dict(by_epoch=True, max_epochs=max_epochs),
        default_hooks=dict(
            checkpoint=dict(type='CheckpointHook', interval=1),
            logger=dict(type='LoggerHook', interval=100)),
        custom_hooks=[hook],
        randomness=dict(seed=0),
        experiment_name=f'exp_{osp.basename(str(work_dir))}_{max_epochs}_'
        f'{id(hook)}',
        **kwargs)
    return runner, hook


@pytest.fixture(autouse=True)
def _reset_policy(monkeypatch):
    monkeypatch.delenv(WEIGHTS_ONLY_ENV, raising=False)
    set_weights_only(None)
    yield
    set_weights_only(None)


@pytest.fixture(scope='module')
def trained(tmp_path_factory):
    """A 3-epoch toy run interrupted after 2 epochs (checkpoint per epoch)."""
    work_dir = tmp_path_factory.mktemp('run')
    runner, hook = make_runner(work_dir, 3, stop_after=2)
    runner.train()
    return work_dir, hook


def test_loader_is_registered_and_others_untouched():
    loader = CheckpointLoader._get_checkpoint_loader('work_dirs/a/epoch_1.pth')
    assert loader is ckpt_mod.load_from_local
    http = CheckpointLoader._get_checkpoint_loader('https://x/y.pth')
    assert http.__module__ == 'mmengine.runner.checkpoint'
    pavi = CheckpointLoader._get_checkpoint_loader('pavi://x/y.pth')
    assert pavi.__module__ == 'mmengine.runner.checkpoint'


@pytest.mark.skipif(not TORCH_GE_26, reason='defect only exists on torch>=2.6')
def test_plain_torch_load_fails_without_the_fix(trained):
    """The upstream defect this module works around is real."""
    work_dir, _ = trained
    with pytest.raises(pickle.UnpicklingError, match='HistoryBuffer'):
        torch.load(osp.join(work_dir, 'epoch_2.pth'))


def test_resume_continues_with_identical_state(trained, tmp_path):
    work_dir, first = trained
    assert first.end['epoch'] == 2 and first.end['iter'] == 8

    # auto-resume from the latest checkpoint of the work dir: the last epoch
    resumed, hook = make_runner(work_dir, 3, resume=True)
    resumed.train()
    assert hook.start['epoch'] == 2 and hook.start['iter'] == 8
    for k, v in first.end['state'].items():
        assert torch.equal(hook.start['state'][k], v), k
    assert hook.start['lr'] == pytest.approx(first.end['lr'])  # scheduler
    assert hook.end['epoch'] == 3 and hook.end['iter'] == 12

    # ... equals an uninterrupted 3-epoch run (optimizer, scheduler and
    # sampler state all resumed)
    straight, ref = make_runner(tmp_path / 'straight', 3)
    straight.train()
    for k, v in ref.end['state'].items():
        torch.testing.assert_close(hook.end['state'][k], v, rtol=0, atol=0)


def test_resume_from_explicit_path(trained, tmp_path):
    work_dir, first = trained
    runner, hook = make_runner(
        tmp_path / 'other',
        3,
        stop_after=2,
        resume=True,
        load_from=osp.join(work_dir, 'epoch_1.pth'))
    runner.train()
    assert hook.start['epoch'] == 1 and hook.start['iter'] == 4
    assert hook.end['epoch'] == 2
    for k, v in first.end['state'].items():  # same 2nd epoch as the 1st run
        assert torch.equal(hook.end['state'][k], v), k


def test_load_from_loads_weights_only_state(trained, tmp_path):
    work_dir, first = trained
    path = osp.join(work_dir, 'epoch_2.pth')
    runner, _ = make_runner(tmp_path / 'load', 1, load_from=path)
    runner.load_or_resume()
    for k, v in first.end['state'].items():
        assert torch.equal(runner.model.state_dict()[k], v), k
    assert runner.epoch == 0  # load_from does not resume the loop


@pytest.mark.parametrize('damage', ['truncate', 'garbage'])
def test_corrupt_checkpoint_names_the_file(trained, tmp_path, damage):
    work_dir, _ = trained
    data = open(osp.join(work_dir, 'epoch_2.pth'), 'rb').read()
    bad = tmp_path / f'{damage}.pth'
    bad.write_bytes(data[:len(data) //
                         2] if damage == 'truncate' else b'not a checkpoint' *
                    10)
    runner, _ = make_runner(tmp_path / 'bad', 1, load_from=str(bad))
    with pytest.raises(CheckpointLoadError) as info:
        runner.load_or_resume()
    assert str(bad) in str(info.value)
    assert 'truncated, corrupt' in str(info.value)


def test_missing_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match='nothere.pth'):
        _load_checkpoint(str(tmp_path / 'nothere.pth'))


# --------------------------------------------------------------------------- #
# weights_only switch for external weights
_side_effects = []


def _mark_executed():
    _side_effects.append('executed')
    return {}


class Malicious:

    def __reduce__(self):
        return (_mark_executed, ())


def test_env_switch_refuses_runner_checkpoints(trained, monkeypatch):
    work_dir, _ = trained
    monkeypatch.setenv(WEIGHTS_ONLY_ENV, '1')
    assert get_weights_only() is True
    with pytest.raises(CheckpointLoadError, match=WEIGHTS_ONLY_ENV):
        _load_checkpoint(osp.join(work_dir, 'epoch_2.pth'))
    monkeypatch.setenv(WEIGHTS_ONLY_ENV, 'maybe')
    with pytest.raises(ValueError, match=WEIGHTS_ONLY_ENV):
        get_weights_only()


def test_weights_only_loads_plain_weights_not_code(tmp_path, monkeypatch):
    sd = ToyModel().state_dict()
    plain = tmp_path / 'plain.pth'
    torch.save(dict(state_dict=sd, meta=dict(epoch=torch.tensor(3))), plain)
    evil = tmp_path / 'evil.pth'
    torch.save(dict(state_dict=sd, payload=Malicious()), evil)

    # per-file prefix and the process switch
    obj = _load_checkpoint(f'weights-only://{plain}')
    assert torch.equal(obj['state_dict']['lin.weight'], sd['lin.weight'])
    with pytest.raises(CheckpointLoadError, match='weights_only=True'):
        _load_checkpoint(f'weights-only://{evil}')
    apply_checkpoint_cfg(dict(checkpoint_weights_only=True))
    assert get_weights_only() is True
    with pytest.raises(CheckpointLoadError, match='evil.pth'):
        _load_checkpoint(str(evil))
    assert _side_effects == []  # nothing was executed

    # the helper: always weights_only, unwraps 'state_dict', strips prefixes
    set_weights_only(False)
    ext = load_external_weights(str(plain))
    assert set(ext) == set(sd)
    torch.save({f'module.{k}': v for k, v in sd.items()}, tmp_path / 'dp.pth')
    ext = load_external_weights(
        str(tmp_path / 'dp.pth'), strip_prefix='module.')
    assert set(ext) == set(sd)
    with pytest.raises(CheckpointLoadError, match='evil.pth'):
        load_external_weights(str(evil))
    assert _side_effects == []
    torch.save(dict(a=1), tmp_path / 'empty.pth')
    with pytest.raises(CheckpointLoadError, match='no tensors'):
        load_external_weights(str(tmp_path / 'empty.pth'))

    # trusted mode (default) loads even the odd file: an explicit choice
    set_weights_only(None)
    assert get_weights_only() is False
    _load_checkpoint(str(evil))
    assert _side_effects == ['executed']
    _side_effects.clear()


def test_apply_checkpoint_cfg_validates():
    assert apply_checkpoint_cfg(dict()) is None
    with pytest.raises(TypeError, match='checkpoint_weights_only'):
        apply_checkpoint_cfg(dict(checkpoint_weights_only='yes'))
    with pytest.raises(TypeError):
        set_weights_only(1)
    assert os.environ.get(WEIGHTS_ONLY_ENV) is None
