from __future__ import annotations

import numpy as np

from mp_planner.metrics.chance import chance_violations
from mp_planner.planning.mpc import MpcPlanner
from tests.mp_planner.planning.synthetic import static_agent, straight_scene


def test_realized_positions_as_predicted_violate_nothing_and_intruders_do():
    planner = MpcPlanner()
    plan = planner.plan(straight_scene(), static_agent(25.0))
    n = planner.config.horizon
    as_predicted = [{1: (np.array([25.0, 0.0]), 0.0)} for _ in range(n)]
    violated, total = chance_violations(plan, as_predicted)
    assert total > 0 and violated == 0.0
    # the car is in fact where the ego plans to be at every step: every constraint breaks
    intruder = [{1: (plan.branch_states[0, t + 1, :2].copy(), 0.0)} for t in range(n)]
    violated, total = chance_violations(plan, intruder)
    assert violated == total > 0
    # agents that are gone do not count
    assert chance_violations(plan, [{} for _ in range(n)]) == (0.0, 0.0)
