"""Kill and resume: a real demo training (tools/train.py on a tiny version of
configs/demo/lmscnet-ss_prior_demo.py, see tiny_demo.py) that is SIGKILLed
after a checkpoint and resumed with ``--resume`` ends with exactly the
weights, optimizer state, losses and val metrics of an uninterrupted run.

What makes this hold (CPU): a fixed ``randomness.seed``; the same intra-op
thread count for both runs; mmengine restores the epoch, iteration,
optimizer, schedulers and the DefaultSampler's per-epoch shuffle
(seed + epoch); and :class:`sscp_plugin.engine.EpochSeedHook` (added by
tools/train.py) reseeds ``random``/``np.random``/torch at every epoch start,
so RandomFlipSSC/RandomCropSSC draw the same flips and crops in a resumed
epoch as in the uninterrupted one. Without the hook the resumed epochs
restart the global ``np.random`` stream from the Runner's seed and the
weights differ. mmengine resumes at the epoch boundary of the last
checkpoint, so a kill in the middle of an epoch simply redoes that epoch.

The three runs take ~45 s on 2 shared cores, so the test is gated like the
other long runs (``SSCP_RUN_SLOW=1`` or ``-m slow``).
"""
import os
import signal
import subprocess
import time

import pytest

from tests.helpers.tiny_demo import (differing_tensors, final_metrics,
                                     load_checkpoint, make_demo,
                                     skip_unless_slow, tool, tool_argv,
                                     tool_env, train_losses, write_tiny_config)

MAX_EPOCHS = 3


def _wait_for_checkpoint(proc, work_dir, log_path, timeout=600):
    """Poll until the run has *finished* writing a checkpoint: mmengine
    writes ``last_checkpoint`` (the resume pointer) after the .pth file."""
    pointer = work_dir / 'last_checkpoint'
    deadline = time.monotonic() + timeout
    while not pointer.is_file() or not pointer.read_text().strip():
        if proc.poll() is not None:
            pytest.fail(f'training exited (rc {proc.returncode}) before its '
                        'first checkpoint:\n' + log_path.read_text()[-4000:])
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail('no checkpoint within the timeout')
        time.sleep(0.02)


@pytest.mark.slow
def test_sigkill_then_resume_equals_uninterrupted_run(tmp_path, request):
    skip_unless_slow(request.config)
    root = make_demo(tmp_path / 'demo')
    cfg = write_tiny_config(
        tmp_path / 'tiny_resume.py', root, max_epochs=MAX_EPOCHS)

    # A: uninterrupted
    wa = tmp_path / 'run_a'
    out_a = tool(['train.py', cfg, '--work-dir', str(wa)], tmp_path)
    assert f'Epoch(train) [{MAX_EPOCHS}][3/3]' in out_a

    # B: killed with SIGKILL right after its first complete checkpoint
    wb = tmp_path / 'run_b'
    log_path = tmp_path / 'run_b_killed.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            tool_argv('train.py', cfg, '--work-dir', str(wb)),
            cwd=str(tmp_path),
            env=tool_env(tmp_path),
            stdout=log,
            stderr=subprocess.STDOUT)
        try:
            _wait_for_checkpoint(proc, wb, log_path)
            os.kill(proc.pid, signal.SIGKILL)
        finally:
            rc = proc.wait(timeout=120)
    assert rc == -signal.SIGKILL, (
        f'the run was not killed (rc {rc}): it finished before the kill '
        'landed?\n' + log_path.read_text()[-3000:])
    saved = os.path.basename((wb / 'last_checkpoint').read_text().strip())
    resumed_epoch = int(saved[len('epoch_'):-len('.pth')])
    assert 1 <= resumed_epoch < MAX_EPOCHS, saved
    assert not (wb / f'epoch_{MAX_EPOCHS}.pth').exists()

    # B resumed from the latest checkpoint of its work dir
    out_b = tool(['train.py', cfg, '--work-dir',
                  str(wb), '--resume'], tmp_path)
    assert f'resumed epoch: {resumed_epoch}, iter: {3 * resumed_epoch}' \
        in out_b
    losses_a, losses_b = train_losses(out_a), train_losses(out_b)
    assert not any(k.startswith('[1]') for k in losses_b)  # not retrained
    assert losses_b and all(losses_b[k] == losses_a[k]
                            for k in losses_b), (losses_a, losses_b)

    ckpt_a = load_checkpoint(wa / f'epoch_{MAX_EPOCHS}.pth')
    ckpt_b = load_checkpoint(wb / f'epoch_{MAX_EPOCHS}.pth')
    assert len(ckpt_a['state_dict']) > 50
    assert differing_tensors(ckpt_a['state_dict'], ckpt_b['state_dict']) \
        == []
    state_a = ckpt_a['optimizer']['state']
    state_b = ckpt_b['optimizer']['state']
    assert sorted(state_a) == sorted(state_b)
    for key in state_a:
        assert differing_tensors(state_a[key], state_b[key]) == [], key
    assert ckpt_b['meta']['epoch'] == MAX_EPOCHS
    assert ckpt_a['meta']['iter'] == ckpt_b['meta']['iter'] == 3 * MAX_EPOCHS

    metrics_a, metrics_b = final_metrics(out_a), final_metrics(out_b)
    assert {'IoU', 'mIoU', 'Precision', 'Recall'} <= set(metrics_a)
    assert metrics_b == metrics_a
