"""Anchor trajectories: MultiPath's fixed set of K future templates, in the agent frame.

Three ways to get them, as in the paper (Method, "Obtaining anchor trajectories", and the SDD
set of the appendix):

- :func:`kmeans` — k-means over futures in the canonical agent frame (translated to the
  agent, rotated to its heading: :func:`mp_planner.geometry.to_agent_frame`), with the paper's
  squared distance d(u, v) = Σ_t ||u_t − v_t||²;
- :func:`uniform` — anchors spread uniformly over the part of trajectory space the data
  occupies rather than over its density, for data whose futures pile up on a few modes
  (k-means then spends most anchors on them). Our reading of the paper's "uniformly sampling
  trajectory space": farthest-point sampling of the data's futures under the same distance;
- :func:`enumerated` — straight, constant-speed anchors at evenly spaced orientations and
  final distances, plus one stationary anchor.

Futures are arrays ``[M, T, 2]`` (metres, agent frame, steps t = 1..T after the present);
anchors ``[K, T, 2]``. Only complete futures (every step valid) are fitted.

``python -m mp_planner.anchors`` (:mod:`.cli`) fits them on a dataset's train split. This
module reads no dataset: the loader (:mod:`mp_planner.data.loader`) labels samples with
:func:`nearest_anchor`, and the command line sits above both.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

METHODS = ("kmeans", "uniform", "enumerated")


def _flat(futures: np.ndarray) -> np.ndarray:
    futures = np.asarray(futures, dtype=np.float64)
    if futures.ndim != 3 or futures.shape[-1] != 2:
        raise ValueError(f"futures must be [M, T, 2], got shape {futures.shape}")
    return futures.reshape(len(futures), -1)


def _check_k(k: int, available: int) -> None:
    if not 1 <= k <= available:
        raise ValueError(f"k must be in 1..{available} (the number of futures), got {k}")


def squared_distances(futures: np.ndarray, anchors: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """d(u, v) = Σ_t ||u_t − v_t||² between every future [M, T, 2] and anchor [K, T, 2]: [M, K]."""
    x, c = _flat(futures), _flat(anchors)
    if x.shape[1] != c.shape[1]:
        raise ValueError(f"futures {futures.shape} and anchors {anchors.shape} differ in T")
    c2 = np.sum(c * c, axis=1)
    out = np.empty((len(x), len(c)))
    for start in range(0, len(x), chunk):
        xb = x[start : start + chunk]
        out[start : start + chunk] = np.sum(xb * xb, axis=1)[:, None] - 2.0 * xb @ c.T + c2
    return np.maximum(out, 0.0)


def nearest_anchor(
    futures: np.ndarray, anchors: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """[M] index of each future's nearest anchor (the paper's hard assignment k̂).

    With ``mask`` [M, T], only a future's valid steps count (a cut-short future is assigned
    by the part that was observed).
    """
    if mask is None:
        return np.argmin(squared_distances(futures, anchors), axis=1)
    futures, anchors = np.asarray(futures, float), np.asarray(anchors, float)
    diff = futures[:, None] - anchors[None]  # [M, K, T, 2]
    d2 = np.sum(np.sum(diff**2, axis=-1) * np.asarray(mask, float)[:, None], axis=-1)
    return np.argmin(d2, axis=1)


def speed_scales(speeds: np.ndarray, min_speed: float) -> np.ndarray:
    """[M] s = max(speed, min_speed) m/s: the factor of speed-scaled anchors (see
    :class:`~mp_planner.models.config.ModelConfig`, ``anchor_speed_scale``)."""
    if not min_speed > 0:
        raise ValueError(f"min_speed must be > 0 m/s, got {min_speed}")
    return np.maximum(np.asarray(speeds, dtype=np.float64), min_speed)


def mean_nearest_distance(
    futures: np.ndarray, anchors: np.ndarray, scales: np.ndarray | None = None
) -> float:
    """Mean over futures of the per-step L2 distance (ADE, metres) to the nearest anchor;
    with ``scales`` [M] (speed-scaled anchors) future m's anchors are scales[m] · anchors."""
    futures = np.asarray(futures, dtype=np.float64)
    if scales is None:
        k_hat = nearest_anchor(futures, anchors)
        diff = futures - np.asarray(anchors)[k_hat]
    else:
        s = np.asarray(scales, dtype=np.float64)[:, None, None]
        k_hat = nearest_anchor(futures / s, anchors)  # the same argmin as in metres
        diff = futures - s * np.asarray(anchors)[k_hat]
    return float(np.linalg.norm(diff, axis=-1).mean())


def kmeans(
    futures: np.ndarray,
    k: int,
    seed: int = 0,
    iterations: int = 100,
    max_samples: int = 200_000,
) -> np.ndarray:
    """k-means (k-means++ start, Lloyd iterations) over futures [M, T, 2]: anchors [k, T, 2].

    Deterministic for a seed. At most ``max_samples`` futures, drawn uniformly with the seed,
    are fitted. An empty cluster is re-seeded with the future farthest from its anchor.
    """
    x = _flat(futures)
    _check_k(k, len(x))
    rng = np.random.default_rng(seed)
    if len(x) > max_samples:
        x = x[np.sort(rng.choice(len(x), max_samples, replace=False))]
    shape = (k, *np.asarray(futures).shape[1:])
    centres = [x[rng.integers(len(x))]]
    d2 = np.sum((x - centres[0]) ** 2, axis=1)
    for _ in range(1, k):  # k-means++: the next centre with probability ∝ d²
        total = d2.sum()
        i = rng.choice(len(x), p=d2 / total) if total > 0 else rng.integers(len(x))
        centres.append(x[i])
        d2 = np.minimum(d2, np.sum((x - x[i]) ** 2, axis=1))
    c = np.array(centres)
    labels = None
    for _ in range(iterations):
        dist = squared_distances(x.reshape(len(x), *shape[1:]), c.reshape(shape))
        new_labels = np.argmin(dist, axis=1)
        if labels is not None and np.array_equal(new_labels, labels):
            break
        labels = new_labels
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(c)
        np.add.at(sums, labels, x)
        c = np.where(counts[:, None] > 0, sums / np.maximum(counts, 1)[:, None], c)
        for j in np.flatnonzero(counts == 0):
            far = int(np.argmax(dist[np.arange(len(x)), labels]))
            c[j] = x[far]
            labels[far] = j
    return c.reshape(shape)


def uniform(futures: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Farthest-point sampling of the futures [M, T, 2]: anchors [k, T, 2] spread over the
    trajectory space the data covers, whatever its density. Deterministic for a seed."""
    x = _flat(futures)
    _check_k(k, len(x))
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(x)))]
    d2 = np.sum((x - x[chosen[0]]) ** 2, axis=1)
    for _ in range(1, k):
        i = int(np.argmax(d2))
        chosen.append(i)
        d2 = np.minimum(d2, np.sum((x - x[i]) ** 2, axis=1))
    return np.asarray(futures, dtype=np.float64)[chosen]


def enumerated(
    horizon: int, orientations: int = 16, distances: tuple[float, ...] = (10.0, 20.0, 40.0)
) -> np.ndarray:
    """Straight anchors at ``orientations`` evenly spaced headings (the first straight ahead)
    × final distances [m], covered at constant speed over ``horizon`` steps, then one
    stationary anchor: [orientations · len(distances) + 1, horizon, 2]."""
    if horizon < 1 or orientations < 1 or not distances or min(distances) <= 0:
        raise ValueError(
            f"need horizon >= 1, orientations >= 1 and positive distances, got {horizon}, "
            f"{orientations}, {distances}"
        )
    frac = np.arange(1, horizon + 1) / horizon  # [T]
    theta = 2.0 * np.pi * np.arange(orientations) / orientations
    direction = np.stack([np.cos(theta), np.sin(theta)], axis=-1)  # [O, 2]
    d = np.asarray(distances, dtype=np.float64)
    lines = d[None, :, None, None] * frac[None, None, :, None] * direction[:, None, None, :]
    lines = lines.reshape(-1, horizon, 2)
    return np.concatenate([lines, np.zeros((1, horizon, 2))])


def fit(method: str, futures: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """Anchors [k, T, 2] by ``method`` (one of :data:`METHODS`; ``enumerated`` needs
    k = 16 · 3 + 1 = 49 with its defaults, or call :func:`enumerated` directly)."""
    if method == "kmeans":
        return kmeans(futures, k, seed)
    if method == "uniform":
        return uniform(futures, k, seed)
    if method == "enumerated":
        anchors = enumerated(np.asarray(futures).shape[1])
        if len(anchors) != k:
            raise ValueError(f"the enumerated set has {len(anchors)} anchors, not k = {k}")
        return anchors
    raise ValueError(f"unknown anchor method {method!r}; choose one of {METHODS}")


def save_anchors(path: str, anchors: np.ndarray, **info) -> str:
    """Writes anchors [K, T, 2] and ``info`` to a torch file, atomically."""
    import torch

    from mp_planner.io import atomic_path

    with atomic_path(path) as tmp:
        torch.save({"anchors": torch.tensor(anchors, dtype=torch.float32), **info}, tmp)
    return str(path)


def load_anchors(path: str) -> tuple[np.ndarray, dict]:
    """(anchors [K, T, 2], the rest of the file) of :func:`save_anchors`; loaded without
    executing pickled code.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not an anchors file (corrupt, truncated, or no [K, T, 2] ``anchors``).
    """
    import torch

    if not Path(path).is_file():
        raise FileNotFoundError(f"no anchors file at {path}")
    try:
        data = torch.load(path, weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or unsafe files
        raise ValueError(f"{path} is not a loadable anchors file: {err}") from err
    anchors = data.pop("anchors", None) if isinstance(data, dict) else None
    if not isinstance(anchors, torch.Tensor) or anchors.ndim != 3 or anchors.shape[-1] != 2:
        raise ValueError(f"{path} holds no [K, T, 2] anchors tensor")
    return anchors.numpy().astype(np.float64), data


def draw(futures: np.ndarray, anchors: np.ndarray, path: str, title: str = "") -> str:
    """The paper's anchor figure: futures in grey, anchors on top (agent frame, +x ahead)."""
    import matplotlib

    from mp_planner.viz import new_figure, save_figure

    rng = np.random.default_rng(0)
    shown = futures[rng.choice(len(futures), min(len(futures), 20_000), replace=False)]
    fig = new_figure(figsize=(7, 6))
    ax = fig.subplots()
    for f in shown:
        ax.plot(f[:, 0], f[:, 1], color="0.6", lw=0.3, alpha=0.3)
    colours = matplotlib.colormaps["tab20"](np.linspace(0, 1, len(anchors)))
    for a, colour in zip(anchors, colours, strict=True):
        ax.plot(a[:, 0], a[:, 1], "-", color=colour, lw=2)
        ax.plot(a[-1, 0], a[-1, 1], "o", color=colour, ms=4)
    ax.set_aspect("equal")
    ax.invert_yaxis()  # highway-env's y points down on screen: keep the simulator's picture
    ax.set_xlabel("x ahead [m]")
    ax.set_ylabel("y [m] (towards increasing heading)")
    ax.set_title(title or f"{len(anchors)} anchors over {len(shown)} futures")
    fig.tight_layout()
    save_figure(fig, path)
    return path
