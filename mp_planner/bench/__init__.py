"""Benchmarks: ``python -m mp_planner.bench`` runs the sections, prints their tables and writes
the JSON. :mod:`.cli` describes every section (its docstring is the command's ``--help``).
"""

from mp_planner.bench.cli import main

__all__ = ["main"]
