"""Semantic scene completion of lidar scans (``sscp-infer``): see
:mod:`sscp_plugin.cli.infer`."""
import sys

from sscp_plugin.cli.infer import console_main

if __name__ == '__main__':
    sys.exit(console_main())
