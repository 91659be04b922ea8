"""The ego ``Policy`` interface and the registry of policies by name."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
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
        plan: the planner's :class:`~mp_planner.planning.plan.Plan` (None: no planner).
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
    config_type: ClassVar[type | None] = None
    """The settings dataclass whose scalar fields a spec's ``+KEY=VALUE`` options set (its
    constructor takes ``config=``); None: the policy takes no options."""

    @classmethod
    def config_of(cls, options: dict):
        """The ``config_type`` settings the policy drives with for a spec's options, checked
        by the type's constructor (a policy with overrides of its own applies them here)."""
        return cls.config_type(**options)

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


@dataclass(frozen=True)
class PolicySpec:
    """A parsed policy spec: ``NAME[+KEY=VALUE...][@CHECKPOINT]``.

    Attributes:
        name: the registered policy name.
        checkpoint: the network file given after ``@`` (None: the policy's default one).
        options: (key, value) settings of the policy's ``config_type`` (e.g.
            ``mpc-oracle+compact_rows=false+horizon=20``), sorted by key.
    """

    name: str
    checkpoint: str | None = None
    options: tuple[tuple[str, bool | int | float | str], ...] = ()

    def __str__(self) -> str:
        """The canonical text: options sorted, values as Python writes them, lowercased
        booleans; the same settings give the same text (and the same results-store key)."""
        text = self.name + "".join(f"+{k}={_option_text(v)}" for k, v in self.options)
        return text if self.checkpoint is None else f"{text}@{self.checkpoint}"


def _option_text(value: bool | int | float | str) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _option_value(spec: str, key: str, text: str, default):
    """``text`` read as the type of the setting's ``default``; ValueError names the spec."""
    kind = type(default)
    what = {bool: "a boolean (true or false)", int: "an integer", float: "a finite number"}.get(
        kind, "a string"
    )
    try:
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            return text.lower() in ("true", "1")
        value = kind(text)
        if kind is float and not math.isfinite(value):
            raise ValueError
        return value
    except ValueError:
        raise ValueError(
            f"option {key}={text!r} in policy {spec!r} is not {what} "
            f"(the default is {_option_text(default)})"
        ) from None


def parse_policy_spec(spec: str) -> PolicySpec:
    """The checked :class:`PolicySpec` of ``NAME[+KEY=VALUE...][@CHECKPOINT]``.

    Options set scalar fields of the policy's ``config_type`` (:class:`MpcConfig` for the
    MPC policies); a value is read as the type of the field's default.

    Raises:
        ValueError: an unknown name (the known ones are listed), a checkpoint for a policy
            that takes none, an empty checkpoint path, an option for a policy without
            settings, an unknown or non-scalar option (the settable ones are listed), a
            value of the wrong type, an option given twice, a value out of range or at odds
            with the others (the ``config_type``'s own check, e.g. ``MpcConfig``'s).
    """
    head, at, checkpoint = spec.partition("@")
    name, *items = head.split("+")
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
    cls = POLICIES[name]
    if at and not cls.takes_checkpoint:
        takers = [n for n in POLICIES if POLICIES[n].takes_checkpoint]
        raise ValueError(
            f"policy {name!r} takes no checkpoint (in {spec!r}); these do: {', '.join(takers)}"
        )
    if at and not checkpoint:
        raise ValueError(f"empty checkpoint path in policy {spec!r}; write NAME@PATH")
    options: dict[str, bool | int | float | str] = {}
    if items:
        if cls.config_type is None:
            raise ValueError(f"policy {name!r} takes no options (in {spec!r})")
        settable = {
            f.name: f.default
            for f in fields(cls.config_type)
            if isinstance(f.default, bool | int | float | str)
        }
        for item in items:
            key, eq, text = item.partition("=")
            if key not in settable or not eq:
                raise ValueError(
                    f"option {item!r} in policy {spec!r}: write KEY=VALUE with KEY one of "
                    f"{', '.join(sorted(settable))}"
                )
            if key in options:
                raise ValueError(f"option {key!r} is given twice in policy {spec!r}")
            options[key] = _option_value(spec, key, text, settable[key])
        try:  # range and consistency: the config type's own checks
            cls.config_of(options)
        except ValueError as err:
            raise ValueError(f"{err} (in policy {spec!r})") from None
    return PolicySpec(name, checkpoint if at else None, tuple(sorted(options.items())))


def make_policy(spec: str) -> Policy:
    """A new policy from ``NAME[+KEY=VALUE...][@CHECKPOINT]`` (network policies, e.g.
    ``mpc-regression@runs/regression.pt``; planner options, e.g.
    ``mpc-cv+horizon=20``); its ``name`` is the whole spec, so results keep which
    checkpoint and settings drove.

    Raises:
        ValueError: see :func:`parse_policy_spec`.
    """
    parsed = parse_policy_spec(spec)
    cls = POLICIES[parsed.name]
    kwargs: dict = {}
    if parsed.checkpoint is not None:
        kwargs["checkpoint"] = parsed.checkpoint
    if parsed.options:
        kwargs["config"] = cls.config_of(dict(parsed.options))
    policy = POLICIES.make(parsed.name, **kwargs)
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
