"""Property-based tests (hypothesis) of every file format we read: random
byte strings, truncations, byte flips and appended bytes of valid files.

Each read either returns a valid result (the documented shape, dtype and
value range) or raises our error type (``SSCDataError``; its subclass
``PriorCacheError`` for the priors cache) naming the file -- never a numpy,
zipfile, zlib or torch exception, never a silently wrong shape.

Seeded (``derandomize=True``) so CI runs the same examples every time; the
example counts are in the ``settings`` below.
"""
import io
import os
import os.path as osp
import tempfile

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sscp_plugin.datasets.transforms.priors import LoadPseudoLabels
from sscp_plugin.fileio import (SSCDataError, pack_bits, read_calib,
                                read_point_labels, read_poses, read_scan,
                                read_voxel_labels, read_voxel_mask)
from sscp_plugin.fileio.converters.common import npy_loader
from sscp_plugin.fileio.prior_cache import read_cache_entry, write_cache_entry

SETTINGS = dict(
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow])
DIMS = (8, 4, 8)  # 256 voxels: packed masks of 32 bytes
N_POINTS = 5


def _valid_files():
    """Name -> bytes of one valid file of each format (small)."""
    rng = np.random.default_rng(0)
    poses = '\n'.join(' '.join(f'{v:.6e}' for v in np.eye(4)[:3].ravel() +
                               rng.normal(0, 0.1, 12)) for _ in range(3))
    calib = '\n'.join(f'{k}: ' + ' '.join('%.6e' % v
                                          for v in rng.normal(0, 1, 12))
                      for k in ('P0', 'P1', 'P2', 'P3', 'Tr'))
    npy, npz, probs = io.BytesIO(), io.BytesIO(), io.BytesIO()
    np.save(npy, rng.integers(0, 20, N_POINTS).astype(np.int32))
    np.savez_compressed(npz, labels=rng.integers(0, 20, N_POINTS))
    np.save(probs, rng.random((N_POINTS, 19)).astype(np.float32))
    cache = tempfile.NamedTemporaryFile(suffix='.npz', delete=False).name
    write_cache_entry(cache,
                      rng.integers(0, 21, DIMS).astype(np.uint8),
                      dict(sequence='00', frame='000000'))
    with open(cache, 'rb') as f:
        cache_bytes = f.read()
    os.unlink(cache)
    return {
        'scan': rng.normal(0, 10, (N_POINTS, 4)).astype(np.float32).tobytes(),
        'point_labels': rng.integers(0, 260,
                                     N_POINTS).astype(np.uint32).tobytes(),
        'voxel_mask': pack_bits(rng.random(DIMS) < 0.3).tobytes(),
        'voxel_labels': rng.integers(0, 260, DIMS).astype(np.uint16).tobytes(),
        'poses': poses.encode(),
        'calib': calib.encode(),
        'npy': npy.getvalue(),
        'npz': npz.getvalue(),
        'probs': probs.getvalue(),
        'cache': cache_bytes,
    }


VALID = _valid_files()
SUFFIX = dict(
    scan='.bin',
    point_labels='.label',
    voxel_mask='.invalid',
    voxel_labels='.label',
    poses='.txt',
    calib='.txt',
    npy='.npy',
    npz='.npz',
    probs='.npy',
    cache='.npz')


def _pseudo(source, path):
    results = dict(
        points=np.zeros((N_POINTS, 4), np.float32),
        pseudo_label_path=path,
        sample_idx=0)
    return LoadPseudoLabels(source=source).transform(results)


def _read_and_check(kind, path, size):
    """Read ``path`` as ``kind``; assert the result is valid if no error."""
    if kind == 'scan':
        pts = read_scan(path)
        assert pts.dtype == np.float32 and pts.shape == (size // 16, 4)
    elif kind == 'point_labels':
        lab = read_point_labels(path, num_points=N_POINTS)
        assert lab.dtype == np.uint16 and lab.shape == (N_POINTS, )
    elif kind == 'voxel_mask':
        m = read_voxel_mask(path, DIMS)
        assert m.dtype == bool and m.shape == DIMS
    elif kind == 'voxel_labels':
        v = read_voxel_labels(path, DIMS)
        assert v.dtype == np.uint16 and v.shape == DIMS
    elif kind == 'poses':
        p = read_poses(path)
        assert p.ndim == 3 and p.shape[1:] == (4, 4)
        assert np.isfinite(p).all()
    elif kind == 'calib':
        c = read_calib(path)
        for key, mat in c.items():
            assert mat.shape == ((4, 4) if key == 'Tr' else (3, 4))
            assert np.isfinite(mat).all()
    elif kind in ('npy', 'npz'):
        out = _pseudo('npy', path)['pts_semantic_mask']
        assert out.dtype == np.int64 and out.shape == (N_POINTS, )
        assert out.min() >= 0 and out.max() <= 19
    elif kind == 'probs':
        out = _pseudo('probs', path)
        assert out['pts_semantic_prob'].shape == (N_POINTS, 19)
        assert np.isfinite(out['pts_semantic_prob']).all()
    elif kind == 'cache':
        entry = read_cache_entry(path)  # PriorCacheError is an SSCDataError
        assert isinstance(entry['meta'], dict)
        assert isinstance(entry['prior'], np.ndarray)
    else:  # pragma: no cover
        raise AssertionError(kind)


def _check_array(arr):
    assert isinstance(arr, np.ndarray)


@st.composite
def damaged(draw):
    """(kind, bytes): a valid file damaged one way, or random bytes."""
    kind = draw(st.sampled_from(sorted(VALID)))
    data = bytearray(VALID[kind])
    how = draw(
        st.sampled_from(['truncate', 'flip', 'append', 'random', 'empty']))
    if how == 'truncate':
        data = data[:draw(st.integers(0, max(0, len(data) - 1)))]
    elif how == 'flip':
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
    elif how == 'append':
        data += draw(st.binary(min_size=1, max_size=64))
    elif how == 'random':
        data = bytearray(draw(st.binary(max_size=256)))
        if draw(st.booleans()) and kind in ('npy', 'probs'):
            data = bytearray(b'\x93NUMPY') + data  # past the magic check
        if draw(st.booleans()) and kind in ('npz', 'cache'):
            data = bytearray(b'PK\x03\x04') + data
    else:
        data = bytearray()
    return kind, bytes(data)


def test_the_valid_files_read():
    with tempfile.TemporaryDirectory() as tmp:
        for kind, data in VALID.items():
            path = osp.join(tmp, kind + SUFFIX[kind])
            with open(path, 'wb') as f:
                f.write(data)
            _read_and_check(kind, path, len(data))


@settings(max_examples=1500, **SETTINGS)
@given(damaged())
def test_damaged_files_give_our_error_or_a_valid_result(case):
    kind, data = case
    with tempfile.TemporaryDirectory() as tmp:
        path = osp.join(tmp, kind + SUFFIX[kind])
        with open(path, 'wb') as f:
            f.write(data)
        readers = [lambda: _read_and_check(kind, path, len(data))]
        if kind in ('npy', 'npz', 'probs'):  # tools/convert_predictions.py
            readers.append(lambda: _check_array(npy_loader(path)()))
        for read in readers:
            try:
                read()
            except SSCDataError as e:
                assert path in str(e), f'{kind}: the message does not ' \
                    f'name the file: {e}'


def test_regression_damaged_npz_pseudo_labels_name_the_file():
    # found by the test above: a damaged .npz raised zipfile.BadZipFile /
    # zlib.error from LoadPseudoLabels instead of our error
    npz = VALID['npz']
    crc_broken = bytearray(npz)
    crc_broken[len(npz) // 3] ^= 0xFF  # inside the compressed member
    with tempfile.TemporaryDirectory() as tmp:
        for i, data in enumerate((b'PK\x03\x04', npz[:40], crc_broken)):
            path = osp.join(tmp, f'{i}.npz')
            with open(path, 'wb') as f:
                f.write(bytes(data))
            try:
                _pseudo('npy', path)
            except SSCDataError as e:
                assert path in str(e) and 'not a valid .npy/.npz' in str(e)
            else:
                raise AssertionError(f'case {i}: no error')


def test_regression_convert_npy_loader_names_the_file():
    # found by the test above: an empty file raised EOFError and a .npz
    # came back as an NpzFile instead of our error
    with tempfile.TemporaryDirectory() as tmp:
        for i, (data, msg) in enumerate(
            ((b'', 'cannot read as .npy'), (VALID['npz'], 'a .npz archive'))):
            path = osp.join(tmp, f'{i}.npy')
            with open(path, 'wb') as f:
                f.write(data)
            try:
                npy_loader(path)()
            except SSCDataError as e:
                assert path in str(e) and msg in str(e)
            else:
                raise AssertionError(f'case {i}: no error')
