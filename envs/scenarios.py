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
from collections.abc import Iterator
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
    """highway-env config for ``spec`` with user ``overrides`` on top.

    Raises:
        ValueError: an override key that the simulator class does not know.
    """
    known = spec.sim_class.default_config()
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(known))
    if unknown:
        raise ValueError(
            f"unknown highway-env config key(s) {unknown} for scenario {spec.name!r} "
            f"({spec.sim_class.__name__}); known keys: {', '.join(sorted(known))}"
        )
    return {**_COMMON, **spec.config, **overrides}
