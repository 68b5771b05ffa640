"""The suite's environment switches (``tests/_switches.py``)."""
import sys

import pytest

from tests import conftest
from tests._switches import env_flag, import_open3d, kill_all_events


@pytest.mark.parametrize('value, on', [('1', True), ('true', True),
                                       (' TRUE ', True), ('', False),
                                       ('0', False), ('false', False)])
def test_env_flag_values(monkeypatch, value, on):
    monkeypatch.setenv('SSCP_TEST_SWITCH', value)
    assert env_flag('SSCP_TEST_SWITCH') is on


def test_env_flag_unset_is_off_and_typos_are_errors(monkeypatch):
    monkeypatch.delenv('SSCP_TEST_SWITCH', raising=False)
    assert env_flag('SSCP_TEST_SWITCH') is False
    for typo in ('yes', 'on', '2'):
        monkeypatch.setenv('SSCP_TEST_SWITCH', typo)
        with pytest.raises(ValueError, match='SSCP_TEST_SWITCH'):
            env_flag('SSCP_TEST_SWITCH')


def test_kill_all_events_switch(monkeypatch):
    monkeypatch.delenv('SSCP_KILL_ALL_EVENTS', raising=False)
    assert kill_all_events() is False  # default: first event of each kind
    monkeypatch.setenv('SSCP_KILL_ALL_EVENTS', '1')
    assert kill_all_events() is True
    monkeypatch.setenv('SSCP_KILL_ALL_EVENTS', 'all')
    with pytest.raises(ValueError, match='SSCP_KILL_ALL_EVENTS'):
        kill_all_events()


@pytest.mark.parametrize('required, outcome', [('1', pytest.fail.Exception),
                                               ('0', pytest.skip.Exception)])
def test_missing_real_sample_fails_only_when_required(monkeypatch, required,
                                                      outcome):
    monkeypatch.setenv('SSCP_REQUIRE_REAL_SAMPLE', required)
    with pytest.raises(outcome, match='not found'):
        conftest._missing('sample not found at /nowhere')


@pytest.mark.parametrize('required, outcome', [('1', pytest.fail.Exception),
                                               ('0', pytest.skip.Exception)])
def test_missing_open3d_fails_only_when_required(monkeypatch, required,
                                                 outcome):
    monkeypatch.setenv('SSCP_REQUIRE_OPEN3D', required)
    monkeypatch.setitem(sys.modules, 'open3d', None)  # import fails
    with pytest.raises(outcome):
        import_open3d()
