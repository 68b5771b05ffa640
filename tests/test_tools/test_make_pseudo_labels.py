"""tools/make_pseudo_labels.py: WaffleIron pseudo-labels inside the plugin.

On a tiny generated demo tree (3 frames of sequence 08, 64 x 256 rays) with
``configs/waffleiron/waffleiron-tiny_demo.py`` and random weights
(``--checkpoint none``), and on 2 frames of the real sample: the outputs
are read back by ``LoadPseudoLabels`` (``'label'`` and ``'probs'``) and
scored by ``evaluate_point_predictions``; resume, ``--overwrite``, the
settings manifest, checkpoint layouts, data errors, the rank split, and a
run SIGKILLed after its first file that leaves no partial file and
completes on a rerun. Most runs call the tool's ``main`` in-process (a
fresh interpreter costs ~5 s of imports); the killed run is forked from
the tool server, the torchrun run is a subprocess.
"""
import contextlib
import importlib.util
import os
import os.path as osp
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from sscp_plugin.apis.pseudo_label_job import (list_scan_frames,
                                               make_pseudo_labels)
from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.datasets.transforms import LoadPseudoLabels
from sscp_plugin.evaluation.point_metric import evaluate_point_predictions
from sscp_plugin.fileio import layout, read_scan
from sscp_plugin.models import WaffleIronSegmentor
from sscp_plugin.models.waffleiron import load_segmentor_checkpoint
from sscp_plugin.registry import MODELS, build_in_scope
from tests._switches import slow_requested
from tests.helpers.tiny_demo import free_port
from tests.helpers.tool_server import start_script

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOL = osp.join(REPO, 'tools', 'make_pseudo_labels.py')
TINY_CFG = osp.join(REPO, 'configs', 'waffleiron', 'waffleiron-tiny_demo.py')
FRAMES = ['000000', '000005', '000010']
_LABEL = re.compile(r'^\d{6}\.label$')


@pytest.fixture(scope='module')
def tool():
    spec = importlib.util.spec_from_file_location('sscp_tools_make_pseudo',
                                                  TOOL)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    root = str(tmp_path_factory.mktemp('wi_pseudo') / 'demo')
    ensure_demo_data(
        root, sequences={'08': 3}, azimuth_steps=256, progress=False)
    return root


def _tiny_model():
    from mmengine.config import Config
    torch.manual_seed(0)
    return build_in_scope(MODELS, Config.fromfile(TINY_CFG).model)


def _args(root, out, *extra):
    return [
        TINY_CFG, '--checkpoint', 'none', '--data-root', root, '--sequences',
        '08', '--out',
        str(out), '--no-progress', *extra
    ]


def _label_path(out, frame, seq='08'):
    return layout.prediction_path(str(out), seq, frame)


def _probs_path(out, frame, seq='08'):
    return osp.join(
        str(out), layout.PROBS_PATTERN.format(seq=seq, frame=frame))


def _read_back(root, out, frame, source, seq='08'):
    """``LoadPseudoLabels(source)`` on the tool's file of one frame."""
    scan = read_scan(layout.scan_path(root, seq, frame))
    path = _label_path(out, frame, seq) if source == 'label' else \
        _probs_path(out, frame, seq)
    return LoadPseudoLabels(source=source)(
        dict(points=scan, pseudo_label_path=path))


def _summary(text):
    m = re.search(
        r'(\d+) frame\(s\) written, (\d+) complete and skipped, (\d+) '
        r'incomplete rewritten', text)
    assert m, text
    return tuple(int(v) for v in m.groups())


def _bytes(out, frames=FRAMES, probs=False):
    files = [_label_path(out, f) for f in frames]
    files += [_probs_path(out, f) for f in frames] if probs else []
    return {p: open(p, 'rb').read() for p in files}


def _assert_same_outputs(a, b, probs=False):
    """Byte-equal outputs of two roots (names the files that differ; a
    plain list comparison makes pytest diff megabytes for minutes)."""
    got, want = _bytes(a, probs=probs), _bytes(b, probs=probs)
    differ = [
        osp.relpath(pa, a) for (pa, x), y in zip(got.items(), want.values())
        if x != y
    ]
    assert not differ, f'{a} and {b} differ in {differ}'


@contextlib.contextmanager
def _torch_threads(n):
    """In-process runs with the thread count of the tool's subprocesses
    (OMP_NUM_THREADS=1): another count sums the float votes in another
    order, and the scores differ in the last bits."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


# --------------------------------------------------------------------------- #
def test_demo_end_to_end_tta_probs(tool, demo, tmp_path, capsys):
    out = tmp_path / 'preds'
    rc = tool.main(_args(demo, out, '--tta', '2', '--seed', '3', '--probs'))
    text = capsys.readouterr()
    assert rc == 0, text.err
    assert _summary(text.out) == (3, 0, 0)
    assert 'random weights' in text.err
    inv = set(SEMANTIC_KITTI.learning_map_inv.values()) - {0}
    for frame in FRAMES:
        raw = np.fromfile(_label_path(out, frame), dtype=np.uint32)
        assert set(np.unique(raw)) <= inv  # raw ids of classes 1..19
        lab = _read_back(demo, out, frame, 'label')['pts_semantic_mask']
        assert lab.min() >= 1 and lab.max() <= 19
        # the scores: argmax + 1 is the .label, rows sum to the 2 votes
        res = _read_back(demo, out, frame, 'probs')
        np.testing.assert_array_equal(res['pts_semantic_mask'], lab)
        np.testing.assert_allclose(
            res['pts_semantic_prob'].sum(1), 2.0, rtol=1e-5)
    # the printed point mIoU is evaluate_point_predictions' on the tree
    ev = evaluate_point_predictions(demo, str(out), ['08'], progress=False)
    assert ev.num_frames == 3
    line = next(ln for ln in text.out.splitlines() if ln.startswith('| mIoU '))
    assert float(line.split('|')[2]) == pytest.approx(
        ev.metrics['mIoU'], abs=0.006)
    assert '3 frames with GT labels and predictions' in text.out
    # same seed, new root: identical files; another seed: other scores
    same, other = tmp_path / 'same', tmp_path / 'other'
    assert tool.main(
        _args(demo, same, '--tta', '2', '--seed', '3', '--probs')) == 0
    assert tool.main(
        _args(demo, other, '--tta', '2', '--seed', '4', '--probs')) == 0
    capsys.readouterr()
    ref = _bytes(out, probs=True)
    assert list(_bytes(same, probs=True).values()) == list(ref.values())
    assert list(_bytes(other, probs=True).values()) != list(ref.values())


def test_resume_overwrite_and_manifest(tool, demo, tmp_path, capsys):
    out = tmp_path / 'preds'
    assert tool.main(_args(demo, out, '--no-eval')) == 0
    assert _summary(capsys.readouterr().out) == (3, 0, 0)
    first = _bytes(out)
    stamps = {p: os.stat(p).st_mtime_ns for p in first}
    # a rerun skips every complete frame and leaves the files alone
    assert tool.main(_args(demo, out, '--no-eval')) == 0
    assert _summary(capsys.readouterr().out) == (0, 3, 0)
    assert {p: os.stat(p).st_mtime_ns for p in first} == stamps
    # a foreign / short file is not "complete": recomputed
    with open(_label_path(out, '000005'), 'r+b') as f:
        f.truncate(40)
    assert tool.main(_args(demo, out, '--no-eval')) == 0
    assert _summary(capsys.readouterr().out) == (1, 2, 1)
    assert _bytes(out) == first
    # --probs later: the scores are missing, so all frames are redone
    assert tool.main(_args(demo, out, '--no-eval', '--probs')) == 0
    assert _summary(capsys.readouterr().out) == (3, 0, 3)
    # --overwrite rewrites everything (deterministic: same bytes)
    assert tool.main(_args(demo, out, '--no-eval', '--overwrite')) == 0
    assert _summary(capsys.readouterr().out) == (3, 0, 0)
    assert _bytes(out) == first
    assert all(os.stat(p).st_mtime_ns != stamps[p] for p in first)
    # other settings into the same root are refused (exit 2, one line)
    assert tool.main(_args(demo, out, '--no-eval', '--tta', '2')) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and 'random weights' in err[0]
    assert err[1].startswith('make_pseudo_labels: ')
    assert 'make_pseudo_labels.json' in err[1] and 'num_votes: 1 -> 2' in \
        err[1]
    assert tool.main(
        _args(demo, out, '--no-eval', '--tta', '2', '--overwrite')) == 0
    assert _summary(capsys.readouterr().out) == (3, 0, 0)


def test_checkpoint_layouts(tool, demo, tmp_path, capsys):
    from mmengine.logging import HistoryBuffer
    trained = _tiny_model()
    sd = trained.state_dict()
    official = tmp_path / 'ckpt_last.pth'
    torch.save(
        dict(
            epoch=44,
            net={
                f'module.{k}': v
                for k, v in sd.items()
            },
            optim=None,
            best_miou=np.float64(0.7)), official)
    ours = tmp_path / 'epoch_1.pth'
    torch.save(dict(meta=dict(epoch=1), state_dict=sd), ours)
    bare = tmp_path / 'bare.pth'
    torch.save(sd, bare)
    for path, kind in ((official, 'official'), (ours, 'mmengine'),
                       (bare, 'state_dict')):
        torch.manual_seed(1)  # other random weights before the load
        model = WaffleIronSegmentor(**_tiny_kwargs())
        assert load_segmentor_checkpoint(model, str(path)) == kind
        for k, v in model.state_dict().items():
            assert torch.equal(v, sd[k]), (path, k)
    # a Runner checkpoint with non-weight objects needs trust
    runner = tmp_path / 'runner.pth'
    torch.save(
        dict(state_dict=sd, message_hub=dict(log=HistoryBuffer())), runner)
    with pytest.raises(ValueError, match='--trust-checkpoint'):
        load_segmentor_checkpoint(_tiny_model(), str(runner))
    assert load_segmentor_checkpoint(
        _tiny_model(), str(runner), trust=True) == 'mmengine'
    # the tool with the official file; errors name the file (exit 2)
    out = tmp_path / 'preds'
    args = _args(demo, out, '--no-eval', '--max-frames', '1')
    args[args.index('none')] = str(official)
    assert tool.main(args) == 0
    text = capsys.readouterr().out
    assert 'checkpoint official' in text and _summary(text) == (1, 0, 0)
    junk = tmp_path / 'junk.pth'
    torch.save(dict(foo=1), junk)
    big = osp.join(REPO, 'configs', 'waffleiron',
                   'waffleiron-48-256_semantickitti.py')
    for ckpt, cfg, what in ((junk, TINY_CFG, 'not a WaffleIron checkpoint'),
                            (official, big, 'shape mismatches'),
                            (tmp_path / 'missing.pth', TINY_CFG, 'not found')):
        args[0], args[args.index('--checkpoint') + 1] = cfg, str(ckpt)
        assert tool.main(args) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f'make_pseudo_labels: {ckpt}')
        assert what in err and '\n' not in err


def _tiny_kwargs():
    from mmengine.config import Config
    cfg = dict(Config.fromfile(TINY_CFG).model)
    cfg.pop('type')
    return cfg


def test_data_errors(tool, demo, tmp_path, capsys):
    root = tmp_path / 'tree'
    shutil.copytree(demo, root)
    bad = layout.scan_path(str(root), '08', '000005')
    with open(bad, 'r+b') as f:
        f.truncate(16 * 100 + 3)
    out = tmp_path / 'preds'
    assert tool.main(_args(str(root), out)) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f'make_pseudo_labels: {bad}: scan size')
    # frame 000000 before it is complete; no stray files
    assert sorted(os.listdir(osp.dirname(_label_path(out, '000000')))) == \
        ['000000.label']
    # a scan too small for the neighbourhoods names its file
    with open(bad, 'wb') as f:
        f.write(np.zeros((5, 4), np.float32).tobytes())
    assert tool.main(_args(str(root), out)) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f'make_pseudo_labels: {bad}: ')
    # no scan in the selection
    args = _args(str(root), out)
    args[args.index('--sequences') + 1] = '03'
    assert tool.main(args) == 2
    assert 'no scan' in capsys.readouterr().err


def test_rank_split_equals_one_process(demo, tmp_path):
    model = _tiny_model().fold_norms()
    frames = list_scan_frames(demo, ['08'])
    assert frames == [('08', f) for f in FRAMES]
    one, two = tmp_path / 'one', tmp_path / 'two'
    make_pseudo_labels(
        model, demo, str(one), frames, num_votes=2, seed=5, progress=False)
    parts = [
        make_pseudo_labels(
            model,
            demo,
            str(two),
            frames,
            num_votes=2,
            seed=5,
            rank=r,
            world_size=2,
            progress=False) for r in (0, 1)
    ]
    assert [p.written for p in parts] == [frames[0::2], frames[1::2]]
    # per-frame seeds: the votes do not depend on the split
    assert list(_bytes(two).values()) == list(_bytes(one).values())


def test_launcher_pytorch_single_process(tool, demo, tmp_path, capsys,
                                         monkeypatch):
    import torch.distributed as dist
    for k, v in dict(
            RANK='0',
            WORLD_SIZE='1',
            LOCAL_RANK='0',
            MASTER_ADDR='127.0.0.1',
            MASTER_PORT=str(free_port())).items():
        monkeypatch.setenv(k, v)
    out = tmp_path / 'preds'
    assert tool.main(_args(demo, out, '--launcher', 'pytorch')) == 0
    assert _summary(capsys.readouterr().out) == (3, 0, 0)
    assert not dist.is_initialized()  # the tool's group is gone again


def test_sigkill_leaves_no_partial_file_and_rerun_completes(
        tool, demo, tmp_path, capsys):
    out = tmp_path / 'preds'
    folder = osp.dirname(_label_path(out, '000000'))
    env = dict(os.environ, OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')
    env['PYTHONPATH'] = os.pathsep.join(
        [REPO] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    # 8 votes per frame: ~1 s per frame, the kill lands before the end
    proc = start_script(
        [sys.executable, TOOL] + _args(demo, out, '--tta', '8', '--probs'),
        env=env)
    try:
        deadline = time.monotonic() + 240
        while not (osp.isdir(folder)
                   and any(_LABEL.match(n) for n in os.listdir(folder))):
            assert proc.poll() is None, proc.stdout.read()[-3000:]
            assert time.monotonic() < deadline, 'no output file in time'
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        rc = proc.wait(timeout=60)
    assert rc == -signal.SIGKILL, 'the run ended before the kill'
    done = [n for n in os.listdir(folder) if _LABEL.match(n)]
    assert 1 <= len(done) < 3
    for name in done:  # whatever exists is complete
        frame = name[:6]
        n = len(read_scan(layout.scan_path(demo, '08', frame)))
        assert os.path.getsize(_label_path(out, frame)) == 4 * n
        assert np.load(_probs_path(out, frame)).shape == (n, 19)
    # the rerun does the rest, and equals an uninterrupted run
    with _torch_threads(1):
        assert tool.main(
            _args(demo, out, '--tta', '8', '--probs', '--no-eval')) == 0
    written, skipped, _ = _summary(capsys.readouterr().out)
    assert written + skipped == 3 and skipped >= len(done)
    for sub in ('predictions', 'probs'):
        names = sorted(os.listdir(osp.join(out, 'sequences', '08', sub)))
        assert names == [
            f + ('.label' if sub == 'predictions' else '.npy') for f in FRAMES
        ]  # no temp file left
    ref = tmp_path / 'ref'
    model = _tiny_model().fold_norms()
    with _torch_threads(1):
        make_pseudo_labels(
            model,
            demo,
            str(ref),
            list_scan_frames(demo, ['08']),
            num_votes=8,
            seed=0,
            probs=True,
            progress=False)
    _assert_same_outputs(out, ref, probs=True)


def test_real_sample_two_frames(tool, real_root, tmp_path, capsys):
    out = tmp_path / 'preds'
    args = [
        TINY_CFG, '--checkpoint', 'none', '--data-root', real_root,
        '--sequences', '00', '--frames', 'ssc', '--out',
        str(out), '--probs', '--no-progress'
    ]
    assert tool.main(args) == 0
    text = capsys.readouterr().out
    assert _summary(text) == (2, 0, 0)  # 000000 and 000005 have voxels
    assert '2 frames with GT labels and predictions' in text
    for frame in ('000000', '000005'):
        lab = _read_back(real_root, out, frame, 'label', seq='00')
        prob = _read_back(real_root, out, frame, 'probs', seq='00')
        assert len(lab['pts_semantic_mask']) == len(lab['points']) > 100000
        np.testing.assert_array_equal(prob['pts_semantic_mask'],
                                      lab['pts_semantic_mask'])
    ev = evaluate_point_predictions(
        real_root, str(out), ['00'], allow_missing=True, progress=False)
    assert ev.num_frames == 2 and len(ev.missing) == 8
    assert 0.0 <= ev.metrics['mIoU'] <= 100.0


@pytest.mark.slow
def test_torchrun_two_ranks_equal_one_process(demo, tmp_path, request):
    if not slow_requested(request.config):
        pytest.skip('two fresh interpreters under torchrun (~15 s); run '
                    'with -m slow or SSCP_RUN_SLOW=1')
    exe = osp.join(osp.dirname(sys.executable), 'torchrun')
    runner = [exe] if osp.isfile(exe) else [
        sys.executable, '-m', 'torch.distributed.run'
    ]
    env = dict(os.environ, OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')
    env.pop('LOCAL_RANK', None)
    env['PYTHONPATH'] = os.pathsep.join(
        [REPO] + ([env['PYTHONPATH']] if env.get('PYTHONPATH') else []))
    two = tmp_path / 'two'
    proc = subprocess.run(
        runner + [
            '--nproc_per_node', '2', '--master_addr', '127.0.0.1',
            '--master_port',
            str(free_port()), TOOL
        ] + _args(demo, two, '--tta', '2', '--launcher', 'pytorch'),
        env=env,
        capture_output=True,
        text=True,
        timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert _summary(proc.stdout) == (3, 0, 0)  # summed over the ranks
    assert proc.stdout.count('Point-level results') == 1  # rank 0 only
    one = tmp_path / 'one'
    with _torch_threads(1):
        make_pseudo_labels(
            _tiny_model().fold_norms(),
            demo,
            str(one),
            list_scan_frames(demo, ['08']),
            num_votes=2,
            seed=0,
            progress=False)
    _assert_same_outputs(two, one)
