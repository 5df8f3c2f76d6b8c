"""Benchmarks, sweeps and figures. Run each from the repository root as a module:
``python -m tools.NAME --help``."""
