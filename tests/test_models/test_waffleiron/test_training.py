"""Training WaffleIron under mmengine's Runner (issue 15, item 4).

The batch path (packed scans -> ``WaffleIronDataPreprocessor`` -> loss /
predict), the official schedule (``utils/scheduler.py``'s ``WarmupCosine``
of valeoai/WaffleIron, written out from reading it) against the config's
mmengine schedulers, the pipelines' geometry against the model's in every
training config, and a short Runner training on a tiny demo tree whose
checkpoint ``tools/make_pseudo_labels.py`` then uses.
"""
import copy
import math
import os.path as osp

import numpy as np
import pytest
import torch
from mmcv.transforms import Compose
from mmengine.config import Config
from mmengine.dataset import pseudo_collate
from mmengine.optim import OptimWrapper

from sscp_plugin.datasets.transforms import (LoadLidarScan, PackPointSegInputs,
                                             PointSegFeatures,
                                             PointVoxelDownsample)
from sscp_plugin.models.waffleiron import (WaffleIronDataPreprocessor,
                                           WaffleIronSegmentor)
from sscp_plugin.registry import TRANSFORMS, build_in_scope

REPO = osp.dirname(
    osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))
WI_CONFIGS = osp.join(REPO, 'configs', 'waffleiron')
TRAIN_CFGS = [
    'waffleiron-48-256_1xb4-45e_semantickitti.py',
    'waffleiron-small_1xb4-30e_demo.py'
]
SMALL = dict(nb_channels=8, depth=2, grids_size=[[50, 50], [50, 6], [50, 6]])


def _scan(n, seed):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-20, 20, (n, 4)).astype(np.float32)
    pts[:, 2] = rng.uniform(-2.5, 1.5, n)
    pts[:, 3] = rng.uniform(0, 1, n)
    return pts


def _packed(n, seed, upsample, labels=True):
    pipe = Compose([
        PointSegFeatures(),
        PointVoxelDownsample(voxel_size=0.1),
        PackPointSegInputs(
            grids_size=SMALL['grids_size'],
            num_neighbors=16,
            upsample=upsample)
    ])
    scan = _scan(n, seed)
    results = dict(points=scan, token=f'00/{seed:06d}')
    if labels:
        results['pts_semantic_mask'] = np.random.default_rng(seed).integers(
            0, 19, n)
    return pipe(results)


# ------------------------------------------------------- preprocessor
def test_preprocessor_pads_stacks_and_keeps_labels_per_scan():
    a, b = _packed(300, 0, False), _packed(200, 1, False)
    batch = WaffleIronDataPreprocessor()(pseudo_collate([a, b]), True)
    inp = batch['inputs']
    m_a, m_b = a['inputs']['feat'].shape[1], b['inputs']['feat'].shape[1]
    n = max(m_a, m_b)
    assert inp['feat'].shape == (2, 5, n)
    assert inp['num_points'] == [m_a, m_b]
    assert inp['occupied_cells'].sum(1).tolist() == [m_a, m_b]
    assert inp['upsample'] is None
    np.testing.assert_array_equal(inp['labels'][1].numpy(),
                                  b['inputs']['labels'])
    np.testing.assert_array_equal(inp['feat'][1, :, :m_b].numpy(),
                                  b['inputs']['feat'])
    assert (inp['feat'][1, :, m_b:] == 0).all()
    assert len(batch['data_samples']) == 2


def test_loss_backward_and_predict_through_the_model():
    torch.manual_seed(0)
    model = WaffleIronSegmentor(
        data_preprocessor=dict(type='WaffleIronDataPreprocessor'), **SMALL)
    wrapper = OptimWrapper(torch.optim.AdamW(model.parameters(), lr=1e-2))
    data = pseudo_collate([_packed(300, 0, False), _packed(250, 1, False)])
    before = copy.deepcopy(model.state_dict())
    losses = model.train_step(data, wrapper)
    assert set(losses) == {'loss', 'loss_ce', 'loss_lovasz'}  # + the sum
    assert all(torch.isfinite(v) for v in losses.values())
    changed = [
        k for k, v in model.state_dict().items()
        if v.is_floating_point() and not torch.equal(v, before[k])
    ]
    assert any(k.startswith('classif') for k in changed)
    assert any(k.startswith('embed') for k in changed)

    val = [_packed(400, 2, True), _packed(300, 3, True)]
    model.eval()  # as mmengine's ValLoop
    out = model.val_step(pseudo_collate(val))
    assert [len(s.point_labels) for s in out] == [400, 300]
    assert out[0].gt_labels.shape == (400, )
    # the batched predict equals each scan's own single-scan pass
    with torch.no_grad():
        for sample, packed in zip(out, val):
            one = model.val_step(pseudo_collate([packed]))[0]
            torch.testing.assert_close(
                one.point_logits, sample.point_logits, rtol=1e-4, atol=1e-5)


def test_pipeline_with_other_planes_than_the_model_is_refused():
    model = WaffleIronSegmentor(
        data_preprocessor=dict(type='WaffleIronDataPreprocessor'),
        nb_channels=8,
        depth=1,
        grids_size=[[10, 10], [10, 2], [10, 2]])
    data = pseudo_collate([_packed(300, 0, False)])  # 50 x 50 planes
    with pytest.raises(ValueError, match='grids_size'):
        model.val_step(data)


# ----------------------------------------------------------- schedule
def _official_factor(it, warmup_end, max_iter, factor_min):
    # utils/scheduler.py WarmupCosine of valeoai/WaffleIron
    if it < warmup_end:
        return it / warmup_end
    it = it - warmup_end
    span = max_iter - warmup_end
    return factor_min + 0.5 * (1 - factor_min) * (
        math.cos(it / span * math.pi) + 1)


@pytest.mark.parametrize('cfg_name', TRAIN_CFGS)
def test_schedule_is_the_official_warmup_cosine(cfg_name):
    from mmengine.registry import PARAM_SCHEDULERS
    cfg = Config.fromfile(osp.join(WI_CONFIGS, cfg_name))
    epoch_len = 7
    base = cfg.optim_wrapper.optimizer.lr
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=base)
    scheds = []
    for s in cfg.param_scheduler:
        s = dict(s)
        kind = PARAM_SCHEDULERS.get(s.pop('type'))
        s.pop('convert_to_iter_based')
        scheds.append(
            kind.build_iter_from_epoch(opt, epoch_length=epoch_len, **s))
    max_epochs = cfg.train_cfg.max_epochs
    warm = cfg.param_scheduler[0]['end'] * epoch_len
    total = max_epochs * epoch_len
    fmin = cfg.param_scheduler[1]['eta_min'] / base
    for it in range(total):
        lr = opt.param_groups[0]['lr']
        want = base * _official_factor(it, warm, total, fmin)
        if it < warm:  # mmengine's ramp ends one step earlier
            assert abs(lr - want) <= base / (warm - 1) + 1e-12, it
        else:
            assert lr == pytest.approx(want, rel=1e-6, abs=1e-12), it
        opt.step()
        for s in scheds:
            s.step()
    assert cfg.optim_wrapper.optimizer.type == 'AdamW'


@pytest.mark.parametrize('cfg_name', TRAIN_CFGS)
def test_pipelines_use_the_model_geometry(cfg_name):
    cfg = Config.fromfile(osp.join(WI_CONFIGS, cfg_name))
    m = cfg.model
    for loader in ('train_dataloader', 'val_dataloader'):
        pipeline = cfg[loader].dataset.pipeline
        steps = {t['type']: t for t in pipeline}
        pack = build_in_scope(TRANSFORMS, steps['PackPointSegInputs'])
        assert pack.grids_size == [list(g) for g in m.grids_size], loader
        assert pack.dim_proj == list(m.dim_proj)
        assert pack.fov_xyz == [[float(v) for v in f] for f in m.fov_xyz]
        assert pack.num_neighbors == m.num_neighbors
        assert list(steps['PointSegFeatures']['input_feat']) == list(
            m.input_feat)
        assert steps['PointVoxelDownsample']['voxel_size'] == m.voxel_size
        assert steps['PackPointSegInputs'].get('upsample', False) == (
            loader == 'val_dataloader')
    assert cfg.val_evaluator.type == 'PointSegMetric'


def test_train_pipeline_is_the_official_order():
    cfg = Config.fromfile(osp.join(WI_CONFIGS, TRAIN_CFGS[0]))
    order = [t['type'] for t in cfg.train_dataloader.dataset.pipeline]
    assert order == [
        'LoadLidarScan', 'LoadPointSegLabels', 'PointSegFeatures',
        'PointVoxelDownsample', 'LimitNumPoints', 'RandomRotatePoints',
        'RandomRotatePoints', 'RandomFlipPoints', 'RandomScalePoints',
        'PackPointSegInputs'
    ]
    steps = cfg.train_dataloader.dataset.pipeline
    assert steps[3]['shuffle'] is True
    assert steps[4]['max_points'] == 20000
    assert [steps[5]['columns'], steps[6]['columns']] == [(0, 1), (4, 5)]
    assert steps[8]['columns'] == (4, 5, 6, 7) and steps[8]['range'] == 0.1
    assert cfg.train_dataloader.batch_size == 4


# ------------------------------------------------------------ runner
@pytest.fixture(scope='module')
def tiny_demo(tmp_path_factory):
    from sscp_plugin.demo import ensure_demo_data
    from tests.helpers.tiny_demo import DEMO_PARAMS
    root = str(tmp_path_factory.mktemp('wi_train') / 'demo')
    ensure_demo_data(root, progress=False, **DEMO_PARAMS)
    return root


def test_runner_trains_validates_and_the_checkpoint_labels_a_tree(
        tiny_demo, tmp_path):
    from mmengine.runner import Runner

    from sscp_plugin.apis.pseudo_label_job import (list_scan_frames,
                                                   make_pseudo_labels)
    from sscp_plugin.datasets.transforms import LoadPseudoLabels
    from sscp_plugin.fileio import layout
    from sscp_plugin.models.waffleiron import load_segmentor_checkpoint
    from sscp_plugin.registry import MODELS
    cfg = Config.fromfile(osp.join(WI_CONFIGS, TRAIN_CFGS[1]))
    grids = SMALL['grids_size']
    cfg.model.update(nb_channels=8, depth=2, grids_size=grids)
    for loader in ('train_dataloader', 'val_dataloader'):
        ds = cfg[loader].dataset
        ds.data_root = tiny_demo
        for t in ds.pipeline:
            if t['type'] == 'PackPointSegInputs':
                t['grids_size'] = grids
    cfg.train_dataloader.batch_size = 2
    cfg.val_dataloader.dataset.max_frames = 2
    cfg.test_dataloader = cfg.val_dataloader
    cfg.train_cfg.update(max_epochs=2, val_interval=2)
    cfg.param_scheduler[0]['end'] = 1
    cfg.param_scheduler[1].update(begin=1, end=2, T_max=1)
    cfg.default_hooks.checkpoint.interval = 2
    cfg.work_dir = str(tmp_path / 'work')
    cfg.pop('demo_data')
    runner = Runner.from_cfg(cfg)
    runner.train()
    scores = runner.message_hub.get_scalar('val/mIoU')
    assert np.isfinite(scores.current())
    ckpt = osp.join(cfg.work_dir, 'epoch_2.pth')
    assert osp.isfile(ckpt)

    model = build_in_scope(MODELS, cfg.model)
    assert load_segmentor_checkpoint(model, ckpt, trust=True) == 'mmengine'
    model.fold_norms()
    out = str(tmp_path / 'pseudo')
    frames = list_scan_frames(tiny_demo, ['08'])
    summary = make_pseudo_labels(model, tiny_demo, out, frames, progress=False)
    assert len(summary.written) == len(frames) == 3
    scan_path = layout.scan_path(tiny_demo, '08', frames[0][1])
    info = dict(
        points=LoadLidarScan()(dict(lidar_path=scan_path))['points'],
        pseudo_label_path=layout.prediction_label_path(out, '08',
                                                       frames[0][1]))
    labels = LoadPseudoLabels(source='label')(info)['pts_semantic_mask']
    assert labels.shape == (len(info['points']), )
