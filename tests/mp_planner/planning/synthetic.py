"""Synthetic scenes for planner tests: a straight route along +x and static agents."""

from __future__ import annotations

import numpy as np

from mp_planner.prediction import Prediction
from mp_planner.types import RoadMap, Route, Scene


def straight_scene(speed: float = 10.0) -> Scene:
    route = Route(
        lane_keys=(),
        points=np.array([[0.0, 0.0], [200.0, 0.0]]),
        reference_speed=np.array([15.0, 15.0]),
    )
    return Scene(
        scenario="test",
        step=0,
        dt=0.2,
        track_ids=np.array([0]),
        xy=np.zeros((1, 6, 2)),
        heading=np.zeros((1, 6)),
        speed=np.full((1, 6), speed),
        length=np.array([5.0]),
        width=np.array([2.0]),
        valid=np.ones((1, 6), dtype=bool),
        route=route,
        road_map=RoadMap("test", ()),
    )


def static_agent(x: float, y: float = 0.0, horizon: int = 30) -> Prediction:
    means = np.broadcast_to(np.array([x, y]), (1, 1, horizon, 2)).copy()
    return Prediction(np.array([1]), np.ones((1, 1)), means, np.zeros((1, 1, horizon, 2, 2)))
