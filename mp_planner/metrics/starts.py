"""Does a prediction know when a car moves: standing cars' starts and priority cars' slowing.

The planner's decisions at a junction turn on two facts a predictor can get wrong: whether a
car that stands now starts (a standing car predicted to start blocks every gap), and whether
a car on the road with the right of way slows for the ego (it does not, in highway-env).

Inputs for M samples, K modes, T steps, in one frame (world or agent): ``probs`` [M, K],
``means`` [M, K, T, 2], ``covariances`` [M, K, T, 2, 2] (zero for point predictions),
``future`` [M, T, 2], ``mask`` [M, T], ``origin`` [M, 2] the agent's position now.

- :func:`start_probability` / :func:`observed_start`: predicted probability / outcome that
  the agent is more than ``radius`` from where it is now at ``step`` (1, 2, 3 s: steps 5, 10,
  15 at dt 0.2 s). A car that starts from standing moves away monotonically, so "more than
  2 m away at t" is "moved more than 2 m within t". The probability integrates each mode's
  Gaussian with fixed draws (deterministic; Σ = 0 gives the mode's indicator).
- :func:`slowing_share` / :func:`observed_slowing`: the probability mass of modes whose speed
  (finite differences of the mean) falls below ``fraction`` of the current speed within
  ``steps``, against whether the agent's did.
- :func:`reliability`: a reliability diagram (bins of predicted probability: count, mean
  predicted, observed frequency) and the Brier score.
"""

from __future__ import annotations

import numpy as np

START_RADIUS = 2.0
"""[m] a standing car has started once it is this far from where it stood."""
STANDING_SPEED = 0.5
"""[m/s] an agent slower than this stands (:data:`mp_planner.metrics.failures.STANDING`)."""
START_SECONDS = (1.0, 2.0, 3.0)
START_MASS_TIME = 3.0
"""[s] when the start modes' mass is read (``motion_report``'s ``start_mass_3s``; the start
map's time, :mod:`mp_planner.start_calibration`)."""
SLOWING_FRACTION = 0.5
SLOWING_SECONDS = 3.0
RELIABILITY_BINS = 10
DRAWS = 256


def _draws(count: int = DRAWS, seed: int = 0) -> np.ndarray:
    """[count, 2] standard normal draws, the same at every call."""
    return np.random.default_rng(seed).standard_normal((count, 2))


def start_probability(
    probs: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    origin: np.ndarray,
    steps: tuple[int, ...],
    radius: float = START_RADIUS,
) -> np.ndarray:
    """[M, S] Σ_k π_k P(‖X_k(t) − origin‖ > radius) at each of ``steps`` (0-based step indices
    into T), X_k(t) ~ N(μ_k(t), Σ_k(t))."""
    idx = np.asarray(steps)
    mu = means[:, :, idx] - origin[:, None, None]  # [M, K, S, 2]
    cov = covariances[:, :, idx]
    # a Cholesky factor that also takes Σ = 0 (point predictions, zero-width modes)
    a = np.sqrt(np.maximum(cov[..., 0, 0], 0.0))
    safe = np.where(a > 0, a, 1.0)
    b = np.where(a > 0, cov[..., 1, 0] / safe, 0.0)
    c = np.sqrt(np.maximum(cov[..., 1, 1] - b**2, 0.0))
    z = _draws()
    x = mu[..., None, 0] + a[..., None] * z[:, 0]  # [M, K, S, D]
    y = mu[..., None, 1] + b[..., None] * z[:, 0] + c[..., None] * z[:, 1]
    outside = (np.hypot(x, y) > radius).mean(-1)  # [M, K, S]
    return np.einsum("mk,mks->ms", probs, outside)


def observed_start(
    future: np.ndarray,
    mask: np.ndarray,
    origin: np.ndarray,
    steps: tuple[int, ...],
    radius: float = START_RADIUS,
) -> np.ndarray:
    """[M, S] 1.0 where the agent is more than ``radius`` from ``origin`` at each of ``steps``,
    0.0 where it is not, NaN where that step is masked."""
    idx = np.asarray(steps)
    far = np.linalg.norm(future[:, idx] - origin[:, None], axis=-1) > radius
    return np.where(mask[:, idx], far.astype(float), np.nan)


def _min_speed(paths: np.ndarray, origin: np.ndarray, dt: float, valid: np.ndarray) -> np.ndarray:
    """[...] the least speed over the steps of ``paths`` [..., T, 2] (starting from ``origin``
    [..., 2]) where ``valid`` [..., T]; inf where none is."""
    start = np.broadcast_to(origin[..., None, :], (*paths.shape[:-2], 1, 2))
    points = np.concatenate([start, paths], axis=-2)
    speed = np.linalg.norm(np.diff(points, axis=-2), axis=-1) / dt
    return np.where(valid, speed, np.inf).min(-1)


def slowing_share(
    probs: np.ndarray,
    means: np.ndarray,
    origin: np.ndarray,
    speed: np.ndarray,
    dt: float,
    steps: int,
    fraction: float = SLOWING_FRACTION,
) -> np.ndarray:
    """[M] the mass of modes whose mean slows below ``fraction`` · ``speed`` [M] (m/s, now)
    within the first ``steps`` steps."""
    valid = np.ones((*means.shape[:2], steps), dtype=bool)
    least = _min_speed(means[:, :, :steps], origin[:, None], dt, valid)  # [M, K]
    return (probs * (least < fraction * speed[:, None])).sum(1)


def observed_slowing(
    future: np.ndarray,
    mask: np.ndarray,
    origin: np.ndarray,
    speed: np.ndarray,
    dt: float,
    steps: int,
    fraction: float = SLOWING_FRACTION,
) -> np.ndarray:
    """[M] 1.0 where the agent's speed fell below ``fraction`` · ``speed`` within the first
    ``steps`` steps, 0.0 where it did not, NaN where any of those steps is masked (a step
    after a masked one has no speed)."""
    window = mask[:, :steps]
    least = _min_speed(future[:, :steps], origin, dt, window)
    return np.where(window.all(1), (least < fraction * speed).astype(float), np.nan)


def reliability(predicted: np.ndarray, observed: np.ndarray, bins: int = RELIABILITY_BINS) -> dict:
    """The reliability diagram and Brier score of probabilities ``predicted`` [N] against
    outcomes ``observed`` [N] in {0, 1} (NaN outcomes left out).

    Returns:
        ``count``, ``brier`` (None without outcomes), ``predicted_mean``, ``observed_mean`` and
        ``bins``: per equal-width bin of [0, 1], ``lo``, ``hi``, ``count``, ``predicted``
        (mean) and ``observed`` (frequency; None in an empty bin).
    """
    keep = ~np.isnan(observed)
    p, o = predicted[keep], observed[keep]
    edges = np.linspace(0.0, 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, p, side="right") - 1, 0, bins - 1)
    table = []
    for i in range(bins):
        sel = which == i
        table.append(
            {
                "lo": float(edges[i]),
                "hi": float(edges[i + 1]),
                "count": int(sel.sum()),
                "predicted": float(p[sel].mean()) if sel.any() else None,
                "observed": float(o[sel].mean()) if sel.any() else None,
            }
        )
    return {
        "count": int(keep.sum()),
        "brier": float(np.mean((p - o) ** 2)) if len(p) else None,
        "predicted_mean": float(p.mean()) if len(p) else None,
        "observed_mean": float(o.mean()) if len(o) else None,
        "bins": table,
    }


def largest_gap(diagram: dict, min_count: int = 20) -> float | None:
    """The largest |predicted − observed| over the bins of ``diagram`` (:func:`reliability`)
    that hold at least ``min_count`` outcomes; None if none does."""
    gaps = [abs(b["predicted"] - b["observed"]) for b in diagram["bins"] if b["count"] >= min_count]
    return max(gaps) if gaps else None


MOVING_SPEED = 2.0
"""[m/s] an agent this fast counts for the slowing share (half of it is a clear slowdown)."""


def motion_metrics(
    probs: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    future: np.ndarray,
    mask: np.ndarray,
    origin: np.ndarray,
    speed: np.ndarray,
    dt: float,
    priority_road: np.ndarray,
) -> dict[str, np.ndarray]:
    """The per-sample fields :func:`motion_report` summarizes: ``standing`` [M],
    ``start_predicted`` / ``start_observed`` [M, S] at the first S of :data:`START_SECONDS`
    that the horizon T reaches,
    ``priority_moving`` [M] (on a lane of the road's highest priority, at least
    :data:`MOVING_SPEED`: given as ``priority_road`` [M]) and ``slowing_predicted`` /
    ``slowing_observed`` [M] within :data:`SLOWING_SECONDS` (or T)."""
    horizon = means.shape[2]
    steps = tuple(k for k in (round(t / dt) - 1 for t in START_SECONDS) if k < horizon)
    slow = min(round(SLOWING_SECONDS / dt), horizon)
    return {
        "standing": speed < STANDING_SPEED,
        "start_predicted": start_probability(probs, means, covariances, origin, steps),
        "start_observed": observed_start(future, mask, origin, steps),
        "priority_moving": priority_road & (speed >= MOVING_SPEED),
        "slowing_predicted": slowing_share(probs, means, origin, speed, dt, slow),
        "slowing_observed": observed_slowing(future, mask, origin, speed, dt, slow),
    }


def motion_report(per_sample: dict[str, np.ndarray]) -> dict:
    """Of one scenario's samples: ``starts`` — per start time ("1s", …), the reliability
    diagram of the standing agents (:func:`reliability`, with ``largest_gap`` over bins of
    at least 20); ``start_mass_3s`` — the same at 3 s of the mass of the modes whose mean has
    moved away (``start_mass``, what the planner's budget counts; None without it);
    ``priority_slowing`` — the moving priority-road agents' ``count``, mean
    predicted slowing share and observed frequency (None without such agents)."""
    standing = per_sample["standing"]
    starts = {}
    for i, t in enumerate(START_SECONDS[: per_sample["start_predicted"].shape[1]]):
        diagram = reliability(
            per_sample["start_predicted"][standing, i], per_sample["start_observed"][standing, i]
        )
        starts[f"{t:g}s"] = {**diagram, "largest_gap": largest_gap(diagram)}
    sel = per_sample["priority_moving"]
    observed = per_sample["slowing_observed"][sel]
    known = ~np.isnan(observed)
    slowing = None
    if known.any():
        slowing = {
            "count": int(known.sum()),
            "predicted": float(per_sample["slowing_predicted"][sel][known].mean()),
            "observed": float(observed[known].mean()),
        }
    mass = None
    if "start_mass" in per_sample and f"{START_MASS_TIME:g}s" in starts:
        i = START_SECONDS.index(START_MASS_TIME)
        diagram = reliability(
            per_sample["start_mass"][standing], per_sample["start_observed"][standing, i]
        )
        mass = {**diagram, "largest_gap": largest_gap(diagram)}
    return {"starts": starts, "start_mass_3s": mass, "priority_slowing": slowing}
