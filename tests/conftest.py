"""Shared fixtures: the real SemanticKITTI sample (skipped when absent)."""
import os
import os.path as osp

import pytest

REAL_ROOT = os.environ.get(
    'SSCP_REAL_SAMPLE',
    osp.join(osp.dirname(osp.abspath(__file__)), '..', '..', 'shared', 'data',
             'semantickitti_mini'))
REAL_ROOT = osp.normpath(REAL_ROOT)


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
