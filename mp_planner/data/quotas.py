"""Per-scenario sampling quotas: each epoch of training holds the scenarios in fixed shares,
whatever their share of the train split's windows.

The paper's balancing (:mod:`.balance`) caps every curvature × distance cell, and straight
fast futures share a few cells: highway ends up a small part of the balanced split (6 % of
the windows of the README's dataset), and the model saw little of it. With quotas, scenario s
gives round(share_s · n) of an epoch's n windows (largest remainders, so they sum to n):
without replacement while it has that many (a fresh seeded permutation each epoch), and
cycling through all of its windows before repeating one when it is oversampled. The epoch is
then shuffled and cut into batches. Everything is a function of (seed, epoch), so a resumed
run draws the same batches as an uninterrupted one.
"""

from __future__ import annotations

import numpy as np

QUOTA_MODES = ("equal", "data")


def parse_quotas(text: str, scenarios: list[str]) -> dict[str, float] | None:
    """``"data"`` (None: windows in the split's own shares), ``"equal"`` (the same share for
    every scenario) or ``"highway=2,merge=2,intersection=1,roundabout=1"`` (relative weights,
    normalized; a scenario left out gets none).

    Raises:
        ValueError: an unknown scenario, a weight that is not a number >= 0, or all zero.
    """
    text = text.strip()
    if text == "data":
        return None
    if text == "equal":
        return {name: 1.0 / len(scenarios) for name in scenarios}
    weights = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in scenarios:
            raise ValueError(
                f"quota {part!r}: expected 'equal', 'data' or name=weight pairs with names "
                f"from {', '.join(scenarios)}"
            )
        try:
            weight = float(value)
        except ValueError:
            raise ValueError(f"quota {part!r}: the weight must be a number") from None
        if not (np.isfinite(weight) and weight >= 0):
            raise ValueError(f"quota {part!r}: the weight must be a finite number >= 0")
        weights[name] = weight
    total = sum(weights.values())
    if total <= 0:
        raise ValueError(f"quotas {text!r}: at least one weight must be > 0")
    return {name: weights.get(name, 0.0) / total for name in scenarios}


def quota_counts(shares: np.ndarray, total: int) -> np.ndarray:
    """[S] whole counts summing to ``total`` in proportion to ``shares`` [S] (sum 1), by
    largest remainders (ties to the lower index)."""
    exact = np.asarray(shares, dtype=np.float64) * total
    counts = np.floor(exact).astype(np.int64)
    short = total - int(counts.sum())
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:short]] += 1
    return counts


def quota_batches(
    window_scenario: np.ndarray,
    shares: dict[int, float],
    batch_size: int,
    num_batches: int,
    seed: int,
    epoch: int,
) -> list[list[int]]:
    """The seeded batches of one epoch under quotas.

    Args:
        window_scenario: [W] the scenario index of each window.
        shares: scenario index -> share of the epoch's windows (summing to 1).
        batch_size, num_batches: the epoch is ``num_batches`` batches of ``batch_size``.

    Raises:
        ValueError: a scenario with a share > 0 has no window.
    """
    window_scenario = np.asarray(window_scenario)
    names = sorted(shares)
    counts = quota_counts(np.array([shares[s] for s in names]), batch_size * num_batches)
    chosen = []
    for scenario, count in zip(names, counts, strict=True):
        if count == 0:
            continue
        members = np.flatnonzero(window_scenario == scenario)
        if not len(members):
            raise ValueError(
                f"scenario {scenario} has a quota of {shares[scenario]:.3f} but no window"
            )
        rng = np.random.default_rng([seed, epoch, scenario])
        rounds = -(-int(count) // len(members))
        chosen.append(np.concatenate([rng.permutation(members) for _ in range(rounds)])[:count])
    epoch_order = np.random.default_rng([seed, epoch]).permutation(np.concatenate(chosen))
    return epoch_order.reshape(num_batches, batch_size).tolist()
