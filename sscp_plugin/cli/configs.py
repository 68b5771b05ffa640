"""Find the project's config files from an installed package or a checkout.

A wheel carries the repository's ``configs/`` tree, with its structure, under
``sscp_plugin/.mim/configs`` (setup.py's ``build_py`` copies it, the
OpenMMLab "mim" layout); a checkout has it at ``<repo>/configs``.
:func:`config_root` finds it, :func:`resolve_config` lets the tools take
``configs/demo/x.py`` or ``demo/x.py`` from any directory, and
``sscp-config-path`` (:func:`main`) prints the absolute path a user config
names in its ``_base_`` (relative ``_base_`` paths resolve as in a checkout).
"""
import argparse
import os
import os.path as osp
from typing import List, Optional

from mmengine.logging import print_log

_PACKAGE_DIR = osp.dirname(osp.dirname(osp.abspath(__file__)))


def config_root() -> Optional[str]:
    """The directory of the project's configs, or None when there is none.

    Returns:
        str or None: ``sscp_plugin/.mim/configs`` of an installed wheel if
        present, else the ``configs/`` directory of the checkout the package
        was imported from (editable install), else None.
    """
    packaged = osp.join(_PACKAGE_DIR, '.mim', 'configs')
    if osp.isdir(packaged):
        return packaged
    checkout = osp.join(osp.dirname(_PACKAGE_DIR), 'configs')
    if osp.isdir(checkout):
        return checkout
    return None


def _candidates(config: str, root: str) -> List[str]:
    """Paths under ``root`` that ``config`` may name: itself, and without a
    leading ``configs/`` (the repository-relative spelling)."""
    rel = osp.normpath(config)
    found = [osp.join(root, rel)]
    head, sep, rest = rel.partition(os.sep)
    if head == 'configs' and sep and rest:
        found.append(osp.join(root, rest))
    return found


class ConfigNotFoundError(FileNotFoundError):
    """A config path that is neither a file nor in the config tree (the
    message names every place looked at)."""


def resolve_config(config: str, log: bool = True) -> str:
    """Resolve a config path given on the command line.

    A path that exists (relative to the current directory, or absolute) is
    returned unchanged, so the tools behave as before for every existing
    file. Otherwise a relative path is looked up in :func:`config_root`,
    as written and without a leading ``configs/``.

    Args:
        config: The path as given.
        log: Log which file is used when it is not ``config`` itself.

    Returns:
        str: ``config`` itself, or the matching file under the config root.

    Raises:
        ConfigNotFoundError: Neither ``config`` nor a packaged match exists
            (a :class:`FileNotFoundError`).
    """
    if osp.isfile(config):
        return config
    root = config_root()
    tried = [osp.abspath(config)]
    if root is not None and not osp.isabs(config):
        for candidate in _candidates(config, root):
            if osp.isfile(candidate):
                if log:
                    print_log(
                        f'config {config!r} is not in {os.getcwd()}; '
                        f'using the packaged config {candidate}',
                        logger='current')
                return candidate
            tried.append(candidate)
    raise ConfigNotFoundError(f'config {config!r} not found; looked for ' +
                              ', '.join(dict.fromkeys(tried)))


def main(argv: Optional[List[str]] = None) -> int:
    """``sscp-config-path [NAME ...]``: print the config root, or the
    resolved path of every NAME (for ``_base_`` of a user config).

    Args:
        argv: Command-line arguments (default ``sys.argv[1:]``).

    Returns:
        int: 0 when every NAME was found, 1 otherwise.
    """
    parser = argparse.ArgumentParser(
        description='Print where the sscp_plugin configs are installed, or '
        'the full path of the given configs')
    parser.add_argument(
        'names', nargs='*', help='configs, e.g. demo/lmscnet-ss_prior_demo.py')
    args = parser.parse_args(argv)
    if not args.names:
        root = config_root()
        if root is None:
            print('no configs found next to the sscp_plugin package')
            return 1
        print(root)
        return 0
    code = 0
    for name in args.names:
        try:
            print(osp.abspath(resolve_config(name, log=False)))
        except FileNotFoundError as e:
            print(e)
            code = 1
    return code


if __name__ == '__main__':
    raise SystemExit(main())
