"""Scope alias of :mod:`sscp_plugin`.

mmengine resolves a registry scope by importing ``<scope>.registry``; our
scope is ``sscp`` while the package is ``sscp_plugin``, so this two-file
package lets that lookup succeed (no "Failed to import sscp.registry"
warning) and lets ``'sscp.X'`` keys from other scopes find our registry.
"""
