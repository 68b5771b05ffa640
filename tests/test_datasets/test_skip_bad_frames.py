"""``skip_bad_frames``: a corrupt frame in the middle of an epoch.

Default: the error names the file and stops the run. Opted in (training
only): the frame is skipped with a warning naming it, another frame is
drawn, and ``SkippedFramesHook`` logs the count at the end of the epoch.
"""
import os.path as osp
import shutil

import numpy as np
import pytest

from sscp_plugin.datasets import SemanticKittiSSCDataset
from sscp_plugin.fileio import SSCDataError, layout
from tests.helpers.tiny_demo import (make_demo, skip_unless_slow, tool_argv,
                                     tool_env, write_tiny_config)
from tests.helpers.tool_server import run_script

PIPE = [dict(type='LoadLidarScan'), dict(type='LoadSSCTarget')]


@pytest.fixture(scope='module')
def broken(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('skip_bad')
    root = make_demo(tmp / 'demo')
    broken = str(tmp / 'broken')
    shutil.copytree(root, broken)
    scan = layout.scan_path(broken, '00', '000005')  # the 2nd of 3 frames
    with open(scan, 'r+b') as f:
        f.truncate(1019)  # not a multiple of 16 bytes
    return tmp, broken, scan


def _expected_skips(seed, bad=1, n=3):
    """Skips of ``ds[bad]`` under ``np.random.seed(seed)``: mmengine's
    refetch draws ``np.random.randint(0, n)`` until a good frame."""
    np.random.seed(seed)
    skips = 1
    while np.random.randint(0, n) == bad:
        skips += 1
    return skips


def _get(ds, idx, seed):
    np.random.seed(seed)
    return ds[idx]


def _dataset(root, **kw):
    return SemanticKittiSSCDataset(
        data_root=root, sequences=['00'], pipeline=PIPE, **kw)


def test_default_raises_naming_the_file(broken):
    _, root, scan = broken
    ds = _dataset(root)
    with pytest.raises(SSCDataError, match='000005.bin'):
        ds[1]


def test_skip_draws_another_frame_and_counts(broken, monkeypatch):
    from sscp_plugin.datasets import semantickitti_ssc
    seen = []
    monkeypatch.setattr(semantickitti_ssc, 'print_log',
                        lambda msg, *a, **k: seen.append(str(msg)))
    _, root, scan = broken
    ds = _dataset(root, skip_bad_frames=True)
    out = _get(ds, 1, seed=0)
    assert out['token'] in ('00/000000', '00/000010')
    first = _expected_skips(0)
    assert ds.skipped_frames.value == first
    text = '\n'.join(seen)
    assert '00/000005' in text and '000005.bin' in text
    _get(ds, 1, seed=1)
    assert ds.skipped_frames.value == first + _expected_skips(1)


def test_validation_never_skips(broken):
    _, root, _ = broken
    ds = _dataset(root, skip_bad_frames=True, test_mode=True)
    with pytest.raises(SSCDataError, match='000005.bin'):
        ds[1]


def test_a_pickled_copy_starts_its_own_count(broken):
    import pickle
    _, root, _ = broken
    ds = _dataset(root, skip_bad_frames=True)
    _get(ds, 1, seed=0)
    copy = pickle.loads(pickle.dumps(ds))
    _get(copy, 1, seed=1)
    assert ds.skipped_frames.value == _expected_skips(0)
    assert copy.skipped_frames.value == _expected_skips(1)


@pytest.mark.slow
def test_training_goes_on_and_reports_the_count(broken, request):
    skip_unless_slow(request.config)
    tmp, root, _ = broken
    cfg = write_tiny_config(
        tmp / 'tiny_skip.py',
        root,
        max_epochs=2,
        extra="train_dataloader['dataset']['skip_bad_frames'] = True\n")
    # the demo generator must not rebuild the damaged tree
    text = open(cfg).read().replace('demo_data = dict(', 'demo_data = None\n'
                                    '_unused = dict(')
    open(cfg, 'w').write(text)
    proc = run_script(
        tool_argv('train.py', cfg, '--work-dir', str(tmp / 'work')),
        cwd=str(tmp),
        env=tool_env(tmp),
        capture_output=True,
        text=True,
        timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-3000:]
    assert 'frame 00/000005 skipped' in out
    # each epoch meets the bad frame: its skips are reported per epoch
    import re
    counts = re.findall(r'(\d+) bad frame\(s\) skipped in epoch (\d+)', out)
    assert [e for _, e in counts] == ['1', '2'], out[-3000:]
    assert all(int(n) >= 1 for n, _ in counts)
    assert osp.isfile(tmp / 'work' / 'epoch_2.pth')
