"""Tests of sscp_plugin.visualization."""
