"""The ``Predictor`` interface (Scene -> Prediction) and the registry of predictors by name."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

from mp_planner.prediction import Prediction
from mp_planner.registry import Registry
from mp_planner.types import Scene


class Predictor(ABC):
    """Predicts the future of the agents of a scene.

    Attributes:
        horizon: T, future steps predicted (``dt`` = the scene's policy step).
        include_ego: whether the ego is predicted too (planners need only the others).
    """

    name: ClassVar[str] = ""

    def __init__(self, horizon: int = 30, include_ego: bool = False) -> None:
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 step, got {horizon}")
        self.horizon = int(horizon)
        self.include_ego = include_ego

    def agent_indices(self, scene: Scene) -> list[int]:
        """Indices on the scene's agent axis of the agents to predict."""
        return [a for a in range(scene.num_agents) if self.include_ego or a != scene.ego_index]

    def reset(self, scene: Scene) -> None:  # noqa: B027
        """Starts an episode (for predictors that keep state)."""

    def observe_plan(self, controls) -> None:  # noqa: B027
        """The ego's latest planned controls [N, 2] (for predictors that use them)."""

    @abstractmethod
    def predict(self, scene: Scene) -> Prediction:
        """The Prediction of :meth:`agent_indices` of ``scene``, world frame."""


PREDICTORS: Registry[Predictor] = Registry("predictor")
"""Every predictor by name."""

register_predictor = PREDICTORS.register
make_predictor = PREDICTORS.make
