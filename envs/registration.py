"""gymnasium registration of the scenario presets: :mod:`mp_planner.gym_ids` (``import
mp_planner`` registers them too, without importing this package)."""

from __future__ import annotations

from mp_planner.gym_ids import ENV_IDS, register_envs

__all__ = ["ENV_IDS", "register_envs"]
