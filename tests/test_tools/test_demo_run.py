"""The demo configs on a tiny generated demo tree.

* ``test_demo_configs_predict_and_score``: each demo config's datasets,
  pipelines, model and metric work together (one val sample, full-grid,
  through ``model.val_step`` into ``SSCMetric``), without a Runner.
* ``test_test_split_without_labels_writes_submission``: the test pipeline,
  model and metric on a sequence without voxel labels.
* ``test_demo_prior_config_two_iterations``: a 2-iteration train + test run
  of the prior config through tools/train.py and tools/test.py; the test
  run and its submission on the full 256x256x32 grid. It takes ~1 min on 2
  shared CPU cores, so it is opt-in on CPU (``-m slow`` or
  ``SSCP_RUN_SLOW=1``); it runs by default when CUDA is available.

A full-grid LMSCNet-SS forward costs ~8 s on one CPU thread: the in-process
tests run the model on the box :data:`BOX` of the full-grid samples (the
model is fully convolutional; the full grid is the last test's), and the
training run validates on that box (its test run covers the full grid
with the same pipeline).
"""
import os.path as osp

import pytest
import torch

from tests._switches import slow_requested
from tests.helpers.toy_plugin import run_tool

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))
DEMO_CFG = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
#: x 0-12.8 m, y -6.4-6.4 m, the full height: the voxels in front of the
#: sensor (1/16 of the grid).
BOX = (slice(0, 64), slice(96, 160), slice(0, 32))


def _boxed(sample):
    """The packed sample with its grids (prior, gt_ssc) cut to BOX."""
    sample['inputs']['prior'] = sample['inputs']['prior'][BOX].contiguous()
    data = sample['data_samples']
    if 'gt_ssc' in data:
        data.gt_ssc = data.gt_ssc[BOX].contiguous()
    return sample


def _skip_unless_slow_enabled(config):
    """Run with ``-m slow``, ``SSCP_RUN_SLOW=1`` or on a CUDA machine."""
    if slow_requested(config) or torch.cuda.is_available():
        return
    pytest.skip('slow on CPU (LMSCNet-SS train + full-grid test, 1-2 min); '
                'run with -m slow or SSCP_RUN_SLOW=1')


TINY = '''
_base_ = [{base!r}]
root = {root!r}
demo_data = dict(root=root, sequences={{'00': 2, '08': 1}}, azimuth_steps=256,
                 progress=False)
train_cfg = dict(max_epochs=1, val_interval=1)
param_scheduler = [dict(type='ExponentialLR', gamma=0.98, by_epoch=True,
                        begin=0, end=1)]
default_hooks = dict(logger=dict(interval=1), checkpoint=dict(interval=1))
train_dataloader = dict(batch_size=1, dataset=dict(
    data_root=root, pseudo_label_root=root, max_frames=2))
# validation on BOX (box_crop.py); the test run is the full-grid one
custom_imports = dict(imports=['sscp_plugin', 'box_crop'],
                      allow_failed_imports=False)
val_dataloader = dict(dataset=dict(
    data_root=root, pseudo_label_root=root, max_frames=1,
    post_pipeline=[dict(type='BoxCropSSC', crop_size=(64, 64, 32)),
                   dict(type='PackSSCInputs', keys=('prior', ))]))
test_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root,
                                    max_frames=1))
'''
BOX_CROP = '''
"""Test only: RandomCropSSC's crop at a fixed corner (demo_run's BOX)."""
from sscp_plugin.datasets.transforms import RandomCropSSC
from sscp_plugin.registry import TRANSFORMS


@TRANSFORMS.register_module(force=True)
class BoxCropSSC(RandomCropSSC):

    def _draw(self, dims, gt):
        return (0, 96, 0)
'''


def _run(script, args, cwd):
    """The tools/ script run as a program (``run_tool``; ``cwd`` on
    PYTHONPATH: the config's custom imports); its output, or the test
    fails."""
    return run_tool([script] + list(args), cwd, str(cwd), timeout=1200)


@pytest.fixture(scope='module')
def tiny_demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    root = str(tmp_path_factory.mktemp('demo') / 'sscp_demo')
    return ensure_demo_data(
        root, sequences={
            '00': 1,
            '08': 1
        }, azimuth_steps=256, progress=False)


@pytest.mark.parametrize('name, num_states',
                         [('lmscnet-ss_prior_demo.py', 21),
                          ('lmscnet-ss_baseline_demo.py', 2)])
def test_demo_configs_predict_and_score(tiny_demo, name, num_states):
    from mmengine.config import Config
    from mmengine.dataset import pseudo_collate

    from sscp_plugin.datasets.prior_stage import dataset_pipeline
    from sscp_plugin.evaluation import SSCMetric
    from sscp_plugin.registry import DATASETS, MODELS
    from sscp_plugin.utils import register_all_modules
    register_all_modules()
    cfg = Config.fromfile(osp.join(REPO, 'configs', 'demo', name))
    assert cfg.model.num_states == num_states
    for split in ('train', 'val'):
        ds_cfg = cfg[f'{split}_dataloader'].dataset
        ds_cfg.data_root = tiny_demo
        if ds_cfg.get('pseudo_label_root'):
            ds_cfg.pseudo_label_root = tiny_demo
        dataset = DATASETS.build(ds_cfg)
        sample = dataset[0]
        prior = sample['inputs']['prior']
        crop = [
            t['crop_size'] for t in dataset_pipeline(ds_cfg)
            if t['type'] == 'RandomCropSSC'
        ]
        expected = tuple(crop[0]) if crop else (256, 256, 32)
        assert split == 'train' or expected == (256, 256, 32)
        assert prior.dtype == torch.uint8 and tuple(prior.shape) == expected
        assert tuple(sample['data_samples'].gt_ssc.shape) == expected
        assert sample['data_samples'].num_states == num_states
        assert int(prior.max()) < num_states
    model = MODELS.build(cfg.model).eval()
    with torch.no_grad():
        out = model.val_step(pseudo_collate([_boxed(sample)]))
    assert out[0].pred_ssc.shape == out[0].gt_ssc.shape == (64, 64, 32)
    metric = SSCMetric(log_table=False)
    metric.process(None, [o.to_dict() for o in out])
    res = metric.evaluate(1)
    assert 0 <= res['mIoU'] <= 100 and 0 <= res['IoU'] <= 100


def test_test_split_without_labels_writes_submission(tiny_demo, tmp_path):
    """The test pipeline + model + metric on a sequence without voxel labels
    (like SemanticKITTI 11-21): predictions are written, no scores."""
    import shutil

    from mmengine.config import Config
    from mmengine.dataset import pseudo_collate

    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.evaluation import SSCMetric
    from sscp_plugin.fileio import read_voxel_labels
    from sscp_plugin.registry import DATASETS, MODELS
    from sscp_plugin.utils import register_all_modules
    register_all_modules()
    root = tmp_path / 'kitti_like'
    shutil.copytree(
        osp.join(tiny_demo, 'sequences', '08'), root / 'sequences' / '11')
    for f in (root / 'sequences' / '11' / 'voxels').iterdir():
        if f.suffix in ('.label', '.invalid', '.occluded'):
            f.unlink()
    cfg = Config.fromfile(
        osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py'))
    ds_cfg = cfg.test_dataloader.dataset
    ds_cfg.update(
        data_root=str(root), pseudo_label_root=str(root), sequences=['11'])
    sample = DATASETS.build(ds_cfg)[0]
    assert 'gt_ssc' not in sample['data_samples']
    assert tuple(sample['inputs']['prior'].shape) == (256, 256, 32)
    model = MODELS.build(cfg.model).eval()
    with torch.no_grad():
        out = model.test_step(pseudo_collate([_boxed(sample)]))
    sub = tmp_path / 'submission'
    metric = SSCMetric(submission_dir=str(sub), log_table=False)
    metric.process(None, [o.to_dict() for o in out])
    assert metric.evaluate(1) == {}
    path = sub / 'sequences' / '11' / 'predictions' / '000000.label'
    raw = read_voxel_labels(str(path), (64, 64, 32))
    pred = out[0].pred_ssc.numpy()
    assert (SEMANTIC_KITTI.raw_to_ssc(raw) == pred).all()


@pytest.mark.slow
def test_demo_prior_config_two_iterations(tmp_path, request):
    _skip_unless_slow_enabled(request.config)
    cfg = tmp_path / 'tiny_prior_demo.py'
    cfg.write_text(TINY.format(base=DEMO_CFG, root=str(tmp_path / 'demo')))
    (tmp_path / 'box_crop.py').write_text(BOX_CROP)
    out = _run('train.py', [str(cfg)], str(tmp_path))
    assert 'Epoch(train) [1][2/2]' in out  # exactly 2 iterations
    assert 'SSC results over 1 samples' in out
    work_dir = tmp_path / 'work_dirs' / 'tiny_prior_demo'
    ckpt = work_dir / 'epoch_1.pth'
    assert ckpt.is_file()

    sub = tmp_path / 'submission'
    out = _run('test.py',
               [str(cfg), str(ckpt), '--submission-dir',
                str(sub)], str(tmp_path))
    assert 'mIoU' in out and 'SSC results over 1 samples' in out
    assert (sub / 'sequences' / '08' / 'predictions' /
            '000000.label').stat().st_size == 2 * 256 * 256 * 32
