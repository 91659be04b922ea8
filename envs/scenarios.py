"""The four scenario presets over highway-env, and the fixes they need.

Each preset runs highway-env at policy 5 Hz / simulation 15 Hz with a ``ContinuousAction`` ego
([acceleration, steering] in [-1, 1], mapped by highway-env to ±5 m/s² and ±π/4 rad) and
highway-env's own IDM/MOBIL traffic.

Process-wide state. highway-env's intersection reset writes IDMVehicle *class* attributes
(jam distance, comfort acceleration and braking) that every later env of the process
inherits. :func:`traffic_profile` sets the values a scenario needs around each reset and step
of its simulator and restores the previous ones afterwards, so that envs of several scenarios
in one process, even stepped in turn, behave as in separate processes.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from highway_env.envs.highway_env import HighwayEnv
from highway_env.envs.intersection_env import IntersectionEnv
from highway_env.envs.merge_env import MergeEnv
from highway_env.envs.roundabout_env import RoundaboutEnv
from highway_env.vehicle.behavior import IDMVehicle

POLICY_FREQUENCY = 5  # [Hz]
SIMULATION_FREQUENCY = 15  # [Hz]
DT = 1.0 / POLICY_FREQUENCY  # [s]

# IDMVehicle class attributes as highway-env 1.12.1 defines them, and as its intersection
# reset overwrites them (IntersectionEnv._make_vehicles).
IDM_DEFAULTS: dict[str, float] = {
    "DISTANCE_WANTED": 5.0 + IDMVehicle.LENGTH,  # [m]
    "COMFORT_ACC_MAX": 3.0,  # [m/s2]
    "COMFORT_ACC_MIN": -5.0,  # [m/s2]
}
IDM_INTERSECTION: dict[str, float] = {
    "DISTANCE_WANTED": 7.0,  # [m]
    "COMFORT_ACC_MAX": 6.0,  # [m/s2]
    "COMFORT_ACC_MIN": -3.0,  # [m/s2]
}


@contextlib.contextmanager
def traffic_profile(values: dict[str, float], cls: type = IDMVehicle) -> Iterator[None]:
    """Sets class attributes of ``cls`` for the duration of the block, then restores them."""
    saved = {name: cls.__dict__[name] for name in values if name in cls.__dict__}
    try:
        for name, value in values.items():
            setattr(cls, name, value)
        yield
    finally:
        for name in values:
            if name in saved:
                setattr(cls, name, saved[name])
            else:
                delattr(cls, name)


class _ContinuousRewardsMixin:
    """roundabout-v0 and merge-v0 compute ``action in [0, 2]`` (a discrete lane change) in
    ``_rewards``, which raises on a continuous ndarray action. A continuous action is never a
    discrete lane change, so the term is evaluated with no action."""

    def _rewards(self, action):  # type: ignore[no-untyped-def]
        return super()._rewards(None)  # type: ignore[misc]


class ContinuousRoundaboutEnv(_ContinuousRewardsMixin, RoundaboutEnv):
    pass


class ContinuousMergeEnv(_ContinuousRewardsMixin, MergeEnv):
    pass


@dataclass(frozen=True)
class ScenarioSpec:
    """One scenario preset.

    Attributes:
        name: scenario name.
        sim_class: the highway-env environment class it runs.
        config: highway-env config overrides on top of the class defaults.
        duration: default episode length, seconds.
        target_speed: the ego's target speed, m/s (caps the lanes' speed limits).
        destination: road-network node the ego's route leads to; ``None`` reads the
            simulator's ``destination`` config (intersection).
        yield_node: road-network node where the ego's route enters a junction or ring whose
            crossing traffic has the right of way (the yield line); None if there is none.
        allow_lane_changes: whether the ego may change lanes.
        traffic: IDMVehicle class attributes this scenario's traffic runs with.
        success: the success rule, see :mod:`envs.success`.
        summary: one line for ``--help`` texts.
    """

    name: str
    sim_class: type
    config: dict = field(default_factory=dict)
    duration: float = 20.0
    target_speed: float = 10.0
    destination: str | None = None
    yield_node: str | None = None
    allow_lane_changes: bool = False
    traffic: dict[str, float] = field(default_factory=lambda: dict(IDM_DEFAULTS))
    success: str = ""
    summary: str = ""

    @property
    def max_steps(self) -> int:
        """Policy steps in one full-length episode (integer, free of clock drift)."""
        return round(self.duration * POLICY_FREQUENCY)


_COMMON = {
    "action": {"type": "ContinuousAction"},
    # A tiny highway-env observation: DrivingEnv builds its own from the road.
    "observation": {"type": "Kinematics", "vehicles_count": 1, "features": ["presence"]},
    "policy_frequency": POLICY_FREQUENCY,
    "simulation_frequency": SIMULATION_FREQUENCY,
    # DrivingEnv owns the time limit; highway-env's own would cut episodes one step early.
    "duration": 10_000,
}

SCENARIO_SPECS: dict[str, ScenarioSpec] = {
    spec.name: spec
    for spec in (
        ScenarioSpec(
            name="highway",
            sim_class=HighwayEnv,
            config={"vehicles_count": 20},  # highway-env's 50 triple the step time
            duration=40.0,
            target_speed=25.0,
            destination="1",
            allow_lane_changes=True,
            success="highway",
            summary="4-lane highway, 20 vehicles, 40 s",
        ),
        ScenarioSpec(
            name="intersection",
            sim_class=IntersectionEnv,
            config={},
            duration=20.0,
            target_speed=9.0,
            destination=None,
            yield_node="ir0",  # the end of the ego's approach lane o0 -> ir0
            traffic=dict(IDM_INTERSECTION),
            success="intersection",
            summary="4-way unsignalized intersection, ego turns left, 20 s",
        ),
        ScenarioSpec(
            name="roundabout",
            sim_class=ContinuousRoundaboutEnv,
            config={},
            duration=20.0,
            target_speed=10.0,
            destination="nxr",
            yield_node="se",  # where the entry lane ses -> se joins the ring
            success="roundabout",
            summary="2-lane roundabout, ego takes the north exit, 20 s",
        ),
        ScenarioSpec(
            name="merge",
            sim_class=ContinuousMergeEnv,
            config={},
            duration=40.0,
            target_speed=25.0,
            destination="d",
            allow_lane_changes=True,
            success="merge",
            summary="highway with an on-ramp merging into the ego's lane, 40 s",
        ),
    )
}

SCENARIOS: tuple[str, ...] = tuple(SCENARIO_SPECS)
"""The scenario names, in a fixed order."""


def get_spec(name: str) -> ScenarioSpec:
    """The preset called ``name``; ValueError names the unknown name and the allowed ones."""
    try:
        return SCENARIO_SPECS[name]
    except KeyError:
        raise ValueError(
            f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}"
        ) from None


def sim_config(spec: ScenarioSpec, overrides: dict | None) -> dict:
    """highway-env config for ``spec`` with user ``overrides`` on top, every value checked
    (:func:`check_config`).

    Raises:
        ValueError: an override key that the simulator class does not know, or a value it
            cannot run with (one line naming the key, the value and what is allowed).
    """
    known = spec.sim_class.default_config()
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ValueError(
            f"unknown highway-env config key(s) {unknown} for scenario {spec.name!r} "
            f"({spec.sim_class.__name__}); known keys: {', '.join(sorted(known))}"
        )
    config = {**_COMMON, **spec.config, **overrides}
    check_config(spec, config, overrides)
    return config


def _number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _pair(value) -> bool:
    return isinstance(value, list | tuple) and len(value) == 2 and all(map(_number, value))


def _vehicle_class(value) -> bool:
    from highway_env.utils import class_from_path

    try:
        return isinstance(value, str) and issubclass(class_from_path(value), IDMVehicle)
    except (ImportError, AttributeError, ValueError, TypeError):
        return False


_CONFIG_RULES: dict[str, tuple[str, Callable[[object], bool]]] = {
    **dict.fromkeys(
        (
            "policy_frequency",
            "simulation_frequency",
            "lanes_count",
            "screen_width",
            "screen_height",
        ),
        ("an integer >= 1", lambda v: _integer(v) and v >= 1),
    ),
    **dict.fromkeys(
        ("vehicles_count", "initial_vehicle_count"),
        ("an integer >= 0", lambda v: _integer(v) and v >= 0),
    ),
    **dict.fromkeys(
        ("duration", "vehicles_density", "ego_spacing", "scaling"),
        ("a finite number > 0", lambda v: _number(v) and v > 0),
    ),
    "spawn_probability": ("a probability in [0, 1]", lambda v: _number(v) and 0 <= v <= 1),
    "controlled_vehicles": ("1 (DrivingEnv drives one ego)", lambda v: _integer(v) and v == 1),
    "manual_control": ("false (the policy drives the ego)", lambda v: v is False),
    "centering_position": ("two finite numbers [x, y]", _pair),
    "reward_speed_range": (
        "two finite numbers [low, high] with low < high",
        lambda v: _pair(v) and v[0] < v[1],
    ),
    "initial_lane_id": (
        "null or a lane index >= 0",
        lambda v: v is None or (_integer(v) and v >= 0),
    ),
    "destination": ('null or one of "o1", "o2", "o3"', lambda v: v in (None, "o1", "o2", "o3")),
    "incoming_vehicle_destination": (
        "null or an exit index 0, 1 or 2",
        lambda v: v is None or (_integer(v) and 0 <= v <= 2),
    ),
    "offscreen_rendering": ("null, true or false", lambda v: v is None or isinstance(v, bool)),
    "other_vehicles_type": (
        'the import path of an IDMVehicle class, e.g. "highway_env.vehicle.behavior.IDMVehicle"',
        _vehicle_class,
    ),
    "observation": ('an object with a "type"', lambda v: isinstance(v, dict) and "type" in v),
}
"""What a highway-env config value must be, by key (the rest: the JSON type of the simulator's
default, numbers finite)."""

_FIXED = {
    "observation": "DrivingEnv builds its own observation",
    "duration": "DrivingEnv owns the time limit (the episode length is --duration, or "
    "DrivingEnv's duration=)",
}
"""Keys of :data:`_COMMON` that an override would change nothing or break with: why."""

_ACTION_KEYS = {
    "type": '"ContinuousAction" (the ego\'s action is [acceleration, steering])',
    "acceleration_range": "[-a, a] with a > 0 (symmetric)",
    "steering_range": "[-d, d] with d > 0 (symmetric)",
    "speed_range": "null or two finite numbers [low, high] with low < high",
    "longitudinal": "true (the ego's action is [acceleration, steering])",
    "lateral": "true (the ego's action is [acceleration, steering])",
    "dynamical": "true or false",
    "clip": "true or false",
}


def _action_ok(key: str, value) -> bool:
    if key == "type":
        return value == "ContinuousAction"
    if key in ("acceleration_range", "steering_range"):
        return _pair(value) and value[1] > 0 and value[0] == -value[1]
    if key == "speed_range":
        return value is None or (_pair(value) and value[0] < value[1])
    if key in ("longitudinal", "lateral"):
        return value is True
    return isinstance(value, bool)


def check_config(spec: ScenarioSpec, config: dict, overrides: dict | None = None) -> None:
    """Checks every value of the highway-env ``config`` a preset runs with (type and range,
    the simulation frequency a multiple of the policy frequency, the action a symmetric
    ``ContinuousAction``); ``overrides``: the keys the user set (some keys are fixed).

    Raises:
        ValueError: one line naming the key, its value and what is allowed.
    """
    defaults = spec.sim_class.default_config()
    where = f"for scenario {spec.name!r}"

    def bad(key: str, value, allowed: str) -> ValueError:
        return ValueError(
            f"highway-env config {key}={json.dumps(value, default=repr)} {where}: must be {allowed}"
        )

    for key in overrides or {}:
        if key in _FIXED and overrides[key] != _COMMON[key]:
            raise ValueError(f"highway-env config {key} cannot be set {where}: {_FIXED[key]}")
    for key, value in config.items():
        if key in _CONFIG_RULES:
            allowed, ok = _CONFIG_RULES[key]
        elif key == "action":
            if not isinstance(value, dict):
                raise bad(key, value, 'an object {"type": "ContinuousAction", ...}')
            for sub, item in value.items():
                if sub not in _ACTION_KEYS:
                    raise ValueError(
                        f"unknown highway-env action key {sub!r} {where}; known keys: "
                        f"{', '.join(_ACTION_KEYS)}"
                    )
                if not _action_ok(sub, item):
                    raise bad(f"action.{sub}", item, _ACTION_KEYS[sub])
            if "type" not in value:
                raise bad(key, value, 'an object with "type": "ContinuousAction"')
            continue
        else:
            default = defaults.get(key)
            if isinstance(default, bool):
                allowed, ok = "true or false", lambda v: isinstance(v, bool)
            elif isinstance(default, int | float):
                allowed, ok = "a finite number", _number
            elif isinstance(default, str):
                allowed, ok = "a string", lambda v: isinstance(v, str)
            elif isinstance(default, list | dict):
                what = type(default)
                allowed, ok = (
                    f"a JSON {'array' if what is list else 'object'}",
                    (lambda v, what=what: isinstance(v, what)),
                )
            else:
                continue
        if not ok(value):
            raise bad(key, value, allowed)
    policy_hz, sim_hz = config["policy_frequency"], config["simulation_frequency"]
    if sim_hz % policy_hz:
        raise ValueError(
            f"highway-env config simulation_frequency={sim_hz} {where}: must be a multiple of "
            f"policy_frequency={policy_hz}"
        )
    lane, lanes = (
        config.get("initial_lane_id"),
        config.get("lanes_count", defaults.get("lanes_count")),
    )
    if lane is not None and lanes is not None and lane >= lanes:
        raise bad("initial_lane_id", lane, f"null or a lane index below lanes_count={lanes}")
