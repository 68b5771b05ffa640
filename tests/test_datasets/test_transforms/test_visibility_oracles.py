"""The two visibility oracles on a hand-built scene, states worked out by hand.

Grid: 16 x 16 x 8 voxels of 0.2 m from (0, -1.6, -0.8); the sensor at the
origin sits in voxel (0, 8, 4).

* Return A at (2.1, 0.1, 0.1), voxel (10, 8, 4), GT class 9. Its ray
  direction is (0.9977, 0.0475, 0.0475); markers at t = 0.2 k, k = 1..10
  (t < 2.1048) have x = 0.1995 k, so marker k lands in voxel (k - 1, 8, 4):
  voxels (0..9, 8, 4) are crossed, each once.
* Return B at (0.5, -1.0, 0.1), voxel (2, 3, 4), GT *empty* (a return where
  GT says empty, e.g. a moving object). Its markers land in (0, 7, 4),
  (0, 6, 4), (1, 5, 4), (1, 4, 4) and its own voxel.
* GT: empty everywhere except (3, 8, 4) = 13 and (5, 8, 4) = 255 on A's ray,
  (10, 8, 4) = 9 (A), (12, 8, 4) = 11 behind A, (2, 2, 3) = 255 off every ray.

Voxels of interest: (2, 2, 2) GT-empty, no ray crosses it; (8, 8, 4) and
(9, 8, 4) GT-empty, crossed, inside A's 5 x 5 x 5 safety cube (i in 8..12);
(10, 7, 4) GT-empty, not crossed, inside the cube; (11, 8, 4) GT-empty
behind A (no ray).
"""
import glob
import os.path as osp

import numpy as np
import pytest
import torch
from mmcv.transforms import Compose
from mmengine.config import Config
from mmengine.registry import DefaultScope

import sscp_plugin  # noqa: F401  (registers the sscp scope)
from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.datasets.prior_stage import dataset_pipeline
from sscp_plugin.datasets.transforms.priors import RaycastVisibility
from sscp_plugin.ops import oracle_visibility

U, E, O = 0, 1, 2  # noqa: E741 (the state letters of the docstring)
GRID = dict(min_bound=(0.0, -1.6, -0.8), voxel_size=0.2, dims=(16, 16, 8))
POINTS = np.array([[2.1, 0.1, 0.1, 0.5], [0.5, -1.0, 0.1, 0.5]], np.float32)
REPO = osp.dirname(
    osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__)))))


def gt_scene():
    gt = np.zeros(GRID['dims'], np.uint8)
    gt[3, 8, 4], gt[5, 8, 4] = 13, 255
    gt[10, 8, 4], gt[12, 8, 4] = 9, 11
    gt[2, 2, 3] = 255
    return gt


def run(points=POINTS, **kw):
    t = RaycastVisibility(grid=GRID, **kw)
    return t(dict(points=points, gt_ssc=gt_scene()))['visibility']


def test_icip_oracle_on_the_hand_built_scene():
    vis = run(mode='oracle')
    # A's row: every GT-empty voxel EMPTY, ray or not, safety cube or not;
    # GT-occupied (13) and GT-ignored (255) without a return UNKNOWN
    assert vis[:16, 8,
               4].tolist() == [E, E, E, U, E, U, E, E, E, E, O, E, U, E, E, E]
    assert vis[2, 2, 2] == E  # GT-empty, no ray crosses it
    assert vis[10, 7, 4] == E  # GT-empty inside the safety cube, no ray
    assert vis[2, 2, 3] == U  # GT-ignored, off every ray
    assert vis[2, 3, 4] == O  # a return where GT says empty stays occupied
    # everything else is GT-empty: 2048 voxels - 5 non-empty GT - 1 return
    # on GT-empty = 2042 EMPTY; 2 OCCUPIED; U = (3,8,4), (5,8,4), (12,8,4),
    # (2,2,3)
    assert np.bincount(vis.ravel(), minlength=3).tolist() == [4, 2042, 2]


def test_icip_oracle_ignores_delta_and_safety_margin():
    base = run(mode='oracle')
    for kw in (dict(safety_margin=5), dict(safety_margin=9, delta=0.05)):
        np.testing.assert_array_equal(run(mode='oracle', **kw), base)
    assert RaycastVisibility(mode='oracle', safety_margin=5).safety_margin \
        == 0


def test_denoised_oracle_on_the_hand_built_scene():
    vis = run(mode='denoised')  # default margin: 0, as the journal ran it
    # A's ray minus the GT-occupied / GT-ignored voxels; no ray → UNKNOWN
    assert vis[:16, 8,
               4].tolist() == [E, E, E, U, E, U, E, E, E, E, O, U, U, U, U, U]
    assert vis[2, 2, 2] == U  # GT-empty but no ray: the journal's oracle
    assert vis[10, 7, 4] == U  # does not know it
    assert vis[2, 3, 4] == O
    assert [vis[v] for v in ((0, 7, 4), (0, 6, 4), (1, 5, 4), (1, 4, 4))
            ] == [E] * 4  # B's ray
    assert np.bincount(
        vis.ravel(), minlength=3).tolist() == [2048 - 12 - 2, 12, 2]
    keep = run(mode='denoised', oracle_ignore='keep')
    assert keep[5, 8, 4] == E and keep[3, 8, 4] == U
    # with the ICIP safety cube the crossed voxels next to A are demoted
    cube = run(mode='denoised', safety_margin=5)
    assert cube[8, 8, 4] == U and cube[9, 8, 4] == U and cube[7, 8, 4] == E


def test_ours_on_the_hand_built_scene_reads_no_gt():
    vis = run(mode='ours')  # margin 5
    assert vis[:16, 8, 4].tolist() == [E] * 8 + [U, U, O] + [U] * 5
    assert vis[2, 2, 2] == U
    # B's cube (i 0..4, j 1..5, k 2..6) demotes (1, 5, 4) and (1, 4, 4)
    assert [vis[v] for v in ((0, 7, 4), (0, 6, 4), (1, 5, 4), (1, 4, 4))
            ] == [E, E, U, U]
    np.testing.assert_array_equal(
        RaycastVisibility(grid=GRID)(dict(points=POINTS))['visibility'], vis)


def test_oracles_need_the_target():
    for mode in ('oracle', 'denoised'):
        with pytest.raises(KeyError, match='00/000001.*gt_ssc.*LoadSSCTarget'):
            RaycastVisibility(
                grid=GRID, mode=mode)(
                    dict(points=POINTS, token='00/000001'))
        with pytest.raises(ValueError, match='00/000001.*gt_ssc.*shape'):
            RaycastVisibility(
                grid=GRID, mode=mode)(
                    dict(
                        points=POINTS,
                        token='00/000001',
                        gt_ssc=np.zeros((2, 2, 2), np.uint8)))


def test_icip_oracle_tensor_in_tensor_out():
    grid = VoxelGrid(**GRID)
    out = oracle_visibility(torch.from_numpy(POINTS), gt_scene(), grid)
    assert isinstance(out, torch.Tensor) and out.dtype == torch.uint8
    np.testing.assert_array_equal(out.numpy(), run(mode='oracle'))
    out = RaycastVisibility(
        grid=GRID, mode='oracle')(
            dict(points=torch.from_numpy(POINTS), gt_ssc=gt_scene()))
    assert isinstance(out['visibility'], torch.Tensor)


# --------------------------------------------------------------------------- #
# the same scene through the pipelines of the vis-gt / vis-dn configs
def _prior_steps(cfg_path):
    cfg = Config.fromfile(cfg_path)
    steps = [
        dict(t, grid=GRID) if t['type'] == 'RaycastVisibility' else t
        for t in dataset_pipeline(cfg.val_dataloader.dataset)
        if t['type'] == 'RaycastVisibility'
    ]
    assert len(steps) == 1, cfg_path
    return steps


VIS_GT = sorted(glob.glob(osp.join(REPO, 'configs', '*', '*_vis-gt_*.py')))
VIS_DN = sorted(glob.glob(osp.join(REPO, 'configs', '*', '*_vis-dn_*.py')))


@pytest.mark.parametrize(
    'path', VIS_GT, ids=lambda p: osp.basename(p).split('_')[0])
def test_vis_gt_configs_run_the_icip_oracle(path):
    with DefaultScope.overwrite_default_scope('sscp'):
        pipe = Compose(_prior_steps(path))
    out = pipe(dict(points=POINTS.copy(), gt_ssc=gt_scene()))
    np.testing.assert_array_equal(out['visibility'], run(mode='oracle'))
    assert out['visibility'][2, 2, 2] == E


@pytest.mark.parametrize(
    'path', VIS_DN, ids=lambda p: osp.basename(p).split('_')[0])
def test_vis_dn_configs_run_the_denoised_oracle_without_margin(path):
    with DefaultScope.overwrite_default_scope('sscp'):
        pipe = Compose(_prior_steps(path))
    out = pipe(dict(points=POINTS.copy(), gt_ssc=gt_scene()))
    assert out['visibility'][:12, 8, 4].tolist() == [
        E, E, E, U, E, U, E, E, E, E, O, U
    ]
    assert out['visibility'][2, 2, 2] == U


def test_there_are_vis_gt_and_vis_dn_configs():

    def models(paths):
        return sorted(osp.basename(p).split('_')[0] for p in paths)

    # the paper's Tab. 2 (c), (f) + the point models + the demo upper bound
    assert models(VIS_GT) == [
        'js3c-net', 'lmscnet-ss', 'lmscnet-ss', 'semcity-ae', 'ssa-sc'
    ]
    assert models(VIS_DN) == ['lmscnet-ss', 'semcity-ae']
