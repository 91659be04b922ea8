"""Training curves of the learned planner from its CSV logs (its ``LOG_COLUMNS``).

:func:`read_log` reads one log; :func:`episode_weighted` smooths a column over a window of
iterations, weighting each by the episodes that ended in it; :func:`plot_curves` draws return,
success and collision rate against environment steps, a line per log (the training episodes)
and its evaluations as points.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from matplotlib.ticker import FuncFormatter

CURVES = (
    ("return_mean", "episode return"),
    ("success_rate", "success"),
    ("collision_rate", "collision"),
)
"""The logged columns drawn, with their axis labels."""


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of one CSV log as float arrays [iterations] (NaN where no episode ended).

    Raises:
        FileNotFoundError: no file; ValueError: not a training log (a column missing).
    """
    path = Path(path)
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    needed = {"frames", "episodes", *(c for c, _ in CURVES)}
    if not rows or not needed <= set(rows[0]):
        raise ValueError(f"{path} is not a training log: needs the columns {sorted(needed)}")
    return {
        key: np.array([float(r[key]) if r[key] != "" else np.nan for r in rows]) for key in rows[0]
    }


def episode_weighted(values: np.ndarray, episodes: np.ndarray, window: int) -> np.ndarray:
    """[N] the mean of ``values`` over the last ``window`` iterations up to each one, each
    iteration weighted by its ``episodes`` (iterations without an ending carry no weight;
    NaN until one has)."""
    v = np.where(episodes > 0, np.nan_to_num(values) * episodes, 0.0)
    num, den = np.cumsum(v), np.cumsum(episodes.astype(float))
    num = num - np.concatenate([np.zeros(window), num[:-window]])[: len(num)]
    den = den - np.concatenate([np.zeros(window), den[:-window]])[: len(den)]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def plot_curves(logs: dict[str, str | Path], path: str | Path, window: int = 10) -> Path:
    """Return, success and collision rate (episode-weighted over ``window`` iterations)
    against environment steps, a line per ``logs`` entry (label -> CSV path); writes ``path``."""
    from mp_planner.viz import new_figure, save_figure

    fig = new_figure(figsize=(11, 3.2), layout="constrained")
    axes = fig.subplots(1, len(CURVES))
    for label, log in logs.items():
        data = read_log(log)
        for ax, (column, _) in zip(axes, CURVES, strict=True):
            smooth = episode_weighted(data[column], data["episodes"], window)
            (line,) = ax.plot(data["frames"], smooth, label=f"{label}: training")
            evaluated = data.get(f"eval_{column}")  # success and collision only
            if evaluated is not None and np.isfinite(evaluated).any():
                ax.plot(
                    data["frames"],
                    evaluated,
                    "o",
                    ms=4,
                    color=line.get_color(),
                    label=f"{label}: evaluation",
                )
    for ax, (column, name) in zip(axes, CURVES, strict=True):
        ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:g}k"))
        ax.set_xlabel("environment steps")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        if column != "return_mean":
            ax.set_ylim(0, 1)
    axes[1].legend(fontsize=8)
    return save_figure(fig, Path(path))
