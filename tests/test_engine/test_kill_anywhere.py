"""Kill anywhere: SIGKILL a real training at every checkpoint file event.

The test run's reference training (fixture ``tiny_reference``,
``tests/helpers/tiny_demo.py``: the tiny main demo job, 2 epochs,
validation and ``save_best`` every epoch on two metrics with opposite
rules, ``max_keep_ckpts=1`` -- the setting where a lost checkpoint is the
only one) ran once uninterrupted with :mod:`tests.test_engine.kill_points`
tracing every rename / remove under its work dir. Then, for the first
traced event of each *kind* that touches a checkpoint (``*.pth``,
``last_checkpoint``; the kind is the operation, the file kind --
``epoch_N.pth``, ``best_*.pth``, ``last_checkpoint``, a temp file --
whether the target existed, and before / after: 14 of the 26 events), or
for every such event with ``SSCP_KILL_ALL_EVENTS=1`` (run it whenever the
checkpoint hook changes), a fresh run is SIGKILLed at exactly that instant
and checked:

* the work dir is resumable: ``last_checkpoint``, when present, names a
  complete checkpoint, and every ``*.pth`` left loads;
* a best checkpoint exists whenever one had been fully written before the
  kill;
* ``--resume`` finishes, continues at the saved epoch (not retraining it),
  logs the reference run's losses for every iteration it runs, validates to
  the reference's metrics, and its final checkpoint is bit-identical to the
  reference's (weights, optimizer state).

Why a resumed CPU run is exact: a fixed ``randomness.seed``, one intra-op
thread for every run, mmengine restoring epoch, iteration, optimizer,
schedulers and the DefaultSampler's shuffle (seed + epoch), and
:class:`sscp_plugin.engine.EpochSeedHook` (added by tools/train.py)
reseeding ``random`` / ``np.random`` / torch at every epoch start, so the
flips and crops of a resumed epoch are the uninterrupted one's. mmengine
resumes at the epoch boundary of the last checkpoint.

The same kill points against mmengine's stock ``CheckpointHook`` show the
windows :class:`sscp_plugin.engine.AtomicCheckpointHook` closes. Runs are
forked from the tool server (``tests/helpers/tool_server.py``); two at a
time.
"""
import concurrent.futures as futures
import os
import os.path as osp
import re
import signal

import pytest

from tests._switches import kill_all_events
from tests.helpers.tiny_demo import (REFERENCE_EPOCHS, differing_tensors,
                                     final_metrics, load_checkpoint,
                                     reference_config, reference_env,
                                     tool_argv, tool_env, train_losses)
from tests.helpers.tool_server import run_script

MAX_EPOCHS = REFERENCE_EPOCHS
ITERS_PER_EPOCH = 3


def _is_checkpoint_event(path: str) -> bool:
    name = osp.basename(path)
    return name == 'last_checkpoint' or '.pth' in name or ('last_checkpoint'
                                                           in name)


def _run(cfg, work_dir, cwd, env_extra, resume=False, timeout=600):
    argv = tool_argv('train.py', cfg, '--work-dir', str(work_dir))
    if resume:
        argv.append('--resume')
    env = tool_env(cwd)
    env.update(reference_env(cwd))
    env.update(env_extra)
    return run_script(argv, str(cwd), env, timeout=timeout)


def _trace(path):
    events = []
    with open(path) as f:
        for line in f:
            index, when, op, rel = line.rstrip('\n').split('\t')
            events.append((int(index), when, op, rel))
    return events


def _check_work_dir(work_dir, events_before):
    """The invariants after a kill; returns a list of violations."""
    problems = []
    pointer = osp.join(work_dir, 'last_checkpoint')
    pths = sorted(p for p in os.listdir(work_dir) if p.endswith('.pth'))
    for name in pths:
        try:
            load_checkpoint(osp.join(work_dir, name))
        except Exception as e:  # a partial checkpoint
            problems.append(f'{name} does not load ({type(e).__name__})')
    if osp.isfile(pointer):
        target = open(pointer).read().strip()
        if not target or not osp.isfile(target):
            problems.append(f'last_checkpoint names {target!r}, missing')
    # per watched metric: once its best file was written, one must be left
    written = {
        osp.basename(rel).rsplit('_epoch_', 1)[0]
        for _, when, op, rel in events_before if when == 'after' and op in (
            'replace', 'rename') and osp.basename(rel).startswith('best_')
    }
    for prefix in sorted(written):
        if not any(p.startswith(prefix + '_epoch_') for p in pths):
            problems.append(f'a {prefix} checkpoint was written, none is '
                            'left')
    return problems


@pytest.fixture(scope='module')
def kill_setup(tmp_path_factory, tiny_reference):
    tmp = tmp_path_factory.mktemp('kill_anywhere')
    cfgs = {
        'AtomicCheckpointHook':
        tiny_reference['cfg'],
        'CheckpointHook':
        reference_config(
            tmp / 'tiny_CheckpointHook.py',
            tiny_reference['root'],
            hook='CheckpointHook')
    }
    work = tiny_reference['work_dir']
    return dict(
        tmp=tmp,
        cfgs=cfgs,
        events=_trace(tiny_reference['trace']),
        final=load_checkpoint(osp.join(work, f'epoch_{MAX_EPOCHS}.pth')),
        losses=train_losses(tiny_reference['out']),
        metrics=final_metrics(tiny_reference['out']))


def _saved_epoch(work_dir):
    """The epoch ``last_checkpoint`` names (0 without a usable pointer)."""
    pointer = osp.join(work_dir, 'last_checkpoint')
    if not osp.isfile(pointer):
        return 0
    target = open(pointer).read().strip()
    match = re.fullmatch(r'epoch_(\d+)\.pth', osp.basename(target))
    return int(match.group(1)) if match and osp.isfile(target) else 0


def _resumed_like_the_reference(setup, out, saved):
    """What the resumed run's log must show; returns the violations."""
    problems = []
    if saved and (f'resumed epoch: {saved}, iter: '
                  f'{ITERS_PER_EPOCH * saved}') not in out:
        problems.append(f'no "resumed epoch: {saved}" line')
    losses, reference = train_losses(out), setup['losses']
    ran = sorted({int(k[1:k.index(']')]) for k in losses})
    if ran != list(range(saved + 1, MAX_EPOCHS + 1)):
        problems.append(f'resumed from epoch {saved} but trained epochs {ran}')
    differ = [k for k in losses if losses[k] != reference.get(k)]
    if differ:
        problems.append(f'resumed losses differ at {differ[:3]}: '
                        f'{[(losses[k], reference.get(k)) for k in differ]}')
    # a run resumed after its last epoch has nothing left to validate
    if saved < MAX_EPOCHS and final_metrics(out) != setup['metrics']:
        problems.append(f'resumed val metrics {final_metrics(out)} != '
                        f'{setup["metrics"]}')
    return problems


def _kill_and_resume(setup, hook, index):
    tmp, events = setup['tmp'], setup['events']
    work = tmp / f'{hook}_kill{index:03d}'
    killed = _run(setup['cfgs'][hook], work, tmp,
                  dict(SSCP_KILL_DIR=str(work), SSCP_KILL_AT=str(index)))
    if killed.returncode != -signal.SIGKILL:
        return dict(
            index=index,
            problems=[
                f'not killed (rc {killed.returncode}): ' +
                (killed.stdout + killed.stderr)[-2000:]
            ])
    problems = _check_work_dir(str(work), events[:index])
    saved = _saved_epoch(str(work))
    resumed = _run(setup['cfgs'][hook], work, tmp, {}, resume=True)
    if resumed.returncode != 0:
        problems.append('--resume failed: ' +
                        (resumed.stdout + resumed.stderr)[-600:])
    else:
        final = load_checkpoint(work / f'epoch_{MAX_EPOCHS}.pth')
        for part in ('state_dict', 'optimizer'):
            a, b = setup['final'][part], final[part]
            if part == 'optimizer':
                a, b = a['state'], b['state']
                a = {f'{k}.{n}': v for k, s in a.items() for n, v in s.items()}
                b = {f'{k}.{n}': v for k, s in b.items() for n, v in s.items()}
            diff = differing_tensors(a, b)
            if diff:
                problems.append(f'resumed {part} differs: {diff[:5]}')
        if not any(p.startswith('best_') for p in os.listdir(work)):
            problems.append('no best checkpoint after the resumed run')
        problems += _resumed_like_the_reference(
            setup, resumed.stdout + resumed.stderr, saved)
    return dict(index=index, event=events[index], problems=problems)


def _file_kind(rel: str) -> str:
    name = osp.basename(rel)
    if name.startswith('.'):  # atomic_output's .NAME.<hex>.tmp
        return 'tmp'
    if name == 'last_checkpoint':
        return name
    if name.startswith('best_') and name.endswith('.pth'):
        return 'best_*.pth'
    if re.fullmatch(r'epoch_\d+\.pth', name):
        return 'epoch_N.pth'
    return name


def _event_kinds(events):
    """``(op, file kind, 'new' | 'over', before | after)`` per event:
    ``over`` when the path existed at the call (a replace onto an earlier
    file, every remove), from the trace's own replaces and removes."""
    present, kinds = set(), []
    for _, when, op, rel in events:
        target = 'over' if rel in present or op in ('remove',
                                                    'unlink') else 'new'
        kinds.append((op, _file_kind(rel), target, when))
        if when == 'after':
            if op in ('replace', 'rename'):
                present.add(rel)
            else:
                present.discard(rel)
    return kinds


def _kill_points(events, every=False):
    """The checkpoint events to kill at: all of them, or the first of each
    kind (:func:`_event_kinds`)."""
    points, seen = [], set()
    for (i, _, _, rel), kind in zip(events, _event_kinds(events)):
        if _is_checkpoint_event(rel) and (every or kind not in seen):
            points.append(i)
            seen.add(kind)
    return points


def test_kill_points_first_of_each_kind():
    """The default set on the tiny training's trace: each kind once."""
    steps = [('replace', 'epoch_1.pth'), ('replace', 'last_checkpoint'),
             ('replace', 'best_a_epoch_1.pth'), ('replace', 'epoch_1.pth'),
             ('replace', 'last_checkpoint'), ('replace', 'epoch_2.pth'),
             ('replace', 'log.json'), ('remove', 'epoch_1.pth'),
             ('replace', 'best_a_epoch_2.pth'),
             ('remove', 'best_a_epoch_1.pth'),
             ('remove', '.last_checkpoint.0123abcd.tmp')]
    events = [(2 * k + j, when, op, rel) for k, (op, rel) in enumerate(steps)
              for j, when in enumerate(('before', 'after'))]
    assert _kill_points(
        events,
        every=True) == [i for i, _, _, rel in events if rel != 'log.json']
    # first writes (0-5), overwrites (6-9), the prune, the replaced best's
    # removal and a temp file's; not epoch_2 / best_a_epoch_2 (new again)
    assert _kill_points(events) == [
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 14, 15, 18, 19, 20, 21
    ]
    kinds = _event_kinds(events)
    assert kinds[6] == ('replace', 'epoch_N.pth', 'over', 'before')
    assert kinds[10] == ('replace', 'epoch_N.pth', 'new', 'before')
    assert kinds[21] == ('remove', 'tmp', 'over', 'after')


@pytest.mark.slow
def test_kill_at_checkpoint_events_then_resume(kill_setup):
    """The first event of each kind; every event under
    ``SSCP_KILL_ALL_EVENTS=1``."""
    events = kill_setup['events']
    points = _kill_points(events, every=kill_all_events())
    # the trace covers every kind of step: epoch, best and re-saved epoch
    # checkpoints, pointers, the prune of epoch 1 and a replaced best file
    # (two indicators with opposite rules: one of them improves in epoch 2)
    done = {(op, osp.basename(rel)) for _, when, op, rel in events}
    assert ('replace', 'last_checkpoint') in done, events
    assert ('remove', 'epoch_1.pth') in done, events
    assert any(op == 'remove' and name.startswith('best_')
               for op, name in done), events
    assert any(op == 'replace' and name.startswith('best_')
               for op, name in done), events
    # each kind of write (new file or over an earlier one) and removal
    kinds = {k[:3] for k in _event_kinds(events)}
    assert {('replace', 'epoch_N.pth', 'new'),
            ('replace', 'epoch_N.pth', 'over'),
            ('replace', 'last_checkpoint', 'new'),
            ('replace', 'last_checkpoint', 'over'),
            ('replace', 'best_*.pth', 'new'),
            ('remove', 'epoch_N.pth', 'over'),
            ('remove', 'best_*.pth', 'over')} <= kinds, events
    with futures.ThreadPoolExecutor(max_workers=2) as pool:
        results = list(
            pool.map(
                lambda i: _kill_and_resume(kill_setup, 'AtomicCheckpointHook',
                                           i), points))
    failed = [r for r in results if r['problems']]
    print(f'kill-anywhere: {len(points)} of {len(_kill_points(events, True))}'
          f' kill points, {len(points) - len(failed)} passed')
    assert not failed, '\n'.join(f"{r['index']} {r.get('event')}: "
                                 f"{r['problems']}" for r in failed)


@pytest.mark.slow
def test_stock_checkpoint_hook_loses_checkpoints(kill_setup):
    """The windows the atomic hook closes, shown on mmengine's own hook at
    the instants where it has deleted a file before writing its successor
    (its trace differs from ours, so the points are found in its order:
    just after each removal)."""
    tmp = kill_setup['tmp']
    ref = tmp / 'stock_reference'
    trace = tmp / 'stock_trace.tsv'
    proc = _run(kill_setup['cfgs']['CheckpointHook'], ref, tmp,
                dict(SSCP_KILL_DIR=str(ref), SSCP_KILL_TRACE=str(trace)))
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    events = _trace(trace)
    removals = [
        i for i, when, op, rel in events
        if when == 'after' and op in ('remove', 'unlink')
        and rel.endswith('.pth') and not osp.basename(rel).startswith('.')
    ]
    assert removals, events
    setup = dict(kill_setup, events=events)
    with futures.ThreadPoolExecutor(max_workers=2) as pool:
        results = list(
            pool.map(lambda i: _kill_and_resume(setup, 'CheckpointHook', i),
                     removals))
    for r in results:
        print(f"stock hook, kill at {r.get('event')}: {r['problems']}")
    lost = [
        r for r in results
        if any('last_checkpoint names' in p or 'none is left' in p
               for p in r['problems'])
    ]
    assert lost, results
    # both windows: the pruned epoch checkpoint and the removed best file
    assert any('last_checkpoint names' in p for r in lost
               for p in r['problems']), results
    assert any('none is left' in p for r in lost
               for p in r['problems']), results
