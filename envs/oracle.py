"""``oracle``: the simulator's own future, replayed from a copy of the running environment.

For evaluation only — it reads the simulator's state, which no real predictor can. At each
call the highway-env environment is deep-copied (its random generator included, so vehicles
spawn as they will in the real run) and stepped ``horizon`` policy steps with the ego applying
``ego_controls`` (the planner's latest plan; zero acceleration and steering when there is
none). The other vehicles' positions in the copy are the prediction: K = 1, Σ = 0. It is exact
when the ego then drives those controls; otherwise traffic reacting to the ego may differ.
A vehicle that leaves the simulation inside the horizon keeps its last position.

Cost: one deep copy and ``horizon`` simulator steps per call (about 0.2–0.4 s at T = 15).
"""

from __future__ import annotations

import copy

import numpy as np

from envs.driving_env import DrivingEnv
from envs.scenarios import traffic_profile
from mp_planner.prediction import Prediction
from mp_planner.predictors.base import Predictor, register_predictor
from mp_planner.types import Scene


@register_predictor("oracle")
class OraclePredictor(Predictor):
    """Perfect foresight from a cloned environment (evaluation only).

    Args:
        env: the DrivingEnv being driven.
        horizon: T steps.
        include_ego: predict the ego too.
    """

    def __init__(self, env: DrivingEnv, horizon: int = 15, include_ego: bool = False) -> None:
        super().__init__(horizon, include_ego)
        self.env = env
        self.ego_controls: np.ndarray | None = None  # [N, 2] (a [m/s²], δ [rad])

    def observe_plan(self, controls: np.ndarray) -> None:
        """The ego's planned controls [N, 2], applied in the copy from the next call on."""
        self.ego_controls = np.asarray(controls, dtype=float)

    def _actions(self) -> np.ndarray:
        """[T, 2] ContinuousActions in [-1, 1] for the copy's ego: the latest plan's."""
        if self.ego_controls is None:
            return np.zeros((self.horizon, 2))
        # the plan starts at the step being taken now; the copy starts after it
        return self._to_actions(self.ego_controls[1:], self.horizon)

    def _to_actions(self, controls: np.ndarray, steps: int) -> np.ndarray:
        """[steps, 2] ContinuousActions from controls [M, 2] (a [m/s²], δ [rad]), the last
        one held beyond M (zero when M = 0)."""
        actions = np.zeros((steps, 2))
        planned = np.asarray(controls, dtype=float)[:steps]
        d = self.env.dynamics
        actions[: len(planned)] = planned / np.array([d.max_acceleration, d.max_steering])
        if len(planned):
            actions[len(planned) :] = actions[len(planned) - 1]
        return np.clip(actions, -1.0, 1.0)

    def _simulate(self, scene: Scene, actions: np.ndarray) -> tuple[Prediction, int | None]:
        """Steps a copy of the simulator with the ego applying ``actions`` [T, 2]: the
        positions of the scene's predicted agents after each step (K = 1, Σ = 0), and the
        first step (0-based) at which the copy's ego collided or left the road (None:
        neither)."""
        env = self.env
        memo: dict[int, object] = {}
        with traffic_profile(env.spec_.traffic):
            sim = copy.deepcopy(env.sim, memo)
        ids = {env.tracks.track_id(v): memo[id(v)] for v in env.sim.road.vehicles}
        idx = self.agent_indices(scene)
        copies = [ids[int(t)] for t in scene.track_ids[idx]]
        means = np.zeros((len(idx), len(actions), 2))
        last = np.array([v.position for v in copies]).reshape(-1, 2)
        crashed = None
        for k, action in enumerate(actions):
            with traffic_profile(env.spec_.traffic):
                sim.step(action)
            if crashed is None and (sim.vehicle.crashed or not sim.vehicle.on_road):
                crashed = k
            alive = {id(v) for v in sim.road.vehicles}
            for a, vehicle in enumerate(copies):
                if id(vehicle) in alive:
                    last[a] = vehicle.position
            means[:, k] = last
        return Prediction.deterministic(scene.track_ids[idx], means, scene.dt), crashed

    def predict(self, scene: Scene) -> Prediction:
        return self._simulate(scene, self._actions())[0]

    def answer(
        self, scene: Scene, controls: np.ndarray, steps: int | None = None
    ) -> tuple[Prediction, int | None]:
        """Traffic answering the ego driving ``controls`` [M, 2] from now (a plan made at this
        step: its first control is the one applied now; the last one held beyond M), over
        ``steps`` (default: the horizon): the prediction, and the first step (0-based) at
        which the ego collides or leaves the road in the copy (None: neither)."""
        return self._simulate(scene, self._to_actions(controls, steps or self.horizon))
