"""spconv 2.3.x helpers: the CPU fixes and a safe ``SparseConvTensor``.

Three traps of spconv 2.3.x (measured with spconv 2.3.8, torch 2.13 CPU):
its backward asks for the CUDA stream even on CPU
(:func:`cpu_safe_get_current_stream`), non-contiguous indices give silently
wrong results (:func:`make_sparse_tensor`), and its CPU kernels race with
more than one torch thread (:func:`single_thread_on_cpu`).
:func:`apply_spconv_cpu_fix` installs the fixes (idempotent and cheap; the
backbones call it lazily, so importing the plugin does not import spconv);
CUDA runs are unchanged. See docs/priors.md#backbone-notes.
"""
import functools
import importlib
import sys
import threading
from typing import Any, Callable, Dict, Optional, Sequence

import torch

__all__ = [
    'apply_spconv_cpu_fix', 'is_spconv_cpu_fix_applied',
    'cpu_safe_get_current_stream', 'make_sparse_tensor',
    'single_thread_on_cpu', 'SPCONV_STREAM_MODULES',
    'SPCONV_THREAD_GUARDED_OPS'
]

#: spconv modules that import ``get_current_stream`` by name (spconv 2.3.x).
#: Every one of them gets the patched function; modules that do not exist in
#: the installed version are skipped.
SPCONV_STREAM_MODULES = (
    'spconv.pytorch.cppcore',
    'spconv.pytorch.ops',
    'spconv.pytorch.hash',
    'spconv.pytorch.utils',
    'spconv.pytorch.quantization.core',
    'spconv.pytorch.quantization.quantized.conv',
    'spconv.pytorch.quantization.intrinsic.quantized.conv_relu',
)

#: Functions of ``spconv.pytorch.ops`` whose CPU kernels run with a single
#: torch thread after the fix (the racy ``scatter_add_cpu`` lives in the conv
#: ones; pooling and pair generation are guarded as a precaution).
SPCONV_THREAD_GUARDED_OPS = (
    'indice_conv',
    'indice_conv_backward',
    'indice_maxpool',
    'indice_maxpool_backward',
    'get_indice_pairs',
)

_LOCK = threading.Lock()
_ORIGINAL: Optional[Callable[[], int]] = None
_ORIGINAL_OPS: Dict[str, Callable[..., Any]] = {}
_PATCH_MARK = '_sscp_cpu_fix'


def _first_tensor(args: tuple, kwargs: dict) -> Optional[torch.Tensor]:
    for value in args:
        if isinstance(value, torch.Tensor):
            return value
    for key in ('features', 'indices'):
        if isinstance(kwargs.get(key), torch.Tensor):
            return kwargs[key]
    return None


def single_thread_on_cpu(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a spconv op so that its CPU path runs with one torch thread.

    spconv's CPU ``scatter_add_cpu`` (every sparse convolution, forward and
    backward) gives sporadically wrong sums with > 1 intra-op thread: with 2
    threads about 1 call in 3 of a small SubMConv3d (~130 active sites) is
    off by 0.1-0.4, and called alone it writes a wrong row in 5-40 % of the
    calls; with 1 thread every call matches a dense ``conv3d`` to 1e-16
    (``index_add_`` in its place also fixes it). The first tensor argument
    decides: a CUDA tensor calls ``fn`` unchanged;
    a CPU tensor calls it under ``torch.set_num_threads(1)`` and restores the
    previous thread count afterwards (also on errors).

    Args:
        fn: The spconv function to wrap.

    Returns:
        The wrapper (marked so that re-wrapping is detected).

    Examples:
        >>> import torch
        >>> f = single_thread_on_cpu(lambda t: torch.get_num_threads())
        >>> f(torch.zeros(1))
        1
    """
    if getattr(fn, _PATCH_MARK, False):
        return fn

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        ref = _first_tensor(args, kwargs)
        if ref is not None and ref.is_cuda:
            return fn(*args, **kwargs)
        threads = torch.get_num_threads()
        if threads == 1:
            return fn(*args, **kwargs)
        torch.set_num_threads(1)
        try:
            return fn(*args, **kwargs)
        finally:
            torch.set_num_threads(threads)

    setattr(wrapper, _PATCH_MARK, True)
    wrapper.__wrapped_original__ = fn
    return wrapper


def cpu_safe_get_current_stream() -> int:
    """``get_current_stream`` that works without CUDA.

    spconv's backward kernels (and a few forward ones) ask for
    ``torch.cuda.current_stream().cuda_stream`` through
    ``spconv.pytorch.cppcore.get_current_stream`` even on the CPU path,
    which raises ``Torch not compiled with CUDA enabled`` / ``Found no
    NVIDIA driver``; the CPU kernels never use the stream.

    Returns:
        int: ``0`` (the null stream, ignored by spconv's CPU kernels) when
        ``torch.cuda.is_available()`` is False; otherwise whatever spconv's
        original ``get_current_stream`` returns (the current CUDA stream
        handle), so GPU runs are unchanged.

    Examples:
        >>> import torch
        >>> no_cuda = not torch.cuda.is_available()
        >>> cpu_safe_get_current_stream() if no_cuda else 0
        0
    """
    if not torch.cuda.is_available():
        return 0
    original = _ORIGINAL
    if original is None:  # the fix was never applied: use torch directly
        return torch.cuda.current_stream().cuda_stream
    return original()


setattr(cpu_safe_get_current_stream, _PATCH_MARK, True)


def is_spconv_cpu_fix_applied() -> bool:
    """Whether spconv's ``get_current_stream`` is the CPU-safe one.

    Returns:
        bool: True when ``spconv.pytorch.ops`` (the module the conv backward
        uses) holds :func:`cpu_safe_get_current_stream` and the thread-guarded
        conv functions.

    Examples:
        >>> apply_spconv_cpu_fix() and is_spconv_cpu_fix_applied()
        True
    """
    ops = sys.modules.get('spconv.pytorch.ops')
    if ops is None or getattr(ops, 'get_current_stream', None) \
            is not cpu_safe_get_current_stream:
        return False
    return all(
        getattr(getattr(ops, name, None), _PATCH_MARK, False)
        for name in SPCONV_THREAD_GUARDED_OPS if hasattr(ops, name))


def apply_spconv_cpu_fix() -> bool:
    """Make spconv 2.3.x backward work on CPU-only machines (idempotent).

    Imports spconv, remembers its original ``get_current_stream`` and puts
    :func:`cpu_safe_get_current_stream` in its place in every module of
    :data:`SPCONV_STREAM_MODULES` that exists, and wraps the functions of
    :data:`SPCONV_THREAD_GUARDED_OPS` with :func:`single_thread_on_cpu`
    (the multi-thread race of the CPU kernels).
    Calling it again is a no-op.

    Returns:
        bool: True once the fix is in place.

    Raises:
        ImportError: spconv is not installed (with the pip command to fix it).

    Examples:
        >>> apply_spconv_cpu_fix()
        True
        >>> apply_spconv_cpu_fix()  # idempotent
        True
    """
    global _ORIGINAL
    with _LOCK:
        try:
            cppcore = importlib.import_module('spconv.pytorch.cppcore')
            importlib.import_module('spconv.pytorch')
        except ImportError as err:  # pragma: no cover - spconv is a dependency
            raise ImportError(
                'spconv 2.x is required by the SSA-SC / JS3C-Net backbones: '
                '`pip install spconv` (CPU) or `pip install spconv-cu1xx` '
                f'(CUDA); import failed with: {err}') from err
        current = getattr(cppcore, 'get_current_stream', None)
        if current is None:
            raise ImportError(
                'spconv.pytorch.cppcore has no get_current_stream: this '
                'spconv version is not supported by the CPU fix (tested '
                'with 2.3.x)')
        if _ORIGINAL is None and not getattr(current, _PATCH_MARK, False):
            _ORIGINAL = current
        for name in SPCONV_STREAM_MODULES:
            try:
                mod = importlib.import_module(name)
            except ImportError:
                continue
            if getattr(mod, 'get_current_stream', None) is not None:
                mod.get_current_stream = cpu_safe_get_current_stream
        ops = importlib.import_module('spconv.pytorch.ops')
        for name in SPCONV_THREAD_GUARDED_OPS:
            fn = getattr(ops, name, None)
            if fn is None or getattr(fn, _PATCH_MARK, False):
                continue
            _ORIGINAL_OPS[name] = fn
            setattr(ops, name, single_thread_on_cpu(fn))
        return is_spconv_cpu_fix_applied()


def make_sparse_tensor(features: torch.Tensor,
                       indices: torch.Tensor,
                       spatial_shape: Sequence[int],
                       batch_size: int,
                       name: str = 'sparse tensor',
                       check_bounds: bool = True):
    """Build a ``spconv.pytorch.SparseConvTensor`` safely.

    Always passes ``indices.int().contiguous()`` (non-contiguous indices give
    silently wrong convolutions in spconv 2.3.x) and validates the inputs.
    Also applies :func:`apply_spconv_cpu_fix`.

    Args:
        features: (N, C) float features, one row per active site.
        indices: (N, 1 + D) integer ``[batch, i0, i1, ...]`` coordinates, any
            integer dtype, contiguous or not.
        spatial_shape: D sizes of the sparse volume.
        batch_size: Number of samples (``indices[:, 0]`` must be in
            ``[0, batch_size)``).
        name: Name used in error messages.
        check_bounds: Check that every coordinate lies inside
            ``[0, spatial_shape)`` (one reduction over the indices).

    Returns:
        spconv.pytorch.SparseConvTensor: with int32 contiguous indices.

    Raises:
        ValueError: on wrong shapes, a non-integer index dtype, mismatched
            row counts or out-of-range coordinates.

    Examples:
        >>> import torch
        >>> idx = torch.tensor([[0, 1], [2, 3], [1, 0], [0, 0]]).t()  # view
        >>> idx.is_contiguous()
        False
        >>> t = make_sparse_tensor(torch.zeros(2, 1), idx, (4, 4, 4), 2)
        >>> t.indices.tolist()
        [[0, 2, 1, 0], [1, 3, 0, 0]]
        >>> t.indices.dtype, t.indices.is_contiguous()
        (torch.int32, True)
    """
    apply_spconv_cpu_fix()
    import spconv.pytorch as spconv

    if not isinstance(features, torch.Tensor) or features.ndim != 2:
        raise ValueError(f'{name}: features must be a 2-D (N, C) tensor, got '
                         f'{type(features).__name__} of shape '
                         f'{tuple(getattr(features, "shape", ()))}')
    if not isinstance(indices, torch.Tensor) or indices.ndim != 2:
        raise ValueError(f'{name}: indices must be a 2-D (N, 1 + D) tensor, '
                         f'got shape {tuple(getattr(indices, "shape", ()))}')
    if indices.dtype.is_floating_point or indices.dtype == torch.bool \
            or indices.dtype.is_complex:
        raise ValueError(f'{name}: indices must be an integer tensor, got '
                         f'{indices.dtype}')
    spatial_shape = [int(s) for s in spatial_shape]
    ndim = len(spatial_shape)
    if indices.shape[1] != ndim + 1:
        raise ValueError(f'{name}: indices must have 1 + {ndim} columns '
                         f'([batch, {ndim} coords]) for spatial shape '
                         f'{spatial_shape}, got {indices.shape[1]}')
    if features.shape[0] != indices.shape[0]:
        raise ValueError(f'{name}: {features.shape[0]} feature rows but '
                         f'{indices.shape[0]} index rows')
    if int(batch_size) < 1:
        raise ValueError(f'{name}: batch_size must be >= 1, got {batch_size}')
    if min(spatial_shape) < 1:
        raise ValueError(f'{name}: spatial_shape must be positive, got '
                         f'{spatial_shape}')
    if check_bounds and indices.shape[0] > 0:
        lo = indices.amin(dim=0)
        hi = indices.amax(dim=0)
        limits = torch.tensor(
            [int(batch_size)] + spatial_shape, device=indices.device)
        if bool((lo < 0).any()) or bool((hi >= limits.to(hi.dtype)).any()):
            raise ValueError(
                f'{name}: indices out of range: per-column min {lo.tolist()}, '
                f'max {hi.tolist()}, allowed [0, {limits.tolist()})')
    return spconv.SparseConvTensor(features,
                                   indices.int().contiguous(), spatial_shape,
                                   int(batch_size))
