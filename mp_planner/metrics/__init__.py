"""Closed-loop metrics: time to collision, comfort (nuPlan thresholds), progress."""

from __future__ import annotations

from mp_planner.metrics.comfort import COMFORT_LIMITS, ComfortReport, comfort
from mp_planner.metrics.ttc import boxes_overlap, time_to_collision

__all__ = ["COMFORT_LIMITS", "ComfortReport", "boxes_overlap", "comfort", "time_to_collision"]
