"""The inferencer's predictions equal ``tools/test.py``'s, bit for bit, for
each of the four backbones (random weights: the plumbing is what is held).

``tools/test.py --submission-dir`` writes the frames of a private demo tree;
:class:`SSCInferencer` runs on the same ``velodyne/*.bin`` files with the
same pseudo-labels; the ``.label`` files must be identical bytes.

SemCity-AE's decoder MLP is narrowed here (``mlp_hidden=16`` in the dumped
config both sides read): its width is no part of the plumbing, and at 256 it
cost ~40 s of one CPU thread per full-grid decode and side (the full-width
release model runs ``tools/test.py`` on a real frame in
``tests/test_tools/test_release_eval.py``).
"""
import os.path as osp

import numpy as np
import pytest
import torch
from mmengine.config import Config

from tests.helpers.tiny_demo import make_demo, skip_unless_slow
from tests.helpers.toy_plugin import REPO

CONFIGS = {
    'lmscnet-ss': 'demo/lmscnet-ss_prior_demo.py',
    'ssa-sc': 'demo/ssa-sc_prior_demo.py',
    'js3c-net': 'demo/js3c-net_prior_demo.py',
    'semcity-ae': 'semcity-ae/semcity-ae_sem-wi-vis_1xb4-50e_semantickitti.py',
}
# frames of 08 compared per backbone (the slow full-grid CPU forwards of
# JS3C-Net and SemCity-AE get one)
FRAMES = {'lmscnet-ss': 2, 'ssa-sc': 2, 'js3c-net': 1, 'semcity-ae': 1}
# config overrides of the model (see the module docstring)
MODEL = {'semcity-ae': dict(mlp_hidden=16)}


@pytest.fixture(scope='module')
def demo_root(tmp_path_factory):
    return make_demo(tmp_path_factory.mktemp('infer_demo'))


def _config(root: str, name: str, out: str, frames: int) -> str:
    cfg = Config.fromfile(osp.join(REPO, 'configs', CONFIGS[name]))
    cfg.demo_data = None
    cfg.model.update(MODEL.get(name, {}))
    for split in ('train', 'val', 'test'):
        ds = cfg[f'{split}_dataloader'].dataset
        ds.data_root = root
        ds.pseudo_label_root = root
        ds.z_offset = 0
    cfg.test_dataloader.dataset.sequences = ['08']
    cfg.test_dataloader.dataset.max_frames = frames
    cfg.test_dataloader.num_workers = 0
    cfg.test_dataloader.persistent_workers = False
    path = osp.join(out, f'{name}.py')
    cfg.dump(path)
    return path


def _random_checkpoint(cfg_path: str, out: str) -> str:
    from sscp_plugin.registry import MODELS, build_in_scope
    torch.manual_seed(0)
    model = build_in_scope(MODELS, Config.fromfile(cfg_path).model)
    path = osp.join(out, 'random.pth')
    torch.save(dict(state_dict=model.state_dict(), meta={}), path)
    return path


@pytest.mark.slow
@pytest.mark.parametrize('name', list(CONFIGS))
def test_inferencer_predictions_equal_test_tool(name, demo_root, tmp_path,
                                                request):
    skip_unless_slow(request.config)
    from sscp_plugin.apis import SSCInferencer
    from sscp_plugin.cli.test import main as test_main
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    from sscp_plugin.fileio import layout, read_voxel_labels

    frames_n = FRAMES[name]
    cfg_path = _config(demo_root, name, str(tmp_path), frames_n)
    ckpt = _random_checkpoint(cfg_path, str(tmp_path))
    sub = str(tmp_path / 'submission')
    test_main([
        cfg_path, ckpt, '--submission-dir', sub, '--work-dir',
        str(tmp_path / 'work')
    ])
    frames = layout.list_sequence_frames(demo_root, '08', 'bin')[:frames_n]
    scans = [layout.scan_path(demo_root, '08', f) for f in frames]
    inferencer = SSCInferencer(
        cfg_path,
        ckpt,
        device='cpu',
        labels=osp.join(demo_root, 'sequences', '08', 'predictions'))
    preds = inferencer(scans)
    assert len(preds) == frames_n
    for frame, pred in zip(frames, preds):
        ref_path = layout.prediction_path(sub, '08', frame)
        ref = read_voxel_labels(ref_path)
        ours = SEMANTIC_KITTI.train_to_raw(pred).astype(np.uint16)
        assert ours.shape == ref.shape
        assert np.array_equal(
            ours,
            ref), (f'{name} {frame}: {int((ours != ref).sum())} voxels differ')
        # not a trivial grid: the random model predicts several classes
        assert len(np.unique(pred)) > 1
