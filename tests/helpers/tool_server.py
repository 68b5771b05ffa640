"""Run ``tools/*.py`` in forked children of a pre-imported interpreter.

A fresh interpreter spends ~5 s importing torch, mmengine and the plugin
before a tool does anything, and ~2 s exiting; the suite runs well over a
hundred tool scripts. :func:`run_script` forks each of them instead from a
per-worker server that imported those once (and ran nothing of them: no
thread, no kernel of the plugin, no torch op; numba's compiler is set up on
a throw-away function) and runs the script as ``__main__`` there: its
own argv, cwd, environment, ``sys.path`` (script directory, ``PYTHONPATH``
entries, the rest), stdout / stderr files and exit status, a SIGKILL
(kill-anywhere's) reported as ``-9`` like ``subprocess``.

A request whose environment differs from the server's in a variable read
at import time (threads, numba, torch, allocator, Python flags) runs in a
fresh interpreter, as does every request under
``SSCP_TEST_FRESH_INTERPRETERS=1``. Tests of the start-up path itself (the
console scripts, a wheel in a venv, ``python -c``) use ``subprocess``.
"""
import atexit
import json
import os
import os.path as osp
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional

from tests._switches import fresh_interpreters

#: What the server imports once: what tools/train.py and test.py import,
#: and what a Runner imports when it runs (pyplot: the Visualizer;
#: torch._dynamo: torch's optimizers, 0.8 s).
PRELOAD = ('torch', 'numpy', 'mmengine.runner', 'sscp_plugin',
           'sscp_plugin.cli.train', 'sscp_plugin.cli.test',
           'matplotlib.pyplot', 'torch._dynamo')
#: Variables read when those modules load: a different value needs a fresh
#: interpreter.
IMPORT_TIME_PREFIXES = ('OMP_', 'MKL_', 'KMP_', 'GOMP_', 'OPENBLAS_', 'NUMBA_',
                        'TORCH', 'PYTORCH_', 'CUDA_', 'LD_', 'MALLOC_',
                        'PYTHON', 'SPCONV_', 'NUMEXPR_', 'THP_', 'MPL',
                        'DISPLAY')
_NOT_IMPORT_TIME = ('PYTHONPATH', )

_SERVER = r'''
import json, os, sys
sys.path.pop(0)  # the server's '' entry; children get their own [0]
base_path = [p for p in sys.path if p not in
             os.environ.get('PYTHONPATH', '').split(os.pathsep)]
import importlib
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
import numba, numpy  # the compiler's one-time set-up (~0.5 s), once:
numba.njit(lambda a: a.sum())(numpy.zeros(2))  # a throw-away function
import threading
if threading.active_count() != 1 or len(os.listdir('/proc/self/task')) != 1:
    sys.exit(0)  # a thread started at import (a BLAS pool): cannot fork
import gc  # the preloaded heap is permanent: a child's collections skip
gc.freeze()  # it instead of writing its pages (copy-on-write faults)
open(sys.argv[2], 'w').close()  # ready
import signal
signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # reap the waiters
sys.stdout.flush()
sys.stderr.flush()


def run_child(req):
    import atexit, importlib, runpy, traceback
    os.chdir(req['cwd'])
    os.environ.clear()
    os.environ.update(req['env'])
    extra = [p for p in req['env'].get('PYTHONPATH', '').split(os.pathsep)
             if p]
    sys.path[:] = [osp_dirname(req['argv'][0])] + extra + base_path
    sys.argv[:] = req['argv']
    importlib.invalidate_caches()
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    files = {}  # one file for both when stderr goes to stdout
    for fd, key in ((1, 'stdout'), (2, 'stderr')):
        if req[key] not in files:
            files[req[key]] = os.open(req[key],
                                      os.O_WRONLY | os.O_CREAT | os.O_TRUNC,
                                      0o644)
        os.dup2(files[req[key]], fd)
    for f in files.values():
        os.close(f)
    code = 0
    try:
        runpy.run_path(req['argv'][0], run_name='__main__')
    except SystemExit as e:
        if e.code is None:
            code = 0
        elif isinstance(e.code, int):
            code = e.code
        else:
            print(e.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    try:
        threading._shutdown()
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:
                pass
        os._exit(code)


def osp_dirname(path):
    return os.path.dirname(os.path.abspath(path))


def write(path, text):
    tmp = path + '.tmp'
    with open(tmp, 'w') as f:
        f.write(text)
    os.replace(tmp, path)


for line in sys.stdin:
    req = json.loads(line)
    if os.fork() == 0:  # the waiter: forks the run, reports its status
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        pid = os.fork()
        if pid == 0:
            run_child(req)
        write(req['pid'], str(pid))
        _, status = os.waitpid(pid, 0)
        code = (-os.WTERMSIG(status) if os.WIFSIGNALED(status) else
                os.WEXITSTATUS(status))
        write(req['status'], str(code))
        os._exit(0)
'''


def _import_time_env(env: Dict[str, str]) -> Dict[str, str]:
    return {
        k: v
        for k, v in env.items()
        if k.startswith(IMPORT_TIME_PREFIXES) and k not in _NOT_IMPORT_TIME
    }


class _Server:

    def __init__(self, env: Dict[str, str]):
        self.env = dict(env)
        self.dir = tempfile.mkdtemp(prefix='sscp_tool_server_')
        self.count = 0
        self.lock = threading.Lock()
        self.ready_file = osp.join(self.dir, 'ready')
        self.proc = subprocess.Popen([
            sys.executable, '-c', _SERVER,
            json.dumps(PRELOAD), self.ready_file
        ],
                                     stdin=subprocess.PIPE,
                                     env=self.env,
                                     cwd=self.dir,
                                     text=True)
        atexit.register(self.close)

    def accepts(self, executable: str, env: Dict[str, str]) -> bool:
        return (executable == sys.executable
                and _import_time_env(env) == _import_time_env(self.env))

    def alive(self, timeout: float = 300) -> bool:
        """Wait until it is ready; False if it exited (it refuses to serve
        when an import started a thread, e.g. OpenBLAS's pool without
        ``OMP_NUM_THREADS=1``)."""
        deadline = time.monotonic() + timeout
        while not osp.exists(self.ready_file):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                return False
            time.sleep(0.05)
        return self.proc.poll() is None

    def submit(self,
               argv: List[str],
               cwd: str,
               env: Dict[str, str],
               merge: bool = False):
        with self.lock:
            self.count += 1
            stem = osp.join(self.dir, f'run{self.count}')
            req = dict(
                argv=argv,
                cwd=cwd,
                env=env,
                stdout=stem + '.out',
                stderr=stem + ('.out' if merge else '.err'),
                pid=stem + '.pid',
                status=stem + '.status')
            self.proc.stdin.write(json.dumps(req) + '\n')
            self.proc.stdin.flush()
        return (ScriptProcess if merge else _Run)(req, self)

    def close(self):
        if self.proc.poll() is None:
            self.proc.stdin.close()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()


class _Run:
    """A forked run: ``pid``, :meth:`poll`, :meth:`wait`, :meth:`kill`."""

    def __init__(self, req: dict, server: _Server):
        self.req, self.server = req, server
        self._pid: Optional[int] = None
        self.returncode: Optional[int] = None

    @property
    def pid(self) -> int:
        while self._pid is None:
            try:
                with open(self.req['pid']) as f:
                    self._pid = int(f.read())
            except FileNotFoundError:
                if self.server.proc.poll() is not None:
                    raise RuntimeError('the tool server exited') from None
                time.sleep(0.01)
        return self._pid

    def poll(self) -> Optional[int]:
        if self.returncode is None:
            try:
                with open(self.req['status']) as f:
                    self.returncode = int(f.read())
            except FileNotFoundError:
                if self.server.proc.poll() is not None:
                    raise RuntimeError('the tool server exited') from None
        return self.returncode

    def wait(self, timeout: Optional[float] = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.req['argv'], timeout)
            time.sleep(0.02)
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def output(self):
        """``(stdout, stderr)`` once it exited (``stderr`` None when it
        went to stdout)."""
        texts = []
        for key in ('stdout', 'stderr'):
            if key == 'stderr' and self.req['stderr'] == self.req['stdout']:
                texts.append(None)
                continue
            with open(self.req[key], errors='replace') as f:
                texts.append(f.read())
            os.remove(self.req[key])
        return texts


class _Output:
    """``Popen.stdout`` of a forked run: ``read()`` waits for the exit."""

    def __init__(self, run: 'ScriptProcess'):
        self.run = run

    def read(self) -> str:
        return self.run.communicate()[0]


class ScriptProcess(_Run):
    """The part of ``subprocess.Popen(argv, stdout=PIPE,
    stderr=STDOUT, text=True)`` the tests use: ``pid``, :meth:`poll`,
    :meth:`wait`, :meth:`kill`, ``returncode``, :meth:`communicate` and
    ``stdout.read()``."""

    def __init__(self, req: dict, server: _Server):
        super().__init__(req, server)
        self.stdout = _Output(self)
        self._text: Optional[str] = None

    def communicate(self, timeout: Optional[float] = None):
        if self._text is None:
            self.wait(timeout)
            self._text = self.output()[0]
        return self._text, None


#: at most this many servers per test process, one per import-time setting
MAX_SERVERS = 2
_servers: List[_Server] = []
#: import-time settings whose server refused to serve: never retried, and
#: out of the count (a refusing server exits)
_refused: List[Dict[str, str]] = []
_servers_lock = threading.Lock()


def _server_for(executable: str, env: Dict[str, str]) -> Optional[_Server]:
    if fresh_interpreters() or not sys.platform.startswith('linux'):
        return None
    with _servers_lock:
        if _import_time_env(env) in _refused:
            return None
        for server in _servers:
            if server.accepts(executable, env):
                if server.alive():
                    return server
                _servers.remove(server)  # it frees its slot
                _refused.append(_import_time_env(server.env))
                return None
        if executable != sys.executable or len(_servers) >= MAX_SERVERS:
            return None  # a fresh interpreter
        server = _Server(env)
        if server.alive():
            _servers.append(server)
            return server
        _refused.append(_import_time_env(env))
        return None


def _request(argv: List[str],
             cwd: Optional[str] = None,
             env: Optional[Dict[str, str]] = None):
    """``(cwd, env, server)``: the defaults (this process's) and the server
    that can fork ``argv`` (``[python, script.py, ...]``), or None."""
    cwd = os.getcwd() if cwd is None else str(cwd)
    env = dict(os.environ) if env is None else env
    server = None
    if len(argv) >= 2 and str(argv[1]).endswith('.py'):
        server = _server_for(argv[0], env)
    return cwd, env, server


def run_script(argv: List[str],
               cwd: Optional[str] = None,
               env: Optional[Dict[str, str]] = None,
               timeout: Optional[float] = None,
               capture_output: bool = True,
               text: bool = True) -> subprocess.CompletedProcess:
    """``subprocess.run(argv, cwd=cwd, env=env, capture_output=True,
    text=True, timeout=timeout)`` for ``argv = [python, script.py, ...]``,
    forked from the tool server where its environment allows (``cwd`` and
    ``env`` default to this process's).

    Raises:
        subprocess.TimeoutExpired: the run took longer (it is killed).
    """
    if not (capture_output and text):
        raise ValueError('run_script captures text output only')
    cwd, env, server = _request(argv, cwd, env)
    if server is None:
        return subprocess.run(
            argv,
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout)
    run = server.submit([str(a) for a in argv[1:]], cwd, dict(env))
    try:
        code = run.wait(timeout)
    except subprocess.TimeoutExpired:
        run.kill()
        run.wait(30)
        raise
    out, err = run.output()
    return subprocess.CompletedProcess(argv, code, out, err)


def start_script(argv: List[str],
                 cwd: Optional[str] = None,
                 env: Optional[Dict[str, str]] = None):
    """``subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE,
    stderr=subprocess.STDOUT, text=True)`` for ``argv = [python,
    script.py, ...]``: a :class:`ScriptProcess` forked from the tool server
    where the environment allows, else that ``Popen``."""
    cwd, env, server = _request(argv, cwd, env)
    if server is None:
        return subprocess.Popen(
            argv,
            cwd=cwd,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True)
    return server.submit([str(a) for a in argv[1:]],
                         cwd,
                         dict(env),
                         merge=True)
