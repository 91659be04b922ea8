"""One closed-loop episode: a policy drives an env from a seed, and what it did.

:func:`run_episode` is the unit every runner (:mod:`.runner`), benchmark and test drives;
:class:`EpisodeResult` is its typed record, the rows of the rollout's JSON, and
:class:`EpisodeFailure` the record of one that raised instead (the runners make those).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

import envs
from mp_planner.metrics import comfort, time_to_collision
from mp_planner.metrics.chance import chance_violations
from mp_planner.metrics.failures import classify, lane_ahead_blocked, past_yield_line
from mp_planner.types import Feature

OUTCOMES = ("success", "collision", "off_road", "timeout")
TTC_THRESHOLD = 0.95  # [s] the share of steps below it is reported


@dataclass(frozen=True)
class EpisodeResult:
    """One closed-loop episode.

    Attributes:
        scenario, policy, seed: what ran.
        outcome: one of :data:`OUTCOMES`.
        steps: policy steps driven.
        mean_speed_mps: mean ego speed.
        progress_m: metres along the route from start to end.
        min_ttc_s: smallest constant-velocity time to collision over the steps (inf: none;
            null in the JSON, which has no infinity).
        ttc_below_0_95_frac: share of steps with TTC < 0.95 s.
        min_distance_m: smallest centre-to-centre distance to another vehicle.
        jerk_rms: RMS longitudinal jerk, m/s³.
        comfort_violation_frac: share of steps outside nuPlan's comfort limits.
        fallback_rate: share of steps that fell back to the emergency brake (MPC only).
        slack_rate: share of steps whose plan needed the slack re-solve (MPC only): no
            hard-feasible variant, collision rows relaxed.
        chance_violated, chance_total: π-weighted (agent, mode, step) chance constraints that
            the realized traffic violated, and all that could be checked (MPC only; see
            :mod:`mp_planner.metrics.chance`).
        policy_ms: wall time of each ``act`` call: median and 99th percentile.
        plan_ms_median, plan_ms_p99, predict_ms_median: MPC planning and prediction times
            (NaN for policies without them).
        wall_s: wall time of the episode.
        failure: why it failed (:mod:`mp_planner.metrics.failures`; "" for a success);
        collided_with, collision_side: the other vehicle of a collision and where it was.
    """

    scenario: str
    policy: str
    seed: int
    outcome: str
    steps: int
    mean_speed_mps: float
    progress_m: float
    min_ttc_s: float
    ttc_below_0_95_frac: float
    min_distance_m: float
    jerk_rms: float
    comfort_violation_frac: float
    fallback_rate: float
    slack_rate: float
    chance_violated: float
    chance_total: float
    policy_ms_median: float
    policy_ms_p99: float
    plan_ms_median: float
    plan_ms_p99: float
    predict_ms_median: float
    wall_s: float
    failure: str = ""
    collided_with: int = -1
    collision_side: str = ""

    def __post_init__(self) -> None:
        # a record read back from its JSON (EpisodeResult(**e)): null was inf for the "no
        # conflict / nobody near" minima and NaN (not measured) for the rest
        for name in ("min_ttc_s", "min_distance_m"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, float("inf"))
        timings = ("policy_ms_median", "policy_ms_p99", "plan_ms_median", "plan_ms_p99")
        for name in (*timings, "predict_ms_median"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, float("nan"))


@dataclass(frozen=True)
class EpisodeFailure:
    """An episode that raised instead of finishing: what ran and the error.

    Attributes:
        scenario, policy, seed: what ran (``seed`` reproduces it).
        error: ``"ExceptionType: message"``.
        traceback: the formatted traceback, from the process that ran the episode.
    """

    scenario: str
    policy: str
    seed: int
    error: str
    traceback: str


def _scene_safety(scene) -> tuple[float, float]:
    """(TTC [s], min centre distance [m]) of the ego against every other vehicle now."""
    if scene.num_agents < 2:
        return float("inf"), float("inf")
    e, others = scene.ego_index, np.arange(scene.num_agents) != scene.ego_index
    xy, heading, speed = scene.current_xy, scene.heading[:, -1], scene.speed[:, -1]
    ttc = time_to_collision(xy[e], heading[e], speed[e], xy[others], heading[others], speed[others])
    return ttc, float(np.linalg.norm(xy[others] - xy[e], axis=-1).min())


def run_episode(
    env: envs.DrivingEnv,
    policy,
    seed: int,
    frames: list[np.ndarray] | None = None,
    trace: list | None = None,
) -> EpisodeResult:
    """Drives one episode of ``env`` with ``policy`` from ``seed``.

    With ``frames``, a picture of every step is appended to it (see :mod:`mp_planner.viz`);
    with ``trace``, a :class:`~.trace.TraceStep` of every step.
    """
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    progress0 = info["route_progress"]
    speeds, headings, ttcs, dists, act_ms, blocked, inside = [], [], [], [], [], [], []
    fallbacks = slacked = 0
    speeds.append(float(obs["ego"][Feature.SPEED]))
    headings.append(float(obs["ego"][Feature.HEADING]))
    trails: dict[int, list[np.ndarray]] = {}
    plans: list = []  # the plan of each step (None for policies without one)
    plan_ms, predict_ms = [], []
    realized: list[dict[int, tuple[np.ndarray, float]]] = []  # agents after each step
    while True:
        if frames is not None:
            from mp_planner.viz import draw_frame

            scene = info["scene"]
            for tid, xy in zip(scene.track_ids.tolist(), scene.current_xy, strict=True):
                trails.setdefault(tid, []).append(xy)
        t0 = time.perf_counter()
        action = policy.act(obs)
        act_ms.append(1e3 * (time.perf_counter() - t0))
        step = policy.telemetry()
        plan = step.plan
        plan_ms += [step.plan_ms] if np.isfinite(step.plan_ms) else []
        predict_ms += [step.predict_ms] if np.isfinite(step.predict_ms) else []
        fallbacks += plan is not None and plan.variant == "emergency"
        slacked += plan is not None and plan.variant == "soft"
        plans.append(plan)
        if trace is not None:
            from mp_planner.rollout.trace import trace_step

            trace.append(trace_step(len(act_ms) - 1, info["scene"], action, step))
        if frames is not None:
            frames.append(
                draw_frame(
                    info["scene"],
                    step.prediction,
                    plan,
                    trails,
                    title=f"{env.scenario} / {policy.name}  seed {seed}  "
                    f"t = {info['scene'].time:.1f} s",
                )
            )
        obs, _, terminated, truncated, info = env.step(action)
        speeds.append(float(obs["ego"][Feature.SPEED]))
        headings.append(float(obs["ego"][Feature.HEADING]))
        scene = info["scene"]
        if policy.plans:  # realized traffic, only needed to check the plans
            realized.append(
                {
                    int(tid): (scene.current_xy[a].copy(), float(scene.heading[a, -1]))
                    for a, tid in enumerate(scene.track_ids)
                }
            )
        ttc, dist = _scene_safety(scene)
        blocked.append(lane_ahead_blocked(scene))
        inside.append(past_yield_line(scene))
        ttcs.append(ttc)
        dists.append(dist)
        if terminated or truncated:
            break
    steps = len(act_ms)
    chance_violated = chance_total = 0.0
    for k, plan in enumerate(plans):
        if plan is not None:
            v, t = chance_violations(plan, realized[k:])
            chance_violated += v
            chance_total += t
    ride = comfort(np.asarray(speeds), np.asarray(headings), env.dt) if steps >= 2 else None
    failure = classify(
        info["outcome"], scene, np.asarray(speeds[1:]), np.asarray(blocked), np.asarray(inside)
    )
    plan_ms, predict_ms = plan_ms or [float("nan")], predict_ms or [float("nan")]
    return EpisodeResult(
        scenario=env.scenario,
        policy=policy.name,
        seed=seed,
        outcome=info["outcome"],
        steps=steps,
        mean_speed_mps=float(np.mean(speeds[1:])),
        progress_m=float(info["route_progress"] - progress0),
        min_ttc_s=float(min(ttcs)),
        ttc_below_0_95_frac=float(np.mean(np.asarray(ttcs) < TTC_THRESHOLD)),
        min_distance_m=float(min(dists)),
        jerk_rms=ride.jerk_rms if ride else 0.0,
        comfort_violation_frac=ride.violation_frac if ride else 0.0,
        fallback_rate=fallbacks / steps,
        slack_rate=slacked / steps,
        chance_violated=chance_violated,
        chance_total=chance_total,
        policy_ms_median=float(np.median(act_ms)),
        policy_ms_p99=float(np.percentile(act_ms, 99)),
        plan_ms_median=float(np.median(plan_ms)),
        plan_ms_p99=float(np.percentile(plan_ms, 99)),
        predict_ms_median=float(np.median(predict_ms)),
        wall_s=time.perf_counter() - start,
        failure=failure.failure,
        collided_with=failure.collided_with,
        collision_side=failure.collision_side,
    )
