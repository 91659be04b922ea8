"""The ego ``Policy`` interface and the registry of policies by name."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import ClassVar

import numpy as np

from mp_planner.types import RoadMap

Observation = dict[str, np.ndarray]
"""A :class:`envs.DrivingEnv` observation (see its module docstring for keys and shapes)."""


class Policy(ABC):
    """Drives the ego: reset with the first observation of an episode, then observation ->
    action.

    An action is ``[acceleration, steering]`` in [-1, 1], which highway-env's
    ``ContinuousAction`` maps to ±5 m/s² and ±π/4 rad, held for one policy step (0.2 s).
    """

    name: ClassVar[str] = ""
    ego_driver: ClassVar[str] = "policy"
    """The :data:`envs.EGO_DRIVERS` mode the environment must run in for this policy."""

    def reset(self, observation: Observation, road_map: RoadMap) -> None:  # noqa: B027
        """Starts an episode; ``road_map`` is the scenario's static road."""

    @abstractmethod
    def act(self, observation: Observation) -> np.ndarray:
        """The action [2] for ``observation``."""


POLICIES: dict[str, Callable[..., Policy]] = {}


def register_policy(name: str) -> Callable[[type[Policy]], type[Policy]]:
    """Class decorator adding a policy to :data:`POLICIES` under ``name``."""

    def add(cls: type[Policy]) -> type[Policy]:
        if name in POLICIES and POLICIES[name] is not cls:
            raise ValueError(f"policy name {name!r} is already registered")
        cls.name = name
        POLICIES[name] = cls
        return cls

    return add


def make_policy(name: str, **kwargs) -> Policy:
    """A new policy registered as ``name``; ValueError names unknown names and the known ones."""
    try:
        factory = POLICIES[name]
    except KeyError:
        raise ValueError(
            f"unknown policy {name!r}; choose one of {', '.join(sorted(POLICIES))}"
        ) from None
    return factory(**kwargs)
