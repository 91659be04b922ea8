"""The ego's route as a path–speed problem: the s–t occupancy of the scene.

Each kept mode k of each agent occupies, at each step t, the set of ego-centre arc lengths s
along the route at which the ego's box (at the route's pose at s, its own length and width)
overlaps the mode's box (the agent's length and width at the mode's mean, heading along the
mean's motion, the present heading while it stands). :func:`route_occupancy` returns the hull
[s_in, s_out] of that set per step as an :class:`Occupancy` (M regions × T steps).

Exact, not Frenet boxes. Along one segment of the route's polyline the ego translates at a
fixed heading, so each of the four separating axes of the two boxes bounds its position to an
interval: the overlap set is exact for the polyline pose (interpolate_polyline's), where the
Frenet-box approximation (the box's extents along and across the route at its projection)
measured up to 1.9 m off on the intersection's left turn (radius 12 m) as a crossing car
enters or leaves the lane, and 5 m for boxes nearly parallel to the route there. The Σ
tightening widens the ego's box by z σ_s along it and z σ_d across, z = Φ⁻¹(1 − ε_mode), σ_s
and σ_d Σ's standard deviations along the route's tangent and normal at the mean's
projection: on a straight route exactly the tightened interval s_a ± (ℓ + L_e/2 + z σ_s),
overlapping while |d_a| ≤ w + W_e/2 + z σ_d. A 2 m grid of the route's (s, d), cached per
route (:mod:`.route_grid`), finds the boxes within reach and the segments to test.

Continuation. Past the prediction's last step T_p a mode goes on at its last velocity
v = (μ_{T_p} − μ_{T_p−1}) / dt in a straight line with Σ(τ) = Σ_{T_p} + (σ_v τ)² I, τ the time
past T_p and σ_v = ``continuation_sigma`` (m/s): a velocity error of σ_v per axis.

Against the route. A step at which a mode drives against the route (|heading − route
heading| ≥ π − ``crossing_angle``) occupies nothing: no speed passes or yields a car coming
the other way (its box reaches the corridor only through Σ across the lane, or head-on, which
no speed profile avoids); the QP's lane rows keep the ego on its side. Measured: at the
intersection an oncoming car on the exit lane beside the ego's approach, its Σ across the lane
tightened at ε/2, covered the standing ego at 4 s, and every profile was infeasible (seed
20000, step 75, 94f078f).

Reach. Arc lengths count only within [−L_e/2 − L_a, s_reach] of the ego's present s0, s_reach =
v0 τ_T + a_max τ_T² / 2 (τ_T = steps · dt) the most the ego can travel in the steps; a region
that overlaps at no step is left out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from mp_planner.geometry import interpolate_polyline, wrap_angle
from mp_planner.planning.chance import normal_quantile, tightening
from mp_planner.planning.footprint import agent_boxes
from mp_planner.planning.route_grid import GRID_PAD, GRID_SPACING, route_grid
from mp_planner.prediction import Prediction
from mp_planner.types import ArrayRecord, Route, Scene

_CORNERS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])  # in box order


@dataclass(frozen=True, eq=False)
class Occupancy(ArrayRecord):
    """The s–t occupancy of the ego's route by the kept modes of the agents (M regions, T steps).

    Attributes:
        dt: s between steps; step t (0-based) is time (t + 1) * dt from now.
        s_in, s_out: [M, T] m, ego-centre arc lengths relative to the ego's present s0: the
            ego's box (route pose, its own size) overlaps mode m's Σ-tightened box at step t
            for centre positions in [s_in, s_out]; NaN where it does not overlap at that step.
        agent: [M] int, row of the agent in the Prediction.
        track: [M] int64 track id.
        mode: [M] int, mode index k.
        prob: [M] mode probability π_k.
        crossing: [M] bool, the region is a crossing (the mode's heading differs from the
            route's by more than ``crossing_angle`` on average over its overlapping steps:
            it crosses or joins the route from the side) rather than a car driving along the
            route (a leader); steps against the route occupy nothing (module docstring).
        zone_in, zone_out: [M] m, for a crossing the smallest s_in and the largest s_out over
            its steps at a crossing heading (the conflict zone along the route: not where the
            mode, having joined the route, drives along it); NaN otherwise.
    """

    dt: float
    s_in: np.ndarray
    s_out: np.ndarray
    agent: np.ndarray
    track: np.ndarray
    mode: np.ndarray
    prob: np.ndarray
    crossing: np.ndarray
    zone_in: np.ndarray
    zone_out: np.ndarray

    @property
    def num_regions(self) -> int:
        return len(self.agent)

    @property
    def steps(self) -> int:
        return self.s_in.shape[1]


def _overlap(grid, p, c, s, half, ego, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """Hull [lo, hi] [C] of the ego-centre arc lengths within [lo, hi] at which the ego's box
    (half extents ``ego`` [C, 2], at the route's pose) overlaps each agent box (centre p
    [C, 2], heading cosine and sine c, s [C], half extents ``half`` [C, 2]), exactly: along a
    segment of the route's polyline the ego translates at a fixed heading, so each of the four
    separating axes gives an interval of its position. (inf, −inf) where they never overlap."""
    cum = grid.start + grid.cum
    first = np.clip(np.searchsorted(cum, lo, side="right") - 1, 0, len(cum) - 2)
    last = np.clip(np.searchsorted(cum, hi, side="left") - 1, 0, len(cum) - 2)
    last = np.where(lo <= hi, last, first - 1)  # no segment
    seg = np.diff(grid.points, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    unit = seg / length[:, None]
    return _overlap_hull(grid.points, unit, length, cum, p, c, s, half, ego, first, last)


@njit(cache=True, error_model="numpy")
def _overlap_hull(points, unit, length, cum, p, c, s, half, ego, first, last):
    """:func:`_overlap`'s pairs of (box, segment j in first..last): per box the least and the
    most arc length at which the ego's box on segment j overlaps it. The float operations are
    those of the vectorized form it replaced, in the same order (the same hull to the bit)."""
    count = p.shape[0]
    q_lo, q_hi = np.full(count, np.inf), np.full(count, -np.inf)
    for b in range(count):
        ca, sa, la, wa, le, we = c[b], s[b], half[b, 0], half[b, 1], ego[b, 0], ego[b, 1]
        for j in range(first[b], last[b] + 1):
            ux, uy = unit[j, 0], unit[j, 1]
            rx, ry = points[j, 0] - p[b, 0], points[j, 1] - p[b, 1]
            cos, sin = abs(ca * ux + sa * uy), abs(sa * ux - ca * uy)  # relative heading
            r = ux * rx + uy * ry
            reach = le + la * cos + wa * sin
            start, end = max(-reach - r, 0.0), min(reach - r, length[j])
            ok = abs(uy * rx - ux * ry) <= we + la * sin + wa * cos  # across the segment
            # the agent's own axes: off + σ · along within ± rad
            for axis in range(2):
                if axis == 0:
                    along, off = ca * ux + sa * uy, ca * rx + sa * ry
                    rad = la + le * cos + we * sin
                else:
                    along, off = ca * uy - sa * ux, ca * ry - sa * rx
                    rad = wa + le * sin + we * cos
                if abs(along) > 1e-9:
                    mid, width = -off / along, rad / abs(along)
                    start, end = max(start, mid - width), min(end, mid + width)
                else:
                    ok = ok and abs(off) <= rad
            if ok and start <= end:
                q_lo[b] = min(q_lo[b], cum[j] + start)
                q_hi[b] = max(q_hi[b], cum[j] + end)
    return q_lo, q_hi


def _empty(dt: float, steps: int) -> Occupancy:
    """The occupancy without a region."""
    none, ints, never = np.empty((0, steps)), np.empty(0, dtype=int), np.empty(0, dtype=bool)
    return Occupancy(dt, none, none, ints, ints.astype(np.int64), ints, none[:, 0], never,
                     none[:, 0], none[:, 0])  # fmt: skip


def route_occupancy(
    scene: Scene,
    prediction: Prediction,
    route: Route,
    s0: float,
    *,
    epsilon_mode: float | np.ndarray,
    steps: int,
    agent_radius: float = 50.0,
    lateral_reach: float | None = None,
    standing_speed: float = 1.0,
    follower_distance: float = 3.0,
    max_acceleration: float = 2.3,
    continuation_sigma: float = 1.0,
    crossing_angle: float = np.pi / 6,
    sigma_steps: int | None = None,
) -> Occupancy:
    """The s–t occupancy of ``route`` over ``steps`` steps (module docstring).

    Args:
        scene: gives the agents' sizes and present headings by track id (5 × 2 m, heading 0
            for a track it lacks), and the ego's pose, size and speed.
        prediction: the agents' mixture; the ego's own track, if present, is skipped.
        route: the ego's route; s0: the ego's present arc length on it, m.
        epsilon_mode: per-mode risk ε > 0, one for all or [A, K] by the Prediction's agent
            and mode (:func:`~.chance.allocate_risk`'s): boxes grow by Φ⁻¹(1 − ε) σ; from
            ε = 0.5 on (a dropped mode's 1.0 too) the mean's box alone.
        steps: T, steps from now (beyond the prediction's horizon: continued).
        agent_radius: m, agents whose every mode's first step is farther from the ego are left
            out.
        lateral_reach: m, half width of the ego's corridor across the route (None: the ego's
            half width).
        standing_speed: m/s, a mode slower than this over a step keeps the present heading.
        follower_distance: m, agents whose every mode starts this far behind the ego (along
            its heading) and in line with it (lateral offset within the two half widths) and
            that drive its way are left out: it cannot avoid them (one beside it can cut in).
        max_acceleration: m/s², the ego's, for s_reach.
        continuation_sigma: σ_v, m/s, Σ's growth past the prediction's horizon.
        crossing_angle: rad, the mean |heading − route heading| above which a region crosses.
        sigma_steps: Σ held at this step's value after it (None: Σ as predicted).
    """
    ego, dt = scene.ego_index, prediction.dt
    half_e = np.array([scene.length[ego], scene.width[ego]]) / 2.0
    band_e = half_e[1] if lateral_reach is None else float(lateral_reach)
    ego_xy, ego_heading = scene.current_xy[ego], scene.heading[ego, -1]
    s_reach = scene.speed[ego, -1] * steps * dt + 0.5 * max_acceleration * (steps * dt) ** 2
    risk = np.minimum(np.broadcast_to(epsilon_mode, prediction.probs.shape), 0.5)  # [A, K]
    none = _empty(dt, steps)

    # agents kept: near, not the ego, not a follower in line behind it driving its way
    rows, half_a, now = agent_boxes(scene, prediction.track_ids)  # [A], [A, 2], [A]
    known = rows >= 0
    means = prediction.means
    forward = np.array([np.cos(ego_heading), np.sin(ego_heading)])
    rel = means[:, :, 0] - ego_xy
    near = np.linalg.norm(rel, axis=-1).min(axis=1) <= agent_radius
    behind = (rel @ forward < -follower_distance).all(axis=1)
    beside = np.abs(rel @ [-forward[1], forward[0]]) > (half_e[1] + half_a[:, 1])[:, None]
    behind &= ~beside.any(axis=1)
    motion = means[:, :, min(1, prediction.horizon - 1)] - means[:, :, 0]
    same_way = np.einsum("ak,akd->ad", prediction.probs, motion) @ forward > 0.0
    keep = near & ~(behind & same_way) & (prediction.track_ids != scene.track_ids[ego])
    index = np.flatnonzero(keep)
    if len(index) == 0:
        return none
    rows, known, half_a, now = rows[index], known[index], half_a[index], now[index]
    z = normal_quantile(1.0 - risk[index])[:, :, None]  # [A', K, 1]

    # the means and Σ over the steps, continued past the horizon
    mu, cov = means[index], prediction.covariances[index]
    t_p = prediction.horizon
    if steps > t_p:
        start = np.where(known[:, None], scene.current_xy[rows], mu[:, 0, 0])  # [A', 2]
        last = mu[:, :, -2] if t_p > 1 else start[:, None]
        tau = dt * np.arange(1, steps - t_p + 1)  # [E]
        v = (mu[:, :, -1] - last) / dt  # [A', K, 2]
        mu = np.concatenate([mu, mu[:, :, -1:] + v[:, :, None] * tau[:, None]], axis=2)
        grow = (continuation_sigma * tau) ** 2
        cov = np.concatenate([cov, cov[:, :, -1:] + grow[:, None, None] * np.eye(2)], axis=2)
    mu, cov = mu[:, :, :steps], cov[:, :, :steps]
    if sigma_steps is not None and sigma_steps < steps:
        cov = cov.copy()
        cov[:, :, sigma_steps:] = cov[:, :, sigma_steps - 1 : sigma_steps]
    step = np.diff(mu, axis=2, prepend=mu[:, :, :1])
    if steps > 1:
        step[:, :, 0] = step[:, :, 1]
    heading = np.arctan2(step[..., 1], step[..., 0])
    moving = np.hypot(step[..., 0], step[..., 1]) > standing_speed * dt
    heading = np.where(moving, heading, now[:, None, None])  # [A', K, T]

    # candidates: the nearest grid vertex is within any box's reach of the ego's corridor
    reach_a = np.hypot(*half_a.T)[:, None, None]  # [A', 1, 1]
    spread = z * np.sqrt(np.maximum(cov[..., 0, 0] + cov[..., 1, 1], 0.0))
    reach = reach_a + np.hypot(half_e[0], band_e) + spread + GRID_SPACING
    back = half_e[0] + 2.0 * half_a[:, 0].max()
    grid = route_grid(route, s0 - back - GRID_PAD, s0 + s_reach + GRID_PAD)
    s_near, d_near = grid.nearest(mu)
    ahead = s_near - s0
    cand = (d_near <= reach) & (ahead >= -back - reach) & (ahead <= s_reach + reach)
    cand |= np.isinf(d_near) & (reach > GRID_PAD)  # off the grid but reaching far: exact
    flat = np.flatnonzero(cand)
    if len(flat) == 0:
        return none
    a, k, t = np.unravel_index(flat, cand.shape)
    p, psi, sig, half = mu[a, k, t], heading[a, k, t], cov[a, k, t], half_a[a]
    eps = risk[index[a], k]

    # the ego-centre arc lengths each box can overlap: its corners' span ± the ego's reach
    c, s = np.cos(psi), np.sin(psi)
    lx, ly = _CORNERS[:, 0] * half[:, :1], _CORNERS[:, 1] * half[:, 1:]  # [C, 4]
    corners = np.stack([p[:, :1] + c[:, None] * lx - s[:, None] * ly,
                        p[:, 1:] + s[:, None] * lx + c[:, None] * ly], axis=-1)  # fmt: skip
    cs, s_a = grid.arc(corners), grid.arc(p)  # [C, 4], [C]
    _, h_a = interpolate_polyline(grid.points, s_a - grid.start, grid.cum)
    tangent = np.stack([np.cos(h_a), np.sin(h_a)], axis=-1)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=-1)
    ego = np.column_stack(
        [half_e[0] + tightening(eps, tangent, sig),
         band_e + tightening(eps, normal, sig)]
    )  # fmt: skip
    floor = -half_e[0] - 2.0 * half[:, 0]
    reach_e = 1.5 * np.hypot(*ego.T) + 1.0  # arc length within the ego's reach, curves too
    lo = np.maximum(cs.min(axis=1) - reach_e, s0 + floor)
    hi = np.minimum(cs.max(axis=1) + reach_e, s0 + s_reach)
    q_lo, q_hi = _overlap(grid, p, c, s, half, ego, lo, hi)
    s_in, s_out = np.maximum(q_lo - s0, floor), np.minimum(q_hi - s0, s_reach)
    phi = np.abs(wrap_angle(psi - h_a))  # [C] the box's heading against the route's
    hit = (s_in <= s_out) & (phi < np.pi - crossing_angle)  # against the route: no decision

    # regions: (agent, mode) pairs with at least one overlapping step
    shape = (len(index) * mu.shape[1], steps)
    region = (a * mu.shape[1] + k)[hit]
    s_in_all, s_out_all = np.full(shape, np.nan), np.full(shape, np.nan)
    s_in_all[region, t[hit]], s_out_all[region, t[hit]] = s_in[hit], s_out[hit]
    phi = phi[hit]
    counts = np.bincount(region, minlength=shape[0])
    used = np.flatnonzero(counts)
    mean_phi = np.bincount(region, weights=phi, minlength=shape[0])[used] / counts[used]
    crossing = mean_phi > crossing_angle
    s_in_m, s_out_m = s_in_all[used], s_out_all[used]
    ra, rk = np.divmod(used, mu.shape[1])
    # the zone is where the mode's path crosses the route: its steps at a crossing heading
    # only, not those after it has joined the route and drives along it (a leader then)
    across = np.zeros(shape, dtype=bool)
    across[region, t[hit]] = phi > crossing_angle
    across = across[used]
    first = np.min(np.where(across, s_in_m, np.inf), axis=1)
    last = np.max(np.where(across, s_out_m, -np.inf), axis=1)
    zone_in = np.where(crossing & np.isfinite(first), first, np.nan)
    zone_out = np.where(crossing & np.isfinite(last), last, np.nan)
    return Occupancy(
        dt=dt,
        s_in=s_in_m,
        s_out=s_out_m,
        agent=index[ra],
        track=prediction.track_ids[index[ra]].astype(np.int64),
        mode=rk,
        prob=prediction.probs[index[ra], rk],
        crossing=crossing,
        zone_in=zone_in,
        zone_out=zone_out,
    )
