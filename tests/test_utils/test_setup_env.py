"""register_all_modules, registry_hint, prepare_demo_data."""
import importlib

import pytest
from mmengine.config import Config
from mmengine.registry import DefaultScope

from sscp_plugin.registry import METRICS, MODELS
from sscp_plugin.utils import (REGISTRY_HINT, prepare_demo_data,
                               register_all_modules, registry_hint)


def test_register_all_modules_sets_scope():
    register_all_modules()
    assert DefaultScope.get_current_instance().scope_name == 'sscp'
    assert METRICS.get('SSCMetric') is not None


def test_registry_hint_on_unknown_type():
    with pytest.raises(KeyError) as info:
        with registry_hint():
            MODELS.build(dict(type='NoSuchSSCModel'))
    msg = str(info.value)
    assert 'NoSuchSSCModel is not in the' in msg  # mmengine's own message
    assert "custom_imports=dict(imports=['sscp_plugin']" in msg
    assert REGISTRY_HINT in msg


def test_registry_hint_leaves_other_errors_alone():
    with pytest.raises(KeyError) as info:
        with registry_hint():
            raise KeyError('plain')
    assert 'custom_imports' not in str(info.value)
    with pytest.raises(ValueError):
        with registry_hint():
            raise ValueError('x')


def test_prepare_demo_data(monkeypatch, tmp_path):
    assert prepare_demo_data(Config(dict(model=1))) is None
    assert prepare_demo_data(Config(dict(demo_data=None))) is None
    with pytest.raises(TypeError, match='demo_data'):
        prepare_demo_data(dict(demo_data='data/sscp_demo'))

    demo = importlib.import_module('sscp_plugin.datasets.demo')
    calls = []

    def fake_ensure(root, **kwargs):
        calls.append((root, kwargs))
        return root

    monkeypatch.setattr(demo, 'ensure_demo_data', fake_ensure, raising=False)
    root = str(tmp_path / 'demo')
    cfg = Config(dict(demo_data=dict(root=root, seed=3)))
    assert prepare_demo_data(cfg) == root
    assert calls == [(root, dict(seed=3))]
