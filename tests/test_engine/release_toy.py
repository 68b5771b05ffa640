"""A toy dataset and configs that run the release's SemCity-AE on 8×8×4
grids (the network's weights do not depend on the grid size), for the
checkpoint-loading tests of the Runner and the tools."""
import os.path as osp

from tests.helpers.toy_plugin import RUNTIME

PLUGIN_NAME = 'toy_release_plugin'
PLUGIN = '''
"""Toy release-coded SSC frames (test only): the pipeline argument is kept
for the checkpoint checks and not run."""
import numpy as np
import torch
from torch.utils.data import Dataset

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.registry import DATASETS
from sscp_plugin.structures import SSCDataSample

DIMS = (8, 8, 4)


@DATASETS.register_module(force=True)
class ToyReleaseDataset(Dataset):
    metainfo = SEMANTIC_KITTI.metainfo()

    def __init__(self, num=2, pipeline=None, seed=0):
        self.num, self.pipeline, self.seed = num, pipeline, seed

    def __len__(self):
        return self.num

    def __getitem__(self, i):
        rng = np.random.default_rng(self.seed + i)
        gt = rng.integers(0, 20, DIMS).astype(np.uint8)
        gt[rng.random(DIMS) < 0.5] = 0
        gt[rng.random(DIMS) < 0.1] = 255
        prior = np.where(gt == 255, 20, gt).astype(np.uint8)
        sample = SSCDataSample(metainfo=dict(
            num_states=21, sequence='08', frame_id=f'{5 * i:06d}',
            token=f'08/{5 * i:06d}'))
        sample.gt_ssc = torch.from_numpy(gt)
        return dict(inputs=dict(prior=torch.from_numpy(prior)),
                    data_samples=sample)
'''

CONFIG = '''
_base_ = [{runtime!r}]
custom_imports = dict(imports=['sscp_plugin', {plugin!r}],
                      allow_failed_imports=False)
model = dict(
    type='SemCityAE', num_states=21, scene_head=True,
    query_coords='release', train_queries='release', num_train_queries=64,
    class_weights='ssc_priors_release', inference_chunk=128)
__pipeline = [
    dict(type='LoadLidarScan'),
    dict(type='LoadPseudoLabels', source='label'),
    dict(type='RaycastVisibility', delta=0.2, mode={mode!r}),
    dict(type='BuildPriorTensor', semantic={semantic!r}, visibility=True,
         coding='release'),
    dict(type='PackSSCInputs', keys=('prior', )),
]
train_dataloader = dict(
    batch_size=1, num_workers=0, persistent_workers=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(type='ToyReleaseDataset', num=2, pipeline=__pipeline))
val_dataloader = dict(
    batch_size=1, num_workers=0, persistent_workers=False,
    sampler=dict(type='DefaultSampler', shuffle=False),
    dataset=dict(type='ToyReleaseDataset', num=2, pipeline=__pipeline))
test_dataloader = val_dataloader
val_evaluator = dict(type='SSCMetric')
test_evaluator = val_evaluator
optim_wrapper = dict(type='OptimWrapper',
                     optimizer=dict(type='Adam', lr=1e-4))
train_cfg = dict(type='EpochBasedTrainLoop', max_epochs=1, val_interval=1)
val_cfg = dict(type='ValLoop')
test_cfg = dict(type='TestLoop')
default_hooks = dict(logger=dict(interval=1), checkpoint=dict(save_best=None))
'''


def write_release_toy(directory,
                      mode: str = 'release',
                      semantic: bool = True,
                      name: str = 'toy_release.py') -> str:
    """Write the plugin module and a config (dense release visibility and
    the given semantic prior unless told otherwise) into ``directory``;
    return the config path. ``directory`` must be on ``sys.path``."""
    directory = str(directory)
    with open(osp.join(directory, PLUGIN_NAME + '.py'), 'w') as f:
        f.write(PLUGIN)
    path = osp.join(directory, name)
    with open(path, 'w') as f:
        f.write(
            CONFIG.format(
                runtime=RUNTIME,
                plugin=PLUGIN_NAME,
                mode=mode,
                semantic=semantic))
    return path


__all__ = ['write_release_toy', 'PLUGIN_NAME']
