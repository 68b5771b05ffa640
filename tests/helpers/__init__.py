"""Helpers shared by the test modules of every folder (as ``mmengine/testing``
is for mmengine): ``tiny_demo`` (the tiny demo tree and training, slow-test
switches, checkpoint comparisons) and ``toy_plugin`` (a toy model, dataset and
the tools run in-process or as subprocesses)."""
