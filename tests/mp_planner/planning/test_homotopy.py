"""The QP's rows from the speed search's decision (homotopy.py), and the deciding planner
(MpcConfig.decide) on a straight road with a car crossing it."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.metrics.chance import chance_violations
from mp_planner.planning.deciding import decision_margins
from mp_planner.planning.homotopy import decision_rows
from mp_planner.planning.mpc import MpcConfig, MpcPlanner
from mp_planner.planning.occupancy import Occupancy
from mp_planner.planning.speed_search import SpeedDecision
from mp_planner.prediction import Prediction
from tests.mp_planner.planning.synthetic import straight_scene

T = 30


def _occupancy(s_in: np.ndarray, s_out: np.ndarray) -> Occupancy:
    m = len(s_in)
    return Occupancy(
        0.2, s_in, s_out, np.arange(m), np.arange(m, dtype=np.int64), np.zeros(m, dtype=int),
        np.ones(m), np.ones(m, dtype=bool), np.nanmin(s_in, 1), np.nanmax(s_out, 1),
    )  # fmt: skip


def _decision(passed, yielded) -> SpeedDecision:
    passed, yielded = np.array(passed), np.array(yielded)
    m = len(passed)
    return SpeedDecision(
        np.zeros(T + 1), np.zeros(T + 1), np.zeros(T), passed, yielded, ~(passed | yielded),
        np.zeros(m, dtype=bool), np.arange(m), np.zeros(m), 0.0, True, None, 1,
    )  # fmt: skip


def _band(lo: float, hi: float, steps: range) -> tuple[np.ndarray, np.ndarray]:
    s_in, s_out = np.full(T, np.nan), np.full(T, np.nan)
    s_in[list(steps)], s_out[list(steps)] = lo, hi
    return s_in, s_out


def test_yielded_regions_hold_the_ego_behind_and_passed_ones_ahead():
    route = straight_scene().route
    a, b, c = _band(20.0, 26.0, range(5, 10)), _band(8.0, 12.0, range(0, 3)), _band(5, 9, range(3))
    occupancy = _occupancy(*(np.stack(x) for x in zip(a, b, c, strict=True)))
    decision = _decision([False, True, False], [True, False, False])  # the third: entered
    origin, s0, margin = np.array([3.0, 0.0]), 3.0, 0.5  # the ego stands at x = 3 m
    steps = np.arange(1, 16)
    rows = decision_rows(
        occupancy, decision, route, origin, s0, steps, np.zeros((15, 2)), 4, margin
    )
    assert rows.active == 5 + 3 and rows.overflow == 0
    for node, step in enumerate(steps):
        active = np.isfinite(rows.bounds[node])
        normals, bounds = rows.normals[node][active], rows.bounds[node][active]
        want = []
        if 6 <= step <= 10:  # yielded: x − 3 ≤ 20 − 0.5, i.e. −x ≥ −19.5 in the ego's frame
            want.append(([-1.0, 0.0], -(20.0 - margin)))
        if 1 <= step <= 3:  # passed: x − 3 ≥ 12.5
            want.append(([1.0, 0.0], 12.0 + margin))
        assert len(normals) == len(want)
        for (normal, bound), n, bd in zip(want, normals, bounds, strict=True):
            np.testing.assert_allclose(n, normal, atol=1e-12)
            assert bd == pytest.approx(bound)


def test_a_node_keeps_its_most_binding_rows():
    route = straight_scene().route
    bands = [_band(lo, lo + 4.0, range(T)) for lo in (30.0, 10.0, 20.0)]
    occupancy = _occupancy(np.stack([b[0] for b in bands]), np.stack([b[1] for b in bands]))
    rows = decision_rows(
        occupancy, _decision([False] * 3, [True] * 3), route, np.zeros(2), 0.0,
        np.array([1]), np.zeros((1, 2)), 2, 0.0,
    )  # fmt: skip
    assert rows.active == 2 and rows.overflow == 1
    assert sorted(-rows.bounds[0]) == [10.0, 20.0]  # the nearest two of 10, 20, 30 m


def _crossing_car(x_cross: float, t_cross: float, speed: float = 10.0) -> Prediction:
    """A car driving along +y across the route's x = x_cross, at it at time t_cross."""
    t = 0.2 * np.arange(1, T + 1)
    y = speed * (t - t_cross)
    means = np.stack([np.full(T, x_cross), y], axis=-1)[None, None]
    return Prediction(np.array([1]), np.ones((1, 1)), means, np.zeros((1, 1, T, 2, 2)))


def _add_car(scene, prediction):
    """The scene with the predicted car in it (its size and present heading)."""
    from dataclasses import replace

    xy0 = prediction.means[0, 0, 0] - (prediction.means[0, 0, 1] - prediction.means[0, 0, 0])
    track = np.array([0, 1])
    return replace(
        scene,
        track_ids=track,
        xy=np.concatenate([scene.xy, np.broadcast_to(xy0, (1, 6, 2))]),
        heading=np.concatenate([scene.heading, np.full((1, 6), np.pi / 2)]),
        speed=np.concatenate([scene.speed, np.full((1, 6), 10.0)]),
        length=np.array([5.0, 5.0]),
        width=np.array([2.0, 2.0]),
        valid=np.ones((2, 6), dtype=bool),
    )


@pytest.mark.parametrize("t_cross", [1.5, 2.5, 3.5])
def test_the_deciding_planner_never_plans_into_the_crossing_car(t_cross):
    prediction = _crossing_car(35.0, t_cross)
    scene = _add_car(straight_scene(speed=10.0), prediction)
    planner = MpcPlanner(MpcConfig(decide=True))
    plan = planner.plan(scene, prediction)
    assert plan.variant == "plan" and planner.last_decision.feasible
    occupancy, decision = planner.last_occupancy, planner.last_decision
    assert occupancy.num_regions == 1 and decision.entered.sum() == 0
    s_in, s_out = occupancy.s_in[0], occupancy.s_out[0]
    occupied = np.isfinite(s_in)
    assert occupied.any()
    # the decided profile over the whole look-ahead, and the QP's plan over its horizon, on
    # the decided side at every occupied step
    x = np.full(T, np.nan)
    x[:15] = plan.states[1:, 0]  # the route runs along +x from 0, the ego starts at 0
    for s in (decision.s[1:], x):
        at = occupied & np.isfinite(s)
        side = s[at] < s_in[at] if decision.yielded[0] else s[at] > s_out[at]
        assert side.all()
    # the rows the chance metric reads: each occupied step of the horizon once, and the car
    # where it was predicted keeps every one of them
    rows = plan.rows
    if not occupied[:15].any():  # the car crosses after the QP's horizon
        assert rows is None
        return
    assert rows.step.tolist() == (np.flatnonzero(occupied[:15]) + 1).tolist()
    realized = [{1: (prediction.means[0, 0, t], np.pi / 2)} for t in range(15)]
    violated, total = chance_violations(plan, realized)
    assert violated == 0.0 and total == pytest.approx(len(rows.step))


def test_a_leaders_margin_is_its_closing_speed_a_crossings_the_worst_case():
    planner = MpcPlanner(MpcConfig(decide=True))
    cfg, model = planner.config, planner.model
    t = 0.2 * np.arange(1, T + 1)
    leader = 20.0 + 10.0 * t  # moving along the route at 10 m/s
    crossing = _band(30.0, 36.0, range(5, 12))
    occupancy = _occupancy(np.stack([leader, crossing[0]]), np.stack([leader + 9.0, crossing[1]]))
    occupancy = Occupancy(**{**vars(occupancy), "crossing": np.array([False, True])})
    margins = decision_margins(occupancy, 12.0, cfg, model)
    v_max = 12.0 + cfg.acceleration_range[1] * model.dt * cfg.horizon
    np.testing.assert_allclose(
        margins, cfg.base_margin + model.h * np.array([v_max - 10.0, 2.0 * v_max])
    )
