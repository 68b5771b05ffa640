"""Command-line tools of the installed package.

* ``sscp-train`` — :mod:`sscp_plugin.cli.train` (``tools/train.py``);
* ``sscp-test`` — :mod:`sscp_plugin.cli.test` (``tools/test.py``);
* ``sscp-config-path`` — :mod:`sscp_plugin.cli.configs`: where the
  packaged configs are.

Nothing is imported here: ``python -m sscp_plugin.cli.<tool>`` runs a
module that its package must not have imported already.
"""
