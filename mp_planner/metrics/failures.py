"""Why an episode failed, from the scenes it drove through.

Classes (``EpisodeResult.failure``):

- ``collision-ego-moving`` / ``collision-ego-standing``: the ego (faster / slower than
  ``STANDING`` m/s at the crash) hit or was hit; ``collided_with`` names the other vehicle
  (the one whose box is closest to the ego's at the end) and ``collision_side`` where it was
  in the ego's frame (front, rear, left, right);
- ``off-road``;
- ``timeout-in-junction``: the ego waited with its front more than ``INSIDE`` metres past the
  route's yield line on some waiting step: it stood inside the junction or ring, in the way
  of crossing traffic that does not yield to it (a deadlock: the NPCs around it stop for it
  and for one another). A nose a few decimetres over the line is still waiting at it;
- ``timeout-blocked``: the ego waited (slower than ``STANDING``), never past the yield line,
  and on every waiting step the lane ahead of it (``AHEAD`` metres along its route, within
  ``BAND`` of the centreline) held a standing vehicle: the junction or merge gap was
  blocked for the whole wait;
- ``timeout-gap-not-taken``: it waited with the lane ahead free on some step;
- ``timeout-slow``: it never waited but did not arrive in time;
- ``""`` for a success.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.planning.footprint import separating_rows
from mp_planner.types import Scene

FAILURE_CLASSES = (
    "collision-ego-moving",
    "collision-ego-standing",
    "off-road",
    "timeout-in-junction",
    "timeout-blocked",
    "timeout-gap-not-taken",
    "timeout-slow",
)
STANDING = 0.5  # [m/s]
AHEAD = 25.0  # [m] along the route from the ego's centre
BAND = 2.5  # [m] from the route's centreline
INSIDE = 2.0  # [m] the front past the yield line: half a lane, into the first crossing lane


@dataclass(frozen=True)
class Failure:
    """failure class, the other vehicle's track id (−1: none) and its side ('' : none)."""

    failure: str = ""
    collided_with: int = -1
    collision_side: str = ""


def lane_ahead_blocked(scene: Scene) -> bool:
    """Does a standing vehicle occupy the ego's lane within ``AHEAD`` metres in front?"""
    if scene.route is None or scene.num_agents < 2:
        return False
    e = scene.ego_index
    others = np.flatnonzero(np.arange(scene.num_agents) != e)
    standing = others[scene.speed[others, -1] < STANDING]
    if len(standing) == 0:
        return False
    s_ego, _, _ = scene.route.project(scene.current_xy[e])
    s, d, _ = scene.route.project(scene.current_xy[standing])
    return bool(((s > s_ego) & (s - s_ego <= AHEAD) & (np.abs(d) <= BAND)).any())


def past_yield_line(scene: Scene) -> bool:
    """Is the ego's front more than ``INSIDE`` past its route's yield line (False on a route
    without one)?"""
    if scene.route is None or scene.route.yield_arc_length is None:
        return False
    e = scene.ego_index
    s_ego, _, _ = scene.route.project(scene.current_xy[e])
    return bool(s_ego + scene.length[e] / 2.0 > scene.route.yield_arc_length + INSIDE)


def collision_partner(scene: Scene) -> tuple[int, str]:
    """(track id, side in the ego's frame) of the vehicle whose box is closest to the ego's."""
    e = scene.ego_index
    others = np.flatnonzero(np.arange(scene.num_agents) != e)
    if len(others) == 0:
        return -1, ""
    half = np.column_stack([scene.length, scene.width]) / 2.0
    _, _, gap = separating_rows(
        scene.current_xy[e][None],
        scene.heading[e, -1][None],
        tuple(half[e]),
        scene.current_xy[others],
        scene.heading[others, -1],
        half[others],
    )
    j = others[int(np.argmin(gap))]
    rel = scene.current_xy[j] - scene.current_xy[e]
    psi = scene.heading[e, -1]
    along = rel @ np.array([np.cos(psi), np.sin(psi)])
    across = rel @ np.array([-np.sin(psi), np.cos(psi)])
    if abs(along) >= abs(across):
        side = "front" if along > 0 else "rear"
    else:  # highway-env's y axis points down: +across is the driver's right on screen
        side = "right" if across > 0 else "left"
    return int(scene.track_ids[j]), side


def classify(
    outcome: str,
    last_scene: Scene,
    ego_speeds: np.ndarray,
    blocked: np.ndarray,
    inside: np.ndarray | None = None,
) -> Failure:
    """The failure class of an episode.

    Args:
        outcome: the env's outcome of the last step.
        last_scene: the scene after the last step.
        ego_speeds: [S] ego speed after each step, m/s.
        blocked: [S] :func:`lane_ahead_blocked` after each step.
        inside: [S] :func:`past_yield_line` after each step (None: never).
    """
    if outcome == "success":
        return Failure()
    if outcome == "collision":
        who, side = collision_partner(last_scene)
        moving = ego_speeds[-1] >= STANDING
        return Failure("collision-ego-moving" if moving else "collision-ego-standing", who, side)
    if outcome == "off_road":
        return Failure("off-road")
    waiting = ego_speeds < STANDING
    if not waiting.any():
        return Failure("timeout-slow")
    if inside is not None and inside[waiting].any():
        return Failure("timeout-in-junction")
    if blocked[waiting].all():
        return Failure("timeout-blocked")
    return Failure("timeout-gap-not-taken")
