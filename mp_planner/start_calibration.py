"""When a standing car starts: the mass of its start modes recalibrated (Platt scaling).

A network's mixture weights say how likely a car that stands now is to move; the planner reads
them as they are, and every mode it may not enter counts against a per-agent budget. Measured
on the val and test splits (``evaluate``'s ``motion`` section), the shipped network's start
mass is right in the mean but has a floor: on the roundabout a car waiting at an entry gets
3.6–4.5 % of it, though none below 0.15 started (val), and each such mode over the budget slows
the ego in the ring as it drives past (docs/prediction_models.md, "When cars move").

The map. A standing agent (speed below :data:`~mp_planner.metrics.starts.STANDING_SPEED`) has
start modes: those whose mean is more than :data:`~mp_planner.metrics.starts.START_RADIUS`
from where it stands at :data:`START_TIME`. Their mass p becomes
p' = σ(a + b · logit p) (Platt, fitted per scenario by logistic regression on a split's
standing agents against whether they started); the start modes are scaled to sum to p' and
the others to 1 − p' (of the mixture's own total), and the modes' means and Σ are untouched.
Agents that move, and standing agents with p at 0 or 1 (all modes on one side), are left as
they are.
"""

from __future__ import annotations

import numpy as np

from mp_planner.metrics.starts import STANDING_SPEED, START_MASS_TIME, START_RADIUS

START_TIME = START_MASS_TIME
"""[s] the start modes are those that have moved away by this time (evaluate's)."""
MIN_COUNT = 20
"""Standing agents of each outcome a scenario needs for a fit of its own (the roundabout's
val split has 37 starts among 240)."""
CLIP = 1e-4
"""p is clipped to [CLIP, 1 − CLIP] for its logit (a mass of exactly 0 or 1 is not mapped)."""


def start_index(dt: float) -> int:
    """The 0-based step of :data:`START_TIME` at step ``dt`` (s)."""
    return round(START_TIME / dt) - 1


def start_step(dt: float, horizon: int) -> int:
    """:func:`start_index`; ValueError if the horizon (steps) does not reach it."""
    step = start_index(dt)
    if not 0 <= step < horizon:
        raise ValueError(
            f"a start calibration needs {START_TIME:g} s of horizon: step {step} at dt "
            f"{dt:g} s, but the horizon has {horizon} steps"
        )
    return step


def start_modes(means: np.ndarray, origin: np.ndarray, step: int) -> np.ndarray:
    """[M, K] the modes whose mean (``means`` [M, K, T, 2]) is more than
    :data:`~mp_planner.metrics.starts.START_RADIUS` from ``origin`` [M, 2] at ``step``."""
    return np.linalg.norm(means[:, :, step] - origin[:, None], axis=-1) > START_RADIUS


def start_mass(probs: np.ndarray, starting: np.ndarray) -> np.ndarray:
    """[M] Σ π of the start modes (``probs``, ``starting`` [M, K])."""
    return np.where(starting, probs, 0.0).sum(1)


def _logit(p: np.ndarray) -> np.ndarray:
    q = np.clip(p, CLIP, 1.0 - CLIP)
    return np.log(q / (1.0 - q))


def fit_platt(mass: np.ndarray, started: np.ndarray, iterations: int = 100) -> dict[str, float]:
    """(intercept a, slope b) of P(start) = σ(a + b · logit mass) by Newton's method on the
    log loss (``mass``, ``started`` [N], the outcomes in {0, 1}), with Platt's targets
    (N₊ + 1) / (N₊ + 2) and 1 / (N₋ + 2) in place of 1 and 0: separable outcomes (the
    roundabout's val split: no standing car below a mass of 0.15 started, every one above 0.47
    did) give a finite map that stays off 0 and 1 by about one outcome's worth. ValueError
    when the outcomes are all the same or the slope comes out ≤ 0 (no monotone map)."""
    y = np.asarray(started, float)
    if len(y) == 0 or y.min() == y.max():
        raise ValueError(f"a Platt fit needs both outcomes; got {len(y)} all {y[:1]}")
    positives = y.sum()
    target = np.where(y > 0.5, (positives + 1) / (positives + 2), 1.0 / (len(y) - positives + 2))
    x = np.column_stack([np.ones(len(y)), _logit(np.asarray(mass, float))])
    w = np.zeros(2)
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-np.clip(x @ w, -50.0, 50.0)))
        hess = x.T @ (x * (p * (1 - p))[:, None]) + 1e-9 * np.eye(2)
        step = np.linalg.solve(hess, x.T @ (target - p))
        w += step
        if np.abs(step).max() < 1e-10:
            break
    if not w[1] > 0:
        raise ValueError(f"the fitted slope {w[1]:.3g} is not positive: no monotone map")
    return {"intercept": float(w[0]), "slope": float(w[1])}


def fit_start_maps(
    mass: np.ndarray, started: np.ndarray, scenario: np.ndarray, names: list[str]
) -> dict[str, dict]:
    """Per scenario with at least :data:`MIN_COUNT` standing agents of each outcome, its
    :func:`fit_platt` map and ``count``; ``"default"``: the fit of all of them pooled (the
    map of every other road). ``mass``, ``started``, ``scenario`` [N]: the standing agents'
    start mass, outcome (NaN: unknown, left out) and scenario index into ``names``."""
    known = ~np.isnan(started)
    maps: dict[str, dict] = {}
    groups = [(name, known & (scenario == i)) for i, name in enumerate(names)]
    for name, sel in [*groups, ("default", known)]:
        y = started[sel]
        if min(int(y.sum()), int(len(y) - y.sum())) < MIN_COUNT:
            continue
        maps[name] = {**fit_platt(mass[sel], y), "count": int(sel.sum())}
    if "default" not in maps:
        raise ValueError(
            f"too few standing agents to fit a start map: {int(known.sum())} known outcomes, "
            f"need {MIN_COUNT} of each"
        )
    return maps


def recalibrate_starts(
    probs: np.ndarray, starting: np.ndarray, standing: np.ndarray, intercept: float, slope: float
) -> np.ndarray:
    """``probs`` [M, K] with each standing agent's start mass mapped (module docstring):
    ``starting`` [M, K] its start modes, ``standing`` [M]."""
    p = start_mass(probs, starting)
    q = np.where(starting, 0.0, probs).sum(1)  # not 1 − p: a float32 mixture is off by 1e-7
    act = standing & (p > 0.0) & (q > 0.0)
    total = p + q
    share = np.where(act, p / np.where(act, total, 1.0), 0.5)
    mapped = 1.0 / (1.0 + np.exp(-(intercept + slope * _logit(share))))
    up = np.where(act, mapped * total / np.where(act, p, 1.0), 1.0)
    down = np.where(act, (1.0 - mapped) * total / np.where(act, q, 1.0), 1.0)
    return probs * np.where(starting, up[:, None], down[:, None])


def standing_agents(speed: np.ndarray) -> np.ndarray:
    """[M] slower than :data:`~mp_planner.metrics.starts.STANDING_SPEED` (``speed`` [M], m/s)."""
    return np.asarray(speed) < STANDING_SPEED
