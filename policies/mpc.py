"""MPC ego policies: the chance-constrained planner fed by a predictor from the registry.

``mpc-none`` ignores other agents (a progress reference, not safe); ``mpc-cv`` plans around
constant-velocity predictions, ``mpc-linear`` around the paper's Linear baseline;
``mpc-<model>`` around a trained network's (``mpc-multipath``: the shipped MultiPath
checkpoint, all K modes with their covariances — the default policy);
``mpc-multipath-map`` around MultiPath's most likely mode only, without covariance
tightening (the ablation); ``mpc-oracle`` around the simulator's own future (evaluation only:
it needs the env through ``bind_env``). A new predictor becomes a policy by one more
registration; the planner is unchanged. Every one of them decides the crossing first and
optimizes inside the decision (``MpcConfig.decide``); ``+decide=false`` gives the contingency
tree planner instead (the table's ablation row), and the ``-single`` names (``mpc-cv-single``,
``mpc-multipath-single``, ``mpc-oracle-single``) are the single-trajectory ablation: the tree
planner with one branch over the whole horizon.

Network policies take ``checkpoint=PATH`` (``make_policy("mpc-regression@runs/reg.pt")``);
without it they load the package's ``mp_planner/checkpoints/<model>.pt``. Every MPC policy
takes planner options in its spec, scalar fields of :class:`MpcConfig`
(``mpc-cv+horizon=20+compact_rows=false``).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from mp_planner.models import MODEL_KINDS
from mp_planner.observation import scene_from_observation
from mp_planner.planning.mpc import SINGLE, MpcConfig, MpcPlanner, Plan
from mp_planner.prediction import Prediction
from mp_planner.predictors import Predictor, make_predictor
from mp_planner.predictors.learned import CHECKPOINT_DIR
from mp_planner.types import RoadMap, Scene
from policies.base import Observation, Policy, StepTelemetry, register_policy

RADIUS_MARGIN = 10.0
"""[m] beyond the planner's ``agent_radius``, still predicted: the planner keeps an agent whose
predicted path comes within its radius, and two cars closing at 25 m/s each cover 10 m in
one 0.2 s step."""


class MpcPolicy(Policy):
    """The planner of :mod:`mp_planner.planning.mpc` behind the Policy interface.

    Args:
        predictor: predicts the other agents each step (None: plan as if alone).
        config: planner settings.

    Attributes:
        last_plan, last_prediction: of the latest step, for metrics and pictures.
        predict_ms, plan_ms: wall time of each step's prediction and planning.
    """

    plans: ClassVar[bool] = True
    config_type: ClassVar[type | None] = MpcConfig
    predictor_name: ClassVar[str | None] = None
    map_only: ClassVar[bool] = False
    """Plan around each agent's most likely mode only, as certain (the MAP ablation)."""
    single: ClassVar[bool] = False
    """Plan one trajectory for every mode (the single-trajectory ablation), not a tree."""

    def __init__(self, predictor: Predictor | None = None, config: MpcConfig | None = None):
        self.config = config or MpcConfig()
        if self.single:
            self.config = replace(self.config, **SINGLE)
        if predictor is None and self.predictor_name is not None:
            predictor = make_predictor(self.predictor_name, horizon=self.prediction_steps)
        if predictor is not None and predictor.horizon < self.config.horizon:
            raise ValueError(
                f"the predictor ({predictor.name}) predicts {predictor.horizon} steps, "
                f"fewer than the planner's horizon of {self.config.horizon}"
            )
        self.predictor = self._in_range(predictor)
        self.planner = MpcPlanner(self.config)
        self.road_map: RoadMap | None = None

    @classmethod
    def config_of(cls, options: dict) -> MpcConfig:
        """The planner settings of a spec's options; the ``-single`` policies' own overrides
        (:data:`SINGLE`) applied, so that an option they override is refused."""
        if not cls.single:
            return MpcConfig(**options)
        if taken := sorted(set(options) & set(SINGLE)):
            fixed = ", ".join(f"{k}={SINGLE[k]}" for k in taken)
            raise ValueError(f"the single-trajectory ablation sets {fixed} itself")
        return MpcConfig(**options, **SINGLE)

    @property
    def prediction_steps(self) -> int:
        """Steps a predictor built for this policy predicts: the planning horizon, or the
        speed search's look-ahead where it decides (a network predicts its own T; the planner
        reads the steps it needs)."""
        cfg = self.config
        return max(cfg.horizon, cfg.search_steps if cfg.decide else 0)

    def _in_range(self, predictor: Predictor | None) -> Predictor | None:
        """The predictor, set to predict only the agents the planner can meet (within its
        ``agent_radius`` plus ``RADIUS_MARGIN``) unless it was given a radius of its own."""
        if predictor is not None and predictor.radius is None:
            predictor.radius = self.config.agent_radius + RADIUS_MARGIN
        return predictor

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
        if prediction is not None:
            prediction.validate(context=f"{scene.scenario} step {scene.step}")
        if prediction is not None and self.map_only:
            prediction = prediction.most_likely()
        mid = time.perf_counter()
        plan = self.planner.plan(scene, prediction)
        plan, prediction = self._reconsider(scene, plan, prediction)
        end = time.perf_counter()
        if self.predictor is not None:
            self.predictor.observe_plan(plan.controls)
        self.predict_ms.append(1e3 * (mid - start))
        self.plan_ms.append(1e3 * (end - mid))
        self.last_plan, self.last_prediction = plan, prediction
        return plan.action(self.planner.model)

    def _reconsider(
        self, scene: Scene, plan: Plan, prediction: Prediction | None
    ) -> tuple[Plan, Prediction | None]:
        """The plan to drive and the prediction it was made against (here: ``plan`` itself)."""
        return plan, prediction

    def telemetry(self) -> StepTelemetry:
        if self.last_plan is None:
            return StepTelemetry()
        return StepTelemetry(
            self.last_plan, self.last_prediction, self.predict_ms[-1], self.plan_ms[-1]
        )


@register_policy("mpc-none")
class MpcNonePolicy(MpcPolicy):
    """The MPC ignoring every other agent: how fast the route can be driven, not safe."""


@register_policy("mpc-cv")
class MpcCvPolicy(MpcPolicy):
    """The MPC around constant-velocity predictions with growing covariance."""

    predictor_name = "cv"


@register_policy("mpc-linear")
class MpcLinearPolicy(MpcPolicy):
    """The MPC around the paper's Linear baseline (a least-squares line through the past
    positions; Σ = 0, so no tightening)."""

    predictor_name = "linear"


@register_policy("mpc-cv-single")
class MpcCvSinglePolicy(MpcCvPolicy):
    """The tree planner's single-trajectory ablation of mpc-cv (one plan for every mode)."""

    single = True


class MpcNetworkPolicy(MpcPolicy):
    """The MPC around a trained network's predictions (one forward pass a step).

    Args:
        checkpoint: the network (default: the package's ``<model_kind>.pt``); its kind must
            be ``model_kind``.
        config: planner settings.
    """

    model_kind: ClassVar[str] = ""
    takes_checkpoint: ClassVar[bool] = True

    def __init__(self, checkpoint: str | None = None, config: MpcConfig | None = None):
        # The network predicts its own T (30 steps); the planner uses the first N of them.
        # Σ is the network's raw one, not the open-loop 2σ scale of `mp_planner.calibrate`:
        # that scale is fitted to heavy-tailed errors (σ × 3.7 on the roundabout) and in closed
        # loop made the roundabout worse (4 tuning seeds: 3/4 successes instead of 4/4, more
        # chance violations), while the raw Σ keeps chance_violation_rate below ε.
        predictor = make_predictor(self.model_kind, checkpoint=checkpoint, calibrated=False)
        super().__init__(predictor, config)

    @classmethod
    def checkpoint_file(cls, checkpoint: str | None) -> Path:
        if checkpoint is not None:
            return Path(checkpoint)
        return CHECKPOINT_DIR / f"{cls.model_kind}.pt"


def _register_network_policy(kind: str, map_only: bool = False, single: bool = False) -> None:
    name = f"mpc-{kind}-map" if map_only else f"mpc-{kind}-single" if single else f"mpc-{kind}"
    what = (
        f"the most likely mode of {kind} only, as certain (no covariance tightening)"
        if map_only
        else f"{kind} predictions"
        + (
            ", all modes with covariance-tightened chance constraints"
            if kind == "multipath"
            else ""
        )
    )
    if single:
        what += " (the tree planner's single-trajectory ablation: one plan for every mode)"
    cls = type(
        "Mpc"
        + kind.title().replace("-", "")
        + ("Map" if map_only else "Single" if single else "")
        + "Policy",
        (MpcNetworkPolicy,),
        {
            "model_kind": kind,
            "map_only": map_only,
            "single": single,
            "__doc__": f"The MPC around {what}.",
        },
    )
    cls.__module__ = __name__
    register_policy(name)(cls)


for _kind in MODEL_KINDS:
    _register_network_policy(_kind)
_register_network_policy("multipath", map_only=True)
_register_network_policy("multipath", single=True)


@register_policy("mpc-oracle")
class MpcOraclePolicy(MpcPolicy):
    """The MPC with perfect foresight from a cloned simulator (evaluation only)."""

    # no predictor by name: the oracle needs the env, so bind_env builds it

    def bind_env(self, env) -> None:
        from envs.oracle import OraclePredictor

        self.predictor = self._in_range(OraclePredictor(env, horizon=self.prediction_steps))

    def reset(self, observation: Observation, road_map: RoadMap) -> None:
        if self.predictor is None:
            raise RuntimeError(
                "mpc-oracle needs bind_env(env) before reset: it reads the simulator"
            )
        super().reset(observation, road_map)


@register_policy("mpc-oracle-single")
class MpcOracleSinglePolicy(MpcOraclePolicy):
    """The tree planner's single-trajectory ablation of mpc-oracle (evaluation only)."""

    single = True
