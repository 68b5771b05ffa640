"""Array helpers shared by transforms, caches and writers."""
from typing import Any

import numpy as np
import torch

__all__ = ['to_numpy']


def to_numpy(x: Any) -> np.ndarray:
    """A numpy view/copy of a tensor, array or array-like.

    Tensors are detached and moved to the CPU (no copy for CPU tensors);
    anything else goes through :func:`numpy.asarray` (no copy for arrays).

    Args:
        x: A ``torch.Tensor``, ``np.ndarray`` or array-like.

    Returns:
        np.ndarray: The data as a numpy array.

    Examples:
        >>> to_numpy(torch.arange(3)).tolist()
        [0, 1, 2]
    """
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy()
    return np.asarray(x)
