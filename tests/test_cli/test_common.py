"""``sscp_plugin.cli.common.run_console``: the exit status of a CLI main and
the start-up heap kept out of the garbage collector."""
import gc

import pytest

from sscp_plugin.cli.common import run_console
from sscp_plugin.cli.configs import ConfigNotFoundError


@pytest.fixture
def unfrozen():
    """No frozen objects before the test (the suite freezes after
    collection); the suite's state after it."""
    gc.unfreeze()
    yield
    gc.freeze()


def test_the_startup_heap_is_frozen_before_main(unfrozen):
    seen = []
    assert run_console(lambda argv: seen.append(gc.get_freeze_count())) == 0
    # every module object imported so far: tens of thousands at least
    assert seen and seen[0] > 10000


def test_a_missing_config_is_one_line_and_exit_1(capsys):

    def main(argv):
        raise ConfigNotFoundError('no config at nowhere.py')

    assert run_console(main) == 1
    assert capsys.readouterr().err == 'error: no config at nowhere.py\n'
