"""Shared helpers of the converter tests: a hand-written id table, scans
and GT labels per frame, reading the written predictions back."""
import os
import os.path as osp

import numpy as np

from sscp_plugin.fileio import (read_point_labels, write_point_labels,
                                write_scan)

#: Raw id of train ids 0..19 (semantic-kitti.yaml learning_map_inv).
RAW_OF_TRAIN = [
    0, 10, 11, 15, 18, 20, 30, 31, 32, 40, 44, 48, 49, 50, 51, 70, 71, 72, 80,
    81
]


def sample_raw(n, seed, with_unlabeled=True):
    rng = np.random.default_rng(seed)
    pool = RAW_OF_TRAIN if with_unlabeled else RAW_OF_TRAIN[1:]
    return rng.choice(np.asarray(pool, np.uint16), n)


def train_of(raw):
    return np.array([RAW_OF_TRAIN.index(int(r)) for r in raw])


def zero_based_of(raw, unlabeled=-1):
    t = train_of(raw) - 1
    t[t == -1] = unlabeled
    return t


def make_scans(root, frames):
    """velodyne scans (and GT labels = the given raw ids) per frame."""
    for (seq, frame), raw in frames.items():
        d = osp.join(root, 'sequences', seq)
        write_scan(f'{d}/velodyne/{frame}.bin',
                   np.zeros((len(raw), 4), np.float32))
        write_point_labels(f'{d}/labels/{frame}.label', raw)
    return root


def read_pred(out, seq, frame):
    path = osp.join(out, 'sequences', seq, 'predictions', f'{frame}.label')
    full = read_point_labels(path, semantic_only=False)
    assert full.dtype == np.uint32
    return full


def no_temp_files(out):
    for dirpath, _, files in os.walk(out):
        assert not [f for f in files if f.endswith('.tmp')], dirpath
