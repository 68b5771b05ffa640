"""tools/visualize.py (demo frame, prediction tree / file / checkpoint,
.ply export, errors) and tools/test.py --show-dir end to end."""
import os
import os.path as osp

import numpy as np
import pytest
import torch
from mmengine.config import Config
from PIL import Image

from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.evaluation import SubmissionWriter
from sscp_plugin.fileio import SSCDataError, write_voxel_labels
from tests._switches import import_open3d, slow_requested
from tests.helpers.toy_plugin import REPO, load_tool, run_tool, write_toy_files

DEMO_CFG = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
DEMO_PARAMS = dict(sequences={'08': 1}, azimuth_steps=256)
CONFIG = '''
_base_ = [{base!r}]
root = {root!r}
demo_data = dict(root=root, sequences={sequences!r},
                 azimuth_steps={azimuth_steps}, progress=False)
val_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root))
test_dataloader = dict(dataset=dict(data_root=root, pseudo_label_root=root))
'''


@pytest.fixture(scope='module')
def vis_tool():
    return load_tool('visualize')


@pytest.fixture(scope='module')
def demo_cfg(tmp_path_factory):
    """A one-frame private demo tree (sequence 08) and a config of the main
    demo job pointing at it."""
    from sscp_plugin.demo import ensure_demo_data
    tmp = tmp_path_factory.mktemp('vis_demo')
    root = str(tmp / 'demo')
    ensure_demo_data(root, progress=False, **DEMO_PARAMS)
    path = tmp / 'demo_cfg.py'
    path.write_text(CONFIG.format(base=DEMO_CFG, root=root, **DEMO_PARAMS))
    return str(path)


def _png(path):
    with Image.open(path) as im:
        assert im.mode == 'RGB'
        return np.asarray(im)


def _read_ply_points(path):
    o3d = import_open3d()
    pc = o3d.io.read_point_cloud(str(path))
    return (np.asarray(pc.points),
            np.round(np.asarray(pc.colors) * 255).astype(int))


def test_demo_frame_with_a_prediction_tree(vis_tool, demo_cfg, tmp_path):
    from sscp_plugin.registry import DATASETS, build_in_scope
    cfg = Config.fromfile(demo_cfg)
    item = build_in_scope(DATASETS, cfg.val_dataloader.dataset)[0]
    gt = item['data_samples'].gt_ssc.numpy()
    pred = np.zeros_like(gt)
    pred[:100, :, 1] = 1  # a layer of "car" in the near half
    pred_root = tmp_path / 'pred'
    SubmissionWriter(str(pred_root)).write(
        dict(pred_ssc=pred, sequence='08', frame_id='000000'))
    out = tmp_path / 'out'
    written = vis_tool.main([
        demo_cfg, '--token', '08/000000', '--pred',
        str(pred_root), '--out',
        str(out), '--ply',
        str(tmp_path / 'ply'), '--backend', 'matplotlib', '--panel-size',
        '240', '200'
    ])
    assert written == [str(out / '08_000000.png')]
    arr = _png(written[0])
    assert arr.shape[1] == 4 * 240  # scan | prior | prediction | GT
    assert len({tuple(c) for c in arr.reshape(-1, 3)}) > 100
    ply = sorted(os.listdir(tmp_path / 'ply'))
    assert ply == [
        '08_000000_gt.ply', '08_000000_pred.ply', '08_000000_prior.ply',
        '08_000000_scan.ply'
    ]
    pts, cols = _read_ply_points(tmp_path / 'ply' / '08_000000_pred.ply')
    # predicted voxels where the GT is not 255 (the unscored ones hidden)
    assert len(pts) == int(((pred > 0) & (gt != 255)).sum()) > 0
    assert (cols == (100, 150, 245)).all()
    # layer k = 1 of the v1.1 demo grid: z centre -2 + 1.5 * 0.2 = -1.7
    np.testing.assert_allclose(pts[:, 2], -1.7, atol=1e-5)
    pts, _ = _read_ply_points(tmp_path / 'ply' / '08_000000_scan.ply')
    assert len(pts) > 1000  # the scan (read from lidar_path) is drawn


def test_toy_checkpoint_file_and_errors(vis_tool, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = write_toy_files(tmp_path)
    import toy_sscp_plugin  # written above
    ckpt = tmp_path / 'toy.pth'
    torch.manual_seed(0)
    model = toy_sscp_plugin.ToySSCModel()
    torch.save(dict(state_dict=model.state_dict(), meta=dict()), ckpt)
    out = tmp_path / 'vis'
    written = vis_tool.main([
        cfg, '--index', '0', '2', '--checkpoint',
        str(ckpt), '--out',
        str(out), '--backend', 'matplotlib', '--panel-size', '96', '96'
    ])
    assert [osp.basename(p)
            for p in written] == ['08_000000.png', '08_000010.png']
    assert _png(written[0]).shape[1] == 3 * 96  # prior | prediction | GT

    # a single .label prediction file, one frame, --out a .png
    pred = np.zeros((8, 8, 4), np.uint16)
    pred[:, :, 0] = 40  # raw id of road
    label = tmp_path / 'p.label'
    write_voxel_labels(str(label), pred)
    png = tmp_path / 'one.png'
    assert vis_tool.main([
        cfg, '--pred',
        str(label), '--out',
        str(png), '--backend', 'matplotlib', '--panel-size', '96', '96',
        '--panels', 'pred', '--show-unscored', '--ply',
        str(tmp_path / 'ply')
    ]) == [str(png)]
    assert _png(png).shape[1] == 96  # the prediction panel only
    pts, cols = _read_ply_points(tmp_path / 'ply' / '08_000000_pred.ply')
    assert len(pts) == 8 * 8 and (cols == (255, 0, 255)).all()  # road

    # errors name what is wrong
    with pytest.raises(
            SSCDataError, match='missing.label: prediction file '
            'not found'):
        vis_tool.main([
            cfg, '--pred',
            str(tmp_path / 'missing.label'), '--out',
            str(tmp_path / 'x'), '--backend', 'matplotlib'
        ])
    bad = tmp_path / 'bad.label'
    write_voxel_labels(str(bad), np.full((8, 8, 4), 77, np.uint16))
    with pytest.raises(SSCDataError, match=r'bad.label.*\[77\]'):
        vis_tool.main([
            cfg, '--pred',
            str(bad), '--out',
            str(tmp_path / 'x'), '--backend', 'matplotlib'
        ])
    with pytest.raises(IndexError, match='3 frames'):
        vis_tool.main([cfg, '--index', '5', '--backend', 'matplotlib'])
    with pytest.raises(ValueError, match='give a directory'):
        vis_tool.main([
            cfg, '--index', '0', '1', '--out',
            str(png), '--backend', 'matplotlib'
        ])


def test_read_prediction_maps_raw_ids_and_applies_flips(vis_tool, tmp_path):
    from sscp_plugin.structures import SSCDataSample
    raw = np.zeros((4, 4, 2), np.uint16)
    raw[0, 0, 0] = 10  # car
    raw[0, 3, 1] = 48  # sidewalk
    path = tmp_path / 'p.label'
    write_voxel_labels(str(path), raw)
    s = SSCDataSample(metainfo=dict(token='08/000000', flip_y=True))
    out = vis_tool.read_prediction(str(path), s, (4, 4, 2), SEMANTIC_KITTI)
    assert out.dtype == np.uint8
    assert out[0, 3, 0] == 1 and out[0, 0, 1] == 11  # mirrored in y
    assert int((out > 0).sum()) == 2
    np.save(tmp_path / 'p.npy', np.full((4, 4, 2), 3, np.int64))
    s = SSCDataSample(metainfo=dict(token='08/000000'))
    assert (vis_tool.read_prediction(str(tmp_path / 'p.npy'), s,
                                     (4, 4, 2)) == 3).all()
    with pytest.raises(SSCDataError, match='differs from the grid'):
        vis_tool.read_prediction(str(tmp_path / 'p.npy'), s, (4, 4, 3))


# --------------------------------------------------------------------------- #
# tools/test.py --show-dir
@pytest.fixture(scope='module')
def test_tool():
    return load_tool('test')


def test_show_dir_adds_or_updates_the_hook(test_tool):
    cfg = Config(dict())
    test_tool._set_show_dir(cfg, 'vis', 3)
    assert cfg.custom_hooks == [
        dict(type='SSCVisualizationHook', out_dir='vis', interval=3)
    ]
    cfg = Config(
        dict(custom_hooks=[
            dict(type='EmptyCacheHook'),
            dict(type='sscp.SSCVisualizationHook', backend='matplotlib')
        ]))
    test_tool._set_show_dir(cfg, 'out', 1)
    assert len(cfg.custom_hooks) == 2
    assert cfg.custom_hooks[1] == dict(
        type='sscp.SSCVisualizationHook',
        backend='matplotlib',
        out_dir='out',
        interval=1)


def _toy_checkpoint(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    cfg = write_toy_files(tmp_path)
    import toy_sscp_plugin
    ckpt = tmp_path / 'toy.pth'
    torch.manual_seed(0)
    torch.save(
        dict(
            state_dict=toy_sscp_plugin.ToySSCModel().state_dict(),
            meta=dict()), ckpt)
    return cfg, str(ckpt)


def test_test_tool_show_dir_end_to_end(tmp_path, monkeypatch):
    cfg, ckpt = _toy_checkpoint(tmp_path, monkeypatch)
    vis = tmp_path / 'vis'
    out = run_tool(
        ['test.py', cfg, ckpt, '--show-dir',
         str(vis), '--show-interval', '2'], tmp_path, str(tmp_path))
    assert 'SSC results over 3 samples' in out
    assert 'SSCVisualizationHook: rank 0 wrote 2 picture(s)' in out
    # 3 test samples, every 2nd: frames 0 and 10
    assert sorted(os.listdir(vis)) == ['08_000000.png', '08_000010.png']
    arr = _png(vis / '08_000000.png')
    assert arr.shape[1] == 3 * 480  # prior | prediction | GT, default size
    assert len({tuple(c) for c in arr.reshape(-1, 3)}) > 20


def test_dist_test_show_dir(tmp_path, monkeypatch, request):
    if not slow_requested(request.config):
        pytest.skip('2-process torchrun run; set SSCP_RUN_SLOW=1')
    cfg, ckpt = _toy_checkpoint(tmp_path, monkeypatch)
    vis = tmp_path / 'vis'
    with open(cfg, 'a') as f:  # --show-dir updates this hook
        f.write("\ncustom_hooks = [dict(type='SSCVisualizationHook', "
                "backend='matplotlib', panel_size=(96, 96))]\n")
    out = run_tool(['dist_test.sh', cfg, ckpt, '2', '--show-dir',
                    str(vis)],
                   tmp_path,
                   str(tmp_path),
                   env=dict(PORT='29641'))
    assert 'SSC results over 3 samples' in out
    # every rank writes its own samples; rank 1's padded repeat of sample 0
    # rewrites the same file
    assert sorted(os.listdir(vis)) == [
        '08_000000.png', '08_000005.png', '08_000010.png'
    ]
    assert not [f for f in os.listdir(vis) if f.endswith('.tmp')]
