"""The demo data step of ``sscp-train`` / ``sscp-test`` / the tools: a
config's ``demo_data = dict(root=..., **generator_kwargs)`` generates the
synthetic demo tree before the Runner starts (``docs/demo_recipe.md``)."""
import logging
import os
import os.path as osp
from typing import Any, Optional

from mmengine.logging import print_log

from ..fileio.locks import exclusive_lock

__all__ = ['prepare_demo_data']


def prepare_demo_data(cfg: Any) -> Optional[str]:
    """Generate the demo dataset if the config asks for it and it is missing.

    A config opts in with a top-level ``demo_data = dict(root='data/sscp_demo',
    **generator_kwargs)``; the keyword arguments go to
    :func:`sscp_plugin.demo.ensure_demo_data`, which returns at once
    when a complete tree with the same parameters exists. ``demo_data=None``
    (e.g. ``--cfg-options demo_data=None``) turns it off.

    Args:
        cfg: An mmengine ``Config`` or dict.

    Returns:
        str or None: The demo root, or None when the config has no
        ``demo_data``.

    Raises:
        ImportError: the demo generator is not available.
        TypeError: ``demo_data`` is not a dict.
    """
    spec = cfg.get('demo_data', None)
    if spec is None:
        return None
    if not hasattr(spec, 'items'):
        raise TypeError(f'config key `demo_data` must be a dict such as '
                        f"dict(root='data/sscp_demo'), got {spec!r}")
    kwargs = dict(spec)
    try:
        from sscp_plugin.demo import ensure_demo_data
    except ImportError as e:
        raise ImportError('the config sets `demo_data`, but '
                          'sscp_plugin.demo.ensure_demo_data cannot '
                          f'be imported ({e})') from e
    root = kwargs.pop('root', 'data/sscp_demo')
    print_log(
        f'demo data: ensuring {osp.abspath(root)} (demo_data={spec})',
        logger='current',
        level=logging.INFO)
    # Several processes of one machine (torchrun) take turns: the first
    # generates, the others then find the tree up to date.
    with exclusive_lock(osp.abspath(root).rstrip(os.sep) + '.lock'):
        return ensure_demo_data(root, **kwargs)
