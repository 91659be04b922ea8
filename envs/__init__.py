"""Gymnasium driving environments over highway-env, for prediction and planning.

``envs.make(name, **kw)`` builds a :class:`DrivingEnv` for one of :data:`SCENARIOS`;
``envs.make_torchrl(name, **kw)`` wraps one for TorchRL collectors. Importing the package
registers the ids ``mp_planner/Highway-v0``, ``mp_planner/Intersection-v0``,
``mp_planner/Roundabout-v0`` and ``mp_planner/Merge-v0`` with gymnasium.
"""

from __future__ import annotations

from envs import oracle  # noqa: F401  (registers the "oracle" predictor)
from envs.driving_env import EGO_DRIVERS, DrivingEnv
from envs.registration import ENV_IDS, register_envs
from envs.scenarios import DT, SCENARIO_SPECS, SCENARIOS, get_spec
from envs.torchrl_env import make_torchrl


def make(name: str, **kwargs) -> DrivingEnv:
    """A :class:`DrivingEnv` for scenario ``name``; keyword arguments go to its constructor."""
    return DrivingEnv(name, **kwargs)


register_envs()

__all__ = [
    "DT",
    "EGO_DRIVERS",
    "ENV_IDS",
    "SCENARIOS",
    "SCENARIO_SPECS",
    "DrivingEnv",
    "get_spec",
    "make",
    "make_torchrl",
    "register_envs",
]
