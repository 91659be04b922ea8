"""The ego ``Policy`` interface and the registry of policies by name."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from mp_planner.registry import Registry
from mp_planner.types import Dynamics, RoadMap

if TYPE_CHECKING:
    from mp_planner.planning.mpc import Plan
    from mp_planner.prediction import Prediction

Observation = dict[str, np.ndarray]
"""A :class:`envs.DrivingEnv` observation (see its module docstring for keys and shapes)."""


@dataclass(frozen=True)
class StepTelemetry:
    """What a policy's latest step leaves for metrics, benchmarks and pictures.

    Attributes:
        plan: the planner's :class:`~mp_planner.planning.mpc.Plan` (None: no planner).
        prediction: the other agents' prediction it planned around (None: none).
        predict_ms, plan_ms: wall time of the step's prediction and planning (NaN: none).
    """

    plan: Plan | None = None
    prediction: Prediction | None = None
    predict_ms: float = float("nan")
    plan_ms: float = float("nan")


class Policy(ABC):
    """Drives the ego: reset with the first observation of an episode, then observation ->
    action.

    An action is ``[acceleration, steering]`` in [-1, 1], which highway-env's
    ``ContinuousAction`` maps to ± ``max_acceleration`` and ± ``max_steering``, held for one
    policy step: the road map's :class:`~mp_planner.types.Dynamics` (±5 m/s², ±π/4 rad and
    0.2 s in the presets).
    """

    name: ClassVar[str] = ""
    takes_checkpoint: ClassVar[bool] = False
    """Whether the policy drives with a trained network given as ``NAME@CHECKPOINT``."""
    ego_driver: ClassVar[str] = "policy"
    """The :data:`envs.EGO_DRIVERS` mode the environment must run in for this policy."""
    plans: ClassVar[bool] = False
    """Whether its steps carry a Plan (whose chance constraints a rollout checks against the
    traffic that followed)."""

    @classmethod
    def checkpoint_file(cls, checkpoint: str | None) -> Path | None:
        """The file the policy loads its network from, given ``NAME@CHECKPOINT``'s checkpoint
        (None: the default one); None for a policy without a network."""
        return None

    def reset(self, observation: Observation, road_map: RoadMap) -> None:  # noqa: B027
        """Starts an episode; ``road_map`` is the scenario's static road."""

    def bind_env(self, env) -> None:  # noqa: B027
        """Gives the policy the DrivingEnv it drives, before the first reset.

        Only evaluation-only policies that read the simulator (``mpc-oracle``) use it; such a
        policy cannot run from a TorchRL collector.
        """

    @abstractmethod
    def act(self, observation: Observation) -> np.ndarray:
        """The action [2] for ``observation``."""

    def telemetry(self) -> StepTelemetry:
        """What the latest :meth:`act` left (empty for policies without a planner)."""
        return StepTelemetry()


POLICIES: Registry[Policy] = Registry("policy")
"""Every ego policy by name."""

register_policy = POLICIES.register
"""Class decorator adding a policy to :data:`POLICIES` under a name."""


def parse_policy_spec(spec: str) -> tuple[str, str | None]:
    """(name, checkpoint) of ``NAME`` or ``NAME@CHECKPOINT``, checked.

    Raises:
        ValueError: an unknown name (the known ones are listed), a checkpoint for a policy
            that takes none, an empty checkpoint path.
    """
    name, at, checkpoint = spec.partition("@")
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
    if not at:
        return name, None
    if not POLICIES[name].takes_checkpoint:
        takers = [n for n in POLICIES if POLICIES[n].takes_checkpoint]
        raise ValueError(
            f"policy {name!r} takes no checkpoint (in {spec!r}); these do: {', '.join(takers)}"
        )
    if not checkpoint:
        raise ValueError(f"empty checkpoint path in policy {spec!r}; write NAME@PATH")
    return name, checkpoint


def make_policy(spec: str) -> Policy:
    """A new policy from ``NAME`` or ``NAME@CHECKPOINT`` (network policies, e.g.
    ``mpc-regression@runs/regression.pt``); its ``name`` is the whole spec, so results keep
    which checkpoint drove.

    Raises:
        ValueError: see :func:`parse_policy_spec`.
    """
    name, checkpoint = parse_policy_spec(spec)
    policy = (
        POLICIES.make(name) if checkpoint is None else POLICIES.make(name, checkpoint=checkpoint)
    )
    policy.name = spec
    return policy


def required_dynamics(road_map: RoadMap, policy: str) -> Dynamics:
    """The road map's simulator dynamics; a clear error for a map without (from a dataset)."""
    if road_map.dynamics is None:
        raise ValueError(
            f"{policy} needs the simulator's dynamics on the road map; the {road_map.scenario!r} "
            "map has none (maps read from a dataset have no simulator behind them)"
        )
    return road_map.dynamics
