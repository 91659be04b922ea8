"""The learned planner's input: a :class:`envs.DrivingEnv` observation as one normalized vector.

What the environment already gives, in the ego's frame (x forward, y left) and scaled so that
every entry is of order one:

- the ego: speed / :data:`SPEED_SCALE`, the route's reference speed / :data:`SPEED_SCALE`;
- the route ahead: every :data:`ROUTE_STRIDE`-th of the observation's route points, (x, y) /
  :data:`DISTANCE_SCALE` — the path and its curvature;
- the yield line: distance along the route / :data:`DISTANCE_SCALE`, clipped to
  [−1, :data:`YIELD_CLIP`], and 1 where the route has one (0: none, distance 0);
- the :data:`NEAREST` nearest other agents (nearest first): present (1 / 0), (x, y) /
  :data:`DISTANCE_SCALE`, velocity (vx, vy) / :data:`SPEED_SCALE`, heading relative to the
  ego (cos, sin), length / 5 m; absent slots are zero.

With ``kind="crossing"`` the vector goes on with the crossing as the deciding planner sees
it (:func:`crossing_grid`): the s–t occupancy of the ego's route
(:mod:`mp_planner.planning.occupancy`) under constant velocity over :data:`CROSSING_STEPS`
steps, as a grid of :data:`CROSSING_S_BINS` arc-length bins ahead × :data:`CROSSING_T_BINS`
time bins, 1 where some car's box overlaps the ego's box on the route there and then.
Positions and velocities of the eight nearest cars give a left turn's 4–5 s of clear crossing
lanes only through arrival times that an MLP must learn to compute; the grid gives them
(``docs/learned_planner.md``).

Shapes: :class:`ObservationEncoder` maps an episode's observations to [:func:`feature_count`]
float32 (:func:`observation_vector`: the [:data:`FEATURES`] of ``"nearest"``).
"""

from __future__ import annotations

import numpy as np

from mp_planner.geometry import to_agent_frame
from mp_planner.prediction import Prediction
from mp_planner.types import NO_YIELD_LINE, POSITION, Feature, RoadMap, Scene

OBSERVATIONS = ("nearest", "crossing")
"""The observation kinds (module docstring)."""

SPEED_SCALE = 20.0
"""[m/s] speeds are divided by this."""
DISTANCE_SCALE = 50.0
"""[m] positions and distances are divided by this."""
NEAREST = 8
"""Other agents the vector holds, nearest first."""
ROUTE_STRIDE = 2
"""Every ROUTE_STRIDE-th route point is kept (10 m apart at the env's 5-m spacing)."""
ROUTE_POINTS = 10
"""Route points kept (100 m ahead at the env's spacing)."""
YIELD_CLIP = 2.0
"""The yield distance's upper clip, in units of :data:`DISTANCE_SCALE` (100 m)."""
AGENT_COLUMNS = 8
"""present, x, y, vx, vy, cos Δψ, sin Δψ, length."""
FEATURES = 2 + 2 * ROUTE_POINTS + 2 + NEAREST * AGENT_COLUMNS
"""Length of the ``"nearest"`` vector."""
CROSSING_STEPS = 30
"""Steps of the crossing's look-ahead (6 s at the env's 0.2-s step)."""
CROSSING_STEPS_PER_BIN = 3
"""Steps a time bin of the grid spans (0.6 s)."""
CROSSING_T_BINS = CROSSING_STEPS // CROSSING_STEPS_PER_BIN
CROSSING_S_EDGES = np.arange(-5.0, 56.0, 5.0)
"""[m] edges of the grid's arc-length bins, ego-centre positions from the ego's present one."""
CROSSING_S_BINS = len(CROSSING_S_EDGES) - 1
CROSSING_RADIUS = 100.0
"""[m] cars farther from the ego than this are left out of the grid."""


def feature_count(kind: str) -> int:
    """Length of the vector of observation ``kind``; ValueError naming the known kinds."""
    if kind not in OBSERVATIONS:
        raise ValueError(f"unknown observation {kind!r}; choose one of {', '.join(OBSERVATIONS)}")
    return FEATURES + (CROSSING_S_BINS * CROSSING_T_BINS if kind == "crossing" else 0)


class ObservationEncoder:
    """Maps an episode's DrivingEnv observations to vectors of observation ``kind``
    (:data:`OBSERVATIONS`): :meth:`reset` at the episode's first, then call it on each;
    ``"crossing"`` holds the predictor its grid projects the cars with (constant velocity,
    Σ = 0; a predictor may keep state over the episode, which :meth:`reset` starts)."""

    def __init__(self, kind: str = "nearest") -> None:
        feature_count(kind)  # ValueError naming the kinds
        self.kind = kind
        self.road_map: RoadMap | None = None
        self.predictor = None
        if kind == "crossing":
            from mp_planner.predictors.constant_velocity import ConstantVelocityPredictor

            self.predictor = ConstantVelocityPredictor(CROSSING_STEPS, sigma_scale=0.0)

    def reset(self, observation: dict[str, np.ndarray], road_map: RoadMap) -> None:
        """Starts an episode at its first ``observation`` on ``road_map`` (its dynamics give
        the step)."""
        self.road_map = road_map
        if self.predictor is not None:
            self.predictor.reset(self._scene(observation))

    def __call__(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """[:func:`feature_count`] float32 (module docstring)."""
        nearest = observation_vector(observation)
        if self.predictor is None:
            return nearest
        return np.concatenate([nearest, self.grid(observation).ravel()])

    def grid(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """The crossing grid of ``observation`` (:func:`crossing_grid`)."""
        if self.road_map is None:
            raise RuntimeError("ObservationEncoder called before reset()")
        scene = self._scene(observation)
        prediction = self.predictor.predict(scene)
        return crossing_grid(scene, prediction, self.road_map.dynamics.max_acceleration)

    def _scene(self, observation):
        from mp_planner.observation import scene_from_observation

        return scene_from_observation(observation, self.road_map)


def crossing_grid(scene: Scene, prediction: Prediction, max_acceleration: float) -> np.ndarray:
    """[:data:`CROSSING_S_BINS`, :data:`CROSSING_T_BINS`] float32: the probability that some
    car occupies the ego's route (:func:`~mp_planner.planning.occupancy.route_occupancy`: the
    boxes of the modes' means, no Σ) at ego-centre arc lengths within the arc-length bin
    (:data:`CROSSING_S_EDGES`, from the ego's present position) at some step of the time bin:
    1 − Π_a (1 − p_a), p_a the probability of car a's modes that do (1 or 0 under constant
    velocity). ``max_acceleration``: the ego's, m/s² (how far its reach goes)."""
    from mp_planner.planning.occupancy import route_occupancy

    grid = np.zeros((CROSSING_S_BINS, CROSSING_T_BINS), np.float32)
    if not prediction.num_agents:
        return grid
    s0 = float(scene.route.project(scene.current_xy[scene.ego_index])[0])
    occupancy = route_occupancy(
        scene,
        prediction,
        scene.route,
        s0,
        epsilon_mode=0.5,  # the mean's box
        steps=CROSSING_STEPS,
        agent_radius=CROSSING_RADIUS,
        max_acceleration=max_acceleration,
    )
    if not occupancy.num_regions:
        return grid
    shape = (occupancy.num_regions, CROSSING_T_BINS, CROSSING_STEPS_PER_BIN)
    seen = np.isfinite(occupancy.s_in).reshape(shape)
    low = np.where(seen, occupancy.s_in.reshape(shape), np.inf).min(axis=2)  # [M, T_bins]
    high = np.where(seen, occupancy.s_out.reshape(shape), -np.inf).max(axis=2)
    edges = CROSSING_S_EDGES
    overlap = (low[:, None, :] < edges[1:, None]) & (high[:, None, :] > edges[:-1, None])
    free = np.ones_like(grid, dtype=np.float64)
    for agent in np.unique(occupancy.agent):
        mine = occupancy.agent == agent
        p = np.einsum("m,mst->st", occupancy.prob[mine], overlap[mine].astype(np.float64))
        free *= 1.0 - np.minimum(p, 1.0)
    grid[:] = 1.0 - free
    return grid


def observation_vector(observation: dict[str, np.ndarray]) -> np.ndarray:
    """[:data:`FEATURES`] float32, the ``"nearest"`` vector: the ego, the route, the yield
    line, the nearest agents (module docstring)."""
    ego = observation["ego"].astype(np.float64)
    origin, heading = ego[POSITION], float(ego[Feature.HEADING])
    route = observation["route"].astype(np.float64)
    points = route[::ROUTE_STRIDE][:ROUTE_POINTS, :2]
    if len(points) < ROUTE_POINTS:  # a short observation route: repeat its last point
        points = np.concatenate([points, np.repeat(points[-1:], ROUTE_POINTS - len(points), 0)])
    yield_distance = float(observation["yield_distance"][0])
    has_line = yield_distance < NO_YIELD_LINE
    head = [
        ego[Feature.SPEED] / SPEED_SCALE,
        route[0, 2] / SPEED_SCALE,
        *(to_agent_frame(points, origin, np.asarray(heading)) / DISTANCE_SCALE).ravel(),
        float(np.clip(yield_distance / DISTANCE_SCALE, -1.0, YIELD_CLIP)) if has_line else 0.0,
        float(has_line),
    ]
    agents = np.zeros((NEAREST, AGENT_COLUMNS))
    valid = observation["agents_valid"][1:, -1].astype(bool)
    now = observation["agents"][1:, -1][valid].astype(np.float64)
    if len(now):
        rel = to_agent_frame(now[:, POSITION], origin, np.asarray(heading))
        order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[:NEAREST]
        dpsi = now[order, Feature.HEADING] - heading
        speed = now[order, Feature.SPEED]
        n = len(order)
        agents[:n, 0] = 1.0
        agents[:n, 1:3] = rel[order] / DISTANCE_SCALE
        agents[:n, 3] = speed * np.cos(dpsi) / SPEED_SCALE
        agents[:n, 4] = speed * np.sin(dpsi) / SPEED_SCALE
        agents[:n, 5] = np.cos(dpsi)
        agents[:n, 6] = np.sin(dpsi)
        agents[:n, 7] = now[order, Feature.LENGTH] / 5.0
    return np.concatenate([np.asarray(head), agents.ravel()]).astype(np.float32)
