"""``benchmarks/gpu_check.py`` without CUDA: the CPU fallback runs the same
code where it can and marks every CUDA row skipped, so the script a GPU
machine will run one day cannot rot unnoticed. The CPU smoke runs the
backbones and the training on a 32 x 32 x 32 cut-out of the grid (the full
grid is minutes a step on the CPU; the full-grid training of
``configs/ssasc_prior.py`` is ``test_ssasc_prior_two_iterations``);
:func:`test_cpu_smoke_cut_out_keeps_inputs_aligned` checks the cut-out."""
import importlib.util
import os.path as osp
import sys

import numpy as np
import pytest
import torch

from tests.helpers.tiny_demo import make_demo, skip_unless_slow
from tests.helpers.tool_server import run_script

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
SCRIPT = osp.join(REPO, 'benchmarks', 'gpu_check.py')
SMOKE = 'CPU smoke, 32x32x32 cut-out'


def _gpu_check():
    spec = importlib.util.spec_from_file_location('_gpu_check', SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_cpu_fallback_runs_every_section(tmp_path, pytestconfig):
    skip_unless_slow(pytestconfig)
    if torch.cuda.is_available():
        pytest.skip('a CUDA machine runs the real check')
    root = make_demo(tmp_path / 'demo')
    out = tmp_path / 'gpu_check.md'
    proc = run_script([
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
        assert status[f'{name} fwd+bwd, fp32 ({SMOKE})'] == \
            'ran; A100 comparison skipped', table
        assert status[f'{name} fwd+bwd, AMP fp16'] == 'skipped (no CUDA)'
    train = [r for r in rows if r.startswith('| training |')]
    assert len(train) == 1 and train[0].endswith('| ok |'), table
    assert f'batch 2 ({SMOKE})' in train[0], table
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
    proc = run_script([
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


def test_cpu_smoke_cut_out_keeps_inputs_aligned():
    """The CPU smoke's cut-out: ``--cpu-xy 256 256`` cuts nothing; the
    prior, the target and the points are cut to the same box, and the model
    grid of the box puts every kept point in the voxel it had in the full
    grid."""
    from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID as G
    from sscp_plugin.core.grid import VoxelGrid
    from sscp_plugin.structures import SSCDataSample
    gc = _gpu_check()
    assert gc.smoke_box((256, 256)) is None  # the full grid, uncut
    box = gc.smoke_box(gc.CPU_XY)
    assert box == ((0, 112, 0), (32, 32, 32))  # at the sensor, centred in y
    assert gc.box_name(box) == '32x32x32 cut-out'
    for bad in ((60, 64), (64, 512), (0, 64)):
        with pytest.raises(ValueError, match='--cpu-xy'):
            gc.smoke_box(bad)
    g = torch.Generator().manual_seed(0)
    prior = torch.randint(0, 21, G.dims, generator=g).to(torch.uint8)
    gt = torch.randint(0, 20, G.dims, generator=g).to(torch.uint8)
    # points at voxel centres (no rounding at the box faces), some outside
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 256, (20000, 3))
    idx[:, 2] %= 32
    xyz = np.asarray(G.min_bound) + (idx + 0.5) * G.voxel_size
    xyz[:100, 0] = -1.0  # behind the sensor
    points = torch.from_numpy(np.c_[xyz, rng.random(len(xyz))]).float()
    labels = torch.from_numpy(rng.integers(0, 20, len(xyz)))
    sample = SSCDataSample(metainfo=dict(z_offset=0))
    sample.gt_ssc = gt
    packed = dict(prior=prior, points=points, gt_pts_semantic_mask=labels)
    inputs, cut = gc.cut_out(packed, sample, box)
    assert torch.equal(inputs['prior'], prior[:32, 112:144])
    assert torch.equal(cut.gt_ssc, gt[:32, 112:144])
    assert sample.gt_ssc.shape == G.dims  # the input sample is left whole
    inside = (idx[:, 0] < 32) & (idx[:, 1] >= 112) & (idx[:, 1] < 144)
    inside[:100] = False
    assert 200 < inside.sum() < len(xyz) / 2
    assert torch.equal(inputs['points'], points[torch.from_numpy(inside)])
    assert torch.equal(inputs['gt_pts_semantic_mask'],
                       labels[torch.from_numpy(inside)])
    box_grid = VoxelGrid(**gc.box_grid(box))
    got, keep = box_grid.points_to_voxels(inputs['points'].numpy())
    assert keep.all()
    np.testing.assert_array_equal(got, idx[inside] - (0, 112, 0))
    with pytest.raises(RuntimeError, match='no point'):
        gc.cut_out(dict(prior=prior, points=points[:100]), sample, box)
