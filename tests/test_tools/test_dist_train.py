"""Multi-process training and evaluation on CPU (torchrun + gloo).

* ``test_torchrun_train_two_ranks`` (fast, toy model of toy_plugin.py): the
  literal ``torchrun --nproc_per_node 2 tools/train.py CFG --launcher
  pytorch`` trains on CPU; a probe hook on every rank shows that both ranks
  ran, that the DistributedSampler gave them disjoint halves of the data in
  every epoch, that DDP kept their parameters bit-identical (gloo
  all-reduce), and that rank 0's checkpoint holds those parameters; losses
  and val metrics are finite.
* ``test_slurm_launcher_on_cpu`` (fast, toy): two tasks started with
  SLURM's task variables (what ``srun`` sets) and ``--launcher slurm`` train
  together on CPU (gloo), checked the same way; the SLURM variables are
  translated like mmengine's own slurm init does.
* ``test_two_rank_demo_train_and_eval`` (slow): the same through
  ``tools/dist_train.sh`` with the real demo job (tiny_demo.py: LMSCNet-SS,
  priors, random crops); then the trained checkpoint is evaluated on 3
  full-grid val frames by tools/test.py (1 process) and tools/dist_test.sh
  (2 ranks; an odd count, so the sampler pads rank 1 with a copy of frame
  0): identical SSCMetric results, "over 3 samples", identical submission
  files, and the metric equals the sum of the 3 per-frame confusion
  matrices — counting frame 0 twice would have changed it.
"""
import math
import os
import os.path as osp
import subprocess
import sys

import numpy as np
import pytest
import torch

from tests.helpers.tiny_demo import (differing_tensors, final_metrics,
                                     free_port, load_checkpoint, make_demo,
                                     skip_unless_slow, tool, tool_env,
                                     write_tiny_config)
from tests.helpers.toy_plugin import TOOLS, write_toy_files

PROBE = '''
"""Test probe: what each rank trained on, and its final parameters."""
import os.path as osp

import torch
from mmengine.dist import get_rank, get_world_size
from mmengine.hooks import Hook

from sscp_plugin.datasets.transforms import RandomCropSSC
from sscp_plugin.registry import HOOKS, TRANSFORMS


@HOOKS.register_module(force=True)
class RankProbeHook(Hook):

    def before_run(self, runner):
        self.iters = []

    def after_train_iter(self, runner, batch_idx, data_batch=None,
                         outputs=None):
        tokens = [s.metainfo['token'] for s in data_batch['data_samples']]
        self.iters.append(dict(epoch=runner.epoch, tokens=tokens,
                               loss=float(outputs['loss'])))

    def after_train(self, runner):
        model = getattr(runner.model, 'module', runner.model)
        torch.save(dict(rank=get_rank(), world_size=get_world_size(),
                        iters=self.iters,
                        params={k: v.detach().clone()
                                for k, v in model.named_parameters()}),
                   osp.join(runner.work_dir, f'probe_rank{get_rank()}.pth'))


@TRANSFORMS.register_module(force=True)
class FixedCropSSC(RandomCropSSC):
    """RandomCropSSC's crop, always at ``start``."""

    def __init__(self, start, **kwargs):
        super().__init__(**kwargs)
        self.start = tuple(start)

    def _draw(self, dims, gt):
        return self.start
'''

PROBE_CFG = '''
_base_ = [{base!r}]
custom_imports = dict(imports={imports!r}, allow_failed_imports=False)
custom_hooks = [dict(type='RankProbeHook')]
'''


def write_probe_config(directory, base, imports, extra=''):
    with open(osp.join(directory, 'rank_probe.py'), 'w') as f:
        f.write(PROBE)
    path = osp.join(directory, 'probe_' + osp.basename(base))
    with open(path, 'w') as f:
        f.write(
            PROBE_CFG.format(base=base, imports=imports + ['rank_probe']) +
            extra)
    return path


def torchrun():
    exe = osp.join(osp.dirname(sys.executable), 'torchrun')
    return [exe] if osp.isfile(exe) else [
        sys.executable, '-m', 'torch.distributed.run'
    ]


def read_probes(work_dir, world_size=2):
    probes = [
        torch.load(
            osp.join(work_dir, f'probe_rank{r}.pth'), weights_only=False)
        for r in range(world_size)
    ]
    assert [p['rank'] for p in probes] == list(range(world_size))
    assert all(p['world_size'] == world_size for p in probes)
    return probes


def tokens_per_epoch(probe):
    out = {}
    for it in probe['iters']:
        out.setdefault(it['epoch'], []).extend(it['tokens'])
    return out


def check_ddp_probes(probes, all_tokens, epochs):
    """Every epoch, the ranks together saw every sample; DDP kept the
    parameters identical; the losses are finite."""
    for epoch in range(epochs):
        seen = [tokens_per_epoch(p)[epoch] for p in probes]
        assert len(seen[0]) == len(seen[1]) == math.ceil(len(all_tokens) / 2)
        assert set(seen[0]) | set(seen[1]) == set(all_tokens), seen
        assert len(set(seen[0]) & set(seen[1])) <= len(seen[0]) * 2 - len(
            all_tokens)  # only the sampler's padding repeats
    assert all(math.isfinite(it['loss']) for p in probes for it in p['iters'])
    assert differing_tensors(probes[0]['params'], probes[1]['params']) == []


def check_finite_metrics(out):
    metrics = final_metrics(out)
    for key in ('IoU', 'mIoU', 'Precision', 'Recall'):
        assert math.isfinite(float(metrics[key])), metrics
    return metrics


# --------------------------------------------------------------------------- #
def test_torchrun_train_two_ranks(tmp_path):
    toy_cfg = write_toy_files(tmp_path)
    cfg = write_probe_config(
        str(tmp_path),
        toy_cfg, ['sscp_plugin', 'toy_sscp_plugin'],
        extra='train_cfg = dict(max_epochs=2)\n')
    work_dir = tmp_path / 'work'
    cmd = torchrun() + [
        '--nproc_per_node', '2', '--master_addr', '127.0.0.1', '--master_port',
        str(free_port()),
        osp.join(TOOLS, 'train.py'), cfg, '--launcher', 'pytorch',
        '--work-dir',
        str(work_dir)
    ]
    proc = subprocess.run(
        cmd,
        cwd=str(tmp_path),
        env=tool_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    if not torch.cuda.is_available():
        assert 'distributed run on CPU with gloo (rank 0/2)' in out
    # 4 samples, batch 2, 2 ranks: one iteration per rank and epoch
    assert 'Epoch(train) [2][1/1]' in out and '[1][2/2]' not in out
    probes = read_probes(work_dir)
    tokens = [f'08/{5 * i:06d}' for i in range(4)]
    check_ddp_probes(probes, tokens, epochs=2)
    ckpt = load_checkpoint(work_dir / 'epoch_2.pth')['state_dict']
    assert differing_tensors({k: ckpt[k]
                              for k in probes[0]['params']},
                             probes[0]['params']) == []
    check_finite_metrics(out)


def _slurm_env(tmp_path, rank, port):
    env = tool_env(tmp_path)
    for key in ('RANK', 'WORLD_SIZE', 'LOCAL_RANK', 'LOCAL_WORLD_SIZE',
                'MASTER_ADDR', 'MASTER_PORT'):
        env.pop(key, None)
    env.update(
        SLURM_PROCID=str(rank),
        SLURM_NTASKS='2',
        SLURM_LOCALID=str(rank),
        SLURM_NODELIST='localhost',
        MASTER_ADDR='127.0.0.1',
        MASTER_PORT=str(port))
    return env


def test_slurm_launcher_on_cpu(tmp_path):
    if torch.cuda.is_available():
        pytest.skip('with CUDA, mmengine\'s own slurm init runs')
    toy_cfg = write_toy_files(tmp_path)
    cfg = write_probe_config(
        str(tmp_path), toy_cfg, ['sscp_plugin', 'toy_sscp_plugin'])
    work_dir = tmp_path / 'work'
    port = free_port()
    procs, logs = [], []
    for rank in range(2):  # what `srun --ntasks 2 python tools/train.py`
        logs.append(open(tmp_path / f'task{rank}.log', 'w+'))
        procs.append(
            subprocess.Popen([
                sys.executable,
                osp.join(TOOLS, 'train.py'), cfg, '--launcher', 'slurm',
                '--work-dir',
                str(work_dir)
            ],
                             cwd=str(tmp_path),
                             env=_slurm_env(tmp_path, rank, port),
                             stdout=logs[-1],
                             stderr=subprocess.STDOUT))
    rcs = []
    for proc in procs:
        try:
            rcs.append(proc.wait(timeout=300))
        except subprocess.TimeoutExpired:
            for p in procs:
                p.kill()
            raise
    outs = []
    for log in logs:
        log.seek(0)
        outs.append(log.read())
        log.close()
    assert rcs == [0, 0], outs[0][-3000:] + outs[1][-3000:]
    assert 'distributed run on CPU with gloo (rank 0/2)' in outs[0]
    assert 'Epoch(train) [1][1/1]' in outs[0]
    check_ddp_probes(
        read_probes(work_dir), [f'08/{5 * i:06d}' for i in range(4)], epochs=1)
    check_finite_metrics(outs[0])


def test_slurm_environment_translation(monkeypatch, tmp_path):
    from sscp_plugin.utils.setup_env import _slurm_to_torch_env
    for key in ('SLURM_PROCID', 'SLURM_NTASKS', 'SLURM_LOCALID',
                'SLURM_NODELIST', 'SLURM_JOB_NODELIST', 'MASTER_ADDR',
                'MASTER_PORT', 'RANK', 'WORLD_SIZE', 'LOCAL_RANK'):
        monkeypatch.setenv(key, '')  # restored (or removed) after the test
        monkeypatch.delenv(key)
    with pytest.raises(RuntimeError, match='SLURM_PROCID.*srun'):
        _slurm_to_torch_env()
    monkeypatch.setenv('SLURM_PROCID', '3')
    monkeypatch.setenv('SLURM_NTASKS', '8')
    monkeypatch.setenv('SLURM_LOCALID', '1')
    monkeypatch.setenv('SLURM_NODELIST', 'gpu[07-08]')
    monkeypatch.setenv('PATH', str(tmp_path))  # no scontrol here
    with pytest.raises(RuntimeError, match='set MASTER_ADDR'):
        _slurm_to_torch_env()
    monkeypatch.setenv('MASTER_ADDR', 'gpu07')
    _slurm_to_torch_env()
    assert (os.environ['RANK'], os.environ['WORLD_SIZE'],
            os.environ['LOCAL_RANK'], os.environ['MASTER_ADDR'],
            os.environ['MASTER_PORT']) == ('3', '8', '1', 'gpu07', '29500')
    # a fake scontrol provides the first host of the node list
    monkeypatch.delenv('MASTER_ADDR')
    fake = tmp_path / 'scontrol'
    fake.write_text('#!/bin/sh\nprintf "gpu07\\ngpu08\\n"\n')
    fake.chmod(0o755)
    _slurm_to_torch_env()
    assert os.environ['MASTER_ADDR'] == 'gpu07'


# --------------------------------------------------------------------------- #
# the test pipeline's box: x 0-12.8 m, y -6.4-6.4 m, the full height
CROP_START, CROP_SIZE = (0, 96, 0), (64, 64, 32)
CROPPED_TEST = f'''
test_dataloader = dict(dataset=dict(post_pipeline=[
    dict(type='FixedCropSSC', start={CROP_START!r}, crop_size={CROP_SIZE!r}),
    dict(type='PackSSCInputs', keys=('prior', ))]))
'''


def _frame_confusions(cfg_path, submission_dir):
    """Per-frame confusion matrices of the written predictions against the
    targets the test pipeline loads (LoadSSCTarget only, no model), in the
    box of the cropped test pipeline."""
    from mmengine.config import Config

    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.datasets.prior_stage import without_stage
    from sscp_plugin.evaluation.ssc_metric import ssc_confusion_matrix
    from sscp_plugin.fileio import read_voxel_labels
    from sscp_plugin.registry import DATASETS
    from sscp_plugin.utils import register_all_modules
    register_all_modules()
    ds_cfg = Config.fromfile(cfg_path).test_dataloader.dataset.to_dict()
    dataset = DATASETS.build(
        without_stage(ds_cfg, [dict(type='LoadSSCTarget')]))
    confs = {}
    for i in range(len(dataset)):
        info = dataset[i]
        seq, frame = info['token'].split('/')
        raw = read_voxel_labels(
            osp.join(submission_dir, 'sequences', seq, 'predictions',
                     f'{frame}.label'), CROP_SIZE)
        pred = SEMANTIC_KITTI.raw_to_ssc(raw)
        gt = info['gt_ssc'][tuple(
            slice(s, s + c) for s, c in zip(CROP_START, CROP_SIZE))]
        confs[info['token']] = ssc_confusion_matrix(pred, gt, 20, 255)
    return confs


def _percent(conf):
    from sscp_plugin.evaluation.ssc_metric import ssc_scores
    s = ssc_scores(conf)
    return dict(
        IoU=100 * s['iou_completion'],
        mIoU=100 * s['miou'],
        Precision=100 * s['precision'],
        Recall=100 * s['recall'])


@pytest.mark.slow
def test_two_rank_demo_train_and_eval(tmp_path, request):
    skip_unless_slow(request.config)
    root = make_demo(tmp_path / 'demo')
    tiny = write_tiny_config(
        tmp_path / 'tiny_dist.py', root, max_epochs=1, val_frames=3)
    cfg = write_probe_config(
        str(tmp_path),
        tiny, ['sscp_plugin'],
        extra='train_cfg = dict(val_begin=100)\n' + CROPPED_TEST)
    work_dir = tmp_path / 'work'
    out = tool(['dist_train.sh', cfg, '2', '--work-dir',
                str(work_dir)],
               tmp_path,
               env=dict(PORT=str(free_port())))
    if not torch.cuda.is_available():
        assert 'distributed run on CPU with gloo (rank 0/2)' in out
    assert 'Epoch(train) [1][2/2]' in out  # 3 frames -> 2 per rank
    probes = read_probes(work_dir)
    check_ddp_probes(probes, [f'00/{5 * i:06d}' for i in range(3)], epochs=1)
    ckpt = work_dir / 'epoch_1.pth'

    sub1, sub2 = tmp_path / 'sub_single', tmp_path / 'sub_dist'
    single = tool([
        'test.py', cfg,
        str(ckpt), '--work-dir',
        str(tmp_path / 't1'), '--submission-dir',
        str(sub1)
    ], tmp_path)
    dist = tool([
        'dist_test.sh', cfg,
        str(ckpt), '2', '--work-dir',
        str(tmp_path / 't2'), '--submission-dir',
        str(sub2)
    ],
                tmp_path,
                env=dict(PORT=str(free_port())))
    assert 'SSC results over 3 samples' in single
    assert 'SSC results over 3 samples' in dist
    metrics = check_finite_metrics(single)
    assert final_metrics(dist) == metrics

    tokens = [f'08/{5 * i:06d}' for i in range(3)]
    for tok in tokens:
        seq, frame = tok.split('/')
        rel = osp.join('sequences', seq, 'predictions', f'{frame}.label')
        assert (sub1 / rel).read_bytes() == (sub2 / rel).read_bytes(), tok
    assert sorted(os.listdir(sub2 / 'sequences' / '08' / 'predictions')) == \
        [f'{5 * i:06d}.label' for i in range(3)]

    confs = _frame_confusions(tiny, str(sub1))
    assert sorted(confs) == tokens
    total = np.sum([confs[t] for t in tokens], axis=0)
    expected = _percent(total)
    for key, value in expected.items():
        assert float(metrics[key]) == pytest.approx(value, abs=1e-4), key
    doubled = _percent(total + confs[tokens[0]])  # frame 0 counted twice
    assert max(abs(doubled[k] - expected[k]) for k in expected) > 1e-3
