"""Gymnasium driving environments over highway-env, for prediction and planning.

``envs.make(name, **kw)`` builds a :class:`DrivingEnv` for one of :data:`SCENARIOS`;
``envs.make_torchrl(name, **kw)`` wraps one for TorchRL collectors; the ``oracle`` predictor
(:mod:`envs.oracle`, evaluation only) registers itself when that module is imported.
Importing the package imports neither highway-env (about 2 s: it pulls in matplotlib and
pandas; the first env or any simulator name — ``DrivingEnv``, ``SCENARIO_SPECS``, ``DT`` —
imports it) nor torch nor torchrl, and registers the ids
``mp_planner/Highway-v0``, ``mp_planner/Intersection-v0``, ``mp_planner/Roundabout-v0`` and
``mp_planner/Merge-v0`` with gymnasium (:mod:`mp_planner.gym_ids`; ``import mp_planner`` does
too).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from envs.registration import ENV_IDS, register_envs
from mp_planner.gym_ids import SCENARIO_NAMES as SCENARIOS

if TYPE_CHECKING:
    from envs.driving_env import DrivingEnv

_SIMULATOR_NAMES = {
    "DrivingEnv": "envs.driving_env",
    "EGO_DRIVERS": "envs.driving_env",
    "DT": "envs.scenarios",
    "SCENARIO_SPECS": "envs.scenarios",
    "get_spec": "envs.scenarios",
}


def __getattr__(name: str):
    """The names that need highway-env, imported on first use (PEP 562)."""
    if name not in _SIMULATOR_NAMES:
        raise AttributeError(f"module 'envs' has no attribute {name!r}")
    value = getattr(importlib.import_module(_SIMULATOR_NAMES[name]), name)
    globals()[name] = value
    return value


def make(name: str, **kwargs) -> DrivingEnv:
    """A :class:`DrivingEnv` for scenario ``name``; keyword arguments go to its constructor."""
    from envs.driving_env import DrivingEnv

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
