"""Environment helpers for runner tools and notebooks.

:func:`register_all_modules` (every module in the ``sscp`` registries and
``sscp`` the default scope, as a config's ``default_scope`` +
``custom_imports``), :func:`registry_hint` (mmengine's "not in the registry"
``KeyError`` with a hint), :func:`setup_cpu_distributed` (torchrun on
machines without CUDA, with gloo, which mmengine 0.10.7 cannot do) and
:func:`add_epoch_seed_hook` (``EpochSeedHook``, bit-identical resumes).
"""
import contextlib
import importlib
import os
from typing import Any, Iterator

import torch
from mmengine.logging import print_log
from mmengine.registry import init_default_scope

from ..registry import SCOPE

__all__ = [
    'register_all_modules', 'registry_hint', 'REGISTRY_HINT',
    'UnregisteredTypeError', 'setup_cpu_distributed', 'add_epoch_seed_hook'
]

#: Sub-packages whose import registers modules.
SUBPACKAGES = ('datasets', 'datasets.transforms', 'evaluation', 'engine',
               'models', 'visualization')

REGISTRY_HINT = (
    'Hint: sscp_plugin modules are registered in the `sscp` scope. Make sure '
    "the config has `custom_imports=dict(imports=['sscp_plugin'])` (add "
    '`allow_failed_imports=False` to see import errors) and '
    "`default_scope='sscp'` (both come with "
    'configs/_base_/default_runtime.py), that the package is installed '
    '(`pip install -e .`), and that the type name is spelled as registered; '
    "from another scope (mmdet3d, mmdet) write `type='sscp.<Name>'`.")


def register_all_modules(init_scope: bool = True) -> None:
    """Import all ``sscp_plugin`` sub-packages and set the default scope.

    Sub-packages that do not exist (yet) are skipped; an import error inside
    an existing one propagates.

    Args:
        init_scope: Also call ``mmengine.registry.init_default_scope('sscp')``.

    Examples:
        >>> from sscp_plugin.utils import register_all_modules
        >>> register_all_modules()
        >>> from mmengine.registry import DefaultScope
        >>> DefaultScope.get_current_instance().scope_name
        'sscp'
    """
    for sub in SUBPACKAGES:
        name = f'sscp_plugin.{sub}'
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise
    if init_scope:
        init_default_scope(SCOPE)


class UnregisteredTypeError(KeyError):
    """mmengine's unregistered-type ``KeyError`` with :data:`REGISTRY_HINT`.

    A ``KeyError`` (callers catching that still work) whose ``str`` is the
    plain message: a traceback prints the hint on its own line instead of a
    quoted one-liner with literal ``\\n``.
    """

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ''


def _is_registry_miss(err: BaseException) -> bool:
    msg = str(err)
    return 'is not in the' in msg and 'registry' in msg


@contextlib.contextmanager
def registry_hint() -> Iterator[None]:
    """Add :data:`REGISTRY_HINT` to mmengine's unregistered-type ``KeyError``.

    Other exceptions (and ``KeyError`` s of other origins) pass unchanged.

    Raises:
        UnregisteredTypeError: (a ``KeyError``) for an unregistered type.

    Examples:
        >>> from mmengine.registry import MODELS
        >>> with registry_hint():  # doctest: +SKIP
        ...     MODELS.build(dict(type='NoSuchModel'))
        KeyError: "NoSuchModel is not in the ... registry ... Hint: ..."
    """
    try:
        yield
    except KeyError as e:
        if not _is_registry_miss(e) or 'custom_imports' in str(e):
            raise
        msg = e.args[0] if e.args else str(e)
        raise UnregisteredTypeError(f'{msg}\n{REGISTRY_HINT}') from e


def _slurm_to_torch_env() -> None:
    """Set torch.distributed's ``env://`` variables from SLURM's task
    variables, the way mmengine's ``_init_dist_slurm`` does (``MASTER_ADDR``
    and ``MASTER_PORT`` from the environment win; the address defaults to
    the first host of ``SLURM_NODELIST``, the port to 29500)."""
    missing = [
        k for k in ('SLURM_PROCID', 'SLURM_NTASKS') if k not in os.environ
    ]
    if missing:
        raise RuntimeError(f'--launcher slurm needs the SLURM task '
                           f'environment; {missing} are not set (start the '
                           'tasks with srun)')
    os.environ['RANK'] = os.environ['SLURM_PROCID']
    os.environ['WORLD_SIZE'] = os.environ['SLURM_NTASKS']
    os.environ['LOCAL_RANK'] = os.environ.get('SLURM_LOCALID', '0')
    os.environ.setdefault('MASTER_PORT', '29500')
    if 'MASTER_ADDR' in os.environ:
        return
    nodes = os.environ.get('SLURM_NODELIST') or os.environ.get(
        'SLURM_JOB_NODELIST')
    addr = ''
    if nodes:
        import subprocess
        try:
            addr = subprocess.run(['scontrol', 'show', 'hostname', nodes],
                                  capture_output=True,
                                  text=True,
                                  timeout=60).stdout.split('\n')[0].strip()
        except (OSError, subprocess.SubprocessError):
            addr = ''
    if not addr:
        raise RuntimeError('--launcher slurm: cannot determine the master '
                           f'address (SLURM_NODELIST={nodes!r}, `scontrol '
                           'show hostname` gave nothing); set MASTER_ADDR')
    os.environ['MASTER_ADDR'] = addr


def setup_cpu_distributed(cfg: Any) -> bool:
    """Prepare a ``launcher='pytorch'``/``'slurm'`` run without CUDA.

    mmengine 0.10.7's ``init_dist('pytorch')``/``init_dist('slurm')`` always
    call ``torch.cuda.set_device`` and its DDP wrapper passes
    ``device_ids``, both of which fail without CUDA. When the config's
    launcher is ``'pytorch'`` or ``'slurm'`` and CUDA is unavailable, this
    initialises the process group with the ``gloo`` backend from torchrun's
    environment (or from SLURM's ``SLURM_PROCID``/``SLURM_NTASKS``/
    ``SLURM_LOCALID``/``SLURM_NODELIST``, plus optional ``MASTER_ADDR``/
    ``MASTER_PORT``, as mmengine reads them), so the Runner skips its own
    ``init_dist``, and sets ``model_wrapper_cfg.device_ids=None``. Nothing
    changes on CUDA machines or for other launchers.

    Args:
        cfg: The mmengine ``Config`` (modified in place).

    Returns:
        bool: True if the CPU distributed setup was applied.

    Raises:
        RuntimeError: the launcher's environment variables are missing.
    """
    launcher = cfg.get('launcher', 'none')
    if launcher not in ('pytorch', 'slurm') or torch.cuda.is_available():
        return False
    import torch.distributed as dist
    if not dist.is_initialized():
        if launcher == 'slurm':
            _slurm_to_torch_env()
        missing = [
            k for k in ('RANK', 'WORLD_SIZE', 'MASTER_ADDR', 'MASTER_PORT')
            if k not in os.environ
        ]
        if missing:
            raise RuntimeError(f'--launcher pytorch needs the torchrun '
                               f'environment; {missing} are not set (start '
                               'with tools/dist_train.sh or torchrun)')
        dist.init_process_group(backend='gloo')
    wrapper = dict(
        cfg.get('model_wrapper_cfg', None) or dict(
            type='MMDistributedDataParallel',
            broadcast_buffers=False,
            find_unused_parameters=cfg.get('find_unused_parameters', False)))
    wrapper['device_ids'] = None
    cfg.model_wrapper_cfg = wrapper
    print_log(
        f'no CUDA: distributed run on CPU with gloo (rank '
        f'{dist.get_rank()}/{dist.get_world_size()})',
        logger='current')
    return True


def add_epoch_seed_hook(cfg: Any) -> bool:
    """Add ``dict(type='EpochSeedHook')`` to the config's ``custom_hooks``.

    Nothing is added when the config already lists an ``EpochSeedHook``
    (``'EpochSeedHook'`` or ``'sscp.EpochSeedHook'``; the base runtime
    does). A top-level ``reseed_every_epoch = False`` opts out: every
    ``EpochSeedHook`` is then removed from ``custom_hooks``. See
    :class:`sscp_plugin.engine.EpochSeedHook` for why resumable training
    needs it.

    Args:
        cfg: The mmengine ``Config`` (modified in place).

    Returns:
        bool: True if the hook was added.

    Examples:
        >>> from mmengine.config import Config
        >>> cfg = Config(dict(custom_hooks=[]))
        >>> add_epoch_seed_hook(cfg), cfg.custom_hooks
        (True, [{'type': 'EpochSeedHook'}])
        >>> add_epoch_seed_hook(cfg)
        False
    """
    hooks = list(cfg.get('custom_hooks', None) or [])

    def is_seed_hook(hook) -> bool:
        kind = hook.get('type') if hasattr(hook, 'get') else hook
        name = kind if isinstance(kind, str) else getattr(
            kind, '__name__',
            type(kind).__name__)
        return name.split('.')[-1] == 'EpochSeedHook'

    if not cfg.get('reseed_every_epoch', True):
        if any(is_seed_hook(h) for h in hooks):
            cfg.custom_hooks = [h for h in hooks if not is_seed_hook(h)]
        return False
    if any(is_seed_hook(h) for h in hooks):
        return False
    hooks.append(dict(type='EpochSeedHook'))
    cfg.custom_hooks = hooks
    return True
