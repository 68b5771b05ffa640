"""EpochSeedHook: per-epoch reseeding makes a resumed run draw what the
uninterrupted run drew (main process and data loader workers)."""
import functools
import os.path as osp
import random
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.nn as nn
from mmengine.dataset import worker_init_fn as mmengine_worker_init_fn
from mmengine.model import BaseModel
from mmengine.runner import Runner, get_priority
from torch.utils.data import DataLoader, Dataset

import sscp_plugin.engine.seed_hook as seed_hook_mod
from sscp_plugin.engine import EpochSeedHook, epoch_seed, seed_everything
from sscp_plugin.registry import HOOKS, build_in_scope


def fake_runner(seed, epoch, loader=None):
    loader = loader if loader is not None else SimpleNamespace(num_workers=0)
    return SimpleNamespace(
        seed=seed, epoch=epoch, train_loop=SimpleNamespace(dataloader=loader))


def draws():
    return (random.random(), float(np.random.rand()), float(torch.rand(1)))


# --------------------------------------------------------------------------- #
def test_epoch_seed_is_stable_distinct_and_in_range():
    keys = [(s, e, r) for s in (0, 1, 2**31 - 1, 2**40) for e in range(6)
            for r in range(3)]
    seeds = [epoch_seed(*k) for k in keys]
    assert len(set(seeds)) == len(keys)  # no two (seed, epoch, rank) collide
    assert all(0 <= s < 2**31 for s in seeds)
    assert [epoch_seed(*k) for k in keys] == seeds
    assert epoch_seed(0, 1) == epoch_seed(0, 1, 0)
    for bad, name in (((-1, 0, 0), 'seed'), ((0, -1, 0), 'epoch'),
                      ((0, 0, -2), 'rank'), ((0.5, 0, 0),
                                             'seed'), ((True, 0, 0), 'seed')):
        with pytest.raises(ValueError, match=name):
            epoch_seed(*bad)


def test_seed_everything_seeds_three_generators():
    seed_everything(11)
    first = draws()
    draws()
    seed_everything(11)
    assert draws() == first
    seed_everything(12)
    assert all(a != b for a, b in zip(draws(), first))


def test_registered_and_runs_first():
    # whatever the current default scope (another test may have set one)
    hook = build_in_scope(HOOKS, dict(type='EpochSeedHook'))
    assert isinstance(hook, EpochSeedHook)
    assert get_priority(hook.priority) < get_priority('NORMAL')


def test_epoch_rng_state_does_not_depend_on_history():
    hook = EpochSeedHook()
    np.random.seed(123)
    hook.before_train_epoch(fake_runner(0, 2))
    first = draws()
    for _ in range(7):  # whatever ran before (earlier epochs, validation)
        draws()
    hook.before_train_epoch(fake_runner(0, 2))
    assert draws() == first
    seed_everything(hook.last_seed)
    assert draws() == first
    for other in (fake_runner(0, 3), fake_runner(1, 2)):
        hook.before_train_epoch(other)
        assert all(a != b for a, b in zip(draws(), first))


def test_rank_enters_the_seed(monkeypatch):
    hook = EpochSeedHook()
    seeds = []
    for rank in (0, 1):
        monkeypatch.setattr(seed_hook_mod, 'get_rank', lambda r=rank: r)
        hook.before_train_epoch(fake_runner(0, 1))
        seeds.append(hook.last_seed)
    assert seeds == [epoch_seed(0, 1, 0), epoch_seed(0, 1, 1)]
    assert seeds[0] != seeds[1]


# --------------------------------------------------------------------------- #
# data loader workers (fork)
class NumpyDraws(Dataset):
    """Each item is one np.random draw, made in the worker process."""

    def __len__(self):
        return 4

    def __getitem__(self, i):
        return int(np.random.randint(0, 2**31))


def mmengine_loader(persistent=False):
    """A loader seeded the way mmengine's Runner.build_dataloader seeds one
    (mmengine's worker_init_fn with the run seed)."""
    init = functools.partial(
        mmengine_worker_init_fn, num_workers=2, rank=0, seed=0)
    return DataLoader(
        NumpyDraws(),
        batch_size=1,
        num_workers=2,
        worker_init_fn=init,
        multiprocessing_context='fork',
        persistent_workers=persistent)


def epoch_draws(loader):
    return [int(x) for x in loader]


def test_workers_get_the_epoch_seed():
    loader = mmengine_loader()
    # mmengine's seeding alone: non-persistent workers replay every epoch
    assert epoch_draws(loader) == epoch_draws(loader)
    hook = EpochSeedHook()
    per_epoch = []
    for epoch in range(2):
        hook.before_train_epoch(fake_runner(0, epoch, loader))
        per_epoch.append(epoch_draws(loader))
    assert per_epoch[0] != per_epoch[1]
    assert len(set(per_epoch[1])) == 4
    # a resumed run: new loader, first epoch 1 -> the draws of epoch 1
    fresh = mmengine_loader()
    EpochSeedHook().before_train_epoch(fake_runner(0, 1, fresh))
    assert epoch_draws(fresh) == per_epoch[1]
    fn = fresh.worker_init_fn
    assert fn.func is mmengine_worker_init_fn
    assert fn.keywords == dict(num_workers=2, rank=0, seed=epoch_seed(0, 1))


def test_custom_worker_init_fn_and_opt_out_are_left_alone():

    def own_init(worker_id):
        pass

    loader = DataLoader(NumpyDraws(), num_workers=2, worker_init_fn=own_init)
    EpochSeedHook().before_train_epoch(fake_runner(0, 1, loader))
    assert loader.worker_init_fn is own_init
    loader = mmengine_loader()
    before = loader.worker_init_fn
    EpochSeedHook(seed_workers=False).before_train_epoch(
        fake_runner(0, 1, loader))
    assert loader.worker_init_fn is before


def test_persistent_workers_warn_once(monkeypatch):
    logged = []
    monkeypatch.setattr(seed_hook_mod, 'print_log',
                        lambda msg, **kw: logged.append(msg))
    hook = EpochSeedHook()
    loader = mmengine_loader(persistent=True)
    for epoch in range(3):
        hook.before_train_epoch(fake_runner(0, epoch, loader))
    assert len(logged) == 1 and 'persistent_workers' in logged[0]
    hook.before_train_epoch(fake_runner(0, 0, mmengine_loader()))
    assert len(logged) == 1


# --------------------------------------------------------------------------- #
# a real Runner: resume == uninterrupted only with the hook
class AugmentedDataset(Dataset):
    """Inputs with a random 'augmentation' drawn from the global np.random
    in the main process (num_workers=0), like RandomFlipSSC/RandomCropSSC."""

    metainfo = dict()

    def __len__(self):
        return 6

    def __getitem__(self, i):
        x = np.full(4, 0.1 * i, np.float32) + np.random.rand(4)
        return dict(inputs=torch.from_numpy(x.astype(np.float32)))


class LinearModel(BaseModel):

    def __init__(self):
        super().__init__()
        self.lin = nn.Linear(4, 1)

    def forward(self, inputs, data_samples=None, mode='tensor'):
        y = self.lin(torch.stack(inputs))
        if mode == 'loss':
            return dict(loss=((y - 1.0)**2).mean())
        return y


def run(work_dir, max_epochs, with_hook, resume_from=None):
    hooks = [EpochSeedHook()] if with_hook else []
    torch.manual_seed(0)  # the instance is built before the Runner seeds
    runner = Runner(
        model=LinearModel(),
        work_dir=str(work_dir),
        train_dataloader=dict(
            dataset=AugmentedDataset(),
            batch_size=2,
            num_workers=0,
            sampler=dict(type='DefaultSampler', shuffle=True)),
        optim_wrapper=dict(optimizer=dict(type='SGD', lr=0.1)),
        train_cfg=dict(by_epoch=True, max_epochs=max_epochs),
        default_hooks=dict(
            checkpoint=dict(type='CheckpointHook', interval=1),
            logger=dict(type='LoggerHook', interval=100)),
        custom_hooks=hooks,
        randomness=dict(seed=0),
        load_from=resume_from,
        resume=resume_from is not None,
        experiment_name=f'seedhook_{osp.basename(str(work_dir))}_'
        f'{max_epochs}_{with_hook}_{id(hooks)}')
    runner.train()
    return {k: v.clone() for k, v in runner.model.state_dict().items()}


@pytest.mark.parametrize('with_hook', [True, False])
def test_runner_resume_matches_uninterrupted(tmp_path, with_hook):
    full = run(tmp_path / 'full', 3, with_hook)
    run(tmp_path / 'first', 1, with_hook)  # "killed" after epoch 1
    resumed = run(
        tmp_path / 'resumed',
        3,
        with_hook,
        resume_from=str(tmp_path / 'first' / 'epoch_1.pth'))
    same = all(torch.equal(full[k], resumed[k]) for k in full)
    # without the hook the resumed epochs restart np.random from the seed
    assert same is with_hook
