"""Toy SSC model/dataset plugin and config used by the tools tests."""
import importlib.util
import os
import os.path as osp
import sys

from tests.helpers.tool_server import run_script

TOY_PLUGIN = '''
"""Toy SSC model and dataset registered in the sscp scope (test only)."""
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from mmengine.model import BaseModel
from torch.utils.data import Dataset

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.registry import DATASETS, MODELS
from sscp_plugin.structures import SSCDataSample

DIMS = (8, 8, 4)


@DATASETS.register_module(force=True)
class ToySSCDataset(Dataset):
    metainfo = SEMANTIC_KITTI.metainfo()

    def __init__(self, num=4, sequence='08', with_gt=True, seed=0):
        self.num, self.sequence = num, sequence
        self.with_gt, self.seed = with_gt, seed

    def __len__(self):
        return self.num

    def __getitem__(self, i):
        rng = np.random.default_rng(self.seed + i)
        gt = rng.integers(0, 20, DIMS).astype(np.uint8)
        gt[rng.random(DIMS) < 0.5] = 0
        gt[rng.random(DIMS) < 0.1] = 255
        sample = SSCDataSample(metainfo=dict(
            sequence=self.sequence, frame_id=f'{5 * i:06d}',
            token=f'{self.sequence}/{5 * i:06d}'))
        if self.with_gt:
            sample.gt_ssc = torch.from_numpy(gt)
        prior = torch.from_numpy(((gt > 0) & (gt < 255)).astype(np.uint8))
        return dict(inputs=dict(prior=prior), data_samples=sample)


@MODELS.register_module(force=True)
class ToySSCModel(BaseModel):

    def __init__(self):
        super().__init__()
        self.conv = nn.Conv3d(1, 20, 1)

    def forward(self, inputs, data_samples=None, mode='tensor'):
        x = torch.stack(inputs['prior']).float()[:, None]
        logits = self.conv(x)
        if mode == 'loss':
            gt = torch.stack([s.gt_ssc for s in data_samples]).long()
            return dict(loss=F.cross_entropy(logits, gt, ignore_index=255))
        if mode == 'predict':
            pred = logits.argmax(1).to(torch.uint8)
            for s, p in zip(data_samples, pred):
                s.pred_ssc = p
            return data_samples
        return logits
'''

TOY_CONFIG = '''
_base_ = [{runtime!r}]
custom_imports = dict(imports=['sscp_plugin', 'toy_sscp_plugin'],
                      allow_failed_imports=False)
model = dict(type='ToySSCModel')
train_dataloader = dict(
    batch_size=2, num_workers=0, persistent_workers=False,
    sampler=dict(type='DefaultSampler', shuffle=True),
    dataset=dict(type='ToySSCDataset', num=4))
val_dataloader = dict(
    batch_size=2, num_workers=0, persistent_workers=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(type='ToySSCDataset', num=3))
test_dataloader = val_dataloader
val_evaluator = dict(type='SSCMetric')
test_evaluator = val_evaluator
optim_wrapper = dict(type='OptimWrapper',
                     optimizer=dict(type='Adam', lr=0.01))
train_cfg = dict(type='EpochBasedTrainLoop', max_epochs=1, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
default_hooks = dict(logger=dict(interval=1))
'''

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
TOOLS = osp.join(REPO, 'tools')


def load_tool(name: str):
    """Import ``tools/<name>.py`` as a module (the tools are scripts, not a
    package), so tests can call its functions in-process."""
    spec = importlib.util.spec_from_file_location(
        f'sscp_tools_{name}', osp.join(TOOLS, f'{name}.py'))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RUNTIME = osp.join(REPO, 'configs', '_base_', 'default_runtime.py')
CONFIG_NAME = 'toy_ssc_1xb2-1e_toy.py'


def write_toy_files(directory) -> str:
    """Write the toy plugin module and config into ``directory``; return the
    config path (the directory must be on PYTHONPATH to import the plugin)."""
    directory = str(directory)
    with open(osp.join(directory, 'toy_sscp_plugin.py'), 'w') as f:
        f.write(TOY_PLUGIN)
    path = osp.join(directory, CONFIG_NAME)
    with open(path, 'w') as f:
        f.write(TOY_CONFIG.format(runtime=RUNTIME))
    return path


def run_tool(command, cwd, toy_dir, timeout=240, env=None) -> str:
    """Run ``command`` (a list: a tools/ script name and its arguments) in a
    fresh interpreter with ``toy_dir`` on PYTHONPATH; return its output and
    fail the test with the output tail if it fails."""
    full_env = dict(os.environ)
    full_env['PYTHONPATH'] = os.pathsep.join([toy_dir] + (
        [full_env['PYTHONPATH']] if full_env.get('PYTHONPATH') else []))
    full_env.pop('LOCAL_RANK', None)
    full_env.update(env or {})
    script = osp.join(TOOLS, command[0])
    argv = ([sys.executable, script] if script.endswith('.py') else
            ['bash', script]) + list(command[1:])
    proc = run_script(argv, str(cwd), full_env, timeout=timeout)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    return out
