"""Shared fixtures: the real SemanticKITTI sample; one torch thread share
per xdist worker.

Tests that need the sample skip when it is absent, or fail with
``SSCP_REQUIRE_REAL_SAMPLE=1`` (CI, where it always lies beside the clone).
Under ``pytest -n N`` each worker (and every tool it starts) gets
``cpu_count // N`` intra-op threads unless ``OMP_NUM_THREADS`` is set:
two workers of two threads each on two cores ran torch 1.6x slower than
one thread each (docs/testing.md, "Threads").
"""
import os
import os.path as osp
import sys

import pytest

from tests._switches import require_real_sample


def _share_cores_between_workers() -> None:
    workers = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '0') or 0)
    if workers < 2 or os.environ.get('OMP_NUM_THREADS'):
        return
    share = str(max(1, (os.cpu_count() or 1) // workers))
    # before torch is imported by any test module: libgomp reads it at load
    os.environ['OMP_NUM_THREADS'] = os.environ['MKL_NUM_THREADS'] = share
    if 'torch' in sys.modules:  # a plugin imported it first
        sys.modules['torch'].set_num_threads(int(share))


_share_cores_between_workers()


def _huge_pages_for_large_tensors() -> None:
    # torch reads it at its first allocation: before any test module imports
    # it. Fresh 4 KiB pages of the full-grid tensors cost page faults: on
    # the 2-core VM a ReLU of a new 1.2 GB tensor 0.95 s, 0.18 s with it
    # (docs/testing.md, "Huge pages"); results are bit-identical
    os.environ.setdefault('THP_MEM_ALLOC_ENABLE', '1')


_huge_pages_for_large_tensors()

_HERE = osp.dirname(osp.abspath(__file__))
_CANDIDATES = [
    os.environ.get('SSCP_REAL_SAMPLE', ''),
    osp.join(_HERE, '..', '..', 'shared', 'data', 'semantickitti_mini'),
    '/work/shared/data/semantickitti_mini',
]
REAL_ROOT = next(
    (osp.normpath(c)
     for c in _CANDIDATES if c and osp.isdir(osp.join(c, 'sequences', '00'))),
    osp.normpath(_CANDIDATES[1]))


@pytest.fixture(scope='session')
def real_root() -> str:
    """Root of the real sample tree (``sequences/00``), or skip the test
    (fail under ``SSCP_REQUIRE_REAL_SAMPLE=1``)."""
    if not osp.isdir(osp.join(REAL_ROOT, 'sequences', '00')):
        _missing(f'real SemanticKITTI sample not found at {REAL_ROOT}')
    return REAL_ROOT


@pytest.fixture(scope='session')
def real_yaml(real_root) -> str:
    path = osp.join(real_root, 'config', 'semantic-kitti.yaml')
    if not osp.isfile(path):
        _missing(f'{path} not found')
    return path


def _missing(reason: str) -> None:
    if require_real_sample():
        pytest.fail(f'SSCP_REQUIRE_REAL_SAMPLE=1: {reason}')
    pytest.skip(reason)


@pytest.fixture(autouse=True)
def _restore_default_scope():
    """A Runner built by one test leaves its scope as mmengine's global
    default; restore the previous state so tests do not depend on order."""
    from mmengine.registry import DefaultScope
    saved = dict(DefaultScope._instance_dict)
    yield
    DefaultScope._instance_dict.clear()
    DefaultScope._instance_dict.update(saved)


@pytest.fixture(scope='session')
def tiny_reference(tmp_path_factory, request) -> dict:
    """The one uninterrupted tiny demo training of the test run
    (:func:`tests.helpers.tiny_demo.shared_reference`), shared by the
    kill-anywhere, resume and determinism tests across xdist workers."""
    from tests.helpers.tiny_demo import shared_reference, skip_unless_slow
    skip_unless_slow(request.config)
    base = tmp_path_factory.getbasetemp()
    if os.environ.get('PYTEST_XDIST_WORKER'):
        base = base.parent  # shared by the workers of this run
    return shared_reference(base)


def pytest_collection_finish(session):
    # what collection imported (torch, mmengine, the plugin, the tests) lives
    # for the whole run: full collections, mmengine's one per dataset build
    # included (0.2 s over ~400k objects), and forked children skip it
    import gc
    gc.freeze()
