"""The ``Predictor`` interface (Scene -> Prediction) and the registry of predictors by name."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from mp_planner.prediction import Prediction
from mp_planner.registry import Registry
from mp_planner.types import Scene


class Predictor(ABC):
    """Predicts the future of the agents of a scene.

    Attributes:
        horizon: T, future steps predicted (``dt`` = the scene's policy step).
        include_ego: whether the ego is predicted too (planners need only the others).
        radius: predict only the agents within this distance of the ego now, metres (None:
            every agent). A planner that ignores agents beyond its own radius sets it
            (:class:`policies.mpc.MpcNetworkPolicy`); evaluation predicts every agent.
    """

    name: ClassVar[str] = ""

    def __init__(
        self, horizon: int = 30, include_ego: bool = False, radius: float | None = None
    ) -> None:
        if int(horizon) != horizon or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1 step, got {horizon}")
        self.horizon = int(horizon)
        self.include_ego = include_ego
        self.radius = radius

    @property
    def radius(self) -> float | None:
        return self._radius

    @radius.setter
    def radius(self, value: float | None) -> None:
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"radius must be a distance > 0 m or None, got {value!r}")
        self._radius = None if value is None else float(value)

    def agent_indices(self, scene: Scene) -> list[int]:
        """Indices on the scene's agent axis of the agents to predict: every one but the ego
        (unless ``include_ego``), within ``radius`` of the ego now if it is set."""
        chosen = [a for a in range(scene.num_agents) if self.include_ego or a != scene.ego_index]
        if self.radius is None or not chosen:
            return chosen
        offset = scene.current_xy[chosen] - scene.current_xy[scene.ego_index]
        near = np.hypot(offset[:, 0], offset[:, 1]) <= self.radius
        return [a for a, keep in zip(chosen, near, strict=True) if keep]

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
