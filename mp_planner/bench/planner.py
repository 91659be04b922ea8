"""Planner benchmark: the whole of ``plan`` and the QP solve alone, for every solver path, on
the same problems.

The policy (its planner on the default path) drives; before each of its steps the other
planners are put in the same state (previous plan, last control) and plan from the same scene
and prediction, so every path solves the very same sequence of QPs. Per path: ``plan`` ms
(row building, tree, QP update and solve: everything but prediction) and solve ms, median and
99th percentile; failed solves (emergency fallback); and agreement with the default path: the
largest distance between their branch positions over the horizon (metres), median and p99.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

import envs

SOLVER_PATHS = {
    "PIQP": {"solver": "PIQP", "compact_rows": True, "solver_settings": {}},
    "PIQP full rows": {"solver": "PIQP", "compact_rows": False, "solver_settings": {}},
    "PIQP sparse_ldlt": {
        "solver": "PIQP",
        "compact_rows": True,
        "solver_settings": {"kkt_solver": "sparse_ldlt"},
    },
    "OSQP": {"solver": "OSQP", "compact_rows": True, "solver_settings": {}},
}
"""Each path's planner options, each but the default's one change from it: PIQP (the default,
interior point, its KKT system factored with the inequalities condensed, each step's QP on
only as many rows a node as the step uses: ``compact_rows``), the same on all ``max_rows``
rows a node (the default before commit ff62adb, 2026-12-23), PIQP with its own default
factorization (``sparse_ldlt``, the planner's before commit 39085a4, 2026-12-22), and OSQP (ADMM,
warm-started); all updated in place. The path whose options the policy's match is its own;
the others plan in its shadow."""


def bench_solvers(
    scenario: str, steps: int, policy_name: str = "mpc-multipath", seed: int = 0
) -> dict[str, dict[str, float]]:
    """Per solver path: plan and solve ms (median, p99), failures and agreement."""
    from mp_planner.observation import scene_from_observation
    from mp_planner.planning.mpc import MpcPlanner
    from policies import make_policy

    env = envs.make(scenario)
    policy = make_policy(policy_name)
    policy.bind_env(env)
    main_solver = next(
        (
            name
            for name, options in SOLVER_PATHS.items()
            if all(getattr(policy.config, key) == value for key, value in options.items())
        ),
        None,
    )
    if main_solver is None:
        raise ValueError(
            f"policy {policy_name!r} plans on none of the benchmarked solver paths {SOLVER_PATHS}"
        )
    shadows = {
        name: MpcPlanner(replace(policy.config, **options))
        for name, options in SOLVER_PATHS.items()
        if name != main_solver
    }
    names = (main_solver, *shadows)
    plan_ms: dict[str, list[float]] = {name: [] for name in names}
    solve_ms: dict[str, list[float]] = {name: [] for name in names}
    failed: dict[str, int] = dict.fromkeys(names, 0)
    gap: dict[str, list[float]] = {name: [] for name in shadows}
    agents: list[int] = []
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    taken = 0
    while taken < steps:
        previous, u_applied = policy.planner.previous, policy.planner.u_applied.copy()
        action = policy.act(obs)
        step = policy.telemetry()
        plan, prediction = step.plan, step.prediction
        plan_ms[main_solver].append(step.plan_ms)
        solve_ms[main_solver].append(plan.solve_ms)
        failed[main_solver] += plan.fallback
        agents.append(plan.telemetry.agents)
        scene = scene_from_observation(obs, env.road_map)
        for name, shadow in shadows.items():
            shadow.previous, shadow.u_applied = previous, u_applied.copy()
            start = time.perf_counter()
            other = shadow.plan(scene, prediction)
            plan_ms[name].append(1e3 * (time.perf_counter() - start))
            solve_ms[name].append(other.solve_ms)
            failed[name] += other.fallback
            if not (other.fallback or plan.fallback):
                diff = other.branch_states[..., :2] - plan.branch_states[..., :2]
                gap[name].append(float(np.linalg.norm(diff, axis=-1).max()))
        taken += 1
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            obs, _ = env.reset(seed=seed)
            policy.reset(obs, env.road_map)
    env.close()
    out = {}
    for name in names:
        row = {
            "plan_ms_median": float(np.median(plan_ms[name])),
            "plan_ms_p99": float(np.percentile(plan_ms[name], 99)),
            "solve_ms_median": float(np.median(solve_ms[name])),
            "solve_ms_p99": float(np.percentile(solve_ms[name], 99)),
            "failed_steps": failed[name],
            "steps": steps,
            "agents_max": int(max(agents)),
        }
        if name in shadows:
            row["position_gap_m_median"] = float(np.median(gap[name])) if gap[name] else None
            row["position_gap_m_p99"] = float(np.percentile(gap[name], 99)) if gap[name] else None
        out[name] = row
    return out


def bench_deciding(
    scenario: str, steps: int, policy_name: str = "mpc-multipath", seed: int = 0
) -> dict[str, dict[str, float]]:
    """The deciding planner (``+decide=true``) drives; in its shadow, on the same scenes and
    predictions, today's planner (the same policy without ``decide``) and the deciding one on
    OSQP. Per path: ``plan`` ms and solve ms (median, p99), failed solves; for the deciding
    paths also the occupancy's and the search's ms; for the shadows the largest distance of
    their plan's positions from the driving plan's over the horizon, m (median, p99); and
    ``plan_over_today``: the path's median ``plan`` ms over today's planner's."""
    from mp_planner.observation import scene_from_observation
    from mp_planner.planning.mpc import MpcPlanner
    from policies import make_policy

    env = envs.make(scenario)
    policy = make_policy(f"{policy_name}+decide=true")
    policy.bind_env(env)
    if policy.config.solver != "PIQP":
        raise ValueError(f"policy {policy_name!r} must plan on PIQP, got {policy.config.solver}")
    shadows = {
        "today's planner": MpcPlanner(replace(policy.config, decide=False)),
        # the search is deterministic: OSQP solves the same decision's QP
        "deciding, OSQP": MpcPlanner(replace(policy.config, solver="OSQP")),
    }
    names = ("deciding, PIQP", *shadows)
    times = {name: {"plan": [], "solve": [], "occupancy": [], "search": []} for name in names}
    failed: dict[str, int] = dict.fromkeys(names, 0)
    gap: dict[str, list[float]] = {name: [] for name in shadows}
    agents: list[int] = []
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    for _ in range(steps):
        u_applied = policy.planner.u_applied.copy()
        action = policy.act(obs)
        step = policy.telemetry()
        plan, prediction = step.plan, step.prediction
        _record(times["deciding, PIQP"], step.plan_ms, plan)
        failed["deciding, PIQP"] += plan.fallback
        agents.append(plan.telemetry.agents)
        scene = scene_from_observation(obs, env.road_map)
        for name, shadow in shadows.items():
            shadow.u_applied = u_applied.copy()
            start = time.perf_counter()
            other = shadow.plan(scene, prediction)
            _record(times[name], 1e3 * (time.perf_counter() - start), other)
            failed[name] += other.fallback
            if not (other.fallback or plan.fallback):
                gap[name].append(
                    float(np.linalg.norm(other.states[:, :2] - plan.states[:, :2], axis=-1).max())
                )
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            obs, _ = env.reset(seed=seed)
            policy.reset(obs, env.road_map)
            for shadow in shadows.values():
                shadow.reset()
    env.close()
    today = float(np.median(times["today's planner"]["plan"]))
    out = {}
    for name in names:
        row: dict[str, float] = {
            "steps": steps,
            "failed_steps": failed[name],
            "agents_max": int(max(agents)),
        }
        for stage, values in times[name].items():
            if values:
                row[f"{stage}_ms_median"] = float(np.median(values))
                row[f"{stage}_ms_p99"] = float(np.percentile(values, 99))
        row["plan_over_today"] = row["plan_ms_median"] / today
        if name in shadows:
            row["position_gap_m_median"] = float(np.median(gap[name])) if gap[name] else None
            row["position_gap_m_p99"] = float(np.percentile(gap[name], 99)) if gap[name] else None
        out[name] = row
    return out


def _record(times: dict[str, list[float]], plan_ms: float, plan) -> None:
    """Appends one step's ``plan`` ms and its stages' (the plan's telemetry; the occupancy and
    the search where they ran) to ``times``."""
    times["plan"].append(plan_ms)
    times["solve"].append(plan.solve_ms)
    if plan.telemetry.search_ms > 0:
        times["occupancy"].append(plan.telemetry.occupancy_ms)
        times["search"].append(plan.telemetry.search_ms)
