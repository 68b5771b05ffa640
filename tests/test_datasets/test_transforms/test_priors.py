"""Tests of LoadPseudoLabels, RaycastVisibility and BuildPriorTensor."""
import io
import os.path as osp

import numpy as np
import pytest
import torch
from mmcv.transforms import TRANSFORMS as MMCV_TRANSFORMS
from mmcv.transforms import Compose
from mmengine.registry import DefaultScope

import sscp_plugin  # noqa: F401  (registers the sscp scope)
from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from sscp_plugin.datasets.transforms import priors as priors_mod
from sscp_plugin.datasets.transforms.priors import (BuildPriorTensor,
                                                    LoadPseudoLabels,
                                                    RaycastVisibility)
from sscp_plugin.fileio import (SSCDataError, atomic_save_npy,
                                atomic_write_bytes, write_point_labels)
from tests.reference_priors import reference_prior, reference_visibility

SMALL = dict(min_bound=(0.0, -1.6, -0.8), voxel_size=0.2, dims=(16, 16, 8))
SMALL_GRID = VoxelGrid(**SMALL)

# raw id -> train id pairs from semantic-kitti.yaml's learning_map
RAW = np.array([10, 252, 40, 0, 52, 81, 72, 1], np.uint32)
TRAIN = np.array([1, 1, 9, 0, 0, 19, 17, 0], np.int64)


def scan(n=8, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform([0, -1.5, -0.7, 0], [3.1, 1.5, 0.7, 1],
                       (n, 4)).astype(np.float32)


def frame(tmp_path, n=8, **kw):
    return dict(points=scan(n), token='00/000000', sample_idx=0, **kw)


# --------------------------------------------------------------------------- #
# LoadPseudoLabels
@pytest.mark.parametrize('source, key', [('gt', 'pts_semantic_mask_path'),
                                         ('label', 'pseudo_label_path')])
def test_load_label_files(tmp_path, source, key):
    path = str(tmp_path / 'sequences' / '00' / 'x' / '000000.label')
    write_point_labels(path, RAW, instance=np.arange(len(RAW)) + 100)
    out = LoadPseudoLabels(source=source)(frame(tmp_path, **{key: path}))
    assert out['pts_semantic_mask'].dtype == np.int64
    np.testing.assert_array_equal(out['pts_semantic_mask'], TRAIN)
    assert 'pts_semantic_prob' not in out


def test_gt_and_label_read_their_own_key(tmp_path):
    gt = str(tmp_path / 'gt.label')
    pred = str(tmp_path / 'pred.label')
    write_point_labels(gt, RAW)
    write_point_labels(pred, np.full(len(RAW), 50, np.uint32))  # building
    info = frame(tmp_path, pts_semantic_mask_path=gt, pseudo_label_path=pred)
    assert (LoadPseudoLabels('label')(
        dict(info))['pts_semantic_mask'] == 13).all()
    np.testing.assert_array_equal(
        LoadPseudoLabels('gt')(dict(info))['pts_semantic_mask'], TRAIN)


@pytest.mark.parametrize('space, values, expect', [
    ('train', [0, 3, 19, 1, 0, 9, 9, 2], [0, 3, 19, 1, 0, 9, 9, 2]),
    ('train_no_unlabeled', [0, 18, 5, 0, 1, 2, 3, 4
                            ], [1, 19, 6, 1, 2, 3, 4, 5]),
])
def test_load_npy_label_spaces(tmp_path, space, values, expect):
    path = str(tmp_path / '000000_pred.npy')
    atomic_save_npy(path, np.array(values, np.int32))
    t = LoadPseudoLabels(source='npy', label_space=space)
    out = t(frame(tmp_path, pseudo_label_path=path))
    assert out['pts_semantic_mask'].dtype == np.int64
    assert out['pts_semantic_mask'].tolist() == expect
    atomic_save_npy(path, np.array(values, np.uint8)[:, None])  # (N, 1)
    assert t(
        frame(tmp_path,
              pseudo_label_path=path))['pts_semantic_mask'].tolist() == expect


@pytest.mark.parametrize('fmt', ['npy', 'npz'])
def test_load_probabilities(tmp_path, fmt):
    rng = np.random.default_rng(1)
    prob = rng.dirichlet(np.ones(19), 8).astype(np.float64)
    winners = [0, 18, 4, 7, 7, 1, 12, 3]
    for i, w in enumerate(winners):
        prob[i, w] += 2.0
    path = str(tmp_path / f'000000.{fmt}')
    if fmt == 'npy':
        atomic_save_npy(path, prob)
    else:
        buf = io.BytesIO()
        np.savez(buf, vote=prob)
        atomic_write_bytes(path, buf.getvalue())
    out = LoadPseudoLabels(source='probs')(
        frame(tmp_path, pseudo_label_path=path))
    assert out['pts_semantic_mask'].tolist() == [w + 1 for w in winners]
    assert out['pts_semantic_prob'].dtype == np.float32
    assert out['pts_semantic_prob'].shape == (8, 19)
    np.testing.assert_allclose(out['pts_semantic_prob'], prob, rtol=1e-6)


def test_npz_with_several_arrays_needs_a_key(tmp_path):
    path = str(tmp_path / 'p.npz')
    buf = io.BytesIO()
    np.savez(buf, vote=np.eye(19)[:8], embedding=np.zeros((8, 4)))
    atomic_write_bytes(path, buf.getvalue())
    info = frame(tmp_path, pseudo_label_path=path)
    with pytest.raises(SSCDataError, match=r'p\.npz.*npz_key'):
        LoadPseudoLabels(source='probs')(dict(info))
    out = LoadPseudoLabels(source='probs', npz_key='vote')(dict(info))
    assert out['pts_semantic_mask'].tolist() == list(range(1, 9))
    with pytest.raises(SSCDataError, match="no array 'x'"):
        LoadPseudoLabels(source='probs', npz_key='x')(dict(info))


def _write(kind, path, n):
    if kind == 'label':
        write_point_labels(path, np.full(n, 40, np.uint32))
    elif kind == 'npy':
        atomic_save_npy(path, np.ones(n, np.int64))
    else:
        atomic_save_npy(path, np.ones((n, 19), np.float32))


@pytest.mark.parametrize('source', ['gt', 'label', 'npy', 'probs'])
def test_count_mismatch_names_the_file(tmp_path, source):
    ext = 'label' if source in ('gt', 'label') else 'npy'
    path = str(tmp_path / f'bad_count.{ext}')
    _write('label' if ext == 'label' else source, path, 7)
    key = 'pts_semantic_mask_path' if source == 'gt' else 'pseudo_label_path'
    with pytest.raises(SSCDataError, match=r'bad_count\..*7.*8'):
        LoadPseudoLabels(source=source)(frame(tmp_path, **{key: path}))


@pytest.mark.parametrize('source', ['gt', 'label', 'npy', 'probs'])
def test_missing_file(tmp_path, source, monkeypatch):
    key = 'pts_semantic_mask_path' if source == 'gt' else 'pseudo_label_path'
    path = str(tmp_path / 'nope' / '000042.label')
    with pytest.raises(SSCDataError, match=r'nope/000042\.label.*not found'):
        LoadPseudoLabels(source=source)(frame(tmp_path, **{key: path}))
    with pytest.raises(SSCDataError, match=f"00/000000.*{key}"):
        LoadPseudoLabels(source=source)(frame(tmp_path, **{key: None}))
    logged = []
    monkeypatch.setattr(priors_mod, 'print_log',
                        lambda msg, **kw: logged.append((msg, kw)))
    out = LoadPseudoLabels(
        source=source, missing='unknown')(
            frame(tmp_path, **{key: path}))
    assert out['pts_semantic_mask'].dtype == np.int64
    assert (out['pts_semantic_mask'] == 0).all() and \
        out['pts_semantic_mask'].shape == (8,)
    assert len(logged) == 1 and '000042.label' in logged[0][0]
    assert logged[0][1].get('level') == 30  # logging.WARNING
    if source == 'probs':
        np.testing.assert_allclose(out['pts_semantic_prob'], 1 / 19)


def test_bad_contents(tmp_path):
    info = frame(tmp_path)
    p = str(tmp_path / 'raw.label')
    write_point_labels(p, np.array([10] * 7 + [77], np.uint32))
    with pytest.raises(SSCDataError, match=r'raw\.label.*\[77\]'):
        LoadPseudoLabels('label')(dict(info, pseudo_label_path=p))
    p = str(tmp_path / 'range.npy')
    atomic_save_npy(p, np.array([0, 1, 2, 3, 4, 5, 6, 19]))
    with pytest.raises(SSCDataError, match=r'range\.npy.*0\.\.18'):
        LoadPseudoLabels(
            'npy', label_space='train_no_unlabeled')(
                dict(info, pseudo_label_path=p))
    p = str(tmp_path / 'float.npy')
    atomic_save_npy(p, np.zeros(8, np.float32))
    with pytest.raises(SSCDataError, match=r'float\.npy.*integers'):
        LoadPseudoLabels('npy')(dict(info, pseudo_label_path=p))
    p = str(tmp_path / 'junk.npy')
    atomic_write_bytes(p, b'this is not numpy')
    with pytest.raises(SSCDataError, match=r'junk\.npy'):
        LoadPseudoLabels('npy')(dict(info, pseudo_label_path=p))
    p = str(tmp_path / 'cols.npy')
    atomic_save_npy(p, np.zeros((8, 20), np.float32))
    with pytest.raises(SSCDataError, match=r'cols\.npy.*\(N, 19\)'):
        LoadPseudoLabels('probs')(dict(info, pseudo_label_path=p))
    p = str(tmp_path / 'nan.npy')
    bad = np.ones((8, 19), np.float32)
    bad[3, 3] = np.nan
    atomic_save_npy(p, bad)
    with pytest.raises(SSCDataError, match=r'nan\.npy.*NaN'):
        LoadPseudoLabels('probs')(dict(info, pseudo_label_path=p))
    with pytest.raises(KeyError, match='points'):
        LoadPseudoLabels('npy')(dict(pseudo_label_path=p))
    with pytest.raises(ValueError, match='source'):
        LoadPseudoLabels(source='ply')


# --------------------------------------------------------------------------- #
# RaycastVisibility
def test_raycast_transform_grid_and_z_offset():
    pts = np.array([[2.1, 0.1, 0.1, 0]], np.float32)
    t = RaycastVisibility(safety_margin=0, grid=SMALL)
    v0 = t(dict(points=pts))['visibility']
    assert v0.dtype == np.uint8 and v0.shape == (16, 16, 8)
    assert v0[:, 8, 4].tolist() == [1] * 10 + [2] + [0] * 5
    # results' z_offset wins over the argument; the argument is the fallback
    v1 = t(dict(points=pts, z_offset=1))['visibility']
    assert v1[:, 8, 5].tolist() == [1] * 10 + [2] + [0] * 5
    t1 = RaycastVisibility(safety_margin=0, grid=SMALL, z_offset=1)
    np.testing.assert_array_equal(t1(dict(points=pts))['visibility'], v1)
    np.testing.assert_array_equal(
        t1(dict(points=pts, z_offset=0))['visibility'], v0)
    # default grid is SemanticKITTI's
    full = RaycastVisibility()(dict(points=pts))['visibility']
    assert full.shape == SEMANTIC_KITTI_GRID.dims


def test_raycast_transform_backends_and_types():
    rng = np.random.default_rng(2)
    pts = rng.uniform([-1, -2, -1, 0], [4, 2, 1, 1],
                      (300, 4)).astype(np.float32)
    ref = reference_visibility(pts, SMALL_GRID)
    for backend in ('auto', 'numba', 'torch'):
        t = RaycastVisibility(grid=SMALL, backend=backend)
        out = t(dict(points=pts))['visibility']
        assert isinstance(out, np.ndarray)
        np.testing.assert_array_equal(out, ref)
        out = t(dict(points=torch.from_numpy(pts)))['visibility']
        assert isinstance(out, torch.Tensor) and out.dtype == torch.uint8
        np.testing.assert_array_equal(out.numpy(), ref)
    serial = RaycastVisibility(grid=SMALL, parallel=False, num_threads=1)
    np.testing.assert_array_equal(serial(dict(points=pts))['visibility'], ref)


def test_raycast_transform_denoised_oracle():
    pts = np.array([[2.1, 0.1, 0.1, 0]], np.float32)
    gt = np.zeros(SMALL_GRID.dims, np.uint8)
    gt[2, 8, 4], gt[4, 8, 4] = 13, 255
    t = RaycastVisibility(safety_margin=0, grid=SMALL, mode='denoised')
    v = t(dict(points=pts, gt_ssc=gt))['visibility']
    assert v[:6, 8, 4].tolist() == [1, 1, 0, 1, 0, 1]
    v = RaycastVisibility(
        safety_margin=0, grid=SMALL, mode='denoised',
        oracle_ignore='keep')(dict(points=pts, gt_ssc=gt))['visibility']
    assert v[:6, 8, 4].tolist() == [1, 1, 0, 1, 1, 1]
    # the journal's default: no safety dilation
    assert RaycastVisibility(mode='denoised').safety_margin == 0
    assert RaycastVisibility().safety_margin == 5


def test_raycast_transform_errors():
    with pytest.raises(KeyError, match='points'):
        RaycastVisibility()(dict(token='00/000002'))
    with pytest.raises(ValueError, match="'points'"):
        RaycastVisibility(grid=SMALL)(dict(points=np.zeros((3, 2))))
    for kw in (dict(mode='gt'), dict(backend='cuda'), dict(delta=-1),
               dict(safety_margin=2)):
        with pytest.raises(ValueError):
            RaycastVisibility(**kw)
    with pytest.raises(TypeError):
        RaycastVisibility(grid=[1, 2])


# --------------------------------------------------------------------------- #
# BuildPriorTensor
def _scene():
    # voxel (10, 8, 4): 2 car + 1 road; ray through x 0..9 at (y 8, z 4)
    pts = np.array([[2.1, 0.1, 0.1, 0], [2.12, 0.12, 0.12, 0],
                    [2.15, 0.11, 0.13, 0], [1.1, 1.1, 0.5, 0]], np.float32)
    lab = np.array([1, 9, 1, 0])  # the last point is unlabelled
    return pts, lab


@pytest.mark.parametrize('semantic, visibility, num_states, row, lone', [
    (True, True, 21, [19] * 10 + [0] + [20] * 5, 20),
    (True, False, 21, [20] * 10 + [0] + [20] * 5, 20),
    (False, True, 3, [1] * 10 + [0] + [2] * 5, 0),
    (False, False, 2, [1] * 10 + [0] + [1] * 5, 0),
])
def test_build_prior_layouts(semantic, visibility, num_states, row, lone):
    pts, lab = _scene()
    res = dict(points=pts, pts_semantic_mask=lab)
    res = RaycastVisibility(safety_margin=0, grid=SMALL)(res)
    out = BuildPriorTensor(
        semantic=semantic, visibility=visibility, grid=SMALL)(
            dict(res))
    prior = out['prior']
    assert out['num_states'] == num_states
    assert prior.dtype == np.uint8 and prior.shape == (16, 16, 8)
    assert prior[:, 8, 4].tolist() == row
    # the unlabelled point's voxel (5, 13, 6): occupied, class-less
    assert prior[5, 13, 6] == lone
    assert prior.max() < num_states
    # without the visibility grid in results the same prior comes out
    if not visibility:
        res.pop('visibility')
        again = BuildPriorTensor(
            semantic=semantic, visibility=False,
            grid=SMALL)(dict(res))['prior']
        np.testing.assert_array_equal(again, prior)


def test_build_prior_onehot_and_z_offset():
    pts, lab = _scene()
    res = RaycastVisibility(grid=SMALL)(
        dict(points=pts, pts_semantic_mask=lab, z_offset=1))
    idx = BuildPriorTensor(grid=SMALL)(dict(res))
    assert idx['prior'][10, 8, 5] == 0 and idx['prior'][10, 8, 4] == 20
    oh = BuildPriorTensor(grid=SMALL, encoding='onehot')(dict(res))
    assert oh['prior'].dtype == np.float32
    assert oh['prior'].shape == (21, 16, 16, 8)
    np.testing.assert_array_equal(np.argmax(oh['prior'], axis=0), idx['prior'])


def test_build_prior_errors():
    pts, lab = _scene()
    with pytest.raises(KeyError, match="'visibility'.*RaycastVisibility"):
        BuildPriorTensor(grid=SMALL)(dict(points=pts, pts_semantic_mask=lab))
    with pytest.raises(KeyError, match="pts_semantic_mask.*LoadPseudoLabels"):
        BuildPriorTensor(visibility=False, grid=SMALL)(dict(points=pts))
    with pytest.raises(ValueError, match=r'00/000003.*0\.\.19'):
        BuildPriorTensor(
            visibility=False, grid=SMALL)(
                dict(
                    points=pts,
                    pts_semantic_mask=np.array([1, 2, 3, 40]),
                    token='00/000003'))
    with pytest.raises(ValueError, match='encoding'):
        BuildPriorTensor(encoding='bits')


# --------------------------------------------------------------------------- #
# pipelines
def test_cross_scope_compose(tmp_path):
    # mmcv's Compose builds from mmcv's registry (the mmengine root), a
    # foreign scope: only the 'sscp.' prefix reaches our transforms
    scope = MMCV_TRANSFORMS.scope
    assert scope != 'sscp'
    label = str(tmp_path / 'p.label')
    pts, _ = _scene()
    write_point_labels(label, np.array([10, 40, 10, 0], np.uint32))
    with DefaultScope.overwrite_default_scope(scope):
        with pytest.raises(KeyError, match='RaycastVisibility'):
            Compose([dict(type='RaycastVisibility')])
        pipe = Compose([
            dict(type='sscp.LoadPseudoLabels', source='label'),
            dict(type='sscp.RaycastVisibility', safety_margin=0, grid=SMALL),
            dict(type='sscp.BuildPriorTensor', grid=SMALL),
            dict(type='RandomFlip', prob=0.0),  # mmcv's own
            dict(type='sscp.RandomFlipSSC', flip_ratio_y=0.0, grid=SMALL),
            dict(type='sscp.PackSSCInputs'),
        ])
    out = pipe(dict(points=pts, pseudo_label_path=label, token='00/000000'))
    prior = out['inputs']['prior']
    assert prior.dtype == torch.uint8 and prior.shape == (16, 16, 8)
    assert prior[10, 8, 4] == 0 and prior[0, 8, 4] == 19
    assert out['data_samples'].num_states == 21
    assert out['data_samples'].flip_y is False


def test_real_frame_pipeline_matches_reference(real_root):
    seq = osp.join(real_root, 'sequences', '00')
    info = dict(
        lidar_path=osp.join(seq, 'velodyne', '000000.bin'),
        pts_semantic_mask_path=osp.join(seq, 'labels', '000000.label'),
        z_offset=1,
        token='00/000000')
    pipe = Compose([
        dict(type='sscp.LoadLidarScan'),
        dict(type='sscp.LoadPseudoLabels', source='gt'),
        dict(type='sscp.RaycastVisibility'),
        dict(type='sscp.BuildPriorTensor')
    ])
    out = pipe(info)
    grid = SEMANTIC_KITTI_GRID.with_z_offset(1)
    vis = reference_visibility(out['points'], grid)
    ref = reference_prior(out['points'], out['pts_semantic_mask'], grid, vis)
    same = float((out['prior'] == ref).mean())
    print(f'prior identical to the reference: {same:.7f}')
    np.testing.assert_array_equal(out['visibility'], vis)
    np.testing.assert_array_equal(out['prior'], ref)
    counts = np.bincount(out['prior'].ravel(), minlength=21)
    assert counts[19] > 50000 and counts[8] > 500  # empty, road
    assert out['num_states'] == 21
