"""Concurrent writers and readers of one output tree or cache.

* Two ``tools/make_pseudo_labels.py`` runs started together on one output
  root (several rounds): both finish, every file is complete and equal to a
  single run's, no temp file is left; a temp file of a live writer (one that
  holds the root's :class:`OutputLock`) is never removed by a newcomer,
  while a killed run's temp file is.
* Three processes filling one priors cache (two in the same frame order, so
  they miss, compute and write the same entries at the same time, one in
  the reverse order) and one process reading every entry while they write:
  no process fails, every entry read is complete, and every prior equals
  the uncached one.
* Two processes writing the same SSC predictions with
  ``write_ssc_prediction``: every file read back while and after they write
  is complete and equal.
"""
import contextlib
import multiprocessing as mp
import os
import os.path as osp
import sys
import time

import numpy as np
import pytest
import torch

from sscp_plugin.apis.pseudo_label_job import OutputLock
from sscp_plugin.fileio import layout, read_scan
from tests.helpers.tool_server import start_script
from tests.helpers.toy_plugin import load_tool

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOL = osp.join(REPO, 'tools', 'make_pseudo_labels.py')
TINY_CFG = osp.join(REPO, 'configs', 'waffleiron', 'waffleiron-tiny_demo.py')
ENV = dict(os.environ, OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    root = str(tmp_path_factory.mktemp('concurrency') / 'demo')
    ensure_demo_data(
        root, sequences={'08': 6}, azimuth_steps=256, progress=False)
    return root


def _pseudo_args(root, out):
    return [
        TINY_CFG, '--checkpoint', 'none', '--data-root', root, '--sequences',
        '08', '--out',
        str(out), '--no-progress', '--no-eval'
    ]


def _tool(root, out):
    return start_script(
        [sys.executable, TOOL] + _pseudo_args(root, out), env=ENV)


@contextlib.contextmanager
def _one_thread():
    """In-process runs with the subprocesses' OMP_NUM_THREADS=1: another
    intra-op thread count sums the float votes in another order."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _outputs(out):
    folder = osp.join(str(out), 'sequences', '08', 'predictions')
    return {
        name: open(osp.join(folder, name), 'rb').read()
        for name in sorted(os.listdir(folder)) if not name.startswith('.')
    }


def _temps(out):
    return [
        osp.join(d, f) for d, _, fs in os.walk(str(out)) for f in fs
        if f.endswith('.tmp')
    ]


def test_two_pseudo_label_runs_on_one_root(demo, tmp_path):
    ref = tmp_path / 'reference'  # a single run: the tool's main in-process
    with _one_thread():
        assert load_tool('make_pseudo_labels').main(_pseudo_args(demo,
                                                                 ref)) == 0
    expected = _outputs(ref)
    assert len(expected) == 6
    rounds = 3
    for r in range(rounds):
        out = tmp_path / f'round{r}'
        a = _tool(demo, out)
        time.sleep(0.5 * r)  # other start offsets each round
        b = _tool(demo, out)
        for p in (a, b):
            assert p.wait(300) == 0, p.stdout.read()[-3000:]
        assert _outputs(out) == expected, f'round {r}'
        assert not _temps(out)
        for name in expected:  # every file reads back as the scan's labels
            from sscp_plugin.datasets.transforms import LoadPseudoLabels
            frame = name.split('.')[0]
            scan = read_scan(layout.scan_path(demo, '08', frame))
            got = LoadPseudoLabels(source='label')(
                dict(
                    points=scan,
                    pseudo_label_path=layout.prediction_path(
                        str(out), '08', frame)))
            assert got['pts_semantic_mask'].shape == (len(scan), )


def test_a_live_writers_temp_survives_a_killed_runs_is_removed(demo, tmp_path):
    out = tmp_path / 'out'
    folder = osp.join(str(out), 'sequences', '08', 'predictions')
    os.makedirs(folder)
    temp = osp.join(folder, '.000000.label.0badf00d.tmp')
    open(temp, 'wb').write(b'partial')
    with OutputLock(str(out)) as lock:  # a live writer of this root
        lock.share()
        proc = _tool(demo, out)
        assert proc.wait(300) == 0, proc.stdout.read()
        assert osp.isfile(temp)  # not ours to remove: its writer is alive
    assert len(_outputs(out)) == 6
    proc = _tool(demo, out)  # nobody else writes: a killed run's leftover
    text = proc.stdout.read()
    assert proc.wait(300) == 0, text
    assert not osp.exists(temp) and 'removed 1 temp file' in text


def test_output_lock_protocol(tmp_path):
    with OutputLock(str(tmp_path)) as first:
        assert first.exclusive
        first.share()
        with OutputLock(str(tmp_path)) as second:
            assert not second.exclusive  # another writer is active
    with OutputLock(str(tmp_path)) as again:
        assert again.exclusive  # released on exit


# --------------------------------------------------------------- cache
def _cache_worker(frames, order, cache_root, barrier, queue):
    from tests.test_datasets.test_prior_cache import fresh, prior_cfgs
    try:
        from sscp_plugin.datasets.transforms import CachedPriors
        t = CachedPriors(
            transforms=prior_cfgs(), cache_root=cache_root, write=True)
        barrier.wait()
        bad = 0
        for i in order:
            got = t(dict(frames[i]))
            want = fresh(prior_cfgs(), frames[i])
            bad += not np.array_equal(got['prior'], want['prior'])
        queue.put(('ok', bad, dict(t.stats)))
    except BaseException as e:  # reported to the test, not swallowed
        queue.put(('error', repr(e), None))


def _cache_reader(cache_root, barrier, stop, queue):
    from sscp_plugin.fileio.prior_cache import read_cache_entry
    barrier.wait()
    reads = 0
    try:
        while not stop.is_set():
            for d, _, fs in os.walk(cache_root):
                for f in fs:
                    if f.endswith('.npz') and not f.startswith('.'):
                        read_cache_entry(osp.join(d, f))
                        reads += 1
        queue.put(('ok', reads, None))
    except BaseException as e:
        queue.put(('error', repr(e), None))


def test_three_writers_and_a_reader_share_one_priors_cache(tmp_path):
    from tests.test_datasets.test_prior_cache import make_frame
    frames = [
        make_frame(tmp_path / 'data', frame=f'{i:06d}', seed=i)
        for i in range(8)
    ]
    ctx = mp.get_context('fork')
    rounds, total = 3, 0
    for r in range(rounds):
        cache = str(tmp_path / f'cache{r}')
        orders = [list(range(8)), list(range(8)), list(range(8))[::-1]]
        barrier, stop, queue = ctx.Barrier(4), ctx.Event(), ctx.Queue()
        procs = [
            ctx.Process(
                target=_cache_worker, args=(frames, o, cache, barrier, queue))
            for o in orders
        ]
        reader = ctx.Process(
            target=_cache_reader, args=(cache, barrier, stop, queue))
        for p in procs + [reader]:
            p.start()
        results = [queue.get(timeout=300) for _ in procs]
        stop.set()
        results.append(queue.get(timeout=60))
        for p in procs + [reader]:
            p.join(60)
        assert all(kind == 'ok' for kind, _, _ in results), results
        assert all(bad == 0 for _, bad, _ in results[:3]), results
        written = sum(s.get('written', 0) for _, _, s in results[:3])
        assert not any(s.get('write_failed') for _, _, s in results[:3])
        assert written >= 8, results  # every entry written at least once
        total += len(procs) * len(frames)
        assert results[3][1] > 0  # the reader read entries meanwhile
    assert total == 72  # frame transforms run against a shared cache


# ---------------------------------------------------------- predictions
def _prediction_writer(path, pred, n, barrier, queue):
    from sscp_plugin.evaluation import write_ssc_prediction
    try:
        barrier.wait()
        for _ in range(n):
            write_ssc_prediction(path, pred, dims=pred.shape)
        queue.put('ok')
    except BaseException as e:
        queue.put(repr(e))


def test_two_processes_write_one_prediction_file(tmp_path):
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    pred = np.random.default_rng(0).integers(0, 20,
                                             (64, 64, 8)).astype(np.uint8)
    want = SEMANTIC_KITTI.train_to_raw(pred).astype(np.uint16).tobytes()
    path = str(tmp_path / 'sequences' / '08' / 'predictions' / '000000.label')
    ctx = mp.get_context('fork')
    barrier, queue = ctx.Barrier(2), ctx.Queue()
    n = 50
    procs = [
        ctx.Process(
            target=_prediction_writer, args=(path, pred, n, barrier, queue))
        for _ in range(2)
    ]
    for p in procs:
        p.start()
    reads = 0
    while any(p.is_alive() for p in procs):
        if osp.isfile(path):
            assert open(path, 'rb').read() == want  # never a partial file
            reads += 1
    assert [queue.get(timeout=60) for _ in procs] == ['ok', 'ok']
    assert open(path, 'rb').read() == want
    assert not _temps(tmp_path)
    assert reads > 0


# --------------------------------------------- trainings + precompute tool
@pytest.mark.slow
def test_two_trainings_and_precompute_share_one_cache(tmp_path, request,
                                                      capsys):
    """``tools/precompute_priors.py`` filling a cache while two
    ``tools/train.py`` runs read and write it (``prior.cache`` with
    ``write=True`` in the config the tool generates), two rounds: every
    process exits 0, and a rerun of the tool finds every entry valid (none
    stale or corrupt). The generating run and the reruns are the tool's
    main in-process; the concurrent ones are subprocesses."""
    from tests.helpers.tiny_demo import (make_demo, skip_unless_slow,
                                         tool_argv, tool_env,
                                         write_tiny_config)
    skip_unless_slow(request.config)
    root = make_demo(tmp_path / 'demo')
    tiny = write_tiny_config(tmp_path / 'tiny.py', root, max_epochs=1)
    env = tool_env(tmp_path)
    precompute = load_tool('precompute_priors').main

    def popen(*args):
        return start_script(tool_argv(*args), str(tmp_path), env)

    assert precompute([
        tiny, '--cache-dir',
        str(tmp_path / 'cache0'), '--out-config',
        str(tmp_path / 'cached.py'), '--no-progress', '--workers', '1'
    ]) == 0
    for r in range(2):
        cache = str(tmp_path / f'cache{r + 1}')
        text = open(tmp_path / 'cached.py').read()
        text = text.replace(f"cache=dict(root='{tmp_path / 'cache0'}')",
                            f"cache=dict(root='{cache}', write=True)")
        assert 'write=True' in text
        cfg = tmp_path / f'cached_write{r}.py'
        cfg.write_text(text)
        procs = [
            popen('train.py', str(cfg), '--work-dir',
                  str(tmp_path / f'work{r}_{i}')) for i in range(2)
        ]
        procs.append(
            popen('precompute_priors.py', tiny, '--cache-dir', cache,
                  '--no-progress'))
        for p in procs:
            out = p.communicate(timeout=600)[0]
            assert p.returncode == 0, out[-3000:]
        capsys.readouterr()
        assert precompute(
            [tiny, '--cache-dir', cache, '--no-progress', '--workers',
             '1']) == 0
        out = capsys.readouterr().out
        assert '0 written, 0 refreshed (stale/corrupt), 4 skipped (valid)' \
            in out, out
        assert not _temps(cache)


# ------------------------------------------------- ground-truth generator
GT_TOOL = osp.join(REPO, 'tools', 'make_ssc_labels.py')


def _gt_args(root, out):
    return [
        root, '--sequences', '00', '--stride', '1', '--window', '2', '--out',
        str(out), '--no-progress'
    ]


def _gt_tool(root, out):
    return start_script(
        [sys.executable, GT_TOOL] + _gt_args(root, out), env=ENV)


def _voxels(out):
    folder = osp.join(str(out), 'sequences', '00', 'voxels')
    return {
        name: open(osp.join(folder, name), 'rb').read()
        for name in sorted(os.listdir(folder)) if not name.startswith('.')
    }


@pytest.fixture(scope='module')
def gt_sequence(tmp_path_factory):
    from tests.test_ssc_labels.test_generator import write_sequence
    tmp = tmp_path_factory.mktemp('gt_concurrency')
    root = str(tmp / 'data')
    write_sequence(root, n=6, seed=3)
    ref = tmp / 'reference'  # a single run: the tool's main in-process
    assert load_tool('make_ssc_labels').main(_gt_args(root, ref)) == 0
    expected = _voxels(ref)
    assert len(expected) == 24  # 6 frames x 4 files
    return tmp, root, expected


def test_two_gt_generator_runs_on_one_tree(gt_sequence):
    tmp, root, expected = gt_sequence
    for r in range(2):
        out = tmp / f'round{r}'
        a = _gt_tool(root, out)
        time.sleep(0.7 * r)
        b = _gt_tool(root, out)
        for p in (a, b):
            assert p.wait(300) == 0, p.stdout.read()[-3000:]
        assert _voxels(out) == expected, f'round {r}'
        assert not _temps(out)


def test_gt_partial_frame_of_a_live_writer_is_completed(gt_sequence):
    """A frame with 2 of its 4 files: a live writer's (its lock is held) is
    computed and completed; a killed run's (no lock) is refused."""
    from sscp_plugin.fileio import WriterLock
    from sscp_plugin.ssc_labels.generator import GENERATOR_LOCK
    tmp, root, expected = gt_sequence
    for live in (True, False):
        out = tmp / f'partial_live{live}'
        folder = osp.join(str(out), 'sequences', '00', 'voxels')
        os.makedirs(folder)
        for name in ('000003.bin', '000003.label'):
            with open(osp.join(folder, name), 'wb') as f:
                f.write(expected[name])
        if live:
            with WriterLock(str(out), GENERATOR_LOCK) as lock:
                lock.share()
                proc = _gt_tool(root, out)
                assert proc.wait(300) == 0, proc.stdout.read()
            assert _voxels(out) == expected
        else:
            proc = _gt_tool(root, out)
            text = proc.stdout.read()
            assert proc.wait(300) == 2, text
            assert 'only some voxels/ files' in text
