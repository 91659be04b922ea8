"""The core imports neither the simulator nor torchrl's collectors (mp_planner/__init__.py)."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import mp_planner

SIMULATOR = ("envs", "policies", "highway_env", "torchrl.collectors")


def _core_modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(mp_planner.__path__, "mp_planner.")]
    outside = mp_planner.SIMULATOR_ENTRY_POINTS
    return sorted(n for n in names if not any(n == e or n.startswith(e + ".") for e in outside))


def test_the_core_imports_neither_the_simulator_nor_torchrl_collectors():
    core = _core_modules()
    assert "mp_planner.planning.mpc" in core and "mp_planner.rollout" not in core
    code = (
        "import importlib, sys\n"
        f"for name in {core!r}:\n"
        "    importlib.import_module(name)\n"
        f"print(sorted(m for m in {SIMULATOR!r} if m in sys.modules))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]", f"the core imported {run.stdout.strip()}"
