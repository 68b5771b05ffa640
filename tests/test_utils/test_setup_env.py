"""register_all_modules, registry_hint."""

import pytest
from mmengine.registry import DefaultScope

from sscp_plugin.registry import METRICS, MODELS
from sscp_plugin.utils import (REGISTRY_HINT, register_all_modules,
                               registry_hint)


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
