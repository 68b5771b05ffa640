"""Fault injection for the kill-anywhere test: SIGKILL at the k-th file event.

Imported by a training through the config's ``custom_imports``. It wraps
``os.replace``, ``os.rename``, ``os.remove`` and ``os.unlink`` and numbers
every call on a path under ``$SSCP_KILL_DIR`` twice, *before* and *after*
it (the instants "a temp file is fully written but not renamed", "the old
file is gone", ...). Every atomic write of the plugin ends in an
``os.replace`` and every prune in an ``os.remove``, so these instants are
all the states a work dir can be left in by a kill during checkpointing
(a kill in the middle of writing a temp file leaves the same state as one
just before its rename: a partial temp file, the target untouched).

* ``$SSCP_KILL_TRACE=FILE``: append one line per event
  (``index<TAB>before|after<TAB>op<TAB>path``) and never kill;
* ``$SSCP_KILL_AT=k``: SIGKILL this process at event ``k`` (0-based).
"""
import os
import signal

_DIR = os.environ.get('SSCP_KILL_DIR')
_TRACE = os.environ.get('SSCP_KILL_TRACE')
_AT = os.environ.get('SSCP_KILL_AT')
_count = [0]


def _event(when: str, op: str, path) -> None:
    path = os.fspath(path)
    if not _DIR or not os.path.abspath(path).startswith(_DIR):
        return
    index = _count[0]
    _count[0] += 1
    if _TRACE:
        with open(_TRACE, 'a') as f:
            f.write(f'{index}\t{when}\t{op}\t{os.path.relpath(path, _DIR)}\n')
    if _AT is not None and index == int(_AT):
        os.kill(os.getpid(), signal.SIGKILL)


def _wrap(name: str, path_arg: int):
    original = getattr(os, name)

    def wrapped(*args, **kwargs):
        path = args[path_arg]
        _event('before', name, path)
        out = original(*args, **kwargs)
        _event('after', name, path)
        return out

    wrapped.__wrapped__ = original
    setattr(os, name, wrapped)


if _DIR and not getattr(os, '_sscp_kill_points', False):
    os._sscp_kill_points = True
    for _name, _arg in (('replace', 1), ('rename', 1), ('remove', 0),
                        ('unlink', 0)):
        _wrap(_name, _arg)
