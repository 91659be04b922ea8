"""The speed search on closed-form s–t graphs (issue 43's tests) and its properties."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.occupancy import Occupancy
from mp_planner.planning.speed_search import SearchConfig, _within_budget, search

DT, T = 0.2, 30
CFG = SearchConfig()
MARGIN = CFG.margin
JERK_STEP = CFG.max_jerk * DT + 1e-9


def occupancy(s_in, s_out, prob, crossing, agent=None) -> Occupancy:
    """The record from [M, T] intervals (NaN: free); zones from the crossing ones' extent."""
    s_in, s_out = np.atleast_2d(s_in).astype(float), np.atleast_2d(s_out).astype(float)
    m = s_in.shape[0]
    agent = np.arange(m) if agent is None else np.asarray(agent)
    crossing = np.broadcast_to(np.asarray(crossing, bool), (m,)).copy()
    occupied = np.isfinite(s_in).any(1)
    zone_in = np.full(m, np.nan)
    zone_out = np.full(m, np.nan)
    on = crossing & occupied
    zone_in[on] = np.nanmin(s_in[on], axis=1)
    zone_out[on] = np.nanmax(s_out[on], axis=1)
    return Occupancy(
        dt=DT,
        s_in=s_in,
        s_out=s_out,
        agent=agent,
        track=agent.astype(np.int64),
        mode=np.zeros(m, int),
        prob=np.broadcast_to(np.asarray(prob, float), (m,)).copy(),
        crossing=crossing,
        zone_in=zone_in,
        zone_out=zone_out,
    )


def window(low: float, high: float, first: int, last: int, steps: int = T):
    """[T] intervals occupying [low, high] at columns first..last (step t is column t − 1)."""
    s_in, s_out = np.full(steps, np.nan), np.full(steps, np.nan)
    s_in[first : last + 1], s_out[first : last + 1] = low, high
    return s_in, s_out


def fastest(v0: float, a0: float, steps: int = T, pick=np.max) -> np.ndarray:
    """[T+1] s of the quickest profile: each step the largest member the jerk bound allows
    (``pick=np.min``: the quickest stop)."""
    acc = np.asarray(CFG.accelerations)
    s, v, a = [0.0], v0, a0
    for _ in range(steps):
        a = pick(acc[np.abs(acc - a) <= JERK_STEP])
        v_next = max(v + a * DT, 0.0)
        s.append(s[-1] + (v + v_next) / 2 * DT)
        v = v_next
    return np.asarray(s)


def test_a_crossing_car_is_passed_when_the_ego_clears_it_and_yielded_to_otherwise():
    # a car occupies [20, 24] for 8 columns from `first`; the ego passes iff, at full
    # acceleration from 8 m/s, it is past 24 + margin when the car arrives: s(first) > 24.5
    v0, low, high = 8.0, 20.0, 24.0
    quickest = fastest(v0, 0.0)
    threshold = high + MARGIN
    passes = []
    for first in range(1, 21):
        d = search(occupancy(*window(low, high, first, first + 7), 1.0, True), v0, 0.0, 14.0)
        assert d.feasible and d.passed[0] != d.yielded[0]
        assert not d.entered[0]
        passes.append(bool(d.passed[0]))
        clear = quickest[first] - threshold
        if clear <= 0:
            assert d.yielded[0], first  # kinematically impossible to pass
        elif clear > 1.0:
            assert d.passed[0], first  # passes with a metre to spare: it must
    switch = passes.index(True) + 1
    assert all(passes[switch - 1 :]) and not any(passes[: switch - 1])  # one switch
    computed = int(np.argmax(quickest > threshold))  # the first column it can clear
    assert computed <= switch <= computed + 1


def test_a_car_standing_inside_the_junction_is_never_entered():
    s_in, s_out = np.full(T, 15.0), np.full(T, 22.0)
    for line in (None, 13.0):  # braking at once stops at 12.1 m
        d = search(occupancy(s_in, s_out, 1.0, True), 9.0, 0.0, 12.0, yield_arc_length=line)
        assert d.feasible and d.yielded[0] and not d.entered[0]
        assert d.s.max() < 15.0 - MARGIN
        stop = d.s[-1] + d.v[-1] * DT + d.v[-1] ** 2 / 8.0
        assert stop <= 15.0 - MARGIN + 1e-9  # it can still stop short of the car
        assert d.stop_before == (15.0 if line is None or d.s[-1] > line else line)
        if line is not None:  # never stands between the line and the car
            assert not np.any((d.v[1:] < CFG.stop_speed) & (d.s[1:] > line))


@pytest.mark.parametrize("small", [0.02, 0.04])
def test_a_small_mode_turning_into_the_path_is_within_the_budget_or_hard(small):
    # one car: its likely mode crosses [20, 25] late, its small mode early, when the ego
    # at its speed would be inside
    late, early = window(20.0, 25.0, 24, 29), window(20.0, 25.0, 6, 12)
    occ = occupancy(
        np.stack([late[0], early[0]]),
        np.stack([late[1], early[1]]),
        [1.0 - small, small],
        True,
        agent=[0, 0],
    )
    d = search(occ, 10.0, 0.0, 12.0)
    assert d.feasible
    assert d.risk[0] <= CFG.budget + 1e-12
    assert d.s[-1] <= 20.0 or d.s[-1] >= 25.0  # stopped before the zone or out of it
    if small > CFG.budget:
        assert d.hard[1] and not d.entered[1]
    else:
        assert not d.hard[1]
        assert d.risk[0] == pytest.approx(small if d.entered[1] else 0.0)
        assert d.s[-1] <= 20.0 or d.entered[1] or d.passed[1]


def test_only_a_hard_modes_zone_binds_the_commitment():
    # a zone [2, 60] from 4.2 s on that ends beyond the ego's reach (41 m in 6 s from
    # standing): a profile that leaves s < 2 ends inside it, which breaks the commitment
    # only if its mode is hard
    s_in, s_out = window(2.0, 60.0, 20, 29)
    hard = search(occupancy(s_in, s_out, 1.0, True), 0.0, 0.0, 10.0)
    assert hard.feasible and hard.s[-1] < 2.0 - MARGIN and hard.yielded[0]
    soft = search(occupancy(s_in, s_out, CFG.budget / 2, True), 0.0, 0.0, 10.0)
    assert soft.feasible and soft.s[-1] > 5.0  # it drives on, the soft mode's risk accepted


def test_a_crossing_that_covers_every_reachable_s_is_no_decision():
    # the zone [-3, 60] reaches back over the ego from 4.2 s on: standing or driving, the
    # ego is inside it then. No speed avoids it, so it binds nothing and makes nothing
    # infeasible; a leader is never dropped so (braking still lessens the contact)
    s_in, s_out = window(-3.0, 60.0, 20, 29)
    d = search(occupancy(s_in, s_out, 1.0, True), 0.0, 0.0, 10.0)
    assert d.feasible and d.unavoidable[0] and not d.hard[0]
    assert not (d.passed[0] or d.yielded[0] or d.entered[0]) and d.s[-1] > 5.0
    leader = search(occupancy(s_in, s_out, 1.0, False), 0.0, 0.0, 10.0)
    assert not leader.unavoidable[0] and not leader.feasible


def test_a_car_passed_only_above_the_speed_limit_is_yielded_to():
    # the car occupies [20, 24] from column 12 (2.6 s): accelerating from 10 m/s the ego is
    # past 24.5 by then (30 m); held to 10 m/s (a curve's speed), at 24 m: it must yield
    occ = occupancy(*window(20.0, 24.0, 12, 19), 1.0, True)
    free = search(occ, 10.0, 0.0, 16.0)
    assert free.passed[0] and free.v.max() > 10.5
    limit = (np.array([0.0, 100.0]), np.array([10.0, 10.0]))
    d = search(occ, 10.0, 0.0, 16.0, speed_limit=limit)
    assert d.feasible and d.yielded[0]
    assert np.all(d.v <= 10.0 + 1e-9)
    too_fast = search(occupancy(np.zeros((0, T)), np.zeros((0, T)), [], []), 14.0, 0.0, 16.0,
                      speed_limit=10.0)  # fmt: skip
    assert too_fast.feasible and np.all(np.diff(too_fast.v)[:5] < 0) and too_fast.v[-1] <= 10.5


def test_past_the_line_the_ego_stops_at_once_and_creeps_no_further():
    # a car stands in the junction at [4, 15]; at 3 m/s the ego cannot stop before the line
    # 1 m ahead: it stops within its quickest stop's bound, short of the car, breaking no rule
    s_in, s_out = np.full(T, 4.0), np.full(T, 15.0)
    d = search(occupancy(s_in, s_out, 1.0, True), 3.0, 0.0, 10.0, yield_arc_length=1.0)
    assert d.feasible and not d.entered[0] and d.yielded[0]
    assert d.s.max() < 4.0 - MARGIN
    # standing past the line (the next steps), it stays where it is: creeping on towards the
    # car and standing again breaks the rule
    d = search(occupancy(s_in - 2.0, s_out - 2.0, 1.0, True), 0.0, 0.0, 10.0, yield_arc_length=-1.0)
    assert d.feasible and d.yielded[0]
    assert not np.any((d.v[1:] < CFG.stop_speed) & (d.s[1:] > 0.1))  # its quickest stop


def test_a_leader_at_constant_speed_is_followed_behind():
    centre = 20.0 + 8.0 * DT * np.arange(1, T + 1)  # 8 m/s, 20 m ahead
    d = search(occupancy(centre - 5.0, centre + 5.0, 1.0, False), 12.0, 0.0, 15.0)
    assert d.feasible and d.yielded[0] and not d.entered[0]
    assert np.all(d.s[1:] < centre - 5.0 - MARGIN)


def test_config_is_checked():
    with pytest.raises(ValueError, match="epsilon must be in"):
        SearchConfig(epsilon=1.5)
    with pytest.raises(ValueError, match="accelerations must be"):
        SearchConfig(accelerations=(1.0, -1.0))
    with pytest.raises(ValueError, match="stage_steps must be an integer"):
        SearchConfig(stage_steps=0)
    with pytest.raises(ValueError, match="max_jerk"):
        search(
            occupancy(*window(5.0, 9.0, 0, 3), 1.0, True),
            5.0,
            0.0,
            10.0,
            SearchConfig(accelerations=(-4.0, 0.0, 2.0)),
        )


@st.composite
def scenes(draw):
    """Up to 4 agents × 3 modes (crossings, standing cars, leaders) all starting beyond the
    ego's stopping distance, so that braking at once is always clean."""
    steps = draw(st.sampled_from([10, 20, 30]))
    v0 = draw(st.floats(0.0, 14.0))
    a0 = draw(st.sampled_from(CFG.accelerations))
    clear = fastest(v0, a0, 40, np.min)[-1] + MARGIN + 1.0
    rows, agents, probs, crossing = [], [], [], []
    for agent in range(draw(st.integers(0, 4))):
        cross = draw(st.booleans())
        weights = draw(st.lists(st.floats(0.005, 1.0), min_size=1, max_size=3))
        for p in np.asarray(weights) / sum(weights) * draw(st.floats(0.5, 1.0)):
            low = clear + draw(st.floats(0.0, 50.0))
            if cross:
                first = draw(st.integers(0, steps - 1))
                last = draw(st.integers(first, steps - 1))
                row = window(low, low + draw(st.floats(2.0, 10.0)), first, last, steps)
            else:
                run = low + draw(st.floats(0.0, 12.0)) * DT * np.arange(steps)
                row = (run, run + 10.0)
            rows.append(row)
            agents.append(agent)
            probs.append(p)
            crossing.append(cross)
    if rows:
        occ = occupancy([r[0] for r in rows], [r[1] for r in rows], probs, crossing, agent=agents)
    else:
        occ = occupancy(np.zeros((0, steps)), np.zeros((0, steps)), [], [])
    line = draw(st.one_of(st.none(), st.floats(clear, clear + 30.0)))  # braking stops short
    return occ, v0, a0, draw(st.floats(0, 15)), line


@given(scenes())
def test_search_properties(scene):
    occ, v0, a0, reference, line = scene
    d = search(occ, v0, a0, reference, yield_arc_length=line)
    assert d == search(occ, v0, a0, reference, yield_arc_length=line)  # deterministic
    assert d.feasible  # braking at once is clean here
    assert np.all(d.risk <= CFG.budget + 1e-12)  # the mixture bound, per agent
    zones = occ.crossing & np.isfinite(occ.zone_in) & d.hard  # a soft mode's risk is accepted
    inside = (d.s[-1] > occ.zone_in[zones]) & (d.s[-1] < occ.zone_out[zones])
    assert not inside.any()  # commitment: no profile ends inside a hard zone, standing or not
    assert np.all(d.v >= 0) and d.v[0] == v0 and d.s[0] == 0 and np.all(np.diff(d.s) >= 0)
    acc = np.asarray(CFG.accelerations)
    member = np.isclose(d.a[:, None], acc, atol=1e-9).any(1)
    stops = d.v[1:] == 0
    assert np.all(member | (stops & (d.a >= acc[0] - 1e-9) & (d.a <= 1e-9)))
    moving = (d.v[1:-1] > 0) & (d.v[2:] > 0)  # the jerk bound between steps that end moving
    assert np.all(np.abs(np.diff(d.a))[moving] <= JERK_STEP)
    if v0 > 0 and d.v[1] > 0:
        assert abs(d.a[0] - a0) <= JERK_STEP
    assert np.all(d.passed + d.yielded + d.entered <= 1)


def test_the_last_round_keeps_the_least_likely_soft_modes_that_fit_the_budget():
    prob = np.array([0.001, 0.02, 0.01, 0.3, 0.004, 0.02])
    agent = np.array([0, 0, 0, 0, 1, 1])
    soft = prob <= CFG.budget
    keep = _within_budget(prob, agent, soft, CFG.budget)  # 0.001 + 0.01 fit, + 0.02 does not
    assert keep.tolist() == [True, False, True, False, True, True]


def _standoff(line: float | None, v0: float):
    """No clean profile: a car stands in the junction at [22, 30] and a car behind closes at
    10 m/s from 15 m back (it runs into an ego that waits); the ego at ``v0``, the yield line
    at ``line``."""
    behind = -15.0 + 10.0 * DT * np.arange(1, T + 1)
    occ = occupancy(
        np.stack([np.full(T, 22.0), behind - 5.0]),
        np.stack([np.full(T, 30.0), behind + 5.0]),
        1.0,
        [True, False],
    )
    return search(occ, v0, 0.0, 12.0, yield_arc_length=line)


def test_with_no_clean_profile_before_the_line_the_ego_holds_short_of_it():
    d = _standoff(20.0, 8.0)
    assert not d.feasible and d.held
    assert d.s.max() <= 20.0 + 1e-9 and d.v[-1] < CFG.stop_speed  # it stops at the line
    assert d.yielded[0] and not d.entered[0]  # and never meets the car in the junction
    assert d.stop_before == 20.0
    # without a line (a highway, a merge) the least-cost profile stays the choice
    assert not _standoff(None, 8.0).held


def test_inside_a_hard_zone_or_too_fast_to_stop_short_the_ego_does_not_hold():
    # a crossing car's zone reaches back over the ego from 2 s on (driving on, it is past
    # 8.5 m by then): clearing is the way
    behind = -15.0 + 10.0 * DT * np.arange(1, T + 1)
    zone = window(-1.0, 8.0, 10, 29)
    occ = occupancy(
        np.stack([zone[0], behind - 5.0]), np.stack([zone[1], behind + 5.0]), 1.0, [True, False]
    )
    d = search(occ, 3.0, 0.0, 12.0, yield_arc_length=-2.0)
    assert not d.held and not d.unavoidable[0] and d.passed[0]
    # 14 m/s with the line 10 m ahead: its quickest stop (≈ 28 m) is past the standing car
    assert not _standoff(10.0, 14.0).held
