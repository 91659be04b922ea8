"""Planner-centric prediction quality (after Philion et al.'s PKL): how far the planner's plan
given a prediction departs from its plan given the futures that happened.

In a dataset scene the planner (the default :class:`~mp_planner.planning.mpc.MpcPlanner`, a
fresh one each time, on the route of :func:`~mp_planner.data.routes.route_along`) plans twice:
once against the predictor's modes for the scene's agents, once against their realized
futures as certain trajectories (:func:`realized_prediction`: one mode, π = 1, Σ = 0). Both
see the same agents, route and ego state, so a predictor that predicts what happened, with
no spread, scores 0 exactly. At each of :data:`TIMES`:

- **distance** ‖p̂_t − p*_t‖ (m) between the two plans' positions;
- **lag** s*_t − ŝ_t (m), their difference in arc length along the route: positive where the
  prediction held the ego back against the plan that knew the future, negative where it
  pushed it on;

and over the plan's steps up to the last of them, **contact**: whether the ego's box along the
plan given the prediction overlaps an agent's box where that agent really was (its heading
along its realized motion, its present one while it stands), where the plan given the
realized futures makes no contact. A plan that knew the future can meet an agent too — one
that followed the data ego closer than the plan drives — which is nothing the prediction
did; so such scenes count apart (``contact_knowing``).

The realized futures were driven against the data ego's own actions, not the plan's: this is
open loop, what the planner would do next given one prediction or the other.
"""

from __future__ import annotations

import numpy as np

from mp_planner.geometry import project_to_polyline
from mp_planner.metrics.ttc import boxes_overlap
from mp_planner.planning.footprint import agent_boxes
from mp_planner.prediction import Prediction

TIMES = (1.0, 2.0, 3.0)
"""[s] the plan's times compared."""
HELD_BACK = 1.0
"""[m] a lag beyond this (either way) counts as a plan held back or pushed on."""
STANDING_STEP = 0.05
"""[m] a realized step shorter than this keeps the agent's heading (no direction to read)."""


def motion_headings(means: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """[M, T] the heading of each step of ``means`` [M, T, 2] along its motion from the
    position before (``origin`` [M, 2], where the agents are now, before the first); a step
    shorter than :data:`STANDING_STEP` keeps the heading before it, starting from ``heading``
    [M] (the present one)."""
    step = np.diff(means, axis=1, prepend=np.asarray(origin, dtype=float)[:, None])
    out = np.empty(means.shape[:2])
    last = np.asarray(heading, dtype=float).copy()
    for t in range(means.shape[1]):
        moving = np.linalg.norm(step[:, t], axis=-1) >= STANDING_STEP
        last = np.where(moving, np.arctan2(step[:, t, 1], step[:, t, 0]), last)
        out[:, t] = last
    return out


def plan_contact(states: np.ndarray, ego_size, scene, realized: Prediction, steps: int) -> bool:
    """Whether the ego's box along ``states`` [N + 1, 4] (steps 1 … ``steps``; ``ego_size``
    (length, width) m) overlaps a box of ``realized``'s agents (one mode each: their
    positions; sizes, present positions and headings from ``scene``) at the same step."""
    xy = realized.means[:, 0, :steps]  # [M, S, 2]
    rows, half, heading = agent_boxes(scene, realized.track_ids)
    origin = np.where((rows >= 0)[:, None], scene.current_xy[np.maximum(rows, 0)], xy[:, 0])
    agent_heading = motion_headings(xy, origin, heading)
    ego = states[1 : steps + 1]
    hit = boxes_overlap(
        ego[None, :, :2],
        ego[None, :, 2],
        ego_size[0],
        ego_size[1],
        xy,
        agent_heading,
        2.0 * half[:, :1],
        2.0 * half[:, 1:],
    )
    return bool(hit.any())


def realized_prediction(
    track_ids: np.ndarray, future: np.ndarray, mask: np.ndarray, dt: float, steps: int
) -> Prediction:
    """The realized futures as certain trajectories, ``steps`` long.

    Args:
        track_ids: [M] int64; future: [M, T, 2] world metres; mask: [M, T] valid steps, each
            agent with at least one.
        steps: the horizon to give (≥ 1). Past an agent's last valid step (the data's horizon
            or where it left the scene) it goes on at the velocity of its last two valid
            steps (holds, with one); a gap between valid steps is interpolated.
    """
    future = np.asarray(future, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if not mask.any(axis=1).all():
        bad = int(np.flatnonzero(~mask.any(axis=1))[0])
        raise ValueError(f"agent {bad} (track {int(track_ids[bad])}) has no valid future step")
    t_all = np.arange(1, steps + 1, dtype=float)
    means = np.empty((len(future), steps, 2))
    for m in range(len(future)):
        t = np.flatnonzero(mask[m]) + 1.0
        xy = future[m, mask[m]]
        velocity = (xy[-1] - xy[-2]) / (t[-1] - t[-2]) if len(t) > 1 else np.zeros(2)
        for axis in range(2):
            means[m, :, axis] = np.interp(t_all, t, xy[:, axis])
        late = t_all > t[-1]
        means[m, late] = xy[-1] + (t_all[late] - t[-1])[:, None] * velocity
    return Prediction.deterministic(np.asarray(track_ids, dtype=np.int64), means, dt)


def plan_gaps(
    planned: np.ndarray, knowing: np.ndarray, route_points: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """(distance, lag) [len(TIMES)] metres of the plan given the prediction (``planned``
    [N + 1, ≥ 2], its first row now) against the plan given the realized futures
    (``knowing``, the same shape), on the route's polyline ``route_points`` [R, 2]
    (module docstring). ValueError where the plans do not reach the last of :data:`TIMES`."""
    steps = [round(t / dt) for t in TIMES]
    if planned.shape != knowing.shape or steps[-1] >= len(planned):
        raise ValueError(
            f"plans of shapes {planned.shape} and {knowing.shape} at dt {dt:g} s do not both "
            f"reach {TIMES[-1]:g} s (step {steps[-1]})"
        )
    p, k = planned[steps, :2], knowing[steps, :2]
    distance = np.linalg.norm(p - k, axis=-1)
    lag = project_to_polyline(route_points, k)[0] - project_to_polyline(route_points, p)[0]
    return distance, lag


def scene_gaps(planner, scene, prediction: Prediction, realized: Prediction):
    """(distance, lag, contact, contact_knowing) of one scene (its ``route`` set; the ego
    agent 0): ``planner`` (:class:`~mp_planner.planning.mpc.MpcPlanner`) reset and planning
    against ``prediction``, then reset and planning against ``realized``
    (:func:`realized_prediction`), each as a new planner would. ``distance``, ``lag``
    [len(TIMES)] m (:func:`plan_gaps`); ``contact``, ``contact_knowing``: whether each plan
    meets a realized agent up to the last of :data:`TIMES` (:func:`plan_contact`)."""
    plans = []
    for given in (prediction, realized):
        planner.reset()
        plans.append(planner.plan(scene, given).states)
    distance, lag = plan_gaps(plans[0], plans[1], scene.route.points, scene.dt)
    steps = round(TIMES[-1] / scene.dt)
    size = (float(scene.length[0]), float(scene.width[0]))
    contact, knowing = (plan_contact(p, size, scene, realized, steps) for p in plans)
    return distance, lag, contact, knowing


def divergence_scores(
    distance: np.ndarray,
    lag: np.ndarray,
    contact: np.ndarray | None = None,
    contact_knowing: np.ndarray | None = None,
) -> dict:
    """Summaries of S scenes' ``distance`` and ``lag`` [S, len(TIMES)]: per time the mean and
    90th percentile distance, the mean lag, and the shares held back (lag > :data:`HELD_BACK`)
    and pushed on (lag < −:data:`HELD_BACK`); with ``contact`` and ``contact_knowing`` [S]
    (:func:`scene_gaps`), the share of scenes whose plan given the prediction met a realized
    agent where the plan given the realized futures did not (``contact``) and the share where
    that plan met one itself (``contact_knowing``); ``count`` scenes."""
    distance, lag = np.asarray(distance, float), np.asarray(lag, float)
    if len(distance) == 0:
        return {"count": 0}
    out = {
        "count": len(distance),
        "times": list(TIMES),
        "distance_mean": distance.mean(0).tolist(),
        "distance_p90": np.percentile(distance, 90, axis=0).tolist(),
        "lag_mean": lag.mean(0).tolist(),
        "held_back": (lag > HELD_BACK).mean(0).tolist(),
        "pushed_on": (lag < -HELD_BACK).mean(0).tolist(),
    }
    if contact is not None and contact_knowing is not None:
        contact, knowing = np.asarray(contact, bool), np.asarray(contact_knowing, bool)
        out["contact"] = float(np.mean(contact & ~knowing))
        out["contact_knowing"] = float(np.mean(knowing))
    return out
