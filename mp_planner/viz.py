"""Pictures of the closed loop: lanes, vehicles, predicted modes with 1σ/2σ ellipses, the
ego's plan and the realized paths; frames collected into a GIF.

World frame as in :mod:`mp_planner.types`; the y axis is inverted to look like highway-env.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Polygon
from PIL import Image

from mp_planner.io import atomic_path
from mp_planner.planning.mpc import Plan
from mp_planner.prediction import Prediction
from mp_planner.types import Scene

ELLIPSE_STEPS = (4, 9, 14, 19, 24, 29)  # prediction steps with ellipses (1, 2, ..., 6 s)


def new_figure(**kwargs) -> Figure:
    """A matplotlib Figure outside pyplot: it switches no global backend (notebooks keep
    showing their own figures) and needs no closing. ``kwargs`` go to ``Figure``."""
    return Figure(**kwargs)


def _box(xy, heading, length, width) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    f, left = np.array([c, s]) * length / 2, np.array([-s, c]) * width / 2
    return np.array([xy + f + left, xy + f - left, xy - f - left, xy - f + left])


def draw_gaussian_path(ax, mean, covariance, color, prob: float, steps, zorder: int = 3) -> None:
    """One mode: its mean path [T, 2] (more opaque the likelier, ``prob`` in [0, 1]) and the
    1σ / 2σ ellipses of ``covariance`` [T, 2, 2] at ``steps`` (indices into T)."""
    ax.plot(mean[:, 0], mean[:, 1], color=color, lw=1.2, alpha=0.4 + 0.6 * prob, zorder=zorder)
    for t in steps:
        vals, vecs = np.linalg.eigh(covariance[t])
        angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
        for n_sigma, alpha in ((1, 0.15), (2, 0.07)):
            w, h = 2 * n_sigma * np.sqrt(np.maximum(vals[::-1], 0))
            ax.add_patch(
                Ellipse(
                    mean[t],
                    w,
                    h,
                    angle=angle,
                    color=color,
                    alpha=alpha * (0.3 + prob),
                    lw=0,
                    zorder=zorder,
                )
            )


def draw_frame(
    scene: Scene,
    prediction: Prediction | None = None,
    plan: Plan | None = None,
    trails: dict[int, list[np.ndarray]] | None = None,
    view: float = 45.0,
    title: str = "",
) -> np.ndarray:
    """One RGB frame [H, W, 3] uint8 centred on the ego, ``view`` metres each way."""
    fig = new_figure(figsize=(5, 5), dpi=80)
    ax = fig.subplots()
    ego_xy = scene.current_xy[scene.ego_index]
    for lane in scene.road_map.lanes:
        for line in (lane.left_boundary, lane.right_boundary):
            ax.plot(line[:, 0], line[:, 1], color="0.75", lw=0.8, zorder=1)
    for tid, path in (trails or {}).items():
        p = np.asarray(path)
        color = "tab:blue" if tid == scene.ego_track_id else "0.45"
        ax.plot(p[:, 0], p[:, 1], color=color, lw=1.0, alpha=0.6, zorder=2)
    if prediction is not None:
        cmap = matplotlib.colormaps["plasma"]
        for a in range(prediction.num_agents):
            for k in np.argsort(-prediction.probs[a])[:3]:
                pi = float(prediction.probs[a, k])
                color = cmap(0.85 * (1 - pi))
                draw_gaussian_path(
                    ax,
                    prediction.means[a, k],
                    prediction.covariances[a, k],
                    color,
                    pi,
                    [t for t in ELLIPSE_STEPS if t < prediction.horizon],
                )
    if plan is not None:
        ax.plot(
            plan.states[:, 0],
            plan.states[:, 1],
            color="tab:green",
            lw=2,
            zorder=4,
            label=f"plan ({plan.variant})",
        )
    for a in range(scene.num_agents):
        is_ego = a == scene.ego_index
        corners = _box(scene.current_xy[a], scene.heading[a, -1], scene.length[a], scene.width[a])
        ax.add_patch(
            Polygon(corners, closed=True, zorder=5, color="tab:blue" if is_ego else "0.25")
        )
    ax.set_xlim(ego_xy[0] - view, ego_xy[0] + view)
    ax.set_ylim(ego_xy[1] + view, ego_xy[1] - view)  # y down, as on highway-env's screen
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title or f"{scene.scenario}  t = {scene.time:.1f} s", fontsize=9)
    if plan is not None:
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    buf.seek(0)
    return np.asarray(Image.open(buf).convert("RGB"))


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Saves a matplotlib figure as PNG, atomically (temporary file, then rename)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return Path(path)


def save_gif(
    frames: list[np.ndarray],
    path: str | Path,
    fps: float = 5.0,
    every: int = 1,
    colors: int = 64,
) -> Path:
    """Writes RGB frames as a looping GIF, atomically (temporary file, then rename).

    Args:
        fps: frames per second of ``frames`` (the policy rate); playback stays real-time.
        every: keep every n-th frame (smaller files, same speed).
        colors: palette size per frame (no dithering: flat colours compress well).
    """
    if not frames:
        raise ValueError("no frames to write")
    if int(every) != every or every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every}")
    if not 2 <= colors <= 256:
        raise ValueError(f"colors must be in [2, 256], got {colors}")
    images = [
        Image.fromarray(f).quantize(colors, Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        for f in frames[:: int(every)]
    ]
    fps = fps / every
    with atomic_path(path) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            loop=0,
            duration=int(1000 / fps),
            optimize=True,
        )
    return Path(path)
