"""Path tracking: pure-pursuit steering through highway-env's kinematic bicycle."""

from __future__ import annotations

import numpy as np

from mp_planner.geometry import interpolate_polyline, project_to_polyline

LOOKAHEAD_TIME = 1.0
"""[s] the look-ahead time of every route follower (``idm``, the learned planner's steering,
the MPC's fallback): one controller, one setting."""
MIN_LOOKAHEAD = 6.0
"""[m] its shortest look-ahead, at a standstill."""


def pure_pursuit_steering(
    path: np.ndarray,
    xy: np.ndarray,
    heading: float,
    speed: float,
    length: float = 5.0,
    lookahead_time: float = LOOKAHEAD_TIME,
    min_lookahead: float = MIN_LOOKAHEAD,
) -> float:
    """Steering angle δ [rad] that turns the vehicle onto ``path`` (pure pursuit).

    The target point lies ``max(min_lookahead, lookahead_time · speed)`` metres along the path
    from the vehicle's projection; the arc through it has curvature κ = 2 sin α / d, and the
    bicycle ψ̇ = v sin β / (L/2), β = atan(½ tan δ) gives δ = atan(2 tan asin(κ L / 2)).

    Args:
        path: [P, 2] polyline, metres.
        xy: [2] vehicle centre, metres.
        heading: radians.
        speed: m/s.
        length: L, metres.
        lookahead_time: seconds.
        min_lookahead: metres.
    """
    lookahead = max(min_lookahead, lookahead_time * max(speed, 0.0))
    s0, _, _ = project_to_polyline(path, xy)
    target, _ = interpolate_polyline(path, float(s0) + lookahead)
    rel = target - xy
    x = np.cos(heading) * rel[0] + np.sin(heading) * rel[1]
    y = -np.sin(heading) * rel[0] + np.cos(heading) * rel[1]
    kappa = 2.0 * np.sin(np.arctan2(y, x)) / max(np.hypot(x, y), 1e-3)
    beta = np.arcsin(np.clip(kappa * length / 2.0, -0.99, 0.99))
    return float(np.arctan(2.0 * np.tan(beta)))
