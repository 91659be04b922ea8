"""MPC ego policies: the chance-constrained planner fed by a predictor from the registry.

``mpc-none`` ignores other agents (a progress reference, not safe); ``mpc-cv`` plans around
constant-velocity predictions; ``mpc-oracle`` around the simulator's own future (evaluation
only: it needs the env through ``bind_env``). A new predictor becomes a policy by one more
registration; the planner is unchanged.
"""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from mp_planner.observation import scene_from_observation
from mp_planner.planning.mpc import MpcConfig, MpcPlanner, Plan
from mp_planner.prediction import Prediction
from mp_planner.predictors import Predictor, make_predictor
from mp_planner.types import RoadMap
from policies.base import Observation, Policy, register_policy


class MpcPolicy(Policy):
    """The planner of :mod:`mp_planner.planning.mpc` behind the Policy interface.

    Args:
        predictor: predicts the other agents each step (None: plan as if alone).
        config: planner settings.

    Attributes:
        last_plan, last_prediction: of the latest step, for metrics and pictures.
        predict_ms, plan_ms: wall time of each step's prediction and planning.
    """

    predictor_name: ClassVar[str | None] = None

    def __init__(self, predictor: Predictor | None = None, config: MpcConfig | None = None):
        self.config = config or MpcConfig()
        if predictor is None and self.predictor_name is not None:
            predictor = make_predictor(self.predictor_name, horizon=self.config.horizon)
        self.predictor = predictor
        self.planner = MpcPlanner(self.config)
        self.road_map: RoadMap | None = None

    def reset(self, observation: Observation, road_map: RoadMap) -> None:
        self.road_map = road_map
        self.planner.reset()
        self._step = 0
        self.last_plan: Plan | None = None
        self.last_prediction: Prediction | None = None
        self.predict_ms: list[float] = []
        self.plan_ms: list[float] = []
        if self.predictor is not None:
            self.predictor.reset(scene_from_observation(observation, road_map))

    def act(self, observation: Observation) -> np.ndarray:
        if self.road_map is None:
            raise RuntimeError(f"{type(self).__name__}.act called before reset()")
        scene = scene_from_observation(observation, self.road_map, step=self._step)
        self._step += 1
        start = time.perf_counter()
        prediction = self.predictor.predict(scene) if self.predictor is not None else None
        mid = time.perf_counter()
        plan = self.planner.plan(scene, prediction)
        end = time.perf_counter()
        if self.predictor is not None:
            self.predictor.observe_plan(plan.controls)
        self.predict_ms.append(1e3 * (mid - start))
        self.plan_ms.append(1e3 * (end - mid))
        self.last_plan, self.last_prediction = plan, prediction
        return plan.action(self.planner.model)


@register_policy("mpc-none")
class MpcNonePolicy(MpcPolicy):
    """The MPC ignoring every other agent: how fast the route can be driven, not safe."""


@register_policy("mpc-cv")
class MpcCvPolicy(MpcPolicy):
    """The MPC around constant-velocity predictions with growing covariance."""

    predictor_name = "cv"


@register_policy("mpc-oracle")
class MpcOraclePolicy(MpcPolicy):
    """The MPC with perfect foresight from a cloned simulator (evaluation only)."""

    # no predictor by name: the oracle needs the env, so bind_env builds it

    def bind_env(self, env) -> None:
        from envs.oracle import OraclePredictor

        self.predictor = OraclePredictor(env, horizon=self.config.horizon)

    def reset(self, observation: Observation, road_map: RoadMap) -> None:
        if self.predictor is None:
            raise RuntimeError(
                "mpc-oracle needs bind_env(env) before reset: it reads the simulator"
            )
        super().reset(observation, road_map)
