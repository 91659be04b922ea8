"""The scenario tree's collision rows: which predicted agents the planner keeps, which of their
modes constrain which branch (:mod:`.contingency`), and the separating-line rows between the
ego's and each mode's boxes (:mod:`.footprint`), Σ-tightened (:mod:`.chance`), that every node
of the tree holds.

Each node is held against the modes its branch carries at its own step; it keeps the R most
binding of those rows (smallest slack at its nominal), the rest are dropped and counted. The
rows the plan satisfies are recorded once each, on the branch the ego follows if that mode
happens (:func:`tree_plan_rows`), for the chance metric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.planning.chance import tightening
from mp_planner.planning.config import MpcConfig
from mp_planner.planning.contingency import ScenarioTree, build_tree, mode_geometry
from mp_planner.planning.footprint import agent_boxes, separating_rows, substep_margin
from mp_planner.planning.plan import PlanRows, PlanTelemetry
from mp_planner.planning.vehicle_model import BicycleModel
from mp_planner.prediction import Prediction
from mp_planner.types import Route, Scene


@dataclass(frozen=True)
class Agents:
    """The predicted agents the rows are built from (ego-centred), M = A·K flattened modes."""

    index: np.ndarray  # [A] into the prediction
    means: np.ndarray  # [A, K, N, 2]
    cov: np.ndarray  # [A, K, N, 2, 2]
    heading: np.ndarray  # [A, K, N]
    velocity: np.ndarray  # [A, K, N, 2]
    half: np.ndarray  # [A, 2]


@dataclass(frozen=True)
class TreeLayout:
    """Where each node of the tree lies: its branch [V] (−1: the shared trunk) and its step
    [V] (1..N)."""

    branch: np.ndarray
    step: np.ndarray


def check_prediction(prediction: Prediction, horizon: int, dt: float) -> None:
    """Refuses a prediction the planner cannot read.

    Raises:
        ValueError: shorter than ``horizon`` steps, or at another step than ``dt`` seconds.
    """
    if prediction.horizon < horizon:
        raise ValueError(f"prediction horizon {prediction.horizon} < planning horizon {horizon}")
    if not np.isclose(prediction.dt, dt):
        raise ValueError(f"prediction step {prediction.dt} s differs from the planner's {dt} s")


def kept_agents(
    scene: Scene, prediction: Prediction | None, x0: np.ndarray, cfg: MpcConfig, dt: float
) -> Agents | None:
    """The agents of ``prediction`` within ``agent_radius`` of the ego's state ``x0`` that are
    not followers, over the horizon; None when none is left.

    Raises:
        ValueError: a prediction shorter than the horizon or at another step than ``dt``.
    """
    n = cfg.horizon
    if prediction is None or prediction.num_agents == 0:
        return None
    check_prediction(prediction, n, dt)
    means = prediction.means[:, :, :n] - x0[:2]
    near = np.linalg.norm(means[:, :, 0], axis=-1).min(axis=1) <= cfg.agent_radius
    # followers: behind the ego and driving its way; it cannot avoid them by planning
    forward = np.array([np.cos(x0[2]), np.sin(x0[2])])
    behind = (means[:, :, 0] @ forward < -cfg.follower_distance).all(axis=1)
    # each predicted track's box and present heading (a default box where the scene lacks it)
    _, halves, headings_now = agent_boxes(scene, prediction.track_ids)
    motion = prediction.means[:, :, min(1, n - 1)] - prediction.means[:, :, 0]
    same_way = np.einsum("ak,akd->ad", prediction.probs, motion) @ forward > 0.0
    near &= ~(behind & same_way)
    if not near.any():
        return None
    index = np.flatnonzero(near)
    means = means[index]
    steps = np.diff(np.concatenate([means[:, :, :1], means], axis=2), axis=2)
    if n > 1:
        steps[:, :, 0] = steps[:, :, 1]
    moving = np.linalg.norm(steps, axis=-1) > cfg.standing_speed * dt
    heading = np.arctan2(steps[..., 1], steps[..., 0])
    # a standing mode keeps the heading the agent has now
    heading = np.where(moving, heading, headings_now[index][:, None, None])
    return Agents(
        index=index,
        means=means,
        cov=prediction.covariances[index][:, :, :n],
        heading=heading,
        velocity=steps / dt,
        half=halves[index],
    )


def tree_rows(
    agents: Agents,
    prediction: Prediction,
    route: Route,
    x0: np.ndarray,
    s0: float,
    lateral_cap: float,
    ego_half: tuple[float, float],
    node_state: np.ndarray,
    brake_xy: np.ndarray,
    layout: TreeLayout,
    cfg: MpcConfig,
    model: BicycleModel,
):
    """The scenario tree over ``agents`` and its rows: (tree, normals [V, R, 2], bounds [V, R]
    (−inf: inactive), the step's telemetry, the record of the active rows).

    Args:
        x0, s0: the ego's state (world) and arc length on ``route``; lateral_cap: how much
            further than the lane limit slack may take its centre, metres.
        node_state: [V, 4] each node's nominal state (ego-centred); brake_xy: [N + 1, 2] the
            braking nominal's positions (ego-centred).
    """
    a_count, k_count = agents.means.shape[:2]
    n = cfg.horizon
    rs, rd, _ = route.project(agents.means + x0[:2])  # [A, K, N]
    agent_radius = np.hypot(agents.half[:, 0], agents.half[:, 1])
    speed_o = np.linalg.norm(agents.velocity, axis=-1)
    v_max = float(x0[3]) + cfg.acceleration_range[1] * model.dt * n
    margin_bound = cfg.base_margin + model.h * (v_max + speed_o)
    in_lane_ahead = (rs > s0) & (
        np.abs(rd) <= cfg.lateral_limit + ego_half[1] + agents.half[:, None, None, 1]
    )  # [A, K, N] the rows' "stay behind it" case
    geometry = mode_geometry(
        agents.means,
        agents.cov,
        agent_radius,
        agents.half[:, 1],
        rs,
        rd,
        s0,
        float(x0[3]),
        float(np.hypot(*ego_half)),
        ego_half[0],
        ego_half[1],
        cfg.lateral_limit + lateral_cap,
        cfg.acceleration_range[1],
        model.dt,
        margin_bound,
        lane_ahead=in_lane_ahead if cfg.lane_conflicts else None,
    )
    probs = prediction.probs[agents.index]
    tree = build_tree(
        probs,
        geometry,
        cfg.branches,
        cfg.epsilon,
        cfg.drop_fraction,
        cfg.charge_fraction,
    )
    normals, bounds, counts, detail = _rows(
        agents, tree, node_state, brake_xy, ego_half, in_lane_ahead, layout, cfg, model.h
    )
    overflow, active = counts
    crit = tuple(
        int(prediction.track_ids[agents.index[j]]) if j >= 0 else -1 for j in tree.critical
    )
    telemetry = PlanTelemetry(
        agents=a_count,
        modes=a_count * k_count,
        irrelevant_modes=int((~geometry.relevant).sum()),
        conflicting_modes=int(geometry.conflict.sum()),
        rows=active,
        overflow=overflow,
        critical=crit,
        risk_bound=float(tree.bound(probs).max()),
    )
    return tree, normals, bounds, telemetry, detail


def _rows(
    agents: Agents,
    tree: ScenarioTree,
    node_state: np.ndarray,
    brake_xy: np.ndarray,
    ego_half: tuple[float, float],
    in_lane_ahead: np.ndarray,
    layout: TreeLayout,
    cfg: MpcConfig,
    substep: float,
):
    """Rows per node [V, R] (normals, bounds), the counts (dropped, active) and the record
    of the active ones.

    Only the (node, agent, mode, step) tuples that constrain a node are built: every node
    against its modes at its own step. Each node keeps the R most binding of them
    (smallest slack at its nominal)."""
    v_count, r_count = len(layout.branch), cfg.max_rows
    k_count = tree.risks.shape[1]
    branch = layout.branch
    # which (agent, mode) constrains which node: trunk nodes every kept relevant mode
    mask = np.where(
        (branch < 0)[:, None, None], tree.trunk[None], tree.member[np.maximum(branch, 0)]
    )  # [V, A, K]
    node, agent, mode = np.nonzero(mask)
    t = layout.step[node] - 1  # 0-based prediction step of each pair
    p_nom = node_state[node, :2]
    psi_e = node_state[node, 2]
    speed = node_state[node, 3]
    if len(node) == 0:
        empty = np.zeros(0, dtype=int)
        detail = {
            "node": empty,
            "pair": empty,
            "normal": np.zeros((0, 2)),
            "bound": np.zeros(0),
            "margin": np.zeros(0),
        }
        return (
            np.zeros((v_count, r_count, 2)),
            np.full((v_count, r_count), -np.inf),
            (0, 0),
            detail,
        )
    c = agents.means[agent, mode, t]  # [P, 2]
    psi_o = agents.heading[agent, mode, t]
    half = agents.half[agent]
    normal, reach, gap = separating_rows(p_nom, psi_e, ego_half, c, psi_o, half)
    # a nominal that runs into the agent picks its side badly, and one that jumps past a
    # car ahead in the ego's lane would plan to drive through it: take the braking
    # nominal's axis there (stay on this side of the agent, as a yielding driver does)
    redo = (gap < 0.0) | in_lane_ahead[agent, mode, t]
    if redo.any():
        n_b, reach_b, gap_b = separating_rows(
            brake_xy[t[redo]],
            psi_e[redo],
            ego_half,
            c[redo],
            psi_o[redo],
            half[redo],
        )
        use = (gap[redo] < 0.0) & (gap_b > gap[redo]) | in_lane_ahead[agent, mode, t][redo]
        idx = np.flatnonzero(redo)[use]
        normal[idx], reach[idx] = n_b[use], reach_b[use]
    ego_vel = speed[:, None] * np.column_stack([np.cos(psi_e), np.sin(psi_e)])
    agent_vel = agents.velocity[agent, mode, t]
    risk = np.minimum(tree.risks[agent, mode], 0.5)
    margin = cfg.base_margin + substep_margin(normal, ego_vel, agent_vel, substep)
    tight = tightening(risk, normal, agents.cov[agent, mode, t])
    bound = np.einsum("pi,pi->p", normal, c) + reach + margin + tight
    slack_nom = np.einsum("pi,pi->p", normal, p_nom) - bound
    # the R most binding pairs of each node: sort by (node, slack), rank within the node
    order = np.lexsort((slack_nom, node))
    sorted_node = node[order]
    first = np.searchsorted(sorted_node, sorted_node, side="left")
    rank = np.arange(len(order)) - first
    keep = order[rank < r_count]
    slot = rank[rank < r_count]
    normals = np.zeros((v_count, r_count, 2))
    bounds = np.full((v_count, r_count), -np.inf)
    normals[node[keep], slot] = normal[keep]
    bounds[node[keep], slot] = bound[keep]
    detail = {
        "node": node[keep],
        "pair": agent[keep] * k_count + mode[keep],
        "normal": normal[keep],
        "bound": bound[keep],
        "margin": margin[keep],
    }
    return normals, bounds, (len(node) - len(keep), len(keep)), detail


def tree_plan_rows(
    detail: dict,
    agents: Agents,
    tree: ScenarioTree,
    prediction: Prediction,
    best: int,
    ego_half: tuple[float, float],
    layout: TreeLayout,
) -> PlanRows:
    """Each (agent, mode, step) once, on the branch the ego follows if that mode happens:
    the critical agent's branch for its conflicting modes, else the likeliest branch
    (``best``)."""
    k_count = tree.risks.shape[1]
    agent, mode = np.divmod(detail["pair"], k_count)
    node = detail["node"]
    branch = layout.branch[node]
    own = np.full(tree.risks.shape, best)
    for g, j in enumerate(tree.critical):
        if j >= 0:
            own[j, tree.member[g, j] & ~tree.member[0, j]] = g
    want = own[agent, mode]
    keep = (branch < 0) | (branch == want)  # trunk rows belong to every branch
    agent, mode, node = agent[keep], mode[keep], node[keep]
    pidx = agents.index[agent]
    return PlanRows(
        normal=detail["normal"][keep],
        bound=detail["bound"][keep],
        margin=detail["margin"][keep],
        step=layout.step[node],
        branch=np.where(layout.branch[node] < 0, want[keep], layout.branch[node]),
        track_id=prediction.track_ids[pidx],
        mode=mode,
        weight=prediction.probs[pidx, mode],
        agent_half=agents.half[agent],
        ego_half=np.asarray(ego_half, dtype=float),
    )
