"""``benchmarks/gpu_check.py`` without CUDA: the CPU fallback runs the same
code where it can and marks every CUDA row skipped, so the script a GPU
machine will run one day cannot rot unnoticed."""
import os.path as osp
import subprocess
import sys

import pytest
import torch

from tests.helpers.tiny_demo import make_demo, skip_unless_slow

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
SCRIPT = osp.join(REPO, 'benchmarks', 'gpu_check.py')


@pytest.mark.slow
def test_cpu_fallback_runs_every_section(tmp_path, pytestconfig):
    skip_unless_slow(pytestconfig)
    if torch.cuda.is_available():
        pytest.skip('a CUDA machine runs the real check')
    root = make_demo(tmp_path / 'demo')
    out = tmp_path / 'gpu_check.md'
    proc = subprocess.run([
        sys.executable, SCRIPT, '--out',
        str(out), '--train-iters', '2', '--demo-root', root
    ],
                          capture_output=True,
                          text=True,
                          timeout=1200)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    table = out.read_text()
    rows = [r for r in table.splitlines() if r.startswith('| ')][1:]
    status = {r.split(' | ')[1]: r.split(' | ')[-1].rstrip(' |') for r in rows}
    assert not any('FAIL' in s for s in status.values()), table
    # the CPU side of every section ran and passed
    assert any(
        k.startswith('torch on cpu = numba') and v == 'ok'
        for k, v in status.items()), table
    for name in ('LMSCNet-SS', 'SemCity-AE', 'SSA-SC', 'JS3C-Net'):
        assert status[f'{name} fwd+bwd, fp32 (CPU smoke)'] == \
            'ran; A100 comparison skipped', table
        assert status[f'{name} fwd+bwd, AMP fp16'] == 'skipped (no CUDA)'
    train = [r for r in rows if r.startswith('| training |')]
    assert len(train) == 1 and train[0].endswith('| ok |'), table
    assert '2 iterations in' in train[0] and 'checkpoint written' in train[0]
    # every CUDA-only row says so
    for key in ('CUDA time per scan', 'SSA-SC logits, GPU vs CPU spconv',
                'JS3C-Net logits, GPU vs CPU spconv'):
        assert status[key] == 'skipped (no CUDA)', table


def test_a_failing_section_fails_the_script(tmp_path):
    """A broken section (here: a demo root without frames) becomes a FAIL
    row and exit status 1, not a crash that hides the other rows."""
    empty = tmp_path / 'empty'
    (empty / 'sequences').mkdir(parents=True)
    out = tmp_path / 'o.md'
    proc = subprocess.run([
        sys.executable, SCRIPT, '--skip', 'backbones', 'spconv', 'raycast',
        '--demo-root',
        str(empty), '--train-iters', '1', '--out',
        str(out)
    ],
                          capture_output=True,
                          text=True,
                          timeout=600)
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    table = out.read_text()
    assert '| training | section | FileNotFoundError' in table, table
