"""Reference policies that measure the scenarios rather than drive well."""

from __future__ import annotations

import numpy as np

from mp_planner.types import Feature, RoadMap
from policies.base import Observation, Policy, register_policy, required_dynamics


@register_policy("highway-env-idm")
class HighwayEnvIdmPolicy(Policy):
    """highway-env's own IDMVehicle swapped in as the ego (``ego_driver="highway-env-idm"``).

    The environment drives the ego; the action is ignored. The rule-based baseline as
    highway-env ships it, for comparison with :class:`policies.idm.IdmPolicy`.
    """

    ego_driver = "highway-env-idm"

    def act(self, observation: Observation) -> np.ndarray:
        return np.zeros(2, dtype=np.float32)


@register_policy("stand-still")
class StandStillPolicy(Policy):
    """Brakes to a stop and stays there (never reverses): the trivially safe lower bound."""

    def reset(self, observation: Observation, road_map: RoadMap) -> None:
        self.dynamics = required_dynamics(road_map, "stand-still")

    def act(self, observation: Observation) -> np.ndarray:
        speed = float(observation["ego"][Feature.SPEED])
        d = self.dynamics
        return np.array([max(-1.0, -speed / (d.dt * d.max_acceleration)), 0.0], dtype=np.float32)
