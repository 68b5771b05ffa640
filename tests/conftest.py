"""Shared fixtures: the real SemanticKITTI sample.

Tests that need the sample skip when it is absent, or fail with
``SSCP_REQUIRE_REAL_SAMPLE=1`` (CI, where it always lies beside the clone).
"""
import os
import os.path as osp

import pytest

from tests._switches import require_real_sample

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
