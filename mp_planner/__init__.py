"""mp_planner: MultiPath behavior prediction and a chance-constrained MPC ego planner.

The core — records (:mod:`.types`), geometry, prediction, predictors, models, planning,
metrics, raster, anchors, data loading, training and evaluation on a dataset — never imports
the simulator (``envs``, ``policies``, ``highway_env``) nor torchrl's collectors, so it runs
wherever scenes come from. Only the entry points that drive the simulator do, listed in
:data:`SIMULATOR_ENTRY_POINTS` (a test imports everything else in a fresh interpreter and
checks).
"""

from __future__ import annotations

from mp_planner.gym_ids import register_envs

__version__ = "0.1.0"

SIMULATOR_ENTRY_POINTS: tuple[str, ...] = (
    "mp_planner.rollout",  # closed-loop episodes
    "mp_planner.calibrate",  # the planner's covariance scale, in closed loop
    "mp_planner.data.build",  # datasets from TorchRL collectors
    "mp_planner.data.__main__",
    "mp_planner.online",  # training inside collectors
    "mp_planner.bench",  # every speed claim, the simulator's included
    "mp_planner.evaluate",  # the plan divergence rebuilds routes with the scenarios' settings
    "mp_planner.rl",  # the learned planner trains inside collectors
)
"""Modules (and packages, with everything below them) that may import the simulator."""

register_envs()  # gym.make("mp_planner/Intersection-v0") works after `import mp_planner`
