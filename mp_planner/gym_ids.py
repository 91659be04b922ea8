"""The gymnasium ids of the driving scenarios, registered by ``import mp_planner`` and by
``import envs`` without importing the simulator: the entry point is a string that gymnasium
resolves at ``gym.make``, so a fresh interpreter (a ``SubprocVecEnv`` worker, a notebook that
imports inside a function) finds the ids. ``gym.make("envs:mp_planner/Intersection-v0")``
works as well (gymnasium imports the module before the id). Safe to call more than once.
"""

from __future__ import annotations

import gymnasium as gym

SCENARIO_NAMES: tuple[str, ...] = ("highway", "intersection", "roundabout", "merge")
"""The scenario presets of :mod:`envs.scenarios` (a test checks that they agree)."""

ENV_IDS: dict[str, str] = {name: f"mp_planner/{name.capitalize()}-v0" for name in SCENARIO_NAMES}
"""Scenario name -> gymnasium id, e.g. ``"intersection" -> "mp_planner/Intersection-v0"``."""


def register_envs() -> None:
    """Registers every id of :data:`ENV_IDS`; ids already registered are left as they are."""
    for name, env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="envs.driving_env:DrivingEnv",
            kwargs={"scenario": name},
            disable_env_checker=True,
        )
