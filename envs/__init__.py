"""Gymnasium driving environments over highway-env, for prediction and planning.

``envs.make(name, **kw)`` builds a :class:`DrivingEnv` for one of :data:`SCENARIOS`;
``envs.make_torchrl(name, **kw)`` wraps one for TorchRL collectors; the ``oracle`` predictor
(:mod:`envs.oracle`, evaluation only) registers itself when that module is imported.
Importing the package imports neither torch nor torchrl, and registers the ids
``mp_planner/Highway-v0``, ``mp_planner/Intersection-v0``, ``mp_planner/Roundabout-v0`` and
``mp_planner/Merge-v0`` with gymnasium (:mod:`mp_planner.gym_ids`; ``import mp_planner`` does
too).
"""

from __future__ import annotations

from envs.driving_env import EGO_DRIVERS, DrivingEnv
from envs.registration import ENV_IDS, register_envs
from envs.scenarios import DT, SCENARIO_SPECS, SCENARIOS, get_spec


def make(name: str, **kwargs) -> DrivingEnv:
    """A :class:`DrivingEnv` for scenario ``name``; keyword arguments go to its constructor."""
    return DrivingEnv(name, **kwargs)


def make_torchrl(name: str, **kwargs):
    """:func:`envs.torchrl_env.make_torchrl`, imported on first use: torchrl (and torch) cost
    seconds to import, and ``import envs`` should not pay them."""
    from envs.torchrl_env import make_torchrl as make_wrapped

    return make_wrapped(name, **kwargs)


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
