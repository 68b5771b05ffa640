"""LoadLidarScan / LoadSSCTarget messages and rules on hand-written files."""
import logging

import numpy as np
import pytest

from sscp_plugin.core.grid import SEMANTIC_KITTI_GRID
from sscp_plugin.datasets.transforms import loading
from sscp_plugin.datasets.transforms.loading import (LoadLidarScan,
                                                     LoadSSCTarget)
from sscp_plugin.fileio import SSCDataError


@pytest.fixture
def logged(monkeypatch):
    """(message, level) of every print_log call of the loading module."""
    records = []
    monkeypatch.setattr(
        loading, 'print_log', lambda msg, **kw: records.append(
            (msg, kw.get('level'))))
    return records


def scan_file(tmp_path, num_points, bad_rows=()):
    points = np.ones((num_points, 4), np.float32)
    points[list(bad_rows), 1] = np.nan
    path = tmp_path / '000000.bin'
    path.write_bytes(points.tobytes())
    return str(path)


@pytest.mark.parametrize('num_bad, rows', [
    (5, '(rows [0, 1, 2, 3, 4])'),
    (6, '(rows [0, 1, 2, 3, 4]...)'),
])
def test_nonfinite_rows_listed_up_to_five(tmp_path, logged, num_bad, rows):
    path = scan_file(tmp_path, 10, range(num_bad))
    out = LoadLidarScan()(dict(lidar_path=path))
    assert out['points'].shape == (10, 4)  # kept: point labels stay aligned
    assert len(logged) == 1 and logged[0][1] == logging.WARNING
    assert logged[0][0].startswith(
        f'LoadLidarScan: {path}: {num_bad} of 10 points have a NaN/inf value '
        f'{rows}; they are kept')
    with pytest.raises(SSCDataError, match=r'\(rows \[0, 1, 2, 3, 4\]'):
        LoadLidarScan(nonfinite='raise')(dict(lidar_path=path))


def test_all_nonfinite_scan_is_the_empty_scan_rule(tmp_path, logged):
    """No finite point: one warning (the empty-scan one), not two."""
    path = scan_file(tmp_path, 3, range(3))
    LoadLidarScan(empty='warn')(dict(lidar_path=path, token='00/000000'))
    assert len(logged) == 1, logged
    assert logged[0][0] == (
        f'LoadLidarScan: {path}: the scan holds no finite point (all 3 have '
        'a NaN/inf value); frame 00/000000 gets all-UNKNOWN priors')
    with pytest.raises(SSCDataError, match='no finite point'):
        LoadLidarScan()(dict(lidar_path=path))


def test_zero_byte_scan_says_so(tmp_path, logged):
    path = scan_file(tmp_path, 0)
    with pytest.raises(
            SSCDataError,
            match=r'the scan holds no points \(0 bytes\): an interrupted'):
        LoadLidarScan()(dict(lidar_path=path))
    out = LoadLidarScan(empty='warn')(dict(lidar_path=path))
    assert out['points'].shape == (0, 4)
    assert 'holds no points (0 bytes); frame ?' in logged[0][0]


def test_unknown_raw_ids_name_the_file(tmp_path):
    raw = np.zeros(SEMANTIC_KITTI_GRID.dims, np.uint16)
    raw[3, 4, 5] = 7  # not a SemanticKITTI raw class
    path = tmp_path / '000000.label'
    path.write_bytes(raw.tobytes())
    with pytest.raises(
            SSCDataError,
            match=f'^{path}: raw label ids \\[7\\] are not in the '
            'learning_map'):
        LoadSSCTarget(with_invalid=False)(dict(voxel_label_path=str(path)))


@pytest.mark.parametrize('use_dim', [3, 4])
def test_use_dim_three_or_four(tmp_path, logged, use_dim):
    path = scan_file(tmp_path, 2)
    out = LoadLidarScan(use_dim=use_dim)(dict(lidar_path=path))
    assert out['points'].shape == (2, use_dim)
    assert logged == []  # a clean scan is loaded silently


@pytest.mark.parametrize('use_dim', [2, 5])
def test_other_use_dim_refused(use_dim):
    with pytest.raises(
            ValueError, match=f'use_dim must be 3 or 4, got '
            f'{use_dim}'):
        LoadLidarScan(use_dim=use_dim)


def test_loaders_registered_and_occupancy_read(tmp_path):
    """Built from config dicts; the packed input occupancy (the release's
    voxels/*.bin, np.packbits order of the [x, y, z] grid) lands at its
    voxel."""
    from sscp_plugin.registry import TRANSFORMS
    for name in ('LoadLidarScan', 'LoadSSCTarget', 'LoadVoxelOccupancy'):
        assert TRANSFORMS.build(
            dict(type=f'sscp.{name}')).__class__.__name__ == name
    occ = np.zeros(SEMANTIC_KITTI_GRID.dims, bool)
    occ[200, 3, 31] = True
    path = tmp_path / '000000.bin'
    path.write_bytes(np.packbits(occ.reshape(-1)).tobytes())
    load = TRANSFORMS.build(dict(type='sscp.LoadVoxelOccupancy'))
    got = load(dict(voxel_bin_path=str(path)))['voxel_occupancy']
    assert got.shape == SEMANTIC_KITTI_GRID.dims
    assert np.argwhere(got).tolist() == [[200, 3, 31]]
