"""Shared fixtures: the real SemanticKITTI sample (skipped when absent)."""
import os
import os.path as osp

import pytest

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
    """Root of the real sample tree (``sequences/00``), or skip the test."""
    if not osp.isdir(osp.join(REAL_ROOT, 'sequences', '00')):
        pytest.skip(f'real SemanticKITTI sample not found at {REAL_ROOT}')
    return REAL_ROOT


@pytest.fixture(scope='session')
def real_yaml(real_root) -> str:
    path = osp.join(real_root, 'config', 'semantic-kitti.yaml')
    if not osp.isfile(path):
        pytest.skip(f'{path} not found')
    return path


@pytest.fixture(autouse=True)
def _restore_default_scope():
    """A Runner built by one test leaves its scope as mmengine's global
    default; restore the previous state so tests do not depend on order."""
    from mmengine.registry import DefaultScope
    saved = dict(DefaultScope._instance_dict)
    yield
    DefaultScope._instance_dict.clear()
    DefaultScope._instance_dict.update(saved)
