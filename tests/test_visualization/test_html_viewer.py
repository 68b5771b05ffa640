"""The HTML voxel viewer: the page's data, errors and atomic write, then the
real page in headless Chromium (WebGL on SwiftShader): colours on screen, the
frame slider, the layer toggles and the coordinates the script rebuilds.

The browser tests skip without selenium / chromium / chromedriver unless
``SSCP_REQUIRE_BROWSER=1`` (.ci/run), which makes them fail instead.
"""
import base64
import importlib.util
import io
import json
import os
import os.path as osp
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID, VoxelGrid
from sscp_plugin.core.label_map import SEMANTIC_KITTI
from sscp_plugin.core.prior_states import prior_states
from sscp_plugin.visualization import (ViewerLayer, label_layer, prior_layer,
                                       write_html_viewer)
from sscp_plugin.visualization.colors import EMPTY_COLOR, UNKNOWN_COLOR
from tests._switches import env_flag

TOOL = osp.join(
    osp.dirname(__file__), '..', '..', 'tools', 'dev', 'viewer_screenshot.py')
CAR, ROAD, BUILDING, VEG = (
    tuple(int(v) for v in SEMANTIC_KITTI.palette[c]) for c in (1, 9, 13, 15))
DIMS = SEMANTIC_KITTI_GRID.dims


def _require(reason: str):
    """Skip for ``reason``; fail under ``SSCP_REQUIRE_BROWSER=1``."""
    if env_flag('SSCP_REQUIRE_BROWSER'):
        pytest.fail(f'SSCP_REQUIRE_BROWSER=1 but {reason}')
    pytest.skip(reason)


try:
    import plotly  # noqa: F401
except ImportError as exc:  # a test dependency (the 'vis' extra)
    _require(f'plotly is not installed ({exc})')


def _tool():
    spec = importlib.util.spec_from_file_location('sscp_viewer_screenshot',
                                                  TOOL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _scene0():
    pred = np.zeros(DIMS, np.uint8)
    pred[100:140, 100:140, 0:8] = 1  # car
    pred[140:200, 140:200, 0:2] = 9  # road
    gt = np.zeros(DIMS, np.uint8)
    gt[20:60, 190:230, 0:12] = 13  # building
    gt[0:5, 0:5, 0:5] = 255  # ignore: never drawn
    return {'prediction': label_layer(pred), 'ground truth': label_layer(gt)}


def _scene1():
    pred = np.zeros(DIMS, np.uint8)
    pred[60:120, 150:220, 0:10] = 15  # vegetation
    return {'prediction': label_layer(pred)}


def _data(path: str) -> dict:
    text = open(path, encoding='utf-8').read()
    m = re.search(
        r'<script type="application/json" id="sscp-data">(.*?)'
        r'</script>', text, re.S)
    assert m, 'no embedded data block'
    return json.loads(m.group(1))


def _indices(cls: dict) -> np.ndarray:
    return np.frombuffer(base64.b64decode(cls['idx']), '<u4')


# ---------------------------------------------------------------------- #
# the page without a browser
def test_page_is_self_contained(tmp_path):
    path = str(tmp_path / 'v.html')
    assert write_html_viewer(path, [_scene0(), _scene1()],
                             ['000000', '000005']) == path
    assert os.listdir(tmp_path) == ['v.html']
    text = open(path, encoding='utf-8').read()
    tags = re.findall(r'<(?:script|link|img|iframe)\b[^>]*>', text, re.I)
    assert tags and not [t for t in tags if re.search(r'\b(src|href)=', t)]
    assert not re.search(r'<script[^>]+src=["\']?https?://', text, re.I)
    assert '@@' not in text.split('<script>')[0]
    assert 'id="frame-slider"' in text
    assert text.count('<script') == 3  # data, plotly.min.js, the viewer


def test_page_data_round_trip(tmp_path):
    path = str(tmp_path / 'v.html')
    write_html_viewer(
        path, [_scene0(), _scene1()], ['000000', '000005'],
        title='a <b> & "c"')
    text = open(path, encoding='utf-8').read()
    assert '<title>a &lt;b&gt; &amp; &quot;c&quot;</title>' in text
    data = _data(path)
    assert data['layers'] == ['prediction', 'ground truth']
    assert [f['name'] for f in data['frames']] == ['000000', '000005']
    assert data['grid']['dims'] == list(DIMS)
    f0, f1 = data['frames']
    assert set(f1['layers']) == {'prediction'}  # no GT on frame 1
    pred = _scene0()['prediction'].ids
    classes = f0['layers']['prediction']['classes']
    assert [(c['id'], c['name']) for c in classes] == [(1, 'car'), (9, 'road')]
    assert classes[0]['color'] == '#%02x%02x%02x' % CAR
    for c in classes:
        want = np.flatnonzero(pred.reshape(-1) == c['id'])
        np.testing.assert_array_equal(_indices(c), want)
        assert c['count'] == want.size
    gt = f0['layers']['ground truth']
    assert [c['id'] for c in gt['classes']] == [13]  # 0 and 255 hidden
    assert gt['total'] == 40 * 40 * 12 and gt['note'] == ''


def test_ids_outside_palette_and_custom_hidden(tmp_path):
    ids = np.zeros((4, 3, 2), np.int16)
    ids[0, 0, 0], ids[1, 1, 1], ids[2, 2, 0], ids[3, 0, 1] = 1, 2, 7, -3
    pal = np.array([[0, 0, 0], [255, 0, 0], [0, 255, 0]], np.uint8)
    layer = ViewerLayer(ids, pal, ['a', 'b', 'c'], hidden=(2, ))
    path = str(tmp_path / 'v.html')
    write_html_viewer(path, [{'x': layer}], grid=VoxelGrid(dims=(4, 3, 2)))
    (cls0,
     cls1), = [f['layers']['x']['classes'] for f in _data(path)['frames']]
    assert (cls0['id'], cls1['id']) == (0, 1)  # 0 not hidden here
    assert _indices(cls1).tolist() == [0]
    assert cls0['count'] == ids.size - 4  # 2 hidden, 7 and -3 undrawable


def test_cap_keeps_a_deterministic_stride(tmp_path):
    ids = np.zeros(DIMS, np.uint8)
    ids[10:20, 10:20, 0:10] = 1
    ids[30:40, 30:40, 0:5] = 9  # 1500 drawn voxels
    path = str(tmp_path / 'v.html')
    write_html_viewer(path, [{'prediction': label_layer(ids)}], max_voxels=400)
    layer = _data(path)['frames'][0]['layers']['prediction']
    assert (layer['total'], layer['stride'], layer['shown']) == (1500, 4, 375)
    assert layer['note'] == ('showing 375 of 1,500 voxels (every 4th, '
                             'max_voxels=400)')
    kept = np.flatnonzero(ids.reshape(-1))[::4]
    got = np.concatenate([_indices(c) for c in layer['classes']])
    np.testing.assert_array_equal(np.sort(got), kept)
    # the same input gives the same page
    again = str(tmp_path / 'w.html')
    write_html_viewer(
        again, [{
            'prediction': label_layer(ids)
        }], max_voxels=400)
    assert open(path, 'rb').read() == open(again, 'rb').read()


def test_write_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / 'sub' / 'v.html'
    write_html_viewer(str(path), [_scene1()])
    old = path.read_bytes()
    write_html_viewer(str(path), [_scene0()])  # replaces it
    assert path.read_bytes() != old and os.listdir(path.parent) == ['v.html']
    new = path.read_bytes()

    def boom(src, dst):
        raise OSError('disk full')

    monkeypatch.setattr(os, 'replace', boom)
    with pytest.raises(OSError, match='disk full'):
        write_html_viewer(str(path), [_scene1()])
    assert path.read_bytes() == new and os.listdir(path.parent) == ['v.html']


def _layer(**kw):
    base = dict(
        ids=np.zeros(DIMS, np.uint8),
        palette=SEMANTIC_KITTI.palette,
        names=SEMANTIC_KITTI.class_names)
    base.update(kw)
    return ViewerLayer(**base)


def _one(**kw):
    return [dict(p=_layer(**kw))]


@pytest.mark.parametrize('frames,names,match', [
    ([], None, 'no frames'),
    ([{}], None, 'non-empty'),
    (dict(prediction=_layer()), None, 'sequence'),
    (_one(), ['a', 'b'], '2 frame names for 1 frames'),
    (_one(ids=np.zeros((256, 256), np.uint8)), None, '3-D'),
    (_one(ids=np.zeros((8, 8, 8), np.uint8)), None, 'grid is'),
    (_one(ids=np.zeros(DIMS, np.float32)), None, 'integers'),
    (_one(palette=np.zeros((20, 4), np.uint8)), None, r'\(K, 3\)'),
    (_one(palette=np.full((20, 3), 300)), None, '0..255'),
    (_one(names=['a', 'b']), None, '2 names for a palette of 20'),
    ([dict(p=np.zeros(DIMS))], None, 'expected a ViewerLayer'),
])
def test_bad_input_names_the_path(tmp_path, frames, names, match):
    path = str(tmp_path / 'bad.html')
    with pytest.raises(ValueError, match=match) as err:
        write_html_viewer(path, frames, names)
    assert path in str(err.value)
    assert os.listdir(tmp_path) == []


def test_bad_max_voxels(tmp_path):
    with pytest.raises(ValueError, match='max_voxels'):
        write_html_viewer(str(tmp_path / 'v.html'), [_scene1()], max_voxels=0)


def test_missing_plotly_says_how_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, 'plotly', None)
    monkeypatch.setitem(sys.modules, 'plotly.offline', None)
    with pytest.raises(ImportError, match=r'pip install "sscp_plugin\[vis\]"'):
        write_html_viewer(str(tmp_path / 'v.html'), [_scene1()])
    assert os.listdir(tmp_path) == []


def test_label_and_prior_layers():
    lab = label_layer(np.zeros(DIMS, np.uint8))
    assert tuple(lab.hidden) == (0, 255) and lab.names[1] == 'car'
    np.testing.assert_array_equal(lab.palette, SEMANTIC_KITTI.palette)
    full = prior_states(True, True)
    pri = prior_layer(np.zeros(DIMS, np.uint8), full)
    assert tuple(pri.hidden) == (full.empty, full.unknown) == (19, 20)
    assert len(pri.names) == len(pri.palette) == 21
    assert pri.names[0] == 'car' and tuple(pri.palette[0]) == CAR
    assert tuple(pri.palette[19]) == EMPTY_COLOR
    assert tuple(pri.palette[20]) == UNKNOWN_COLOR
    base = prior_layer(np.zeros(DIMS, np.uint8), prior_states(False, False))
    assert tuple(
        base.hidden) == (1, ) and base.names == ['occupied', 'unknown']


# ---------------------------------------------------------------------- #
# the page in headless Chromium
@pytest.fixture(scope='module')
def tool():
    return _tool()


@pytest.fixture(scope='module')
def driver(tool):
    try:
        import selenium  # noqa: F401
    except ImportError as exc:
        _require(f'selenium is not installed ({exc})')
    chrome, chromedriver = tool.find_browser()
    if chrome is None or chromedriver is None:
        _require(f'chromium / chromedriver not found (got {chrome}, '
                 f'{chromedriver}; apt-get install chromium chromium-driver)')
    try:
        drv = tool.chrome_driver()
    except Exception as exc:  # a broken install: report, do not hide
        _require(f'headless chromium does not start: {exc}')
    yield drv
    drv.quit()


@pytest.fixture(scope='module')
def pages(tmp_path_factory):
    root = tmp_path_factory.mktemp('viewer')
    two = str(root / 'two_frames.html')
    write_html_viewer(two, [_scene0(), _scene1()], ['000000', '000005'])
    return {'two': two, 'root': root}


@pytest.fixture
def two_frames(tool, driver, pages):
    """The two-frame page, loaded once per module and reset through
    ``window.sscpViewer`` (frame 0, only the prediction layer on): a WebGL
    scene costs seconds to set up on SwiftShader, a redraw far less."""
    url = Path(pages['two']).as_uri()
    if driver.current_url != url:
        _open(tool, driver, pages['two'])
    else:
        driver.execute_async_script(
            'var done = arguments[0], v = window.sscpViewer;'
            'v.setLayer("prediction", true);'
            'v.setLayer("ground truth", false);'
            'v.setFrame(0).then(function () { done(); });')
    return driver


def _open(tool, driver, path):
    tool.open_viewer(driver, path)
    assert driver.execute_script('return window.sscpViewer.ready') is True


def _console_errors(driver):
    return [e for e in driver.get_log('browser') if e['level'] == 'SEVERE']


def _plot_pixels(driver) -> np.ndarray:
    rect = driver.execute_script(
        'var r = document.getElementById("plot").getBoundingClientRect();'
        'return [r.left, r.top, r.right, r.bottom];')
    png = Image.open(io.BytesIO(driver.get_screenshot_as_png()))
    img = np.asarray(png.convert('RGB'), dtype=np.int16)
    left, top, right, bottom = (int(round(v)) for v in rect)
    return img[top:bottom, left:right]


def _count(img, colour, tol=40) -> int:
    return int((np.abs(img - np.asarray(colour)) <= tol).all(-1).sum())


def _wait_drawn(driver, before: int):
    from selenium.webdriver.support.ui import WebDriverWait
    WebDriverWait(driver, 30).until(lambda d: int(
        d.execute_script('return document.body.dataset.drawn')) > before)


def _drawn(driver) -> int:
    return int(driver.execute_script('return document.body.dataset.drawn'))


PLOT_TOP = 'return document.getElementById("plot").getBoundingClientRect().top'
MANY, NONE = 2000, 30  # pixels: a drawn block / no trace of a colour


def test_browser_first_frame_colours(two_frames):
    driver = two_frames
    img = _plot_pixels(driver)
    assert _count(img, CAR) > MANY and _count(img, ROAD) > MANY
    assert _count(img, VEG) < NONE
    assert _count(img, BUILDING) < NONE  # GT starts unchecked
    api = driver.execute_script('return window.sscpViewer')
    assert api['layers'] == ['prediction', 'ground truth']
    assert api['frame'] == 0
    boxes = driver.execute_script(
        'return Array.from(document.querySelectorAll("input[data-layer]"))'
        '.map(b => [b.dataset.layer, b.checked, b.disabled])')
    assert boxes == [['prediction', True, False],
                     ['ground truth', False, False]]
    legend = driver.execute_script(
        'return document.getElementById("plot").data'
        '.filter(t => t.legendgroup && t.visible === true)'
        '.map(t => t.name)')
    assert legend == ['car', 'road']
    label = driver.find_element('id', 'frame-label').text
    assert label.startswith('000000')
    assert _console_errors(driver) == []


def test_browser_slider_switches_frames(two_frames):
    from selenium.webdriver.common.keys import Keys
    driver = two_frames
    label = driver.find_element('id', 'frame-label')
    assert label.text.startswith('000000')
    before = _drawn(driver)
    slider = driver.find_element('id', 'frame-slider')
    slider.send_keys(Keys.ARROW_RIGHT)
    _wait_drawn(driver, before)
    assert driver.execute_script('return window.sscpViewer.frame') == 1
    assert label.text.startswith('000005')
    img = _plot_pixels(driver)
    assert _count(img, VEG) > MANY
    assert _count(img, CAR) < NONE and _count(img, ROAD) < NONE
    gt = driver.find_element('css selector',
                             'input[data-layer="ground truth"]')
    assert not gt.is_enabled()  # no GT on this frame
    before = _drawn(driver)
    driver.find_element('id', 'frame-prev').click()
    _wait_drawn(driver, before)
    assert label.text.startswith('000000') and gt.is_enabled()
    assert _count(_plot_pixels(driver), CAR) > MANY
    assert _console_errors(driver) == []


def test_browser_layer_toggles(two_frames):
    driver = two_frames
    pred = driver.find_element('css selector',
                               'input[data-layer="prediction"]')
    gt = driver.find_element('css selector',
                             'input[data-layer="ground truth"]')
    before = _drawn(driver)
    pred.click()
    _wait_drawn(driver, before)
    img = _plot_pixels(driver)
    assert not pred.is_selected()
    assert _count(img, CAR) < NONE and _count(img, ROAD) < NONE
    before = _drawn(driver)
    gt.click()
    _wait_drawn(driver, before)
    img = _plot_pixels(driver)
    assert _count(img, BUILDING) > MANY and _count(img, CAR) < NONE
    assert _console_errors(driver) == []


def test_browser_coordinates_and_cap_note(tool, driver, pages):
    grid = VoxelGrid(
        min_bound=(1.0, -2.0, -1.0),
        voxel_size=0.5,
        dims=(8, 6, 5),
        z_offset=1)
    ids = np.random.default_rng(0).integers(0, 4, grid.dims).astype(np.uint8)
    path = str(pages['root'] / 'coords.html')
    write_html_viewer(
        path, [{
            'prediction': label_layer(ids)
        }], grid=grid, max_voxels=100)
    _open(tool, driver, path)
    traces = driver.execute_script(
        'return document.getElementById("plot").data.filter(t => t.name)'
        '.map(t => [t.name, '
        't.marker.color, Array.from(t.x), Array.from(t.y), Array.from(t.z)])')
    assert [t[0] for t in traces] == ['car', 'bicycle', 'motorcycle']
    drawn = np.flatnonzero(ids.reshape(-1))
    stride = -(-drawn.size // 100)
    kept = np.zeros(ids.size, bool)
    kept[drawn[::stride]] = True
    kept = kept.reshape(ids.shape)
    for cid, (_, colour, x, y, z) in zip((1, 2, 3), traces):
        want = grid.voxel_centers(np.argwhere((ids == cid) & kept))
        np.testing.assert_allclose(np.stack([x, y, z], 1), want, atol=1e-5)
        assert colour == '#%02x%02x%02x' % tuple(SEMANTIC_KITTI.palette[cid])
    note = driver.find_element('id', 'notes').text
    assert note == (f'prediction: showing {kept.sum()} of {drawn.size} '
                    f'voxels (every {stride}th, max_voxels=100)')
    # one frame: no frame controls
    assert not driver.find_element('id', 'frame-slider').is_displayed()
    assert _console_errors(driver) == []


def test_screenshot_tool(tool, driver, pages, tmp_path):
    out = str(tmp_path / 'shot.png')
    assert tool.screenshot(driver, pages['two'], out, frame=1) == out
    assert driver.execute_script('return window.sscpViewer.frame') == 1
    img = np.asarray(Image.open(out).convert('RGB'), dtype=np.int16)
    top = int(driver.execute_script(PLOT_TOP))
    img = img[top:]  # the plot, not the controls bar
    assert _count(img, VEG) > MANY and _count(img, CAR) < NONE
    assert _console_errors(driver) == []
