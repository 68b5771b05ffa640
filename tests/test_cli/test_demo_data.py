"""prepare_demo_data: the launcher's demo-data step."""
import importlib

import pytest
from mmengine.config import Config

from sscp_plugin.cli.demo_data import prepare_demo_data


def test_prepare_demo_data(monkeypatch, tmp_path):
    assert prepare_demo_data(Config(dict(model=1))) is None
    assert prepare_demo_data(Config(dict(demo_data=None))) is None
    with pytest.raises(TypeError, match='demo_data'):
        prepare_demo_data(dict(demo_data='data/sscp_demo'))

    demo = importlib.import_module('sscp_plugin.demo')
    calls = []

    def fake_ensure(root, **kwargs):
        calls.append((root, kwargs))
        return root

    monkeypatch.setattr(demo, 'ensure_demo_data', fake_ensure, raising=False)
    root = str(tmp_path / 'demo')
    cfg = Config(dict(demo_data=dict(root=root, seed=3)))
    assert prepare_demo_data(cfg) == root
    assert calls == [(root, dict(seed=3))]
