"""``sscp-infer`` / :class:`SSCInferencer` on hand-made scans of several
formats: outputs, reruns, one bad scan among good ones, and the one-line
refusals of bad inputs (LMSCNet-SS with both priors, random weights)."""
import json
import os
import os.path as osp

import numpy as np
import pytest
import torch
from mmengine.config import Config

from tests.helpers.toy_plugin import REPO

CONFIG = osp.join(REPO, 'configs', 'demo', 'lmscnet-ss_prior_demo.py')
ROAD, CAR = 40, 10  # raw SemanticKITTI ids (train ids 9 and 1)


def street(n_side: int = 60, seed: int = 0) -> np.ndarray:
    """A flat road at z = -1.73 m and a car-sized box 10 m ahead, with
    intensity; every point inside the grid (x 0..51.2, y -25.6..25.6)."""
    rng = np.random.default_rng(seed)
    g = np.linspace(1.0, 40.0, n_side)
    x, y = np.meshgrid(g, np.linspace(-15.0, 15.0, n_side))
    road = np.stack([x.ravel(), y.ravel(), np.full(x.size, -1.73)], 1)
    box = rng.uniform((10, -1, -1.6), (14, 1, 0.0), size=(400, 3))
    xyz = np.concatenate([road, box]).astype(np.float32)
    inten = rng.uniform(0, 1, size=(len(xyz), 1)).astype(np.float32)
    return np.concatenate([xyz, inten], 1)


def raw_labels(points: np.ndarray) -> np.ndarray:
    n_box = 400
    out = np.full(len(points), ROAD, np.uint32)
    out[-n_box:] = CAR
    return out


def write_pcd_ply(path: str, points: np.ndarray, intensity: bool) -> None:
    import open3d as o3d
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(points[:, :3].copy())
    if intensity:
        cloud.point.intensity = o3d.core.Tensor(points[:, 3:4].copy())
    assert o3d.t.io.write_point_cloud(path, cloud)


@pytest.fixture(scope='module')
def scans(tmp_path_factory):
    """scans/a.bin, b.npy, c.pcd (no intensity), d.ply (no intensity),
    each with its labels next to it (<stem>.label)."""
    root = tmp_path_factory.mktemp('scans')
    pts = street()
    labels = raw_labels(pts)
    pts.tofile(root / 'a.bin')
    np.save(root / 'b.npy', pts)
    write_pcd_ply(str(root / 'c.pcd'), pts, intensity=False)
    write_pcd_ply(str(root / 'd.ply'), pts, intensity=False)
    for stem in 'abcd':
        labels.tofile(root / f'{stem}.label')
    return root


@pytest.fixture(scope='module')
def inferencer():
    from sscp_plugin.apis import SSCInferencer
    torch.manual_seed(0)
    return SSCInferencer(CONFIG, None, device='cpu', intensity='zero')


def _cli(argv, capsys):
    from sscp_plugin.cli.infer import console_main
    rc = console_main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


# ---------------------------------------------------------------- readers #
@pytest.mark.parametrize('ext', ['.bin', '.npy', '.npz', '.pcd', '.ply'])
def test_read_point_cloud_formats(tmp_path, ext):
    from sscp_plugin.fileio.point_clouds import read_point_cloud
    pts = street(10)
    path = str(tmp_path / f's{ext}')
    if ext == '.bin':
        pts.tofile(path)
    elif ext == '.npy':
        np.save(path, pts)
    elif ext == '.npz':
        np.savez(path, points=pts[:, :3], intensity=pts[:, 3])
    else:
        write_pcd_ply(path, pts, intensity=True)
    got, has_intensity = read_point_cloud(path)
    assert has_intensity and got.dtype == np.float32
    np.testing.assert_array_equal(got, pts)


def test_read_point_cloud_without_intensity(tmp_path):
    from sscp_plugin.fileio.point_clouds import read_point_cloud
    pts = street(10)
    write_pcd_ply(str(tmp_path / 's.ply'), pts, intensity=False)
    got, has_intensity = read_point_cloud(str(tmp_path / 's.ply'))
    assert not has_intensity and got.shape == (len(pts), 3)
    np.testing.assert_array_equal(got, pts[:, :3])


@pytest.mark.parametrize('name,content,expect', [
    ('s.xyz', b'1 2 3', "unknown point-cloud extension '.xyz'"),
    ('s.pcd', b'garbage', 'open3d read no points'),
    ('s.npy', b'not numpy', 'not a valid .npy file'),
])
def test_read_point_cloud_refusals(tmp_path, name, content, expect):
    from sscp_plugin.fileio import SSCDataError
    from sscp_plugin.fileio.point_clouds import read_point_cloud
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(SSCDataError) as e:
        read_point_cloud(str(path))
    assert str(path) in str(e.value) and expect in str(e.value)
    assert '\n' not in str(e.value)


def test_npy_of_wrong_shape_is_refused(tmp_path):
    from sscp_plugin.fileio import SSCDataError
    from sscp_plugin.fileio.point_clouds import read_point_cloud
    np.save(tmp_path / 's.npy', np.zeros((10, 2), np.float32))
    with pytest.raises(SSCDataError, match=r's\.npy: points must be an'):
        read_point_cloud(str(tmp_path / 's.npy'))


# ---------------------------------------------------------------- loader #
def test_load_point_cloud_intensity_policy_and_transform():
    from sscp_plugin.apis import sensor_height_transform
    from sscp_plugin.datasets.transforms import LoadPointCloud
    from sscp_plugin.fileio import SSCDataError
    xyz = np.array([[10, 0, 0], [20, 5, -1], [100, 0, 0], [10, 0, 5.0]],
                   np.float32)
    with pytest.raises(SSCDataError, match='no intensity column'):
        LoadPointCloud()(dict(points=xyz, lidar_path='x.pcd'))
    out = LoadPointCloud(intensity='zero')(dict(points=xyz))
    assert out['points'].shape == (4, 4) and not out['points'][:, 3].any()
    # grid x [0, 51.2), y [-25.6, 25.6), z [-2, 4.4): x = 100 and z = 5
    # miss it
    assert out['num_points_outside_grid'] == 2
    np.testing.assert_allclose(sensor_height_transform(1.73), np.eye(4))
    lifted = LoadPointCloud(
        3, sensor_to_grid=sensor_height_transform(0.73))(
            dict(points=xyz))
    # a sensor 1 m lower than the velodyne: the points move 1 m down, so
    # z = -1 (now -2) is still inside and z = 5 (now 4) enters the grid
    np.testing.assert_allclose(lifted['points'][:, 2], xyz[:, 2] - 1.0)
    assert lifted['num_points_outside_grid'] == 1


# --------------------------------------------------------------- outputs #
def test_infer_outputs_and_label_format(scans, tmp_path, capsys):
    from sscp_plugin.core.label_map import SEMANTIC_KITTI
    out = tmp_path / 'out'
    rc, stdout, err = _cli([
        CONFIG, 'none',
        str(scans / 'a.bin'),
        str(scans / 'b.npy'), '--out-dir',
        str(out), '--no-progress', '--outputs', 'label', 'npz', 'ply'
    ], capsys)
    assert rc == 0, err
    assert '2 written, 0 skipped' in stdout
    for stem in 'ab':
        # the official semantic-kitti-api reads a voxel .label with
        # np.fromfile(uint16) and reshapes it to the grid
        raw = np.fromfile(out / f'{stem}.label', dtype=np.uint16)
        assert raw.size == 256 * 256 * 32
        with np.load(out / f'{stem}.npz') as z:
            pred, prior = z['pred'], z['prior']
        np.testing.assert_array_equal(
            SEMANTIC_KITTI.raw_to_train(raw.reshape(256, 256, 32)), pred)
        assert prior.shape == (256, 256, 32) and prior.max() <= 20
        assert osp.getsize(out / f'{stem}.ply') > 0
    # the same scan as .bin and .npy gives the same prediction
    with np.load(out / 'a.npz') as a, np.load(out / 'b.npz') as b:
        np.testing.assert_array_equal(a['pred'], b['pred'])
        np.testing.assert_array_equal(a['prior'], b['prior'])
    summary = json.loads((out / 'infer_summary.json').read_text())
    assert summary['written'] == ['a', 'b']
    assert summary['points_outside_grid']['a'] == dict(
        outside=0, points=len(street()))
    assert osp.isfile(out / 'viewer.html')


def test_prior_of_pcd_without_intensity_equals_bin(scans, inferencer):
    from sscp_plugin.apis import list_scans
    a, c, d = (inferencer.prepare(s, i) for i, s in enumerate(
        list_scans([scans / 'a.bin', scans / 'c.pcd', scans / 'd.ply'])))
    # xyz and labels identical: the priors do not read intensity
    np.testing.assert_array_equal(c['prior'], a['prior'])
    np.testing.assert_array_equal(d['prior'], a['prior'])
    states = np.unique(a['prior'])
    assert {0, 8} <= set(states.tolist())  # car and road voted in


def test_array_input_equals_file_input(scans, inferencer):
    from sscp_plugin.apis import SSCInferencer
    torch.manual_seed(0)
    with_labels = SSCInferencer(
        CONFIG, None, device='cpu', labels=str(scans / 'a.label'))
    with_labels.model.load_state_dict(inferencer.model.state_dict())
    by_array = with_labels(street())[0]
    by_file = inferencer(str(scans / 'a.bin'))[0]
    np.testing.assert_array_equal(by_array, by_file)
    # an array without labels: the semantic prior cannot be built
    from sscp_plugin.fileio import SSCDataError
    with pytest.raises(
            SSCDataError,
            match='no per-point labels for the '
            r"semantic prior \(LoadPseudoLabels source='label'\)"):
        inferencer(street())


def test_missing_label_file_names_where_it_looked(tmp_path, inferencer):
    from sscp_plugin.fileio import SSCDataError
    np.save(tmp_path / 'x.npy', street())
    with pytest.raises(SSCDataError) as e:
        inferencer(str(tmp_path / 'x.npy'))
    msg = str(e.value)
    assert msg.startswith(f'{tmp_path / "x.npy"}: no per-point labels')
    assert str(tmp_path / 'x.label') in msg and '--labels' in msg


def test_rerun_skips_finished_scans_and_one_bad_scan(scans, tmp_path, capsys):
    folder = tmp_path / 'in'
    folder.mkdir()
    for stem in 'ab':
        for ext in ('.bin', '.label'):
            src = scans / ('a' + ext)
            (folder / (stem + ext)).write_bytes(src.read_bytes())
    (folder / 'c.bin').write_bytes(b'')  # empty scan: fails
    (folder / 'c.label').write_bytes(b'')
    out = tmp_path / 'out'
    argv = [
        CONFIG, 'none',
        str(folder), '--out-dir',
        str(out), '--no-progress', '--outputs', 'label', '--viewer', 'none'
    ]
    rc, stdout, err = _cli(argv, capsys)
    assert rc == 1
    assert '2 written, 0 skipped (already complete), 1 failed' in stdout
    bad = [ln for ln in stdout.splitlines() if ln.startswith('failed:')]
    assert len(bad) == 1 and str(folder / 'c.bin') in bad[0]
    assert 'holds no points' in bad[0]
    assert osp.isfile(out / 'a.label') and osp.isfile(out / 'b.label')
    stamp = os.stat(out / 'a.label').st_mtime_ns
    rc, stdout, _ = _cli(argv, capsys)
    assert rc == 1 and '0 written, 2 skipped' in stdout
    assert os.stat(out / 'a.label').st_mtime_ns == stamp
    assert not [f for f in os.listdir(out) if f.endswith('.tmp')]


# ------------------------------------------------------------ refusals #
def _bad_scan(tmp_path, kind):
    pts = street()
    labels = raw_labels(pts)
    path = tmp_path / f'{kind}.npy'
    if kind == 'empty':
        pts = pts[:0]
    elif kind == 'all_nan':
        pts = np.full_like(pts, np.nan)
    elif kind == 'outside':
        pts = pts + np.array([500, 0, 0, 0], np.float32)
    elif kind == 'short_labels':
        labels = labels[:-5]
    np.save(path, pts)
    labels.tofile(tmp_path / f'{kind}.label')
    return path


@pytest.mark.parametrize('kind,expect', [
    ('empty', 'holds no points'),
    ('all_nan', 'no finite point'),
    ('outside', 'lies inside the grid'),
    ('short_labels', 'short_labels.label: 3995 labels for a scan of 4000'),
])
def test_bad_scans_fail_in_one_line(kind, expect, tmp_path, capsys):
    path = _bad_scan(tmp_path, kind)
    rc, stdout, _ = _cli([
        CONFIG, 'none',
        str(path), '--out-dir',
        str(tmp_path / 'out'), '--outputs', 'label', '--viewer', 'none'
    ], capsys)
    assert rc == 1
    failed = [ln for ln in stdout.splitlines() if ln.startswith('failed:')]
    assert len(failed) == 1, stdout
    assert str(path) in failed[0] and expect in failed[0], failed[0]
    assert not osp.exists(tmp_path / 'out' / f'{kind}.label')


def test_nan_rows_are_warned_and_skipped(scans, tmp_path, capsys, inferencer):
    from sscp_plugin.apis import list_scans
    pts = street()
    pts[:7] = np.nan
    np.save(tmp_path / 'n.npy', pts)
    raw_labels(pts).tofile(tmp_path / 'n.label')
    got = inferencer.prepare(list_scans(str(tmp_path / 'n.npy'))[0])
    assert got['prior'].shape == (256, 256, 32)
    assert len(got['points']) == len(pts)  # kept: labels stay aligned


def test_wrong_model_and_state_count_checkpoints(tmp_path, capsys, scans):
    from sscp_plugin.registry import MODELS, build_in_scope
    cfg = Config.fromfile(CONFIG)
    three = build_in_scope(MODELS, dict(cfg.model, num_states=3))
    torch.save(
        dict(state_dict=three.state_dict(), meta={}), tmp_path / 'vis.pth')
    seg = Config.fromfile(
        osp.join(REPO, 'configs', 'waffleiron', 'waffleiron-tiny_demo.py'))
    other = build_in_scope(MODELS, seg.model)
    torch.save(
        dict(state_dict=other.state_dict(), meta={}), tmp_path / 'other.pth')
    (tmp_path / 'cut.pth').write_bytes(
        (tmp_path / 'vis.pth').read_bytes()[:1000])
    for name, expect in [('vis.pth', 'of other shape'),
                         ('other.pth', "another model's checkpoint"),
                         ('cut.pth', 'cut.pth')]:
        rc, _, err = _cli([
            CONFIG,
            str(tmp_path / name),
            str(scans / 'a.bin'), '--out-dir',
            str(tmp_path / 'out')
        ], capsys)
        assert rc == 1
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith('error: '), err
        assert str(tmp_path / name) in lines[0] and expect in lines[0]


def test_unknown_extension_among_inputs(scans, tmp_path, capsys):
    bad = tmp_path / 'scan.xyz'
    bad.write_text('1 2 3\n')
    rc, stdout, _ = _cli([
        CONFIG, 'none',
        str(bad), '--out-dir',
        str(tmp_path / 'out'), '--viewer', 'none'
    ], capsys)
    assert rc == 1
    assert f"failed: {bad}: unknown point-cloud extension '.xyz'" in stdout


def test_label_pattern_fields(tmp_path):
    from sscp_plugin.apis.inputs import ScanInput, label_candidates
    from sscp_plugin.fileio import SSCDataError
    tree = ScanInput('03/velodyne/000007',
                     str(tmp_path / 'sequences/03/velodyne/000007.bin'))
    pattern = str(tmp_path / 'pl/{seq}/{frame}.label')
    assert label_candidates(
        pattern, tree, ('.label', )) == [str(tmp_path / 'pl/03/000007.label')]
    loose = ScanInput('a', str(tmp_path / 'a.bin'))
    assert label_candidates('L/{stem}.npy', loose, ('.npy', )) == ['L/a.npy']
    with pytest.raises(SSCDataError, match="has a field this scan lacks"):
        label_candidates(pattern, loose, ('.label', ))


def test_intensity_is_required_only_by_models_that_read_points(scans):
    from sscp_plugin.apis import SSCInferencer, list_scans
    from sscp_plugin.fileio import SSCDataError
    pcd = list_scans(str(scans / 'c.pcd'))[0]  # x, y, z only
    lmscnet = SSCInferencer(CONFIG, None, device='cpu')  # prior only
    assert not lmscnet.reads_intensity
    assert lmscnet.prepare(pcd)['prior'].shape == (256, 256, 32)
    ssa = osp.join(REPO, 'configs', 'demo', 'ssa-sc_prior_demo.py')
    ssasc = SSCInferencer(ssa, None, device='cpu')  # PointNet branch
    assert ssasc.reads_intensity
    with pytest.raises(SSCDataError, match='--intensity zero'):
        ssasc.prepare(pcd)
    zero = SSCInferencer(ssa, None, device='cpu', intensity='zero')
    got = zero.prepare(pcd)['packed']['inputs']['points']
    assert got.shape[1] == 4 and not got[:, 3].any()


def test_save_probs_and_per_scan_viewer(scans, tmp_path, capsys):
    out = tmp_path / 'out'
    rc, stdout, err = _cli([
        CONFIG, 'none',
        str(scans / 'a.bin'), '--out-dir',
        str(out), '--no-progress', '--outputs', 'npz', '--save', 'probs',
        '--viewer', 'scan'
    ], capsys)
    assert rc == 0, err
    with np.load(out / 'a.npz') as z:
        probs, pred = z['probs'], z['pred']
    assert probs.dtype == np.float16 and probs.shape == (20, 256, 256, 32)
    np.testing.assert_allclose(probs.astype(np.float32).sum(0), 1, atol=2e-2)
    # float16 rounding may tie the top two classes of a few voxels
    agree = (probs.astype(np.float32).argmax(0) == pred).mean()
    assert agree > 0.999, agree
    assert osp.isfile(out / 'a.html') and not osp.isfile(out / 'viewer.html')


def test_sensor_options_parse():
    from sscp_plugin.cli.infer import parse_args
    base = [CONFIG, 'none', 'x.bin', '--out-dir', 'o']
    args = parse_args(base + ['--sensor-to-grid', '1 0 0 0 0 1 0 0 0 0 1 2'])
    expected = np.eye(4)
    expected[2, 3] = 2
    np.testing.assert_array_equal(args.sensor_to_grid, expected)
    assert parse_args(base + ['--sensor-height', '2.0']).sensor_height == 2.0
    with pytest.raises(SystemExit):
        parse_args(base + ['--sensor-to-grid', '1 2 3'])
    with pytest.raises(SystemExit):  # one of the two
        parse_args(
            base +
            ['--sensor-height', '2', '--sensor-to-grid', ' '.join(['0'] * 16)])
    with pytest.raises(SystemExit):
        parse_args(base + ['--tta', '4'])  # TTA is the segmentor's


def test_sensor_height_moves_points_and_ray_origin(tmp_path):
    from sscp_plugin.apis import SSCInferencer, list_scans
    pts = street()
    pts[:, 2] += 1.73 - 1.0  # a sensor 1.0 m above the road
    np.save(tmp_path / 's.npy', pts)
    raw_labels(pts).tofile(tmp_path / 's.label')
    inf = SSCInferencer(CONFIG, None, device='cpu', sensor_height=1.0)
    vis = [t for n, t in inf.pipeline if n == 'RaycastVisibility'][0]
    np.testing.assert_allclose(vis.origin, (0, 0, 1.0 - 1.73))
    got = inf.prepare(list_scans(str(tmp_path / 's.npy'))[0])
    np.testing.assert_allclose(got['points'][:, 2], street()[:, 2], atol=1e-5)


def test_a_config_reading_a_priors_cache_infers_from_the_scan(tmp_path):
    """The prior stage's ``cache`` (a dataset tree's) is left out: the
    inferencer builds the priors from the scan, as without it."""
    from sscp_plugin.apis import SSCInferencer
    cached = tmp_path / 'cached.py'
    cached.write_text(f"_base_ = [{CONFIG!r}]\n"
                      "test_dataloader = dict(dataset=dict(prior=dict("
                      "cache=dict(root='/nonexistent/cache'))))\n")
    names = [
        n for n, _ in SSCInferencer(str(cached), None, device='cpu').pipeline
    ]
    assert names == [
        n for n, _ in SSCInferencer(CONFIG, None, device='cpu').pipeline
    ]
    assert 'CachedPriors' not in names and 'RaycastVisibility' in names
