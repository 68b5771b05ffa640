"""SemanticKittiPointDataset: scans of a SemanticKITTI-format tree."""
import os

import numpy as np
import pytest

from sscp_plugin.datasets import SemanticKittiPointDataset
from sscp_plugin.fileio import SSCDataError


def _tree(root, seqs):
    for seq, frames in seqs.items():
        base = os.path.join(root, 'sequences', seq)
        for sub in ('velodyne', 'labels', 'voxels'):
            os.makedirs(os.path.join(base, sub), exist_ok=True)
        for frame, (labelled, voxels) in frames.items():
            np.zeros((4, 4), np.float32).tofile(
                os.path.join(base, 'velodyne', f'{frame}.bin'))
            if labelled:
                np.zeros(4, np.uint32).tofile(
                    os.path.join(base, 'labels', f'{frame}.label'))
            if voxels:
                open(os.path.join(base, 'voxels', f'{frame}.bin'),
                     'wb').close()
    return str(root)


def test_lists_every_scan_in_sequence_then_frame_order(tmp_path):
    root = _tree(
        tmp_path, {
            '08': {
                '000001': (True, False),
                '000000': (True, True)
            },
            '00': {
                '000005': (True, True)
            }
        })
    ds = SemanticKittiPointDataset(data_root=root, sequences=['08', 0])
    tokens = [ds.get_data_info(i)['token'] for i in range(len(ds))]
    assert tokens == ['08/000000', '08/000001', '00/000005']
    info = ds.get_data_info(1)
    assert info['lidar_path'].endswith('sequences/08/velodyne/000001.bin')
    assert info['pts_semantic_mask_path'].endswith(
        'sequences/08/labels/000001.label')
    assert info['sample_idx'] == 1
    ssc = SemanticKittiPointDataset(
        data_root=root, sequences=['08'], frames='ssc')
    assert [ssc.get_data_info(i)['token']
            for i in range(len(ssc))] == ['08/000000']
    assert ds.metainfo['classes'][1] == 'car'


def test_unlabelled_scans_raise_unless_allowed(tmp_path):
    root = _tree(tmp_path, {'11': {'000000': (False, False)}})
    with pytest.raises(SSCDataError, match='000000.bin.*require_labels'):
        SemanticKittiPointDataset(data_root=root, sequences=['11'])
    ds = SemanticKittiPointDataset(
        data_root=root, sequences=['11'], require_labels=False)
    assert ds.get_data_info(0)['pts_semantic_mask_path'] is None


def test_missing_tree_and_bad_arguments(tmp_path):
    with pytest.raises(FileNotFoundError, match='does not exist'):
        SemanticKittiPointDataset(data_root=str(tmp_path / 'nope'))
    root = _tree(tmp_path, {'00': {'000000': (True, False)}})
    with pytest.raises(FileNotFoundError, match='no scan'):
        SemanticKittiPointDataset(data_root=root, sequences=['08'])
    with pytest.raises(ValueError, match='frames'):
        SemanticKittiPointDataset(data_root=root, frames='every')
    with pytest.raises(ValueError, match='unknown split'):
        SemanticKittiPointDataset(data_root=root, split='dev')
