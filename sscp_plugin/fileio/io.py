"""Format-free file helpers: the data error, atomic writes, file digests.

:class:`SSCDataError` is what every reader raises on a bad file;
:func:`atomic_output` (temp file, fsync, ``os.replace``) and the writers on
it, :func:`atomic_write_bytes` and :func:`atomic_save_npy`, never leave a
half-written file behind.
"""
import hashlib
import os
import os.path as osp
import secrets
import stat
from contextlib import contextmanager

import numpy as np

__all__ = [
    'SSCDataError', 'atomic_output', 'atomic_write_bytes', 'atomic_save_npy',
    'file_sha256'
]


class SSCDataError(ValueError):
    """A data file is missing, truncated or holds values it must not."""


@contextmanager
def atomic_output(path: str):
    """Yield a temporary file path next to ``path``; on success it replaces
    ``path``, on any error it is removed and ``path`` keeps its content.

    The temp file (``.NAME.<8 hex>.tmp``, same file system, so ``os.replace``
    is atomic) is created empty; write it by name (e.g. a ``ZipFile``), it
    is fsynced before the rename. Parent directories are created. It gets
    the permissions a plain ``open(path, 'wb')`` would give: those of the
    file it replaces, else ``0o666`` minus the umask (not ``mkstemp``'s
    ``0o600``), so shared work dirs stay readable.

    Args:
        path: Destination file.
    """
    path = os.fspath(path)
    parent = osp.dirname(osp.abspath(path))
    os.makedirs(parent, exist_ok=True)
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = None
    for _ in range(100):
        tmp = osp.join(parent,
                       f'.{osp.basename(path)}.{secrets.token_hex(4)}.tmp')
        try:
            # 0o666 & ~umask, exactly like open(); O_EXCL as mkstemp does
            os.close(
                os.open(
                    tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                    | getattr(os, 'O_BINARY', 0), 0o666))
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - 100 name collisions in a row
        raise FileExistsError(f'{path}: no free temporary file name')
    try:
        yield tmp
        with open(tmp, 'rb+') as f:
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if osp.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_output`: temp
    file + rename; ``path`` keeps its previous content, or stays absent, on
    any failure).

    Args:
        path: Destination file.
        data: Bytes to write.

    Examples:
        >>> import os, tempfile
        >>> p = os.path.join(tempfile.mkdtemp(), 'a', 'x.bin')
        >>> atomic_write_bytes(p, b'abc')
        >>> open(p, 'rb').read()
        b'abc'
    """
    with atomic_output(path) as tmp:
        with open(tmp, 'wb') as f:
            f.write(data)


def atomic_save_npy(path: str, array: np.ndarray) -> None:
    """``np.save`` through :func:`atomic_write_bytes`."""
    import io
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(array), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def file_sha256(path: str) -> str:
    """Hex sha256 of the file at ``path``, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            digest.update(block)
    return digest.hexdigest()
