"""The environment switches of the test suite, parsed in one place.

A switch is **on** for ``1`` or ``true`` and **off** when unset, empty, ``0``
or ``false`` (case and surrounding blanks ignored). Any other value is an
error, so a typo such as ``SSCP_RUN_SLOW=yes`` cannot turn tests off quietly.

* ``SSCP_RUN_SLOW``: run the slow tests (full-resolution models, demo
  trainings, multi-process runs); ``-m slow`` selects them as well.
* ``SSCP_REQUIRE_REAL_SAMPLE``: a missing real SemanticKITTI sample
  (``../shared/data/semantickitti_mini`` beside the checkout) fails the
  tests that need it instead of skipping them.
* ``SSCP_REQUIRE_OPEN3D``: open3d must import and render offscreen; its
  tests fail instead of skipping.
* ``SSCP_REQUIRE_BROWSER``: headless Chromium, chromedriver and selenium
  must be there for the HTML viewer's browser tests.
* ``SSCP_KILL_ALL_EVENTS``: the kill-anywhere test
  (``tests/test_engine/test_kill_anywhere.py``, slow) SIGKILLs the training
  at every traced checkpoint event instead of the first of each kind; run
  it whenever the checkpoint hook changes.
* ``SSCP_TEST_FRESH_INTERPRETERS``: every ``tools/*.py`` run starts a new
  interpreter instead of a fork of the tool server
  (``tests/helpers/tool_server.py``).

``.ci/run`` sets the first four; docs/testing.md lists what each one guards.
"""
import os

import pytest

_ON = ('1', 'true')
_OFF = ('', '0', 'false')


def env_flag(name: str) -> bool:
    """Whether the switch ``name`` is on.

    Args:
        name: Environment variable name.

    Returns:
        bool: True for ``1`` / ``true``, False for unset, empty, ``0`` or
        ``false``.

    Raises:
        ValueError: for any other value.
    """
    value = os.environ.get(name, '').strip().lower()
    if value in _ON:
        return True
    if value in _OFF:
        return False
    raise ValueError(f'{name}={os.environ[name]!r}: use 1/true or 0/false')


def slow_requested(config) -> bool:
    """``SSCP_RUN_SLOW`` on, or a ``-m`` expression that selects ``slow``.

    Args:
        config: The pytest config (``request.config``).

    Returns:
        bool: Whether slow tests should run.
    """
    expr = config.getoption('markexpr', '') or ''
    return env_flag('SSCP_RUN_SLOW') or ('slow' in expr
                                         and 'not slow' not in expr)


def require_real_sample() -> bool:
    """Whether a missing real sample must fail (``SSCP_REQUIRE_REAL_SAMPLE``).
    """
    return env_flag('SSCP_REQUIRE_REAL_SAMPLE')


def require_open3d() -> bool:
    """Whether open3d must work (``SSCP_REQUIRE_OPEN3D``)."""
    return env_flag('SSCP_REQUIRE_OPEN3D')


def kill_all_events() -> bool:
    """Whether kill-anywhere kills at every event (``SSCP_KILL_ALL_EVENTS``).
    """
    return env_flag('SSCP_KILL_ALL_EVENTS')


def fresh_interpreters() -> bool:
    """Whether tool runs start new interpreters
    (``SSCP_TEST_FRESH_INTERPRETERS``)."""
    return env_flag('SSCP_TEST_FRESH_INTERPRETERS')


def import_open3d():
    """``open3d``, or skip; a failure when ``SSCP_REQUIRE_OPEN3D`` is on.

    Returns:
        module: The imported ``open3d``.
    """
    if not require_open3d():
        return pytest.importorskip('open3d')
    try:
        import open3d
    except ImportError as exc:  # the switch promises it is installed
        pytest.fail(f'SSCP_REQUIRE_OPEN3D=1 but open3d does not import: '
                    f'{exc}')
    return open3d
