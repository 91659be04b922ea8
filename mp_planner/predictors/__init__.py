"""Predictors (Scene -> Prediction), registered by name in :data:`PREDICTORS`."""

from __future__ import annotations

from mp_planner.predictors import (
    constant_velocity,  # noqa: F401  (registers "cv")
    learned,  # noqa: F401  (registers every model kind)
    linear,  # noqa: F401  (registers "linear")
)
from mp_planner.predictors.base import PREDICTORS, Predictor, make_predictor, register_predictor

__all__ = ["PREDICTORS", "Predictor", "make_predictor", "register_predictor"]
