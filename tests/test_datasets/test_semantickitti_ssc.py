import os.path as osp

import numpy as np
import pytest

from sscp_plugin.core.label_map import IGNORE_INDEX
from sscp_plugin.datasets import SPLITS, SemanticKittiSSCDataset
from sscp_plugin.fileio import (SSCDataError, write_point_labels, write_scan,
                                write_voxel_labels, write_voxel_mask)

DIMS = (256, 256, 32)


def make_tree(root,
              seqs=('00', '08'),
              frames=('000000', '000005'),
              with_labels=True):
    """A tiny hand-made SemanticKITTI tree."""
    rng = np.random.default_rng(0)
    for seq in seqs:
        d = osp.join(root, 'sequences', seq)
        for fr in frames:
            pts = np.c_[rng.uniform(1, 50, (50, 1)),
                        rng.uniform(-20, 20, (50, 1)),
                        rng.uniform(-1.9, 2, (50, 1)),
                        rng.uniform(0, 1, (50, 1))]
            write_scan(f'{d}/velodyne/{fr}.bin', pts.astype(np.float32))
            occ = np.zeros(DIMS, bool)
            occ[0, 0, 0] = True
            write_voxel_mask(f'{d}/voxels/{fr}.bin', occ)
            if with_labels:
                write_point_labels(f'{d}/labels/{fr}.label',
                                   np.full(50, 40, np.uint16))
                lab = np.zeros(DIMS, np.uint16)
                lab[1, :, 0] = 40  # road
                lab[2, :, 0] = 52  # other-structure -> ignore
                lab[3, :, 0] = 252  # moving car -> car
                write_voxel_labels(f'{d}/voxels/{fr}.label', lab)
                inv = np.zeros(DIMS, bool)
                inv[1, 0, 0] = True
                write_voxel_mask(f'{d}/voxels/{fr}.invalid', inv)
        # a scan without voxels is not a frame
        write_scan(f'{d}/velodyne/000001.bin', np.zeros((2, 4), np.float32))
    return root


def test_splits_are_official():
    assert SPLITS['train'] == [
        '00', '01', '02', '03', '04', '05', '06', '07', '09', '10'
    ]
    assert SPLITS['val'] == ['08']
    assert SPLITS['test'] == [f'{i}' for i in range(11, 22)]


def test_dataset_on_tiny_tree(tmp_path):
    root = make_tree(str(tmp_path))
    ds = SemanticKittiSSCDataset(
        data_root=root,
        split='val',
        pseudo_label_root='/preds',
        pipeline=[dict(type='LoadLidarScan'),
                  dict(type='LoadSSCTarget')])
    assert len(ds) == 2
    info = ds.get_data_info(1)
    assert info['token'] == '08/000005'
    assert info['lidar_path'].endswith('sequences/08/velodyne/000005.bin')
    assert info['pseudo_label_path'] == \
        '/preds/sequences/08/predictions/000005.label'
    assert info['voxel_occluded_path'] is None  # absent file -> None
    assert info['z_offset'] == 0
    sample = ds[0]
    assert sample['points'].shape == (50, 4)
    gt = sample['gt_ssc']
    assert gt.dtype == np.uint8 and gt.shape == DIMS
    assert gt[1, 0, 0] == IGNORE_INDEX  # invalid
    assert gt[1, 1, 0] == 9  # road
    assert (gt[2, :, 0] == IGNORE_INDEX).all()  # other-structure
    assert (gt[3, :, 0] == 1).all()  # moving-car -> car
    assert gt[0, 0, 0] == 0


def test_explicit_sequences_and_max_frames(tmp_path):
    root = make_tree(str(tmp_path))
    ds = SemanticKittiSSCDataset(
        data_root=root, sequences=[0, 8], max_frames=3)
    assert [ds.get_data_info(i)['token'] for i in range(len(ds))] == \
        ['00/000000', '00/000005', '08/000000']


def test_test_split_without_labels(tmp_path):
    root = make_tree(str(tmp_path), seqs=('11', ), with_labels=False)
    ds = SemanticKittiSSCDataset(
        data_root=root,
        split='test',
        test_mode=True,
        pipeline=[
            dict(type='LoadLidarScan'),
            dict(type='LoadSSCTarget', allow_missing=True)
        ])
    assert len(ds) == 2
    assert ds.get_data_info(0)['voxel_label_path'] is None
    assert 'gt_ssc' not in ds[0]
    strict = SemanticKittiSSCDataset(
        data_root=root, split='test', pipeline=[dict(type='LoadSSCTarget')])
    with pytest.raises(
            SSCDataError, match="11/000000 has no 'voxel_label_path'"):
        strict[0]


def test_missing_root_error_mentions_demo(tmp_path):
    with pytest.raises(FileNotFoundError, match='make_demo_data'):
        SemanticKittiSSCDataset(data_root=str(tmp_path / 'nope'))
    (tmp_path / 'sequences').mkdir()
    with pytest.raises(FileNotFoundError, match='no frame with voxels'):
        SemanticKittiSSCDataset(data_root=str(tmp_path), split='val')


def test_bad_split_and_offset():
    with pytest.raises(ValueError, match='unknown split'):
        SemanticKittiSSCDataset(data_root='x', split='foo')
    with pytest.raises(ValueError, match='z_offset'):
        SemanticKittiSSCDataset(data_root='x', z_offset=3)


def test_real_sample(real_root):
    ds = SemanticKittiSSCDataset(
        data_root=real_root,
        sequences=['00'],
        z_offset='auto',
        pipeline=[dict(type='LoadLidarScan')])
    assert len(ds) == 10  # voxels every 5th frame: 000000..000045
    assert ds.get_data_info(0)['z_offset'] == 1  # v1.0 data
    info = ds.get_data_info(1)
    assert info['frame_id'] == '000005'
    assert info['pts_semantic_mask_path'] is not None
    assert info['voxel_label_path'] is None  # not shipped with the sample
    assert info['pose'].shape == (4, 4)
    assert ds.get_data_info(2)['lidar_path'] is None  # scan 000010 absent
    assert ds[0]['points'].shape == (124668, 4)


def test_cross_scope_build(tmp_path):
    """A config of another scope reaches our dataset as 'sscp.X'."""
    from mmengine.registry import DATASETS, DefaultScope
    root = make_tree(str(tmp_path))
    with DefaultScope.overwrite_default_scope('mmengine'):
        ds = DATASETS.build(
            dict(
                type='sscp.SemanticKittiSSCDataset',
                data_root=root,
                split='val',
                pipeline=[dict(type='sscp.LoadLidarScan')]))
    assert ds[0]['points'].shape == (50, 4)


def test_pipeline_builds_under_a_foreign_default_scope(tmp_path):
    """A Runner of another scope (mmengine's default) leaves that scope as
    the global default; our dataset must still build its own pipeline."""
    from mmengine.registry import DefaultScope
    root = make_tree(str(tmp_path), seqs=('08', ), frames=('000000', ))
    with DefaultScope.overwrite_default_scope('mmengine'):
        ds = SemanticKittiSSCDataset(
            data_root=root, split='val', pipeline=[dict(type='LoadLidarScan')])
        assert ds[0]['points'].shape == (50, 4)
