"""A speed along the route (the reference, the curve's limit) as knots, and numpy's
interpolation of them compiled to the same floats.

The speed lattice reads v(s) at every candidate's arc length, millions of times a search:
:func:`numpy.interp` per call costs more than the lattice's own arithmetic. The knots are
parsed once (:func:`speed_knots`), and :func:`knot_index` and :func:`interp_at` do
:func:`numpy.interp`'s search and its own operations inside the compiled stages.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class SpeedKnots(NamedTuple):
    """A reference or limit speed along the route, parsed for the stages' interpolation."""

    s: np.ndarray
    """[K] relative arc length, m, sorted."""
    v: np.ndarray
    """[K] speed, m/s (held beyond the ends)."""
    slopes: np.ndarray
    """[K−1] :func:`numpy.interp`'s slopes, (v[j+1] − v[j]) / (s[j+1] − s[j])."""
    per_metre: float
    """(K − 1) / span: where the knot search starts its guess."""
    least: float
    """min v."""
    flat: bool
    """All v equal: every interpolation is that speed exactly."""


def speed_knots(speed) -> SpeedKnots:
    """The knots of a speed given as a constant or as knots (s [K], v [K]), a pair or a [2, K]
    array. Equal speeds interpolate to that speed exactly (a slope of 0), and no
    interpolation falls below the least by more than a few ulps: the stages skip the search."""
    if isinstance(speed, tuple | list) or np.ndim(speed) == 2:
        knots_s, knots_v = (np.ascontiguousarray(x, dtype=float) for x in speed)
    elif np.ndim(speed) == 0:
        knots_s, knots_v = np.zeros(1), np.full(1, float(speed))
    else:
        raise ValueError(
            f"a speed is a constant or knots (s [K], v [K]), got an array of shape "
            f"{np.shape(speed)}"
        )
    if not (knots_s.ndim == 1 and knots_s.shape == knots_v.shape and knots_s.size >= 1):
        raise ValueError(
            f"speed knots need s [K] and v [K] with K >= 1, got {knots_s.shape} and {knots_v.shape}"
        )
    if not (np.all(np.isfinite(knots_s)) and np.all(np.diff(knots_s) >= 0)):
        raise ValueError(f"speed knots' arc lengths must be finite and sorted, got {knots_s}")
    if np.any(np.isnan(knots_v)):
        raise ValueError(f"speed knots' speeds must not be NaN, got {knots_v}")
    span = knots_s[-1] - knots_s[0]
    per_metre = (knots_s.size - 1) / span if span > 0 else 0.0
    flat = bool(np.all(knots_v == knots_v[0]))
    gradients = interp_slopes(knots_s, knots_v)
    return SpeedKnots(knots_s, knots_v, gradients, per_metre, float(knots_v.min()), flat)


@njit(cache=True, error_model="numpy")
def interp_slopes(xs, ys):
    """[K−1] :func:`numpy.interp`'s slopes, (y[j+1] − y[j]) / (x[j+1] − x[j]) (inf or NaN
    where knots repeat, as its own)."""
    out = np.empty(max(xs.size - 1, 0))
    for j in range(out.size):
        out[j] = (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j])
    return out


@njit(cache=True, error_model="numpy", inline="always")
def knot_index(x, xs, per_metre):
    """The last knot at or below ``x`` (−1: none), as :func:`numpy.interp` finds it: guessed
    from the knots' mean spacing and walked to."""
    n = xs.size
    g = 0
    if x > xs[0]:
        g = int(min((x - xs[0]) * per_metre, n - 1.0))
    if xs[g] <= x:
        while g + 1 < n and xs[g + 1] <= x:
            g += 1
        return g
    while g > 0 and xs[g] > x:
        g -= 1
    return g if xs[g] <= x else -1


@njit(cache=True, error_model="numpy", inline="always")
def interp_at(x, j, xs, ys, slopes):
    """:func:`numpy.interp` at ``x`` from its knot ``j``, in numpy's own operations (the
    same floats)."""
    if j < 0:
        return ys[0]
    if j == xs.size - 1 or xs[j] == x:
        return ys[j]
    slope = slopes[j]
    out = slope * (x - xs[j]) + ys[j]
    if np.isnan(out):
        out = slope * (x - xs[j + 1]) + ys[j + 1]
        if np.isnan(out) and ys[j] == ys[j + 1]:
            out = ys[j]
    return out
