"""Advisory ``flock`` locks: who writes an output tree; one at a time.

Our writers are atomic per file (temp file + ``os.replace``), so two
processes may write the same tree side by side. Two decisions need to know
whether another writer is active right now: removing temp files (a live
writer's would break its rename) and refusing a half-written frame (a live
writer is in the middle of it; a killed one left it). :class:`WriterLock`
answers that (shared while writing, exclusive = no other writer active);
:func:`exclusive_lock` is the plain blocking lock: one holder at a time.
"""
import os
import os.path as osp
from contextlib import contextmanager
from typing import Iterator, Optional

__all__ = ['WriterLock', 'exclusive_lock']


@contextmanager
def exclusive_lock(path: str) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the file ``path``, waiting for it.

    Processes (or threads) that enter it with the same ``path`` take turns:
    e.g. the ranks of one machine preparing the same data, the first does
    the work, the others then find it done. The file (and its parent
    directories) is created if missing and stays; the lock is released on
    exit, and dies with its process. Without ``fcntl`` (not POSIX) there is
    no inter-process lock: the body runs unguarded.

    Args:
        path: The lock file.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), 'a', 'demo.lock')
        >>> with exclusive_lock(path):
        ...     os.path.isfile(path)
        True
    """
    try:
        import fcntl
    except ImportError:  # not POSIX: no inter-process lock
        yield
        return
    os.makedirs(osp.dirname(path) or '.', exist_ok=True)
    with open(path, 'a') as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class WriterLock:
    """``flock`` on ``ROOT/NAME``: shared while writing, exclusive = alone.

    On entry the lock is tried exclusively (without waiting); when another
    writer holds it, the shared lock is taken instead (waiting for an
    exclusive holder to :meth:`share` or leave). Locks die with their
    process, so a SIGKILL leaves nothing to clean up by hand.

    Args:
        root: The output tree (created if missing).
        name: Lock file name inside it.

    Attributes:
        exclusive: Whether the lock was taken exclusively on entry.

    Examples:
        >>> import tempfile
        >>> root = tempfile.mkdtemp()
        >>> with WriterLock(root, '.w.lock') as a:
        ...     a.share()
        ...     with WriterLock(root, '.w.lock') as b:
        ...         print(a.exclusive, b.exclusive)
        False False
        >>> with WriterLock(root, '.w.lock') as c:
        ...     print(c.exclusive)
        True
    """

    def __init__(self, root: str, name: str) -> None:
        self.path = osp.join(root, name)
        self.fd: Optional[int] = None
        self.exclusive = False

    def __enter__(self) -> 'WriterLock':
        import fcntl
        os.makedirs(osp.dirname(self.path), exist_ok=True)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            self.exclusive = True
        except BlockingIOError:
            fcntl.flock(self.fd, fcntl.LOCK_SH)
        return self

    def share(self) -> None:
        """Turn an exclusive lock into a shared one (no-op otherwise)."""
        import fcntl
        if self.exclusive:
            fcntl.flock(self.fd, fcntl.LOCK_SH)
            self.exclusive = False

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)  # releases the lock
            self.fd = None
