"""Renderers: the matplotlib BEV/slice fallback, open3d offscreen, the
backend probe (crash / hang / fallback) and the composed PNG."""
import logging

import numpy as np
import pytest
from PIL import Image

from sscp_plugin.core.grid import VoxelGrid
from sscp_plugin.core.prior_states import prior_states
from sscp_plugin.visualization import render_open3d as ro
from sscp_plugin.visualization import visualizer as vz
from sscp_plugin.visualization.colors import EMPTY_COLOR, UNKNOWN_COLOR
from sscp_plugin.visualization.compose import compose_panels
from sscp_plugin.visualization.render_matplotlib import (
    bev_image, render_panel_matplotlib, side_slice_image)
from sscp_plugin.visualization.scene import (labels_panel, prior_panel,
                                             scan_panel)
from tests._switches import import_open3d, require_open3d

CAR, ROAD = (100, 150, 245), (255, 0, 255)
WHITE = (255, 255, 255)
GRID = VoxelGrid(dims=(4, 6, 3))


def _px(img, r, c):
    return tuple(int(v) for v in img[r, c])


def _colours(img):
    return {tuple(c) for c in np.unique(img.reshape(-1, 3), axis=0)}


@pytest.fixture
def labels():
    lab = np.zeros(GRID.dims, np.uint8)
    lab[0, 0, 0] = 9
    lab[0, 0, 2] = 1  # column (0, 0): the car on top wins
    lab[2, 3, 1] = 9  # a road voxel in the middle layer
    lab[3, 5, 2] = 255  # ignored: not drawn
    return lab


# --------------------------------------------------------------------------- #
def test_bev_shows_the_top_voxel_shaded_by_height(labels):
    img = bev_image(labels_panel(labels, GRID, 'gt'))
    assert img.shape == (4, 6, 3)
    # forward (x) is up, left (+y) is left: voxel (i, j) -> row 3 - i,
    # column 5 - j. Shade 0.6 + 0.4 (k + 1) / 3.
    assert _px(img, 3, 5) == CAR  # k = 2: factor 1
    assert _px(img, 1, 2) == (221, 0, 221)  # k = 1: 255 * 0.8667
    assert _px(img, 0, 0) == WHITE  # 255 is not drawn
    assert (img == 255).all(axis=2).sum() == 4 * 6 - 2


def test_prior_bev_distinguishes_empty_and_unknown():
    prior = np.full(GRID.dims, 20, np.uint8)  # UNKNOWN everywhere
    prior[1, 1, 2] = 19  # EMPTY only
    prior[2, 2, :2] = 19
    prior[2, 2, 2] = 0  # car on top of EMPTY
    img = bev_image(prior_panel(prior, prior_states(True, True), GRID))
    assert _px(img, 2, 4) == EMPTY_COLOR  # voxel column (1, 1)
    assert _px(img, 1, 3) == CAR  # column (2, 2)
    assert _px(img, 3, 5) == UNKNOWN_COLOR  # column (0, 0)
    assert len(_colours(img)) == 3


def test_side_slice_and_scan_bev(labels):
    sl = side_slice_image(labels_panel(labels, GRID, 'gt'), row=3)
    assert sl.shape == (3, 4, 3)  # z rows (top first), x
    assert _px(sl, 1, 2) == ROAD  # voxel (2, 3, 1)
    assert _px(sl, 0, 2) == WHITE
    pts = np.array(
        [[0.1, -25.5, -1.9, 0], [0.1, -25.5, -1.5, 0], [0.7, -24.5, -1.9, 0]],
        np.float32)
    panel = scan_panel(pts, GRID)
    img = bev_image(panel)
    hi, lo = panel.point_colors(np.array([[0, 0, -1.5], [0, 0, -1.9]]))
    # points 1 and 2 share voxel column (0, 0): the higher one is shown
    assert _px(img, 3, 5) == tuple(hi)
    # point 3: x = 0.7 -> i = 3, y = -24.5 -> j = 5 -> row 0, column 0
    assert _px(img, 0, 0) == tuple(lo)
    assert (img != 255).any(axis=2).sum() == 2


def test_matplotlib_panel_layout(labels):
    img = render_panel_matplotlib(labels_panel(labels, GRID, 'gt'), (200, 150))
    assert img.shape == (150, 200, 3)
    # square voxels of s = min(200 / 6, (150 - 6 gap) / (4 + 3)) = 20.57 px:
    # BEV 82 x 123 px at the top, centred (columns 38..160), the slice
    # (62 px high) below the gap
    assert _px(img, 81, 160) == CAR  # voxel column (0, 0)
    assert _px(img, 81, 161) == WHITE  # right of the BEV
    assert _px(img, 0, 37) == WHITE and _px(img, 0, 38) == WHITE
    assert (221, 0, 221) in _colours(img)  # the shaded road voxel


def test_compose_rejects_bad_panels():
    with pytest.raises(ValueError, match='at least one'):
        compose_panels([], [])
    with pytest.raises(ValueError, match='titles'):
        compose_panels([np.zeros((4, 4, 3), np.uint8)], ['a', 'b'])
    with pytest.raises(ValueError, match=r'must all be \(4, 4, 3\)'):
        compose_panels(
            [np.zeros((4, 4, 3), np.uint8),
             np.zeros((5, 4, 3), np.uint8)], ['a', 'b'])


# --------------------------------------------------------------------------- #
def _frame(dims=(32, 32, 8)):
    """A small street: road slab, two cars, a building wall, GT-ignored sky,
    and a prior with classes, EMPTY rays and UNKNOWN shadow."""
    gt = np.zeros(dims, np.uint8)
    gt[:, :, 0] = 9
    gt[:, :4, :6] = 13
    gt[10:14, 12:15, 1:3] = 1
    gt[20:24, 20:23, 1:3] = 1
    gt[:, 28:, 0] = 11
    gt[:, :, 6:] = 255
    prior = np.full(dims, 20, np.uint8)
    prior[:24, 4:28, 1:6] = 19
    prior[::2, 5:27, 0] = 8
    prior[10, 12:15, 1] = 0
    pts = np.stack([
        np.linspace(0.1, 6.3, 300),
        np.linspace(-25.5, -19.3, 300),
        np.linspace(-1.9, -0.8, 300),
        np.zeros(300)
    ], 1)
    return dict(
        points=pts.astype(np.float32), prior=prior, pred=gt.copy(), gt=gt)


def _check_png(path, size):
    with Image.open(path) as im:
        assert im.size == size and im.mode == 'RGB'
        arr = np.asarray(im)
    return arr


def test_render_ssc_matplotlib_png(tmp_path):
    out = tmp_path / 'sub' / 'frame.png'
    img = vz.render_ssc(
        str(out),
        **_frame(),
        backend='matplotlib',
        panel_size=(200, 160),
        header='08/000000',
        num_states=21)
    # 4 panels of 200 px; height = header 30 + title 26 + panel 160 +
    # legend (car, road, sidewalk, building, prior: empty, prior: unknown =
    # 6 entries, 800 // 150 = 5 per row -> 2 rows x 22 + 2 x 10) = 280
    arr = _check_png(out, (800, 280))
    assert (arr == img).all()
    colours = _colours(arr)
    assert len(colours) > 50  # shading, text anti-aliasing, height map
    assert {CAR, ROAD, EMPTY_COLOR, UNKNOWN_COLOR} <= colours
    assert not [p for p in out.parent.iterdir() if p.suffix == '.tmp']


def test_render_ssc_hides_unscored_predictions(tmp_path):
    frame = _frame()
    frame['pred'][:, :, 7] = 1  # cars in the GT-ignored sky
    shown = vz.build_panels(pred=frame['pred'], gt=frame['gt'])[0]
    assert not (shown.data[:, :, 6:] > 0).any()
    assert 'unscored' in shown.title
    raw = vz.build_panels(
        pred=frame['pred'], gt=frame['gt'], hide_unscored=False)[0]
    assert (raw.data[:, :, 7] == 1).all()


def test_render_ssc_input_errors():
    with pytest.raises(ValueError, match='nothing to draw'):
        vz.render_ssc(backend='matplotlib')
    with pytest.raises(ValueError, match='one shape'):
        vz.build_panels(
            prior=np.zeros((4, 4, 2), np.uint8),
            gt=np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(ValueError, match="panel 'ground truth'.*ids \\[30\\]"):
        vz.build_panels(gt=np.full((4, 4, 2), 30, np.uint8))
    with pytest.raises(ValueError, match='backend must be'):
        vz.resolve_backend('vtk')


# --------------------------------------------------------------------------- #
@pytest.fixture
def fresh_probe():
    ro.reset_open3d_status()
    vz._WARNED.clear()
    yield
    ro.reset_open3d_status()


def test_probe_reports_a_crashing_renderer(fresh_probe, monkeypatch):
    import_open3d()
    monkeypatch.setattr(ro, '_PROBE', 'import os; os.abort()')
    ok, reason = ro.open3d_status()
    assert not ok and 'crashed with SIGABRT' in reason
    # cached: the probe does not run again
    monkeypatch.setattr(ro, '_PROBE', 'raise SystemExit(0)')
    assert ro.open3d_status() == (ok, reason)


def test_probe_times_out_on_a_hanging_renderer(fresh_probe, monkeypatch):
    import_open3d()
    monkeypatch.setattr(ro, '_PROBE', 'import time; time.sleep(30)')
    ok, reason = ro.open3d_status(timeout=1)
    assert not ok and 'hung for 1 s' in reason


def test_auto_falls_back_to_matplotlib_with_a_warning(fresh_probe, monkeypatch,
                                                      caplog):
    monkeypatch.setattr(ro, '_probe', lambda timeout:
                        (False, 'no renderer (test)'))
    logged = []
    monkeypatch.setattr(vz, 'print_log', lambda msg, **kw: logged.append(
        (msg, kw)))
    assert vz.resolve_backend('auto') == 'matplotlib'
    assert vz.resolve_backend('auto') == 'matplotlib'
    assert len(logged) == 1  # warned once per reason
    msg, kw = logged[0]
    assert 'no renderer (test)' in msg and 'matplotlib' in msg
    assert kw['level'] == logging.WARNING
    with pytest.raises(RuntimeError, match='no renderer \\(test\\)'):
        vz.resolve_backend('open3d')
    img = vz.render_ssc(
        gt=_frame()['gt'], backend='auto', panel_size=(100, 80))
    assert img.shape[1] == 100


@pytest.fixture(scope='module')
def open3d_ok():
    """open3d must render with ``SSCP_REQUIRE_OPEN3D=1`` (.ci/run installs
    the apt packages and sets it); elsewhere the 3-D tests skip, saying
    why."""
    ok, reason = ro.open3d_status()
    if not ok:
        if require_open3d():
            pytest.fail(
                f'SSCP_REQUIRE_OPEN3D=1 but open3d offscreen rendering '
                f'fails: {reason}')
        pytest.skip(reason)


def test_open3d_backend_png(open3d_ok, tmp_path):
    out = tmp_path / 'o3d.png'
    img = vz.render_ssc(
        str(out),
        **_frame(),
        backend='open3d',
        panel_size=(320, 240),
        num_states=21)
    # 4 x 320 px; header 30 + title 26 + 240 + legend (6 entries, 8 per
    # row -> 1 row: 22 + 20) = 338
    arr = _check_png(out, (1280, 338))
    assert (arr == img).all()
    colours = _colours(arr)
    assert len(colours) > 50
    # top faces are drawn unshaded and unlit: exact palette colours; the
    # prior's canvas is exactly the UNKNOWN grey
    assert {CAR, ROAD, UNKNOWN_COLOR, EMPTY_COLOR} <= colours
    prior_panel_px = arr[56:56 + 240, 320:640]
    assert _px(prior_panel_px, 2, 2) == UNKNOWN_COLOR
    gt_panel_px = arr[56:56 + 240, 960:1280]
    assert _px(gt_panel_px, 2, 2) == WHITE


def test_open3d_scan_panel_differs_by_height(open3d_ok):
    pts = _frame()['points']
    img = ro.render_panel_open3d(
        scan_panel(pts, VoxelGrid(dims=(32, 32, 8))), (160, 120))
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert len(_colours(img)) > 10
