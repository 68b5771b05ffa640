"""``AmpOnCudaOptimWrapper``: mixed precision where it exists, fp32 elsewhere.

The SSC-Priors release trains under fp16 autocast + GradScaler on CUDA;
mmengine's ``AmpOptimWrapper`` refuses a CPU-only machine. This builder
gives that wrapper when CUDA is available and a plain ``OptimWrapper`` with
the same optimizer and clipping otherwise, so one config runs on both.
"""
from mmengine.device import is_cuda_available
from mmengine.logging import print_log
from mmengine.optim import AmpOptimWrapper, OptimWrapper

from ..registry import OPTIM_WRAPPERS

__all__ = ['AmpOnCudaOptimWrapper']

_AMP_ONLY_KEYS = ('loss_scale', 'dtype', 'use_fsdp')


@OPTIM_WRAPPERS.register_module(name='AmpOnCudaOptimWrapper')
def AmpOnCudaOptimWrapper(**kwargs) -> OptimWrapper:  # noqa: N802 (a type)
    """An ``AmpOptimWrapper`` on CUDA, else an fp32 ``OptimWrapper``.

    Args:
        **kwargs: ``AmpOptimWrapper`` arguments (``optimizer``,
            ``loss_scale``, ``dtype``, ``clip_grad``, ...); the AMP-only
            ones are dropped on the CPU.

    Returns:
        OptimWrapper: the wrapper for this machine.
    """
    if is_cuda_available():
        return AmpOptimWrapper(**kwargs)
    print_log(
        'AmpOnCudaOptimWrapper: no CUDA device, training in fp32',
        logger='current')
    return OptimWrapper(**{
        k: v
        for k, v in kwargs.items() if k not in _AMP_ONLY_KEYS
    })
