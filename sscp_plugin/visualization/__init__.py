"""Visualization (headless renderers arrive with the study/pictures issue)."""
