"""The ``scatterkit`` command line: one module per sub-command, each a thin library call."""
