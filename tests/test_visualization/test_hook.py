"""SSCVisualizationHook: unit behaviour and a real (toy) mmengine test run."""
import os
import os.path as osp
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from mmengine.config import Config
from PIL import Image

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.engine.hooks import SSCVisualizationHook
from sscp_plugin.registry import HOOKS, VISUALIZERS, build_in_scope
from sscp_plugin.structures import SSCDataSample
from tests.helpers.toy_plugin import write_toy_files

DIMS = (8, 8, 4)
CAR = (100, 150, 245)


def _sample(i, with_pred=True):
    s = SSCDataSample(
        metainfo=dict(
            sequence='08',
            frame_id=f'{5 * i:06d}',
            token=f'08/{5 * i:06d}',
            num_states=21))
    gt = torch.zeros(DIMS, dtype=torch.uint8)
    gt[:, :, 0] = 9
    s.gt_ssc = gt
    if with_pred:
        pred = gt.clone()
        pred[2:4, 2:4, 1] = 1
        s.pred_ssc = pred
    return s


def _batch(n):
    prior = torch.full(DIMS, 20, dtype=torch.uint8)
    prior[:, :, 0] = 8
    return dict(
        inputs=dict(prior=[prior.clone() for _ in range(n)]),
        data_samples=[_sample(i, False) for i in range(n)])


def _runner(tmp_path):
    return SimpleNamespace(
        work_dir=str(tmp_path / 'wd'),
        timestamp='20260101_000000',
        test_dataloader=SimpleNamespace(
            dataset=SimpleNamespace(metainfo=SEMANTIC_KITTI.metainfo())))


def test_hook_is_registered_and_validates():
    # build_in_scope: whatever default scope an earlier test left behind
    hook = build_in_scope(HOOKS, dict(type='SSCVisualizationHook', interval=3))
    assert isinstance(hook, SSCVisualizationHook) and hook.interval == 3
    with pytest.raises(ValueError, match='interval'):
        SSCVisualizationHook(interval=0)
    with pytest.raises(ValueError, match='backend'):
        SSCVisualizationHook(backend='vtk')
    with pytest.raises(ValueError, match='unknown panels'):
        SSCVisualizationHook(panels=('scan', 'lidar'))


def test_hook_writes_every_interval_th_sample(tmp_path):
    hook = SSCVisualizationHook(
        out_dir=str(tmp_path / 'vis'),
        interval=2,
        backend='matplotlib',
        panel_size=(120, 100))
    runner = _runner(tmp_path)
    hook.before_test(runner)
    for b in range(3):  # 3 batches of 2 samples: samples 0..5
        outputs = [_sample(2 * b), _sample(2 * b + 1)]
        hook.after_test_iter(runner, b, _batch(2), outputs)
    hook.after_test(runner)
    names = sorted(os.listdir(tmp_path / 'vis'))
    # samples 1, 3, 5 of the rank (every 2nd, starting with the first)
    assert names == ['08_000000.png', '08_000010.png', '08_000020.png']
    with Image.open(tmp_path / 'vis' / '08_000000.png') as im:
        arr = np.asarray(im.convert('RGB'))
    assert arr.shape[1] == 3 * 120  # prior | prediction | GT (no scan)
    assert CAR in {tuple(c) for c in arr.reshape(-1, 3)}


def test_hook_default_dir_max_samples_and_ply(tmp_path):
    hook = SSCVisualizationHook(
        max_samples=1,
        backend='matplotlib',
        panel_size=(80, 80),
        ply=True,
        panels=('pred', 'gt'))
    runner = _runner(tmp_path)
    hook.before_test(runner)
    hook.after_test_iter(runner, 0, _batch(2), [_sample(0), _sample(1)])
    out = osp.join(runner.work_dir, runner.timestamp, 'vis')
    assert sorted(os.listdir(out)) == ['08_000000.png', 'ply']
    assert sorted(os.listdir(osp.join(
        out, 'ply'))) == ['08_000000_gt.ply', '08_000000_pred.ply']


def test_hook_survives_a_bad_sample(tmp_path):
    hook = SSCVisualizationHook(
        out_dir=str(tmp_path / 'vis'),
        backend='matplotlib',
        panel_size=(80, 80))
    runner = _runner(tmp_path)
    hook.before_test(runner)
    bad = _sample(0)
    bad.pred_ssc = torch.full(DIMS, 40, dtype=torch.uint8)  # not a class
    hook.after_test_iter(runner, 0, _batch(2), [bad, _sample(1)])
    assert os.listdir(tmp_path / 'vis') == ['08_000005.png']


@pytest.fixture
def toy_cfg(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    return write_toy_files(tmp_path)


def test_hook_in_a_real_toy_test_run(toy_cfg, tmp_path):
    from mmengine.runner import Runner
    cfg = Config.fromfile(toy_cfg)
    cfg.work_dir = str(tmp_path / 'wd')
    vis = str(tmp_path / 'vis')
    cfg.custom_hooks = [
        dict(
            type='SSCVisualizationHook',
            out_dir=vis,
            backend='matplotlib',
            panel_size=(96, 96))
    ]
    cfg.default_hooks.checkpoint = None
    runner = Runner.from_cfg(cfg)
    metrics = runner.test()
    assert 'mIoU' in metrics
    # toy test set: 3 samples of sequence 08, frames 0, 5, 10
    assert sorted(os.listdir(vis)) == [
        '08_000000.png', '08_000005.png', '08_000010.png'
    ]
    for name in os.listdir(vis):
        with Image.open(osp.join(vis, name)) as im:
            arr = np.asarray(im.convert('RGB'))
        assert arr.shape[1] == 3 * 96  # prior | prediction | GT
        assert len({tuple(c) for c in arr.reshape(-1, 3)}) > 20


def test_visualizer_sends_pictures_to_vis_backends(tmp_path):
    vis = build_in_scope(
        VISUALIZERS,
        dict(
            type='SSCLocalVisualizer',
            name='test_backends',
            backend='matplotlib',
            panel_size=(64, 64),
            vis_backends=[dict(type='LocalVisBackend')],
            save_dir=str(tmp_path)))
    frame_inputs = dict(prior=_batch(1)['inputs']['prior'][0])
    img = vis.add_datasample('08_000000', frame_inputs, _sample(0), step=3)
    assert img.shape[1] == 3 * 64  # prior | prediction | GT
    saved = tmp_path / 'vis_data' / 'vis_image' / '08_000000_3.png'
    with Image.open(saved) as im:  # LocalVisBackend's file of step 3
        assert np.array_equal(np.asarray(im.convert('RGB')), img)
