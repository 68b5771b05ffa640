"""Checkpoints with mmengine 0.10.7 under torch >= 2.6: explicit weights_only.

mmengine 0.10.7 calls ``torch.load`` without ``weights_only``, so under
torch >= 2.6 its Runner cannot load its own checkpoints. ``import
sscp_plugin`` registers loaders with an explicit choice
(:func:`register_checkpoint_loaders`): our own checkpoints are trusted,
external weights (:func:`load_external_weights`, ``weights-only://``,
downloads) load weights-only; and it makes saving atomic
(:class:`AtomicLocalBackend`). The policy:
docs/reliability.md#checkpoint-safety-the-weights_only-policy.
"""
import os
import os.path as osp
import pickle
import re
import zipfile
from typing import Any, Dict, Optional, Union

import numpy as np
import torch
from mmengine.fileio import LocalBackend, register_backend
from mmengine.logging import print_log
from mmengine.runner import checkpoint as mmengine_checkpoint
from mmengine.runner.checkpoint import CheckpointLoader

from ..fileio import atomic_write_bytes

__all__ = [
    'CheckpointLoadError', 'WEIGHTS_ONLY_ENV', 'WEIGHTS_ONLY_PREFIX',
    'set_weights_only', 'get_weights_only', 'load_from_local',
    'load_from_weights_only', 'load_external_weights', 'load_torch_file',
    'load_url_weights_only', 'AtomicLocalBackend',
    'register_checkpoint_loaders', 'register_atomic_local_backend',
    'apply_checkpoint_cfg'
]

#: Environment variable selecting ``weights_only=True`` for local files.
WEIGHTS_ONLY_ENV = 'SSCP_CKPT_WEIGHTS_ONLY'
#: Path prefix that loads one file with ``weights_only=True``.
WEIGHTS_ONLY_PREFIX = 'weights-only://'

_TRUE = {'1', 'true', 'yes', 'on'}
_FALSE = {'0', 'false', 'no', 'off', ''}
_override: Optional[bool] = None


class CheckpointLoadError(RuntimeError):
    """A checkpoint file cannot be loaded (truncated, corrupt, unsafe)."""


def set_weights_only(value: Optional[bool]) -> None:
    """Set the process-wide ``weights_only`` choice for local files.

    Args:
        value: True (external weights: safe unpickler), False (trusted
            checkpoints) or None (back to ``$SSCP_CKPT_WEIGHTS_ONLY``, default
            False).
    """
    global _override
    if value is not None and not isinstance(value, bool):
        raise TypeError(f'weights_only must be True, False or None, got '
                        f'{value!r}')
    _override = value


def get_weights_only() -> bool:
    """The ``weights_only`` choice now in force for local files.

    Raises:
        ValueError: ``$SSCP_CKPT_WEIGHTS_ONLY`` holds something else than a
            boolean word.
    """
    if _override is not None:
        return _override
    raw = os.environ.get(WEIGHTS_ONLY_ENV, '').strip().lower()
    if raw in _TRUE:
        return True
    if raw in _FALSE:
        return False
    raise ValueError(f'{WEIGHTS_ONLY_ENV}={raw!r}: expected 1/0/true/false')


def _numpy_safe_globals() -> list:
    """numpy objects that ``weights_only`` unpickling may rebuild (arrays,
    dtypes and scalars in checkpoint metadata); nothing that runs code."""
    core = getattr(np, '_core', None) or np.core
    items = [
        core.multiarray._reconstruct, core.multiarray.scalar, np.ndarray,
        np.dtype
    ]
    dtypes = getattr(np, 'dtypes', None)
    if dtypes is not None:
        items += [
            getattr(dtypes, n) for n in dir(dtypes) if n.endswith('DType')
        ]
    return items


def _refused_global(err: Exception) -> Optional[str]:
    """The global torch's weights-only unpickler refused (``'shutil.copy'``,
    ``'mmengine.logging.history_buffer.HistoryBuffer'``), if it says."""
    m = re.search(r'Unsupported global: GLOBAL (\S+)', str(err))
    return m.group(1) if m else None


def _hint_unsafe(filename: str, err: Exception) -> str:
    name = _refused_global(err)
    what = (f'the non-weight global `{name}`' if name else
            f'non-weight objects ({str(err).splitlines()[-1][:300]})')
    msg = (f'{filename}: refused to unpickle {what} with weights_only=True '
           '(unpickling it could run code; nothing was executed). ')
    if name is None or name.startswith('mmengine.'):
        return msg + (
            'A full mmengine Runner checkpoint (message_hub, HistoryBuffer) '
            'can only be loaded as a trusted file: unset '
            f'{WEIGHTS_ONLY_ENV} / `checkpoint_weights_only` (or drop the '
            f'{WEIGHTS_ONLY_PREFIX} prefix) if you trust it; for external '
            'weights save a plain state_dict instead.')
    return msg + (
        'This is not a plain weights file: do not load it unless you trust '
        'its source (then drop the weights-only mode: unset '
        f'{WEIGHTS_ONLY_ENV} / `checkpoint_weights_only`, or the '
        f'{WEIGHTS_ONLY_PREFIX} prefix).')


def load_torch_file(filename: str,
                    map_location: Any = None,
                    weights_only: Optional[bool] = None) -> Any:
    """``torch.load`` a local file with an explicit ``weights_only`` and
    clear errors.

    Args:
        filename: Local path (``~`` is expanded).
        map_location: Same as :func:`torch.load`.
        weights_only: Explicit choice; None uses :func:`get_weights_only`.

    Returns:
        The unpickled object.

    Raises:
        FileNotFoundError: the file does not exist.
        CheckpointLoadError: the file is truncated/corrupt, or holds objects
            the ``weights_only`` unpickler refuses; the message names the file.
    """
    filename = osp.expanduser(os.fspath(filename))
    if not osp.isfile(filename):
        raise FileNotFoundError(f'{filename}: checkpoint file not found')
    if weights_only is None:
        weights_only = get_weights_only()
    try:
        if weights_only:
            with torch.serialization.safe_globals(_numpy_safe_globals()):
                return torch.load(
                    filename, map_location=map_location, weights_only=True)
        return torch.load(
            filename, map_location=map_location, weights_only=False)
    except pickle.UnpicklingError as e:
        if weights_only and 'Weights only load failed' in str(e):
            raise CheckpointLoadError(_hint_unsafe(filename, e)) from e
        raise CheckpointLoadError(_corrupt_msg(filename, e)) from e
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError,
            OSError) as e:
        raise CheckpointLoadError(_corrupt_msg(filename, e)) from e


def _corrupt_msg(filename: str, err: Exception) -> str:
    size = osp.getsize(filename) if osp.exists(filename) else -1
    first = str(err).strip().splitlines()[0][:300] if str(err) else ''
    return (f'{filename}: cannot load checkpoint ({size} bytes): the file is '
            f'truncated, corrupt or not a torch checkpoint '
            f'[{type(err).__name__}: {first}]. If a run was interrupted while '
            'saving, resume from an earlier checkpoint of the work dir.')


def load_from_local(filename: str, map_location: Any = None) -> Any:
    """Local-file checkpoint loader registered for ``prefixes=''``.

    Replaces mmengine 0.10.7's ``load_from_local`` (which relies on torch's
    default ``weights_only``); the choice comes from
    :func:`get_weights_only` — trusted (``False``) unless configured.

    Args:
        filename: Local checkpoint path.
        map_location: Same as :func:`torch.load`.

    Returns:
        The checkpoint (usually a dict with ``state_dict``, ``meta``, ...).
    """
    return load_torch_file(filename, map_location)


def load_from_weights_only(filename: str, map_location: Any = None) -> Any:
    """Loader of ``weights-only://PATH``: ``PATH`` with ``weights_only=True``.

    Args:
        filename: ``weights-only://`` followed by a local path.
        map_location: Same as :func:`torch.load`.
    """
    path = filename[len(WEIGHTS_ONLY_PREFIX):] \
        if filename.startswith(WEIGHTS_ONLY_PREFIX) else filename
    return load_torch_file(path, map_location, weights_only=True)


def load_external_weights(
        path: str,
        map_location: Any = 'cpu',
        key: Optional[str] = 'auto',
        strip_prefix: Optional[str] = None) -> Dict[str, torch.Tensor]:
    """Load third-party weights safely (``weights_only=True``).

    Args:
        path: Local file (a state dict, or a dict holding one).
        map_location: Same as :func:`torch.load`.
        key: Sub-dict holding the weights: ``'auto'`` takes ``state_dict``
            or ``model`` when present, None uses the object itself.
        strip_prefix: Remove this prefix from parameter names (e.g.
            ``'module.'`` of DataParallel checkpoints).

    Returns:
        dict: parameter name → tensor.

    Raises:
        CheckpointLoadError: unreadable file, non-weight objects, or no
            tensors under ``key``.

    Examples:
        >>> sd = load_external_weights('lmscnet_ss.pth')  # doctest: +SKIP
        >>> model.load_state_dict(sd, strict=False)  # doctest: +SKIP
    """
    obj = load_torch_file(path, map_location, weights_only=True)
    if key == 'auto':
        key = next((k for k in ('state_dict', 'model')
                    if isinstance(obj, dict) and isinstance(obj.get(k), dict)),
                   None)
    if key is not None:
        if not isinstance(obj, dict) or key not in obj:
            keys = sorted(obj)[:10] if isinstance(obj, dict) else type(obj)
            raise CheckpointLoadError(f'{path}: no {key!r} entry (has {keys})')
        obj = obj[key]
    if not isinstance(obj, dict) or not any(
            isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointLoadError(f'{path}: holds no tensors to load as '
                                  'weights (expected a state dict)')
    out = {}
    for name, value in obj.items():
        if strip_prefix and name.startswith(strip_prefix):
            name = name[len(strip_prefix):]
        out[name] = value
    return out


def load_url_weights_only(url: str,
                          model_dir: Optional[str] = None,
                          map_location: Any = None,
                          progress: bool = True,
                          check_hash: bool = False,
                          file_name: Optional[str] = None,
                          weights_only: bool = True) -> Any:
    """Download (or reuse the cached copy of) ``url`` and load it with
    ``weights_only=True``.

    Replaces ``mmengine.runner.checkpoint.load_url`` (torch's
    ``load_state_dict_from_url``, whose default is ``weights_only=False``):
    a downloaded checkpoint is external, so the ``weights_only`` argument
    is ignored and always True.

    Args:
        url: ``http(s)://`` address of the checkpoint.
        model_dir: Download directory (torch hub's ``checkpoints`` dir by
            default: ``$TORCH_HOME/hub/checkpoints``).
        map_location: Same as :func:`torch.load`.
        progress: Show a download progress bar.
        check_hash: Check the ``-<sha256>`` suffix of the file name.
        file_name: Local file name (default: the URL's).
        weights_only: Ignored (always True).

    Returns:
        The unpickled checkpoint.

    Raises:
        CheckpointLoadError: the file holds non-weight objects, or is
            truncated/corrupt; the message names the URL.
    """
    del weights_only
    try:
        with torch.serialization.safe_globals(_numpy_safe_globals()):
            return torch.hub.load_state_dict_from_url(
                url,
                model_dir=model_dir,
                map_location=map_location,
                progress=progress,
                check_hash=check_hash,
                file_name=file_name,
                weights_only=True)
    except pickle.UnpicklingError as e:
        if 'Weights only load failed' in str(e):
            name = _refused_global(e)
            what = (f'the non-weight global `{name}`' if name else
                    f'non-weight objects ({str(e).splitlines()[-1][:300]})')
            raise CheckpointLoadError(
                f'{url}: downloaded checkpoints are loaded with '
                f'weights_only=True and this one holds {what} (unpickling '
                'it could run code; nothing was executed). If you trust it, '
                'download it and load the local file (trusted by default).'
            ) from e
        raise CheckpointLoadError(f'{url}: cannot load the downloaded '
                                  f'checkpoint ({e})') from e
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError) as e:
        raise CheckpointLoadError(
            f'{url}: cannot load the downloaded checkpoint: truncated, '
            f'corrupt or not a torch checkpoint [{type(e).__name__}: '
            f'{str(e).strip().splitlines()[0][:300] if str(e) else ""}]; '
            'delete the cached copy under torch hub\'s checkpoints dir and '
            'retry') from e


def register_checkpoint_loaders() -> None:
    """(Re-)register our local-file and ``weights-only://`` loaders and make
    downloads weights-only.

    Idempotent; called on ``import sscp_plugin``. The other schemes are
    kept; those that download (``http(s)://``, ``torchvision://``,
    ``open-mmlab://``, ``mmcls://``) now load through
    :func:`load_url_weights_only`.
    """
    CheckpointLoader.register_scheme(
        prefixes='', loader=load_from_local, force=True)
    CheckpointLoader.register_scheme(
        prefixes=WEIGHTS_ONLY_PREFIX,
        loader=load_from_weights_only,
        force=True)
    # mmengine's http/zoo loaders look this module attribute up at call time
    mmengine_checkpoint.load_url = load_url_weights_only


class AtomicLocalBackend(LocalBackend):
    """mmengine's local file backend with atomic ``put`` / ``put_text``.

    ``Runner.save_checkpoint`` (``CheckpointHook``, ``save_best``) and
    ``mmengine.dump`` write through the backend of the path; with this one a
    crash or a full disk mid-write leaves the previous file (or none), never
    a truncated one, and no temp file. Registered as ``'local'`` (prefix
    ``''``) by :func:`register_atomic_local_backend` on ``import
    sscp_plugin``; everything else is :class:`mmengine.fileio.LocalBackend`.

    Examples:
        >>> from mmengine.fileio import get_file_backend
        >>> type(get_file_backend('work_dirs/x/epoch_1.pth')).__name__
        'AtomicLocalBackend'
    """

    def put(self, obj: bytes, filepath: Union[str, os.PathLike]) -> None:
        """Write bytes to ``filepath`` atomically (parents are created).

        Args:
            obj: Data to write.
            filepath: Destination path.
        """
        atomic_write_bytes(os.fspath(filepath), obj)

    def put_text(self,
                 obj: str,
                 filepath: Union[str, os.PathLike],
                 encoding: str = 'utf-8') -> None:
        """Write text to ``filepath`` atomically (parents are created).

        Args:
            obj: Text to write.
            filepath: Destination path.
            encoding: Text encoding.
        """
        atomic_write_bytes(os.fspath(filepath), obj.encode(encoding))


def register_atomic_local_backend() -> None:
    """Make :class:`AtomicLocalBackend` mmengine's ``'local'`` backend.

    Idempotent; called on ``import sscp_plugin``. Backend instances that
    were created before keep their class.
    """
    register_backend('local', AtomicLocalBackend, force=True, prefixes='')


def apply_checkpoint_cfg(cfg: Union[dict, Any]) -> Optional[bool]:
    """Apply a config's top-level ``checkpoint_weights_only`` (if set).

    Args:
        cfg: An mmengine ``Config`` or dict.

    Returns:
        The value applied, or None when the config does not set it.
    """
    value = cfg.get('checkpoint_weights_only', None)
    if value is None:
        return None
    if not isinstance(value, bool):
        raise TypeError('config key `checkpoint_weights_only` must be True, '
                        f'False or None, got {value!r}')
    set_weights_only(value)
    print_log(
        f'checkpoint loading: weights_only={value} (config)', logger='current')
    return value


register_checkpoint_loaders()
register_atomic_local_backend()
