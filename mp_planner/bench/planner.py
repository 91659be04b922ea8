"""Planner benchmark: solve time of the MPC through each solver path on the same problems.

The policy (its planner on the default path, CLARABEL through cvxpy) drives; before each of
its steps the other planners are put in the same state (previous plan, last control) and plan
from the same scene and prediction, so every path solves the very same sequence of QPs.
Agreement: the share of steps on which a path picks the same variant (go / brake / soft /
emergency) as the default, and how far its plan's positions lie from the default's on those
steps (metres, the largest over the horizon).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import envs

SOLVER_PATHS = ("CLARABEL", "OSQP", "OSQP-direct")
"""cvxpy + Clarabel (the default), cvxpy + OSQP (warm-started), and OSQP updated in place."""


def bench_solvers(
    scenario: str, steps: int, policy_name: str = "mpc-multipath", seed: int = 0
) -> dict[str, dict[str, float]]:
    """Per solver path: solve ms (median, p99 of a policy step's solves) and agreement."""
    from mp_planner.observation import scene_from_observation
    from mp_planner.planning.mpc import MpcPlanner
    from policies import make_policy

    env = envs.make(scenario)
    policy = make_policy(policy_name)
    policy.bind_env(env)
    main_solver = policy.config.solver
    shadows = {
        name: MpcPlanner(replace(policy.config, solver=name))
        for name in SOLVER_PATHS
        if name != main_solver
    }
    solve_ms: dict[str, list[float]] = {name: [] for name in (main_solver, *shadows)}
    same: dict[str, list[bool]] = {name: [] for name in shadows}
    gap: dict[str, list[float]] = {name: [] for name in shadows}
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    for shadow in shadows.values():
        shadow.reset()
    taken = 0
    while taken < steps:
        previous, u_applied = policy.planner.previous, policy.planner.u_applied.copy()
        action = policy.act(obs)
        plan, prediction = policy.last_plan, policy.last_prediction
        solve_ms[main_solver].append(plan.solve_ms)
        scene = scene_from_observation(obs, env.road_map)
        for name, shadow in shadows.items():
            shadow.previous, shadow.u_applied = previous, u_applied.copy()
            other = shadow.plan(scene, prediction)
            solve_ms[name].append(other.solve_ms)
            same[name].append(other.variant == plan.variant)
            if other.variant == plan.variant:
                diff = np.linalg.norm(other.states[:, :2] - plan.states[:, :2], axis=-1)
                gap[name].append(float(diff.max()))
        taken += 1
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            obs, _ = env.reset(seed=seed)
            policy.reset(obs, env.road_map)
            for shadow in shadows.values():
                shadow.reset()
    env.close()
    out = {}
    for name, times in solve_ms.items():
        row = {
            "solve_ms_median": float(np.median(times)),
            "solve_ms_p99": float(np.percentile(times, 99)),
        }
        if name in shadows:
            row["same_variant"] = float(np.mean(same[name]))
            row["position_gap_m_median"] = float(np.median(gap[name])) if gap[name] else None
            row["position_gap_m_p99"] = float(np.percentile(gap[name], 99)) if gap[name] else None
        out[name] = row
    return out
