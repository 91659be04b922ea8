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
from dataclasses import dataclass, field, replace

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
    from mp_planner.planning.mpc import MpcPlanner
    from policies import make_policy

    policy = make_policy(policy_name)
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
    # every path solves the very QPs of the driving one: its previous plan too
    runs = _drive(scenario, policy, main_solver, shadows, steps, seed, share_previous=True)
    return runs.rows(lambda plan: plan.branch_states[..., :2])


def bench_deciding(
    scenario: str, steps: int, policy_name: str = "mpc-multipath", seed: int = 0
) -> dict[str, dict[str, float]]:
    """The deciding planner (``+decide=true``) drives; in its shadow, on the same scenes and
    predictions, the tree (the same policy with ``decide=false``) and the deciding one on
    OSQP. Per path: ``plan`` ms and solve ms (median, p99), failed solves; for the deciding
    paths also the occupancy's and the search's ms; for the shadows the largest distance of
    their plan's positions from the driving plan's over the horizon, m (median, p99); and
    ``plan_over_tree``: the path's median ``plan`` ms over the tree's."""
    from mp_planner.planning.mpc import MpcPlanner
    from policies import make_policy

    policy = make_policy(f"{policy_name}+decide=true")
    if policy.config.solver != "PIQP":
        raise ValueError(f"policy {policy_name!r} must plan on PIQP, got {policy.config.solver}")
    shadows = {
        "tree (+decide=false)": MpcPlanner(replace(policy.config, decide=False)),
        # the search is deterministic: OSQP solves the same decision's QP
        "deciding, OSQP": MpcPlanner(replace(policy.config, solver="OSQP")),
    }
    # the tree keeps its own previous plan (its tree warm-starts from it)
    runs = _drive(scenario, policy, "deciding, PIQP", shadows, steps, seed, share_previous=False)
    out = runs.rows(lambda plan: plan.states[:, :2])
    tree = out["tree (+decide=false)"]["plan_ms_median"]
    for row in out.values():
        row["plan_over_tree"] = row["plan_ms_median"] / tree
    return out


@dataclass
class _Runs:
    """Per path: each step's ``plan`` ms and its stages' (``times``), failed solves, the
    plans' positions (``plans``: the driving path's first), and the agents of every step."""

    steps: int
    times: dict[str, dict[str, list[float]]]
    failed: dict[str, int]
    plans: dict[str, list]
    agents: list[int] = field(default_factory=list)

    def rows(self, positions) -> dict[str, dict[str, float]]:
        """Median and p99 of every stage a path ran, its failures, and for each shadow the
        largest distance of ``positions(plan)`` from the driving plan's over the horizon,
        metres (median, p99; steps where either fell back left out)."""
        driving, *shadows = self.plans
        out = {}
        for name in self.plans:
            row: dict[str, float] = {
                "steps": self.steps,
                "failed_steps": self.failed[name],
                "agents_max": int(max(self.agents)),
            }
            for stage, values in self.times[name].items():
                if values:
                    row[f"{stage}_ms_median"] = float(np.median(values))
                    row[f"{stage}_ms_p99"] = float(np.percentile(values, 99))
            if name in shadows:
                gap = [
                    float(np.linalg.norm(positions(other) - positions(plan), axis=-1).max())
                    for plan, other in zip(self.plans[driving], self.plans[name], strict=True)
                    if not (other.fallback or plan.fallback)
                ]
                row["position_gap_m_median"] = float(np.median(gap)) if gap else None
                row["position_gap_m_p99"] = float(np.percentile(gap, 99)) if gap else None
            out[name] = row
        return out


def _drive(
    scenario: str, policy, driving: str, shadows: dict, steps: int, seed: int, share_previous: bool
) -> _Runs:
    """``policy`` drives ``steps`` steps of seeded episodes of ``scenario`` (the next seed
    after each end); before each of its steps every shadow planner is given its last control
    (and with ``share_previous`` its previous plan) and plans the same scene and prediction."""
    from mp_planner.observation import scene_from_observation

    env = envs.make(scenario)
    policy.bind_env(env)
    names = (driving, *shadows)
    runs = _Runs(
        steps=steps,
        times={n: {"plan": [], "solve": [], "occupancy": [], "search": []} for n in names},
        failed=dict.fromkeys(names, 0),
        plans={n: [] for n in names},
    )
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    for _ in range(steps):
        previous, u_applied = policy.planner.previous, policy.planner.u_applied.copy()
        action = policy.act(obs)
        step = policy.telemetry()
        _record(runs, driving, step.plan_ms, step.plan)
        runs.agents.append(step.plan.telemetry.agents)
        scene = scene_from_observation(obs, env.road_map)
        for name, shadow in shadows.items():
            if share_previous:
                shadow.previous = previous
            shadow.u_applied = u_applied.copy()
            start = time.perf_counter()
            other = shadow.plan(scene, step.prediction)
            _record(runs, name, 1e3 * (time.perf_counter() - start), other)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            obs, _ = env.reset(seed=seed)
            policy.reset(obs, env.road_map)
            if not share_previous:
                for shadow in shadows.values():
                    shadow.reset()
    env.close()
    return runs


def _record(runs: _Runs, name: str, plan_ms: float, plan) -> None:
    """Keeps one step's plan of path ``name``: its ``plan`` ms, its stages' (the plan's
    telemetry; the occupancy and the search where they ran) and whether it fell back."""
    times = runs.times[name]
    times["plan"].append(plan_ms)
    times["solve"].append(plan.solve_ms)
    if plan.telemetry.search_ms > 0:
        times["occupancy"].append(plan.telemetry.occupancy_ms)
        times["search"].append(plan.telemetry.search_ms)
    runs.failed[name] += plan.fallback
    runs.plans[name].append(plan)
