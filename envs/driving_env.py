"""``DrivingEnv``: a gymnasium environment over one highway-env scenario.

Observation (fixed-size arrays, world frame, see :mod:`mp_planner.types`):

- ``agents`` [N_max, H+1, 6] float32: :data:`~mp_planner.types.AGENT_FEATURES` per agent and
  step, oldest step first; slot 0 is the ego; the others are the N_max - 1 vehicles nearest
  to the ego, ordered by track id; unused slots and steps before a track appeared are zero.
- ``agents_valid`` [N_max, H+1] int8 (0/1).
- ``track_ids`` [N_max] int64, -1 for unused slots.
- ``ego`` [6] float32: the ego's current features.
- ``route`` [R, 3] float32: :data:`~mp_planner.types.ROUTE_FEATURES` at R points ahead of
  the ego along its route, ``route_spacing`` metres apart.
- ``yield_distance`` [1] float32: metres along the route from the ego to the yield line
  (negative once past it; :data:`~mp_planner.types.NO_YIELD_LINE` where the route has none).

``info`` carries ``crashed``, ``on_road``, ``success``, ``outcome`` (``running``,
``success``, ``collision``, ``off_road`` or ``timeout``), ``route_progress`` (metres along
the route the episode started with; lane changes do not reset it) and the full
:class:`~mp_planner.types.Scene` under ``scene``.

Episodes end (``terminated``) at success, collision or leaving the road, and are truncated
at the scenario's duration, counted in policy steps.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from highway_env.vehicle.behavior import IDMVehicle

from envs.road_map import build_route, road_map_for
from envs.scenarios import get_spec, sim_config, traffic_profile
from envs.success import goal_reached, success_at_time_limit
from envs.tracking import TrackTable
from mp_planner.types import (
    AGENT_FEATURES,
    NO_YIELD_LINE,
    POSITION,
    ROUTE_FEATURES,
    Dynamics,
    Feature,
    RoadMap,
    Route,
    Scene,
)

EGO_DRIVERS = ("policy", "highway-env-idm")


def dynamics_of(sim) -> Dynamics:
    """The timing and action scale a highway-env env runs with, read from its configuration
    and its ContinuousAction (so that a config override reaches every consumer)."""
    policy_hz, sim_hz = sim.config["policy_frequency"], sim.config["simulation_frequency"]
    if sim_hz % policy_hz:
        raise ValueError(
            f"simulation_frequency {sim_hz} must be a multiple of policy_frequency {policy_hz}"
        )
    action = sim.action_type
    acc = getattr(action, "acceleration_range", None)
    steer = getattr(action, "steering_range", None)
    if acc is None or steer is None:
        raise ValueError(f"the ego needs a ContinuousAction, got {type(action).__name__}")
    if -acc[0] != acc[1] or -steer[0] != steer[1]:
        raise ValueError(f"action ranges must be symmetric, got {acc} and {steer}")
    return Dynamics(
        dt=1.0 / policy_hz,
        substeps=sim_hz // policy_hz,
        max_acceleration=float(acc[1]),
        max_steering=float(steer[1]),
    )


"""``policy``: the action drives the ego. ``highway-env-idm``: the ego is swapped for
highway-env's own IDMVehicle at reset and ignores actions (a reference baseline)."""


class DrivingEnv(gym.Env):
    """One scenario preset as a gymnasium environment with a continuous-action ego.

    Args:
        scenario: one of :data:`envs.SCENARIOS`.
        config: highway-env config overrides; an unknown key raises ValueError.
        duration: episode length in seconds (default: the scenario's).
        history: H, past steps kept per agent (default 5, i.e. 1 s).
        max_agents: N_max, agent slots of the observation, ego included.
        route_points: R, route points in the observation.
        route_spacing: metres between route points.
        ego_driver: one of :data:`EGO_DRIVERS`.
        render_mode: ``None`` or ``"rgb_array"``.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        scenario: str = "intersection",
        config: dict | None = None,
        *,
        duration: float | None = None,
        history: int = 5,
        max_agents: int = 32,
        route_points: int = 20,
        route_spacing: float = 5.0,
        ego_driver: str = "policy",
        render_mode: str | None = None,
    ) -> None:
        self.spec_ = get_spec(scenario)
        self.scenario = scenario
        if duration is not None and not duration > 0:
            raise ValueError(f"duration must be > 0 s, got {duration}")
        for name, value, low in (
            ("history", history, 0),
            ("max_agents", max_agents, 1),
            ("route_points", route_points, 2),
        ):
            if int(value) != value or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value}")
        if not route_spacing > 0:
            raise ValueError(f"route_spacing must be > 0 m, got {route_spacing}")
        if ego_driver not in EGO_DRIVERS:
            raise ValueError(f"unknown ego_driver {ego_driver!r}; choose one of {EGO_DRIVERS}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.duration = float(duration if duration is not None else self.spec_.duration)
        self.history = int(history)
        self.max_agents = int(max_agents)
        self.route_points = int(route_points)
        self.route_spacing = float(route_spacing)
        self.ego_driver = ego_driver
        self.render_mode = render_mode
        self._config = sim_config(self.spec_, config)
        with traffic_profile(self.spec_.traffic):
            self.sim = self.spec_.sim_class(config=self._config, render_mode=render_mode)
        self.dynamics = dynamics_of(self.sim)
        self.dt = self.dynamics.dt
        self.max_steps = round(self.duration / self.dt)
        self.tracks = TrackTable(self.history)
        self.road_map: RoadMap | None = None
        self.route: Route | None = None
        self._needs_reset = True

        n, t1 = self.max_agents, self.history + 1
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Dict(
            {
                "agents": spaces.Box(
                    -np.inf, np.inf, shape=(n, t1, len(AGENT_FEATURES)), dtype=np.float32
                ),
                "agents_valid": spaces.Box(0, 1, shape=(n, t1), dtype=np.int8),
                "track_ids": spaces.Box(-1, np.iinfo(np.int32).max, shape=(n,), dtype=np.int64),
                "ego": spaces.Box(-np.inf, np.inf, shape=(len(AGENT_FEATURES),), dtype=np.float32),
                "yield_distance": spaces.Box(-np.inf, np.inf, shape=(1,), dtype=np.float32),
                "route": spaces.Box(
                    -np.inf,
                    np.inf,
                    shape=(self.route_points, len(ROUTE_FEATURES)),
                    dtype=np.float32,
                ),
            }
        )

    # -- gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        with traffic_profile(self.spec_.traffic):
            self.sim.reset(seed=seed)
        if self.ego_driver == "highway-env-idm":
            self._swap_in_idm_ego()
        self.road_map = road_map_for(
            self.sim.road.network,
            self.scenario,
            self._config,
            self.spec_.allow_lane_changes,
            self.dynamics,
        )
        self._destination = self._pick_destination()
        self.route = self._build_route()
        self._start_route = self.route  # progress is measured along the route at reset
        self.tracks.reset()
        self._step = 0
        self._ego_speeds: list[float] = []
        self.tracks.update(self.sim.road.vehicles, self._step)
        self._needs_reset = False
        scene = self._scene()
        return self._observation(scene), self._info(scene, "running")

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("DrivingEnv.step called before reset() or after the episode ended")
        act = np.asarray(action, dtype=np.float64).reshape(-1)
        if act.shape != (2,):
            raise ValueError(f"action must have 2 values [acceleration, steering], got {act}")
        if not np.isfinite(act).all():
            raise ValueError(f"action must be finite, got {act}")
        with traffic_profile(self.spec_.traffic):
            _, reward, _, _, _ = self.sim.step(np.clip(act, -1.0, 1.0))
        self._step += 1
        ego = self.sim.vehicle
        self._ego_speeds.append(float(ego.speed))
        self.tracks.update(self.sim.road.vehicles, self._step)
        if self.spec_.allow_lane_changes:
            self.route = self._build_route()

        rule = self.spec_.success
        goal = goal_reached(rule, self.sim, ego, self._destination)
        at_limit = self._step >= self.max_steps
        if ego.crashed:
            outcome = "collision"
        elif not ego.on_road:
            outcome = "off_road"
        elif goal or (at_limit and success_at_time_limit(rule, self._ego_speeds)):
            outcome = "success"
        else:
            outcome = "timeout" if at_limit else "running"
        terminated = bool(ego.crashed or not ego.on_road or goal)
        truncated = at_limit and not terminated
        self._needs_reset = terminated or truncated
        scene = self._scene()
        return (
            self._observation(scene),
            float(reward),
            terminated,
            truncated,
            self._info(scene, outcome),
        )

    def render(self):
        if self.render_mode is None:
            raise RuntimeError("render() needs render_mode='rgb_array'")
        if self.sim.viewer is None:
            from highway_env.envs.common.graphics import EnvViewer

            self.sim.viewer = EnvViewer(self.sim)
        # highway-env draws nothing under SDL_VIDEODRIVER=dummy, the usual headless setting
        # (its viewer disables itself there and rgb_array frames came back black); drawing
        # into an off-screen surface needs no display
        self.sim.viewer.enabled = True
        return self.sim.render()

    def close(self):
        self.sim.close()

    # -- internals ----------------------------------------------------------------------------

    def _pick_destination(self) -> str:
        destination = self.spec_.destination or self.sim.config.get("destination")
        if destination is None:  # intersection with destination=None: draw an exit, seeded
            destination = f"o{self.np_random.integers(1, 4)}"
        return destination

    def _build_route(self) -> Route:
        return build_route(
            self.sim.road.network,
            self.road_map,
            self.sim.vehicle.lane_index,
            self._destination,
            self.spec_.target_speed,
            self.spec_.yield_node,
        )

    def _swap_in_idm_ego(self) -> None:
        old = self.sim.vehicle
        new = IDMVehicle(
            self.sim.road,
            old.position,
            heading=old.heading,
            speed=old.speed,
            target_lane_index=old.lane_index,
            target_speed=self.spec_.target_speed,
        )
        new.plan_route_to(self._pick_destination())
        vehicles = self.sim.road.vehicles
        vehicles[vehicles.index(old)] = new
        self.sim.controlled_vehicles[0] = new

    def _scene(self) -> Scene:
        ego = self.sim.vehicle
        vehicles = self.sim.road.vehicles
        others = sorted((v for v in vehicles if v is not ego), key=self.tracks.track_id)
        ordered = [ego, *others]
        ids = [self.tracks.track_id(v) for v in ordered]
        states, valid = self.tracks.histories(ids)
        return Scene(
            scenario=self.scenario,
            step=self._step,
            dt=self.dt,
            track_ids=np.asarray(ids, dtype=np.int64),
            xy=states[..., POSITION],
            heading=states[..., Feature.HEADING],
            speed=states[..., Feature.SPEED],
            length=np.array([v.LENGTH for v in ordered], dtype=float),
            width=np.array([v.WIDTH for v in ordered], dtype=float),
            valid=valid,
            route=self.route,
            road_map=self.road_map,
            ego_index=0,
        ).validate()  # a non-finite simulator state raises here, naming the step and agent

    def _observation(self, scene: Scene) -> dict[str, np.ndarray]:
        n, t1 = self.max_agents, self.history + 1
        dist = np.linalg.norm(scene.current_xy - scene.current_xy[0], axis=-1)
        nearest = np.argsort(dist[1:], kind="stable")[: n - 1] + 1
        slots = np.concatenate([[0], np.sort(nearest)])  # others ordered by track id
        features = scene.agent_features() * scene.valid[..., None]
        agents = np.zeros((n, t1, len(AGENT_FEATURES)), dtype=np.float32)
        agents_valid = np.zeros((n, t1), dtype=np.int8)
        track_ids = np.full(n, -1, dtype=np.int64)
        agents[: len(slots)] = features[slots]
        agents_valid[: len(slots)] = scene.valid[slots]
        track_ids[: len(slots)] = scene.track_ids[slots]
        s0, _, _ = scene.route.project(scene.current_xy[0])
        route = scene.route.sample_ahead(float(s0), self.route_points, self.route_spacing)
        yield_s = scene.route.yield_arc_length
        yield_distance = NO_YIELD_LINE if yield_s is None else yield_s - float(s0)
        return {
            "yield_distance": np.array([yield_distance], dtype=np.float32),
            "agents": agents,
            "agents_valid": agents_valid,
            "track_ids": track_ids,
            "ego": agents[0, -1].copy(),
            "route": route.astype(np.float32),
        }

    def _info(self, scene: Scene, outcome: str) -> dict:
        ego = self.sim.vehicle
        progress, _, _ = self._start_route.project(scene.current_xy[0])
        return {
            "crashed": bool(ego.crashed),
            "on_road": bool(ego.on_road),
            "success": outcome == "success",
            "outcome": outcome,
            "route_progress": float(progress),
            "scene": scene,
        }
