"""What a set of episodes amounts to: rates with intervals, the JSON groups, the printed
table, and the provenance that says what produced them."""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

from mp_planner.metrics.failures import FAILURE_CLASSES
from mp_planner.metrics.summary import mean_interval, wilson_interval
from mp_planner.rollout.episode import EpisodeFailure, EpisodeResult


def summarize(results: list[EpisodeResult]) -> dict[str, object]:
    """Rates with Wilson 95 % intervals, and means / medians of the per-episode figures."""
    n = len(results)
    out: dict[str, object] = {"episodes": n}
    for outcome, key in (
        ("collision", "collision_rate"),
        ("off_road", "offroad_rate"),
        ("success", "success_rate"),
        ("timeout", "timeout_rate"),
    ):
        k = sum(r.outcome == outcome for r in results)
        out[key] = k / n
        out[f"{key}_ci95"] = wilson_interval(k, n)

    def column(name: str) -> np.ndarray:
        return np.array([getattr(r, name) for r in results], dtype=float)

    for name in (
        "mean_speed_mps",
        "progress_m",
        "ttc_below_0_95_frac",
        "jerk_rms",
        "comfort_violation_frac",
        "fallback_rate",
        "slack_rate",
    ):
        mean, lo, hi = mean_interval(column(name))
        out[name], out[f"{name}_ci95"] = mean, (lo, hi)
    out["failures"] = {c: sum(r.failure == c for r in results) for c in FAILURE_CLASSES}
    total = column("chance_total").sum()
    out["chance_violation_rate"] = float(column("chance_violated").sum() / total) if total else None
    out["min_ttc_s"] = float(np.median(column("min_ttc_s")))  # median of per-episode minima
    out["min_distance_m"] = float(np.median(column("min_distance_m")))
    for name in ("plan_ms_median", "predict_ms_median", "policy_ms_median"):
        out[name] = float(np.nanmedian(column(name))) if np.isfinite(column(name)).any() else None
    for name in ("plan_ms_p99", "policy_ms_p99"):
        out[name] = float(np.nanmax(column(name))) if np.isfinite(column(name)).any() else None
    return out


def provenance() -> dict[str, object]:
    """What produced a table: the git commit (``dirty`` if the tree had changes), the versions
    that change closed-loop behaviour, torch's CPU kernels (``torch_cpu``: AVX2, AVX512, ...)
    and the processor's model name (``cpu``): kernels and BLAS round differently on different
    processors, which can move a seeded episode, so a table says where it was made."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=root,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an installed wheel)
        commit, dirty = None, None
    versions = {}
    for name in ("highway-env", "gymnasium", "torch", "numpy", "cvxpy", "piqp", "osqp"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    import torch

    return {
        "commit": commit,
        "dirty": dirty,
        "python": sys.version.split()[0],
        **versions,
        "torch_cpu": torch.backends.cpu.get_cpu_capability(),
        "cpu": _cpu_model(),
    }


def _cpu_model() -> str:
    """The processor's model name (Linux's /proc/cpuinfo; else :func:`platform.processor`)."""
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass  # not Linux: platform's answer below
    return platform.processor() or platform.machine()


CODE_PACKAGES = ("mp_planner", "envs", "policies")
"""The packages whose source decides what an episode does."""


def code_version() -> str:
    """The code that drives an episode: SHA-256 (first 16 hex digits) over the path and bytes
    of every ``.py`` file of :data:`CODE_PACKAGES`, in path order. Unlike the commit, it stays
    the same across commits that touch only docs, tests or notebooks, so a results store
    stays valid across them; any edit to the source (committed or not) changes it."""
    import hashlib

    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in CODE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return f"src-{digest.hexdigest()[:16]}"


def _fmt_rate(s: dict, key: str) -> str:
    lo, hi = s[f"{key}_ci95"]
    return f"{100 * s[key]:.0f} [{100 * lo:.0f}-{100 * hi:.0f}]"


def format_table(groups: list[dict]) -> str:
    """A table with one row per (scenario, policy) group of the JSON report."""
    width = max([17] + [len(g["policy"]) + 2 for g in groups])
    head = (
        f"{'scenario':<13}{'policy':<{width}}{'n':>4}  {'collision %':<14}{'success %':<14}"
        f"{'speed':>6}{'progress':>9}{'minTTC':>7}{'fallback':>9}{'slack':>7}{'chance':>8}"
        f"{'plan ms':>8}"
    )
    lines = [head, "-" * len(head)]
    for g in groups:
        s = g["summary"]
        plan = "-" if s["plan_ms_median"] is None else f"{s['plan_ms_median']:.1f}"
        rate = s["chance_violation_rate"]
        chance = "-" if rate is None else f"{100 * rate:.1f}%"
        lines.append(
            f"{g['scenario']:<13}{g['policy']:<{width}}{s['episodes']:>4}  "
            f"{_fmt_rate(s, 'collision_rate'):<14}{_fmt_rate(s, 'success_rate'):<14}"
            f"{s['mean_speed_mps']:>6.1f}{s['progress_m']:>9.0f}{s['min_ttc_s']:>7.1f}"
            f"{100 * s['fallback_rate']:>8.1f}%{100 * s['slack_rate']:>6.1f}%{chance:>8}{plan:>8}"
        )
    return "\n".join(lines)


def groups_of(
    scenarios: list[str],
    policies: list[str],
    seed: int,
    results: list[EpisodeResult],
    failures: list[EpisodeFailure],
    interrupted: bool,
) -> list[dict]:
    """The rollout's JSON: one group per (scenario, policy), in that order, each with its
    summary (None without a finished episode), every episode, the failures and provenance."""
    groups = []
    made_by = provenance()
    for scenario in scenarios:
        for policy in policies:
            rows = [r for r in results if r.scenario == scenario and r.policy == policy]
            failed = [f for f in failures if f.scenario == scenario and f.policy == policy]
            groups.append(
                {
                    "scenario": scenario,
                    "policy": policy,
                    "episodes": len(rows),
                    "seed": seed,
                    "summary": summarize(rows) if rows else None,
                    "per_episode": [asdict(r) for r in rows],
                    "failed": [asdict(f) for f in failed],
                    "interrupted": interrupted,
                    "provenance": made_by,
                }
            )
    return groups
