"""Deciding the crossing first (``MpcConfig.decide``): the speed search (:mod:`.speed_search`)
over the route's s–t occupancy (:mod:`.occupancy`) chooses, for every predicted mode,
pass-before or yield; the QP then tracks the decided speeds with rows on the decided side of
each region (:mod:`.homotopy`), each region widened by its own margin."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from mp_planner.geometry import curvature_at, curve_speed
from mp_planner.planning.config import MpcConfig
from mp_planner.planning.footprint import agent_boxes, separating_rows
from mp_planner.planning.homotopy import decision_rows
from mp_planner.planning.occupancy import Occupancy, route_occupancy
from mp_planner.planning.plan import PlanRows, PlanTelemetry
from mp_planner.planning.speed_search import SearchConfig, SpeedDecision, search
from mp_planner.planning.vehicle_model import BicycleModel
from mp_planner.prediction import Prediction
from mp_planner.types import Route, Scene


def decide(
    scene: Scene,
    prediction: Prediction,
    x0: np.ndarray,
    s0: float,
    ego_half: tuple[float, float],
    a_prev: float,
    route_speed: Callable[[np.ndarray], np.ndarray],
    cfg: MpcConfig,
    model: BicycleModel,
) -> tuple[np.ndarray, Occupancy, SpeedDecision, np.ndarray, tuple[float, float]]:
    """The speed search over the route's occupancy, each region widened by its margin
    (:func:`decision_margins`): the decided speeds [N + 1] (m/s), the occupancy, the decision,
    the margins [M] and the wall time of the occupancy and of the search, ms.

    Args:
        x0, s0: the ego's state (world) and arc length on the route; a_prev: the acceleration
            applied last step, m/s².
        route_speed: the route's own reference speed [m/s] at arc lengths of the route (the
            search caps it at the curve's speed, as the planner's speed profile does).
    """
    share = SearchConfig.entered_share
    start = time.perf_counter()
    occupancy = route_occupancy(
        scene,
        prediction,
        scene.route,
        s0,
        epsilon_mode=cfg.epsilon * (1.0 - share),  # Σ_k π_k ε_k + Σ_entered π ≤ ε
        steps=cfg.search_steps,
        agent_radius=cfg.agent_radius,
        standing_speed=cfg.standing_speed,
        follower_distance=cfg.follower_distance,
        max_acceleration=cfg.acceleration_range[1],
        sigma_steps=cfg.horizon,
    )
    occupied = time.perf_counter()
    margins = decision_margins(occupancy, float(x0[3]), cfg, model)
    line = scene.route.yield_arc_length
    # the reference speed as knots a metre apart over what the ego can reach: the search
    # interpolates them (the curvature at every candidate would cost more than it)
    reach = float(x0[3]) * cfg.search_steps * model.dt
    reach += 0.5 * cfg.acceleration_range[1] * (cfg.search_steps * model.dt) ** 2
    knots = np.arange(0.0, reach + 2.0, 1.0)
    route = scene.route
    kappa = curvature_at(route.points, s0 + knots, cum=route.arc_length)
    curve = curve_speed(kappa, cfg.max_lateral_acceleration)
    decision = search(
        occupancy,
        float(x0[3]),
        float(a_prev),
        (knots, np.minimum(route_speed(s0 + knots), curve)),
        SearchConfig(
            max_jerk=cfg.max_jerk,
            margin=0.0,
            epsilon=cfg.epsilon,
            entered_share=share,
        ),
        yield_arc_length=None if line is None else float(line) - ego_half[0] - s0,
        speed_limit=(knots, curve),
        margins=margins,
    )
    stage_ms = (1e3 * (occupied - start), 1e3 * (time.perf_counter() - occupied))
    speeds = np.interp(
        np.arange(cfg.horizon + 1), np.arange(len(decision.v)), decision.v
    )  # a search shorter than the horizon holds its last speed
    speeds[0] = float(x0[3])
    return speeds, occupancy, decision, margins, stage_ms


def decision_margins(
    occupancy: Occupancy, v0: float, cfg: MpcConfig, model: BicycleModel
) -> np.ndarray:
    """Metres beyond each region's ends [M]: the base margin and highway-env's substep
    margin at the closing speed along the route of the ego at its reachable speed v_max
    and the region. A crossing's motion is across the route, which the occupancy does not
    see: it closes at v_max + the agent at the same (the worst case); a region moving
    along the route (a leader, a car joining it) at its own speed v_m there: v_max − v_m.
    Traced at the merge (seed 20016, 28406d5): one worst-case margin for all, 4.1 m at
    20 m/s, made braking behind a car cutting in as unclean as driving into it."""
    v_max = v0 + cfg.acceleration_range[1] * model.dt * cfg.horizon
    step = np.diff(0.5 * (occupancy.s_in + occupancy.s_out), axis=1)  # [M, T − 1]
    seen = np.isfinite(step)
    along = np.where(seen, step, 0.0).sum(1) / np.maximum(seen.sum(1), 1) / model.dt
    closing = np.where(occupancy.crossing, 2.0 * v_max, np.maximum(v_max - along, 0.0))
    return cfg.base_margin + model.h * closing


def decided_rows(
    occupancy: Occupancy,
    decision: SpeedDecision,
    margins: np.ndarray,
    route: Route,
    x0: np.ndarray,
    s0: float,
    node_step: np.ndarray,
    node_state: np.ndarray,
    cfg: MpcConfig,
) -> tuple[np.ndarray, np.ndarray, PlanTelemetry]:
    """Rows [V, R, 2], bounds [V, R] on the decided side of every region of the step's
    decision, its margin beyond it, and the step's telemetry."""
    rows = decision_rows(
        occupancy,
        decision,
        route,
        x0[:2],
        s0,
        node_step,
        node_state[:, :2],
        cfg.max_rows,
        margins[:, None],
    )
    risk = float(decision.risk.max()) if len(decision.risk) else 0.0
    telemetry = PlanTelemetry(
        agents=len(np.unique(occupancy.agent)),
        modes=occupancy.num_regions,
        conflicting_modes=int(occupancy.crossing.sum()),
        rows=rows.active,
        overflow=rows.overflow,
        risk_bound=cfg.epsilon * (1.0 - SearchConfig.entered_share) + risk,
    )
    return rows.normals, rows.bounds, telemetry


def decided_plan_rows(
    scene: Scene,
    prediction: Prediction,
    states: np.ndarray,
    ego_half: tuple[float, float],
    occupancy: Occupancy,
    decision: SpeedDecision,
    margins: np.ndarray,
    cfg: MpcConfig,
    dt: float,
) -> PlanRows | None:
    """The rows the deciding plan keeps, as the chance metric reads them: for every region
    the decision passes or yields and every planning step it occupies, the separating axis
    of the planned ego box (``states`` [N + 1, 4], world) and the mode's mean box, with the
    region's margin; None when there is none."""
    n = cfg.horizon
    sided = decision.passed | decision.yielded
    occupied = np.isfinite(occupancy.s_in[:, :n]) & sided[:, None]
    region, column = np.nonzero(occupied)
    if len(region) == 0:
        return None
    agent, mode, step = occupancy.agent[region], occupancy.mode[region], column + 1
    means = prediction.means[agent, mode]  # [P, L, 2]
    xy = means[np.arange(len(region)), column]
    before = means[np.arange(len(region)), np.maximum(column - 1, 0)]
    after = means[np.arange(len(region)), np.maximum(column, 1)]
    motion = np.where((column > 0)[:, None], xy - before, after - means[:, 0])
    _, half, now = agent_boxes(scene, prediction.track_ids[agent])
    moving = np.hypot(*motion.T) > cfg.standing_speed * dt
    heading = np.where(moving, np.arctan2(motion[:, 1], motion[:, 0]), now)
    ego = states[step]
    normal, reach, _ = separating_rows(ego[:, :2], ego[:, 2], ego_half, xy, heading, half)
    margin = margins[region]
    return PlanRows(
        normal=normal,
        bound=np.einsum("pi,pi->p", normal, xy - states[0, :2]) + reach + margin,
        margin=margin,
        step=step,
        branch=np.zeros(len(region), dtype=int),
        track_id=prediction.track_ids[agent],
        mode=mode,
        weight=occupancy.prob[region],
        agent_half=half,
        ego_half=np.asarray(ego_half, dtype=float),
    )
