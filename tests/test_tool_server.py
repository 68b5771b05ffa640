"""The tool server (``tests/helpers/tool_server.py``): a forked tool run
sees what a fresh interpreter would, and falls back to one when it must."""
import json
import os
import subprocess
import sys

import pytest

from tests.helpers import tool_server
from tests.helpers.tool_server import run_script

SCRIPT = '''
import atexit, json, os, sys
import helper_mod  # from PYTHONPATH, written after the server started
atexit.register(lambda: print('atexit ran'))
print(json.dumps(dict(argv=sys.argv, cwd=os.getcwd(), path0=sys.path[0],
                      var=os.environ.get('SSCP_TOOL_SERVER_VAR'),
                      helper=helper_mod.VALUE,
                      preloaded='mmengine.runner' in sys.modules)))
print('to stderr', file=sys.stderr)
mode = sys.argv[1]
if mode == 'code':
    sys.exit(3)
if mode == 'message':
    sys.exit('a message')
if mode == 'raise':
    raise ValueError('boom')
if mode == 'kill':
    import signal
    os.kill(os.getpid(), signal.SIGKILL)
if mode == 'sleep':
    import time
    time.sleep(60)
'''


@pytest.fixture
def script(tmp_path):
    (tmp_path / 'tools').mkdir()
    path = tmp_path / 'tools' / 'probe.py'
    path.write_text(SCRIPT)
    return path


def _env(tmp_path, value, **extra):
    lib = tmp_path / f'lib_{value}'
    lib.mkdir()
    (lib / 'helper_mod.py').write_text(f'VALUE = {value!r}\n')
    # one thread: the server refuses to fork once a BLAS pool started
    return dict(
        os.environ,
        OMP_NUM_THREADS='1',
        MKL_NUM_THREADS='1',
        PYTHONPATH=str(lib),
        SSCP_TOOL_SERVER_VAR=value,
        **extra)


def _report(proc):
    return json.loads(proc.stdout.splitlines()[0])


def test_forked_run_sees_its_own_argv_cwd_env_and_path(script, tmp_path):
    for value in ('first', 'second'):  # the second reuses the server
        cwd = tmp_path / value
        cwd.mkdir()
        proc = run_script([sys.executable, str(script), 'ok'], str(cwd),
                          _env(tmp_path, value))
        assert proc.returncode == 0, proc.stderr
        got = _report(proc)
        assert got == dict(
            argv=[str(script), 'ok'],
            cwd=str(cwd),
            path0=str(script.parent),
            var=value,
            helper=value,
            preloaded=True)
        assert proc.stdout.splitlines()[-1] == 'atexit ran'
        assert proc.stderr == 'to stderr\n'


@pytest.mark.parametrize('mode, code, err', [('code', 3, ''),
                                             ('message', 1, 'a message'),
                                             ('raise', 1, 'ValueError: boom'),
                                             ('kill', -9, '')])
def test_exit_status_like_subprocess(script, tmp_path, mode, code, err):
    proc = run_script([sys.executable, str(script), mode], str(tmp_path),
                      _env(tmp_path, mode))
    assert _report(proc)['preloaded']
    assert proc.returncode == code
    assert err in proc.stderr


def test_timeout_kills_the_run(script, tmp_path):
    with pytest.raises(subprocess.TimeoutExpired):
        run_script([sys.executable, str(script), 'sleep'],
                   str(tmp_path),
                   _env(tmp_path, 'sleep'),
                   timeout=3)


@pytest.mark.parametrize('why', ['threads', 'switch'])
def test_fresh_interpreter_when_it_must(script, tmp_path, monkeypatch, why):
    """Other import-time settings (servers for others exist already: no
    third is started) or ``SSCP_TEST_FRESH_INTERPRETERS=1``."""
    env = _env(tmp_path, why)
    if why == 'threads':
        monkeypatch.setattr(tool_server, 'MAX_SERVERS',
                            len(tool_server._servers))
        env.update(NUMBA_NUM_THREADS='1', OMP_NUM_THREADS='2')
    else:
        monkeypatch.setenv('SSCP_TEST_FRESH_INTERPRETERS', '1')
    proc = run_script([sys.executable, str(script), 'ok'], str(tmp_path), env)
    assert proc.returncode == 0, proc.stderr
    got = _report(proc)
    assert got['preloaded'] is False  # a new interpreter imported nothing
    assert got['helper'] == why and got['path0'] == str(script.parent)


def test_no_fork_once_an_import_started_a_thread(script, tmp_path,
                                                 monkeypatch):
    """Without one thread, numpy's OpenBLAS pool starts at import: that
    server stops at once and the run is a fresh interpreter; the slot it
    took is free again for the next setting."""
    # the refusing server stays out of the worker's list after the test
    monkeypatch.setattr(tool_server, '_servers', list(tool_server._servers))
    monkeypatch.setattr(tool_server, '_refused', [])
    monkeypatch.setattr(tool_server, 'MAX_SERVERS',
                        len(tool_server._servers) + 1)
    env = _env(tmp_path, 'blas')
    for key in ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS'):
        env.pop(key, None)
    proc = run_script([sys.executable, str(script), 'ok'], str(tmp_path), env)
    assert proc.returncode == 0, proc.stderr
    assert _report(proc)['preloaded'] is False
    assert tool_server._refused  # not started again for the next such run
    env = _env(tmp_path, 'next', NUMBA_NUM_THREADS='1')
    proc = run_script([sys.executable, str(script), 'ok'], str(tmp_path), env)
    assert proc.returncode == 0, proc.stderr
    assert _report(proc)['preloaded'] is True


def test_start_script_is_a_popen_with_merged_output(script, tmp_path):
    from tests.helpers.tool_server import ScriptProcess, start_script
    proc = start_script([sys.executable, str(script), 'code'], str(tmp_path),
                        _env(tmp_path, 'popen'))
    assert isinstance(proc, ScriptProcess) and proc.pid > 0
    text = proc.stdout.read()  # waits for the exit, like a pipe's EOF
    assert proc.wait(30) == 3 and proc.returncode == 3
    assert json.loads(text.splitlines()[0])['preloaded']
    assert 'to stderr' in text and 'atexit ran' in text
    assert proc.communicate()[0] == text
    sleeper = start_script(
        [sys.executable, str(script), 'sleep'], str(tmp_path),
        _env(tmp_path, 'sleeper'))
    assert sleeper.poll() is None
    with pytest.raises(subprocess.TimeoutExpired):
        sleeper.wait(0.5)
    sleeper.kill()
    assert sleeper.wait(30) == -9
