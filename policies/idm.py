"""``idm``: the ego driven like highway-env's IDMVehicle, through continuous actions.

Longitudinal: the Intelligent Driver Model towards the route's reference speed (capped in
curves so that lateral acceleration stays under ``max_lateral_acc``). Unlike highway-env's
IDMVehicle, which only follows the vehicle ahead in its own lane, the leader set also holds
vehicles predicted (at constant velocity) to be at a crossing of the ego's path at the same
time as the ego (time windows with a margin): the ego waits for them at the route's yield line
(``yield_distance``, ``stop_margin`` before it; turning traffic cuts corners), or at the
crossing point on routes without one, and commits once its front is past the line.

Lateral: pure pursuit of the path (the route from the observation, or on multi-lane roads the
centerline of the target lane), converted to a steering angle through highway-env's kinematic
bicycle (β = atan(½ tan δ), ψ̇ = v sin β / (L/2)).

Lane changes (roads with ``allow_lane_changes``): MOBIL with highway-env's parameters
(politeness 0, incentive threshold 0.2 m/s², imposed braking at most 2 m/s², 1 s between
decisions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.geometry import (
    curvature_at,
    curve_speed,
    project_to_polyline,
    wrap_angle,
)
from mp_planner.observation import route_from_observation
from mp_planner.planning.tracking import LOOKAHEAD_TIME, MIN_LOOKAHEAD, pure_pursuit_steering
from mp_planner.types import NO_YIELD_LINE, POSITION, Dynamics, Feature, Lane, RoadMap
from policies.base import Observation, Policy, register_policy, required_dynamics

CROSSING_ALIGNMENT = 0.7  # cos of the heading difference below which a car crosses the path


@dataclass(frozen=True)
class IdmParams:
    """IDM, MOBIL and controller parameters (highway-env's IDMVehicle values where it has one)."""

    comfort_acc: float = 3.0  # [m/s2] a
    comfort_brake: float = 5.0  # [m/s2] b
    delta: float = 4.0  # velocity exponent
    time_headway: float = 1.5  # [s] T
    min_gap: float = 5.0  # [m] s0, bumper to bumper (highway-env: 10 m centre to centre)
    max_lateral_acc: float = 4.0  # [m/s2] for the curve speed cap
    lookahead_time: float = LOOKAHEAD_TIME  # [s] pure pursuit
    min_lookahead: float = MIN_LOOKAHEAD  # [m]
    corridor_half_width: float = 2.5  # [m] |lateral offset| that counts as on the path
    stop_margin: float = 3.0  # [m] bumper to yield line when waiting: turning cars cut corners
    path_range: float = 80.0  # [m] leaders are looked for this far ahead
    crossing_horizon: float = 4.5  # [s] constant-velocity look-ahead for crossing vehicles
    crossing_margin: float = 1.0  # [s] the ego must clear a crossing this much earlier
    crossing_clearance: float = 1.0  # [m] past the crossing car's extent to count as clear
    politeness: float = 0.0
    lane_change_threshold: float = 0.2  # [m/s2]
    max_imposed_brake: float = 2.0  # [m/s2]
    lane_change_delay: float = 1.0  # [s]


def idm_acceleration(
    p: IdmParams, speed: float, target_speed: float, gap: float | None, lead_speed: float
) -> float:
    """IDM acceleration [m/s2] for a follower at ``speed`` behind a leader ``gap`` m ahead
    (bumper to bumper) driving at ``lead_speed``; ``gap=None`` means a free road."""
    v0 = max(target_speed, 0.1)
    acc = p.comfort_acc * (1.0 - (max(speed, 0.0) / v0) ** p.delta)
    if gap is not None:
        dv = speed - lead_speed
        dynamic = speed * p.time_headway + speed * dv / (
            2.0 * np.sqrt(p.comfort_acc * p.comfort_brake)
        )
        desired = p.min_gap + max(0.0, dynamic)
        acc -= p.comfort_acc * (desired / max(gap, 0.1)) ** 2
    return float(acc)


def _travel_time(distance: float, speed: float, acc: float) -> float:
    """Seconds to cover ``distance`` m from ``speed`` m/s accelerating at ``acc`` m/s2."""
    v = max(speed, 0.0)
    return float((-v + np.sqrt(v * v + 2.0 * acc * max(distance, 0.0))) / acc)


@register_policy("idm")
class IdmPolicy(Policy):
    """IDM + MOBIL ego with crossing-traffic yielding, as continuous actions.

    Args:
        params: :class:`IdmParams`.
    """

    def __init__(self, params: IdmParams | None = None) -> None:
        self.p = params or IdmParams()
        self.road_map: RoadMap | None = None
        self.dynamics: Dynamics | None = None
        self.target_lane: Lane | None = None
        self._since_change = 0.0

    def reset(self, observation: Observation, road_map: RoadMap) -> None:
        self.dynamics = required_dynamics(road_map, "idm")
        self.road_map = road_map
        self._since_change = self.p.lane_change_delay
        self.target_lane = None
        if road_map.allow_lane_changes:
            ego = observation["ego"]
            self.target_lane = road_map.closest_lane(ego[POSITION], float(ego[Feature.HEADING]))

    # -- helpers ---------------------------------------------------------------------------

    @staticmethod
    def _others(
        observation: Observation,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Current (xy [M, 2], heading [M], speed [M], length [M]) of the other valid agents."""
        valid = observation["agents_valid"][1:, -1].astype(bool)
        cur = observation["agents"][1:, -1][valid].astype(float)
        return (
            cur[:, POSITION],
            cur[:, Feature.HEADING],
            cur[:, Feature.SPEED],
            cur[:, Feature.LENGTH],
        )

    def _leader(
        self,
        path: np.ndarray,
        ego: np.ndarray,
        others,
        *,
        with_crossing: bool,
        yield_distance: float = NO_YIELD_LINE,
    ) -> tuple[float | None, float]:
        """(gap [m], leader speed [m/s]) of the nearest leader on ``path``; gap None if free.

        With ``with_crossing``, vehicles predicted to cross the path ahead count as stopped
        leaders: at the yield line ``yield_distance`` metres ahead while the ego has not
        reached it, at the crossing point where the route has no yield line, and not at all
        once the ego's front is past the line (stopping inside a junction, where highway-env's
        traffic does not see the ego, is worse than clearing it).
        """
        p = self.p
        xy, heading, speed, length = others
        s_e, _, _ = project_to_polyline(path, ego[POSITION])
        s_e = float(s_e)
        half_ego = float(ego[Feature.LENGTH]) / 2
        best_gap, best_speed = None, 0.0
        if len(xy) == 0:
            return best_gap, best_speed
        has_line = yield_distance < NO_YIELD_LINE
        before_line = has_line and yield_distance > half_ego
        # IDM keeps min_gap to a stopped leader: offset it so the bumper stops at the line
        line_gap = yield_distance - half_ego - p.stop_margin + p.min_gap

        def consider(gap: float, lead_speed: float) -> None:
            nonlocal best_gap, best_speed
            if best_gap is None or gap < best_gap:
                best_gap, best_speed = gap, lead_speed

        s, d, path_heading = project_to_polyline(path, xy)
        ahead = (s > s_e) & (s - s_e < p.path_range) & (np.abs(d) < p.corridor_half_width)
        for i in np.flatnonzero(ahead):
            gap = float(s[i] - s_e - length[i] / 2 - half_ego)
            alignment = float(np.cos(wrap_angle(heading[i] - path_heading[i])))
            if with_crossing and before_line and alignment < CROSSING_ALIGNMENT:
                gap = min(gap, line_gap)  # a crossing car on the path: wait at the line
            consider(gap, max(speed[i] * alignment, 0.0))
        if not with_crossing or (has_line and not before_line):
            return best_gap, best_speed
        dt = self.dynamics.dt
        taus = np.arange(1, round(p.crossing_horizon / dt) + 1) * dt
        for i in np.flatnonzero(~ahead & (np.abs(d) >= p.corridor_half_width)):
            vel = speed[i] * np.array([np.cos(heading[i]), np.sin(heading[i])])
            future = xy[i][None] + taus[:, None] * vel[None]
            fs, fd, _ = project_to_polyline(path, future)
            inside = (np.abs(fd) < p.corridor_half_width) & (fs > s_e) & (fs - s_e < p.path_range)
            if not inside.any():
                continue
            k_in = int(np.argmax(inside))
            leaving = np.flatnonzero(~inside[k_in:])
            s_c, t_in = float(fs[k_in]), float(taus[k_in])
            t_out = float(taus[k_in + leaving[0]]) if len(leaving) else np.inf
            reach = s_c - s_e - half_ego - length[i] / 2 - p.corridor_half_width
            ego_in = _travel_time(reach, float(ego[Feature.SPEED]), p.comfort_acc)
            ego_out = _travel_time(
                s_c - s_e + half_ego + length[i] / 2 + p.crossing_clearance,
                float(ego[Feature.SPEED]),
                p.comfort_acc,
            )
            if ego_out < t_in - p.crossing_margin or t_out < ego_in - p.crossing_margin:
                continue  # one of the two is through the crossing before the other arrives
            gap = s_c - s_e - length[i] / 2 - half_ego
            consider(min(gap, line_gap) if before_line else gap, 0.0)
        return best_gap, best_speed

    def _target_speed(self, path: np.ndarray, ego: np.ndarray, reference: float) -> float:
        s_e, _, _ = project_to_polyline(path, ego[POSITION])
        k_max = float(curvature_at(path, float(s_e) + np.arange(0.0, 30.0, 5.0)).max())
        if k_max < 1e-4:
            return reference
        return min(reference, float(curve_speed(k_max, self.p.max_lateral_acc)))

    def _steering(self, path: np.ndarray, ego: np.ndarray) -> float:
        return pure_pursuit_steering(
            path,
            ego[POSITION],
            float(ego[Feature.HEADING]),
            float(ego[Feature.SPEED]),
            length=float(ego[Feature.LENGTH]),
            lookahead_time=self.p.lookahead_time,
            min_lookahead=self.p.min_lookahead,
        )

    def _lane_path(self, lane: Lane) -> np.ndarray:
        return self.road_map.lane_sequence(lane.key, self.p.path_range + 100.0)

    def _mobil(self, ego: np.ndarray, others, current_acc: float, reference: float) -> None:
        p = self.p
        current = self.target_lane
        _s_cur, d_cur, _ = project_to_polyline(current.centerline, ego[POSITION])
        if self._since_change < p.lane_change_delay or abs(float(d_cur)) > 0.5:
            return
        xy, _heading, speed, length = others
        best_gain, best_lane = p.lane_change_threshold, None
        for lane in self.road_map.side_lanes(current.key):
            if lane.forbidden or abs(lane.key[2] - current.key[2]) != 1:
                continue
            path = self._lane_path(lane)
            gap, lead_speed = self._leader(path, ego, others, with_crossing=False)
            new_acc = idm_acceleration(p, float(ego[Feature.SPEED]), reference, gap, lead_speed)
            # the new follower: nearest car behind the ego in the candidate lane
            if len(xy):
                s, d, _ = project_to_polyline(path, xy)
                s_e, _, _ = project_to_polyline(path, ego[POSITION])
                behind = (s <= s_e) & (np.abs(d) < p.corridor_half_width)
                if behind.any():
                    j = np.flatnonzero(behind)[np.argmax(s[behind])]
                    f_gap = float(s_e - s[j] - (length[j] + ego[Feature.LENGTH]) / 2)
                    if f_gap <= 0.0:
                        continue
                    f_speed = float(speed[j])
                    f_acc = idm_acceleration(
                        p, f_speed, max(f_speed, 1.0), f_gap, float(ego[Feature.SPEED])
                    )
                    if f_acc < -p.max_imposed_brake:
                        continue
            if gap is not None and gap <= 0.0:
                continue
            gain = new_acc - current_acc
            if gain > best_gain:
                best_gain, best_lane = gain, lane
        if best_lane is not None:
            self.target_lane = best_lane
            self._since_change = 0.0

    # -- Policy API ------------------------------------------------------------------------

    def act(self, observation: Observation) -> np.ndarray:
        if self.road_map is None:
            raise RuntimeError("IdmPolicy.act called before reset()")
        ego = observation["ego"].astype(float)
        others = self._others(observation)
        reference = float(observation["route"][0, 2])
        self._since_change += self.dynamics.dt
        if self.target_lane is not None:
            lane_now = self.road_map.closest_lane(
                ego[POSITION],
                float(ego[Feature.HEADING]),
                [self.target_lane, *self.road_map.next_lanes(self.target_lane.key)],
            )
            self.target_lane = lane_now
            path = self._lane_path(self.target_lane)
            gap, lead = self._leader(path, ego, others, with_crossing=False)
            acc = idm_acceleration(self.p, float(ego[Feature.SPEED]), reference, gap, lead)
            self._mobil(ego, others, acc, reference)
            path = self._lane_path(self.target_lane)
        else:
            path = route_from_observation(observation).points
        target = self._target_speed(path, ego, reference)
        gap, lead = self._leader(
            path,
            ego,
            others,
            with_crossing=not self.road_map.allow_lane_changes,
            yield_distance=float(observation["yield_distance"][0]),
        )
        acc = idm_acceleration(self.p, float(ego[Feature.SPEED]), target, gap, lead)
        # when changing lanes, also keep behind the leader of the lane being left
        if self.target_lane is not None:
            old = self.road_map.closest_lane(ego[POSITION], float(ego[Feature.HEADING]))
            if old.key != self.target_lane.key:
                g2, l2 = self._leader(self._lane_path(old), ego, others, with_crossing=False)
                acc = min(acc, idm_acceleration(self.p, float(ego[Feature.SPEED]), target, g2, l2))
        acc = max(acc, -float(ego[Feature.SPEED]) / self.dynamics.dt)  # never brake into reverse
        steer = self._steering(path, ego)
        return self.dynamics.normalized(acc, steer)
