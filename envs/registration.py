"""gymnasium registration of the scenario presets (safe to call more than once)."""

from __future__ import annotations

import gymnasium as gym

from envs.scenarios import SCENARIOS

ENV_IDS: dict[str, str] = {name: f"mp_planner/{name.capitalize()}-v0" for name in SCENARIOS}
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
