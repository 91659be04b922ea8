"""Comfort of an ego trajectory, with nuPlan's thresholds.

From the ego's speed v_k and heading ψ_k sampled every ``dt`` seconds: longitudinal
acceleration a = Δv/dt, jerk = Δa/dt, yaw rate ψ̇ = Δψ/dt (wrapped), lateral acceleration
v ψ̇. A step violates comfort when any of them leaves :data:`COMFORT_LIMITS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.geometry import wrap_angle

COMFORT_LIMITS = {
    "longitudinal_acceleration": (-4.05, 2.40),  # [m/s2]
    "lateral_acceleration": (-4.89, 4.89),  # [m/s2]
    "jerk": (-8.37, 8.37),  # [m/s3]
    "yaw_rate": (-0.95, 0.95),  # [rad/s]
}


@dataclass(frozen=True)
class ComfortReport:
    """Attributes: jerk_rms [m/s³]; violation_frac: share of steps outside the limits."""

    jerk_rms: float
    violation_frac: float


def comfort(speed: np.ndarray, heading: np.ndarray, dt: float) -> ComfortReport:
    """Comfort of a trajectory with ``speed`` [K] m/s and ``heading`` [K] rad, K >= 3."""
    speed, heading = np.asarray(speed, float), np.asarray(heading, float)
    if len(speed) < 3 or speed.shape != heading.shape:
        raise ValueError(f"need >= 3 matching samples, got {speed.shape} and {heading.shape}")
    acc = np.diff(speed) / dt  # [K-1]
    jerk = np.diff(acc) / dt  # [K-2]
    yaw_rate = wrap_angle(np.diff(heading)) / dt  # [K-1]
    lat = speed[1:] * yaw_rate
    values = {
        "longitudinal_acceleration": acc[1:],
        "lateral_acceleration": lat[1:],
        "jerk": jerk,
        "yaw_rate": yaw_rate[1:],
    }
    bad = np.zeros(len(jerk), dtype=bool)
    for name, (lo, hi) in COMFORT_LIMITS.items():
        bad |= (values[name] < lo) | (values[name] > hi)
    return ComfortReport(
        jerk_rms=float(np.sqrt(np.mean(jerk**2))), violation_frac=float(bad.mean())
    )
