"""Peak resident memory of whole jobs, each run as a fresh child process.

The child reports its own high-water mark (``VmHWM`` of ``/proc/self/status``) when it exits:
the kernel's ``ru_maxrss`` would not do, since it keeps the pre-``exec`` image of the forking
parent (this benchmark's own torch-sized process) in the figure.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

_REPORT = "mp_planner_peak_rss_kib="
_WRAPPER = (
    "import atexit, runpy, sys\n"
    "def report():\n"
    "    status = open('/proc/self/status').read()\n"
    f"    print('{_REPORT}' + status.split('VmHWM:')[1].split()[0], file=sys.stderr)\n"
    "atexit.register(report)\n"
    "sys.argv = sys.argv[1:]\n"
    "runpy.run_module(sys.argv[0], run_name='__main__', alter_sys=True)\n"
)


def run_job(module: str, args: list[str], launcher: list[str] | None = None) -> dict:
    """Runs ``python -m module args`` (or ``launcher + [-m, module, *args]``, e.g. torchrun,
    whose processes are not measured) and returns its ``output`` (stdout and stderr), ``wall_s``
    and, without a launcher, ``peak_rss_mb``.

    Raises:
        RuntimeError: the job failed (its exit code and the end of its output).
    """
    if launcher is None:
        command = [sys.executable, "-c", _WRAPPER, module, *args]
    else:
        command = [*launcher, "-m", module, *args]
    start = time.perf_counter()
    done = subprocess.run(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=dict(os.environ)
    )
    output = done.stdout.decode(errors="replace")
    if done.returncode != 0:
        raise RuntimeError(
            f"{module} {' '.join(args)} exited with {done.returncode}:\n{output[-2000:]}"
        )
    result = {"output": output, "wall_s": time.perf_counter() - start}
    if launcher is None:
        found = re.findall(re.escape(_REPORT) + r"(\d+)", output)
        if not found:
            raise RuntimeError(f"{module} reported no peak memory:\n{output[-2000:]}")
        result["peak_rss_mb"] = int(found[-1]) / 1024.0
    return result


def rollout_memory(
    episodes: int, scenario: str, policy: str, duration: float | None = None
) -> dict[str, float]:
    """Peak RSS of ``python -m mp_planner.rollout`` driving ``episodes`` in one process."""
    args = ["--scenario", scenario, "--policy", policy, "--episodes", str(episodes)]
    args += ["--workers", "1", "--no-progress"]
    if duration is not None:
        args += ["--duration", str(duration)]
    result = run_job("mp_planner.rollout", args)
    return {
        "episodes": episodes,
        "duration_s": duration,
        "peak_rss_mb": result["peak_rss_mb"],
        "wall_s": result["wall_s"],
    }
