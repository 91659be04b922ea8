"""Speed search: decide, for every region of the s–t occupancy, pass before or yield.

Dynamic programming over (t, s, v) along the route (Apollo EM planner's s–t DP), in
:mod:`.speed_lattice`; this module decides with it.

Risk. A mode with π above the budget (ε · ``entered_share``) is hard: a step touching it costs
HARD; a smaller one costs ``risk`` · π a step. That over-counts a mode touched at several steps
and ignores that one agent's modes add up, so the chosen profile's exact per-agent risk (Σ π of
the modes it enters) is checked: an agent over the budget gets its entered modes hard and the
search runs again; in the last of ``rounds`` searches only its least likely soft modes that fit
the budget together stay soft (all of them made hard, the network's junk modes of π ≈ 0 that
cover the ego's own position left no clean profile and the ego braked to a stop before every
roundabout entry: seed 20017, 6b676db). Where no
clean profile was found, braking at once is tried as well (the merge may have lost it).

Commitment. s_T ∉ (zone_in, zone_out) of every hard crossing region (RULE · (1 + metres left
to the zone's end)): s is monotone, so the profile stopped before the zone or has left it. With
a yield line, each step slower than ``stop_speed`` beyond the hold point and short of the last
hard zone's end costs RULE; the hold point is the line, or for the ego already past it the
quickest stop from where it is. Traced on the oracle at the intersection (seed 20012): a few
centimetres past the line, every standing profile broke a rule bound to the line itself, and
the ego drove into a gridlocked junction (ba59601); with the rule off past the line, it crept
in towards the jam and a car behind ran into it (c122c15). The rules are a tier below contact:
the ego that had crept past the line with a car standing in the junction ahead drove into a
crossing car when they cost as much (20007, b050515).

Unavoidable crossings. A crossing region that covers every s the ego can reach at some step
(between its quickest stop and its quickest ramp up) is no decision: no speed avoids it, and
as an obstacle it made every profile unclean, so that the least costly contact was chosen and
flipped between going and stopping (roundabout approaches, where MultiPath's modes of a car
leaving the ring beside the entry reach back over the ego: seed 20042 at 6ec6065, every step
from the first). It weighs nothing and binds no zone; a leader is never dropped so (braking
still lessens a contact).

No clean profile. Where every profile touches a hard region or breaks a rule and the route
has a yield line, the least costly of them is not the choice: which of two contacts costs less
can flip from step to step (with the unavoidable crossings dropped, tuning seed 20026 at the
intersection, 625940b, stood where a car then hit it; with the stop it waits at the line).
The ego that can still stop short
of the hold point — the line (past it, its quickest stop) or the nearest crossing zone ahead
if that comes first — takes the minimal-risk stop there: the cheapest profile behind a wall
at the hold point and behind its leaders, its followers and the crossing modes beyond the
wall left out of the cost (``SpeedDecision.held``). Inside a hard crossing zone, or too fast
to stop short, the commitment rule's side stands: clear the zone.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mp_planner.planning.speed_knots import speed_knots
from mp_planner.planning.speed_lattice import (
    HARD,
    RULE,
    acceleration_ramps,
    profiles,
    start_acceleration,
    stop_distance,
)
from mp_planner.types import (
    NON_NEGATIVE,
    POSITIVE,
    ArrayRecord,
    check_integers,
    check_numbers,
    is_finite_number,
)

if TYPE_CHECKING:
    from mp_planner.planning.occupancy import Occupancy


@dataclass(frozen=True)
class SearchConfig:
    """Settings of :func:`search` (its dt and T are the occupancy's).

    Attributes:
        accelerations: m/s², increasing, with 0 (the planner's range −4.0 … 2.3); neighbours
            at most ``max_jerk`` · dt apart (checked by :func:`search`).
        max_jerk: |Δa| / dt, m/s³. stage_steps: steps between choices of the target.
        ds, dv: the merge grid, m and m/s. check_resolution: the region tables' grid, m.
        overspeed: weight of (v − v_max(s))² a step above the speed limit.
        margin: metres added to both ends of every region.
        stop_speed: m/s; slower counts as standing (the yield-line rule).
        speed, acceleration, jerk: weights of (v − v_ref(s))², a², (Δa/dt)² a step.
        progress: reward per metre of s_T. risk: cost of a step in soft modes, per unit π.
        epsilon: the per-agent risk budget ε; entered_share: the share of it that the modes
            the profile enters may take together. rounds: searches at most.
    """

    accelerations: tuple[float, ...] = (-4.0, -2.5, -1.0, 0.0, 1.0, 2.3)
    max_jerk: float = 8.0
    stage_steps: int = 3
    ds: float = 1.0
    dv: float = 0.5
    check_resolution: float = 0.1
    overspeed: float = 1.0e3
    margin: float = 0.5
    stop_speed: float = 0.5
    speed: float = 1.0
    acceleration: float = 0.5
    jerk: float = 0.02
    progress: float = 0.0
    risk: float = 5000.0
    epsilon: float = 0.05
    entered_share: float = 0.5
    rounds: int = 3

    def __post_init__(self) -> None:
        acc = self.accelerations
        if not (
            isinstance(acc, tuple)
            and len(acc) >= 2
            and all(is_finite_number(a) for a in acc)
            and bool(np.all(np.diff(acc) > 0))
            and 0.0 in acc
        ):
            raise ValueError(
                f"accelerations must be a strictly increasing tuple of finite m/s² holding 0, "
                f"got {acc!r}"
            )
        check_numbers(self, _RANGES)
        check_integers(self, {"stage_steps": 1, "rounds": 1})

    @property
    def budget(self) -> float:
        """The most Σ π of one agent's entered modes may reach."""
        return self.epsilon * self.entered_share


_RANGES = {
    **dict.fromkeys(("max_jerk", "ds", "dv", "check_resolution"), POSITIVE),
    **dict.fromkeys(
        ("margin", "stop_speed", "speed", "acceleration", "jerk", "progress", "risk", "overspeed"),
        NON_NEGATIVE,
    ),
    "epsilon": ("in (0, 1)", lambda v: 0 < v < 1),
    "entered_share": ("in (0, 1]", lambda v: 0 < v <= 1),
}


@dataclass(frozen=True, eq=False)
class SpeedDecision(ArrayRecord):
    """The chosen profile and its side of every region (T steps, M regions, A agents).

    Attributes:
        s: [T+1] ego-centre arc length relative to now, m (s[0] = 0, non-decreasing).
        v: [T+1] speed, m/s (≥ 0; v[0] = v0).
        a: [T] (v[t+1] − v[t]) / dt, m/s²: a member, or in [min, 0] on a step that ends
            standing; the jerk bound holds between steps that both end moving (a stop
            resets a to 0: the car holds on its brake).
        passed: [M] ahead over every occupied step: s[t−1] > s_out(t) + margin (step t is
            column t − 1). yielded: [M] behind: s[t] < s_in(t) − margin at every one.
        entered: [M] occupied somewhere, neither passed nor yielded (its risk accepted).
        hard: [M] an obstacle in the last search (π over the budget, or its agent went over).
        agents: [A] agent rows, sorted; risk: [A] Σ π of each one's entered modes.
        cost: the profile's, HARD and RULE terms included. rounds: searches run.
        feasible: no hard region touched, no rule broken, every agent within the budget.
        stop_before: the nearest conflict zone start or yield line at or ahead of s_T within
            the end state's quickest stop (+ ds), m: the stop the profile holds; else None.
        held: no clean profile was found and the ego, before the zones of a route with a
            yield line, takes the minimal-risk stop instead (module docstring).
        unavoidable: [M] crossings that cover every s the ego can reach at some step: no
            decision (neither passed, yielded nor entered; weight 0, no zone).
    """

    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    passed: np.ndarray
    yielded: np.ndarray
    entered: np.ndarray
    hard: np.ndarray
    agents: np.ndarray
    risk: np.ndarray
    cost: float
    feasible: bool
    stop_before: float | None
    rounds: int
    held: bool = False
    unavoidable: np.ndarray | None = None


ReferenceSpeed = float | tuple[np.ndarray, np.ndarray]
"""v_ref(s), m/s: a constant or knots (s [K], v [K]) of relative arc length, interpolated as
:func:`numpy.interp` does (held beyond the ends)."""


def search(
    occupancy: Occupancy,
    v0: float,
    a0: float,
    reference_speed: ReferenceSpeed,
    config: SearchConfig | None = None,
    yield_arc_length: float | None = None,
    speed_limit: ReferenceSpeed | None = None,
    margins: np.ndarray | float = 0.0,
) -> SpeedDecision:
    """The cheapest profile over the occupancy's T steps, and its side of every region.

    Args:
        occupancy: s_in, s_out [M, T] (NaN where free), agent, prob, crossing, zone_in,
            zone_out [M], dt.
        v0: the ego's speed now, m/s; a0: its acceleration now, m/s² (the jerk bound's start).
        reference_speed: v_ref(s), see :data:`ReferenceSpeed`.
        yield_arc_length: the ego-centre relative arc length at which its front reaches the
            yield line, m (None: no line).
        speed_limit: v_max(s), m/s, as ``reference_speed`` (None: none): a step that
            accelerates to above it costs HARD, one that ends above it otherwise
            ``overspeed`` · (v − v_max)² (the ego that is too fast brakes to it). The
            planner's is the curve's speed: a profile faster than it is one the QP's lane
            bound cannot follow.
        margins: [M] (or one) metres beyond each region's ends on top of ``config.margin``.
    """
    cfg = config or SearchConfig()
    dt = float(occupancy.dt)
    acc = np.asarray(cfg.accelerations, float)
    jerk_step = cfg.max_jerk * dt + 1e-9
    if np.diff(acc).max() > jerk_step:
        raise ValueError(
            f"accelerations {cfg.accelerations!r} must be at most max_jerk * dt = "
            f"{cfg.max_jerk * dt:.3g} m/s² apart, for a ramp to reach each"
        )
    extra = cfg.margin + np.broadcast_to(np.asarray(margins, float), occupancy.agent.shape)
    lo = np.asarray(occupancy.s_in, float) - extra[:, None]
    hi = np.asarray(occupancy.s_out, float) + extra[:, None]
    if lo.ndim != 2 or lo.shape[1] < 1 or hi.shape != lo.shape or not dt > 0:
        raise ValueError(f"occupancy needs T >= 1 steps and dt > 0, got {lo.shape}, dt={dt}")
    prob, agent = np.asarray(occupancy.prob, float), np.asarray(occupancy.agent)
    crossing = np.asarray(occupancy.crossing, bool)
    z_in, z_out = (np.asarray(z, float) for z in (occupancy.zone_in, occupancy.zone_out))
    zoned = crossing & np.isfinite(z_in) & np.isfinite(z_out)
    v0 = max(float(v0), 0.0)
    occupied = (np.isfinite(lo) & np.isfinite(hi)).T  # [T, M]
    seen = occupied.any(0)
    agents = np.unique(agent)
    hard = prob > cfg.budget + 1e-12
    # a crossing that covers every reachable s at some step: no speed avoids it, so it is no
    # decision (left to the QP's lane and the next steps' predictions)
    s_stop, s_go = _reach(v0, float(a0), cfg, dt, lo.shape[1])
    unavoidable = crossing & np.any((lo <= s_stop) & (hi >= s_go), axis=1)
    hard &= ~unavoidable
    vref = speed_knots(reference_speed)
    vmax = speed_knots(np.inf if speed_limit is None else speed_limit)
    for done in range(1, cfg.rounds + 1):
        weight = np.where(unavoidable, 0.0, np.where(hard, HARD, cfg.risk * prob))
        binding = zoned & hard & ~unavoidable  # a soft mode's zone: risk accepted
        zones = (z_in[binding], z_out[binding])
        args = (lo, hi, weight, zones, v0, float(a0), vref, vmax, dt, cfg, yield_arc_length)
        (s, v, cost), brake = profiles(*args)
        if cost >= RULE / 2 and brake[2] < cost:  # nothing clean found: braking at once?
            s, v, cost = brake
        passed, yielded, entered = _sides(s, lo, hi, occupied, seen, unavoidable)
        risk = _agent_risk(prob, entered, agent, agents)
        # over the budget by its soft modes (a hard one entered is a contact, not a risk a
        # harder search can lower)
        soft_risk = _agent_risk(prob, entered & ~hard, agent, agents)
        over = np.isin(agent, agents[soft_risk > cfg.budget + 1e-12])
        if not over.any() or done == cfg.rounds:
            break
        hard = hard | (over & entered)
        if done == cfg.rounds - 1:  # the last round: the agent's soft modes within the budget
            fits = _within_budget(prob, agent, ~hard & ~unavoidable, cfg.budget)
            hard = hard | (over & ~unavoidable & ~fits)
    feasible = bool(cost < RULE / 2) and not over.any()
    held = False
    if not feasible and yield_arc_length is not None:
        binding = zoned & hard & ~unavoidable
        wall = _hold_point(v0, float(a0), yield_arc_length, z_in, z_out, binding, cfg, dt)
        if wall is not None:  # no clean profile: the minimal-risk stop short of the zones
            steps = lo.shape[1]
            leader = _leaders(lo, occupied, seen, crossing)
            walled = (
                np.vstack([lo, np.full((1, steps), wall)]),
                np.vstack([hi, np.full((1, steps), np.inf)]),
                np.append(np.where(leader, weight, 0.0), HARD),
                (np.empty(0), np.empty(0)),
            )
            (s, v, cost), _ = profiles(
                *walled, v0, float(a0), vref, vmax, dt, cfg, yield_arc_length
            )
            passed, yielded, entered = _sides(s, lo, hi, occupied, seen, unavoidable)
            risk = _agent_risk(prob, entered, agent, agents)
            held = True
            feasible = bool(cost < RULE / 2) and not (risk > cfg.budget + 1e-12).any()
    stops = np.concatenate([zones[0], [] if yield_arc_length is None else [yield_arc_length]])
    a_end = acc[np.argmin(np.abs(acc - (v[-1] - v[-2]) / dt))]
    reach = s[-1] + stop_distance(v[-1], a_end, cfg.accelerations, jerk_step, dt) + cfg.ds
    stops = stops[(stops >= s[-1] - 1e-9) & (stops <= reach)]
    stop = float(stops.min()) if stops.size else None
    fields = (passed, yielded, entered, hard, agents, risk, float(cost), feasible, stop, done)
    return SpeedDecision(s, v, np.diff(v) / dt, *fields, held, unavoidable)


def _leaders(lo, occupied, seen, crossing):
    """[M] regions along the route that start ahead of the ego's centre where they first
    occupy it: what it stops behind (a follower, starting behind, is not one)."""
    first = np.where(seen, lo[np.arange(len(lo)), np.argmax(occupied.T, axis=1)], -1.0)
    return ~crossing & (first >= 0.0)


def _sides(s, lo, hi, occupied, seen, unavoidable):
    """(passed, yielded, entered) [M] of the profile ``s`` [T+1] against the regions' bounds
    ``lo``, ``hi`` [M, T] (``occupied`` [T, M], ``seen`` [M]; no side for an unavoidable one)."""
    passed = np.all((s[:-1, None] > hi.T) | ~occupied, axis=0) & seen
    yielded = np.all((s[1:, None] < lo.T) | ~occupied, axis=0) & seen
    return passed, yielded, seen & ~passed & ~yielded & ~unavoidable


def _agent_risk(prob: np.ndarray, entered: np.ndarray, agent: np.ndarray, agents: np.ndarray):
    """[A] Σ π of each of ``agents``' ``entered`` modes."""
    return np.array([prob[entered & (agent == g)].sum() for g in agents])


def _hold_point(v0, a0, line, z_in, z_out, binding, cfg: SearchConfig, dt: float):
    """Where the minimal-risk stop holds, m (ego centre, relative): the yield line (or, for
    the ego that cannot stop at it any more, its quickest stop) or the nearest crossing zone
    ahead if that comes first; None where the ego is inside a hard crossing zone or cannot
    stop short of the hold point (it has to clear: the commitment rule's side)."""
    acc = cfg.accelerations
    a0 = start_acceleration(v0, a0, acc)
    quick = float(stop_distance(v0, a0, acc, cfg.max_jerk * dt + 1e-9, dt))
    if np.any(binding & (z_in <= 0.0) & (z_out > 0.0)):
        return None
    ahead = z_in[binding & (z_in > 0.0)]
    wall = min(max(float(line), quick), float(ahead.min()) if ahead.size else np.inf)
    return wall if wall >= quick else None


def _reach(v0: float, a0: float, cfg: SearchConfig, dt: float, steps: int):
    """(s_stop, s_go) [T]: the ego's s at steps 1 … T on the quickest stop and on the quickest
    ramp to the largest acceleration (the jerk bound's ramps from ``a0``): every profile's s
    lies between them."""
    acc = tuple(float(a) for a in cfg.accelerations)
    a0 = start_acceleration(v0, a0, acc)
    ramps = acceleration_ramps(acc, a0, cfg.max_jerk * dt + 1e-9, steps)[[0, -1]]  # [2, T]
    out = []
    for seq in ramps:
        v = np.maximum(v0 + np.cumsum(seq) * dt, 0.0)  # a stop holds at 0
        v_prev = np.concatenate([[v0], v[:-1]])
        out.append(np.cumsum((v_prev + v) * 0.5 * dt))
    return out[0], out[1]


def _within_budget(prob: np.ndarray, agent: np.ndarray, soft: np.ndarray, budget: float):
    """[M] the ``soft`` modes of each agent that stay soft: the least likely first (ties by
    row), while their sum stays within ``budget``; the way the QP's risk allocation drops
    modes (:func:`~.chance.allocate_risk`)."""
    keep = np.zeros(len(prob), dtype=bool)
    for g in np.unique(agent[soft]):
        rows = np.flatnonzero(soft & (agent == g))
        rows = rows[np.argsort(prob[rows], kind="stable")]
        keep[rows[np.cumsum(prob[rows]) <= budget + 1e-12]] = True
    return keep
