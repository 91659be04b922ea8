"""mp_planner: MultiPath behavior prediction and a chance-constrained MPC ego planner.

Core modules (types, geometry, ...) never import the simulator packages `envs` or `policies`;
only application entry points such as :mod:`mp_planner.rollout` do.
"""

from __future__ import annotations

from mp_planner.gym_ids import register_envs

__version__ = "0.1.0"

register_envs()  # gym.make("mp_planner/Intersection-v0") works after `import mp_planner`
