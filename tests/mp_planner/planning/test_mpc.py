from __future__ import annotations

import numpy as np
import pytest

from mp_planner.planning.chance import DiscCover
from mp_planner.planning.mpc import MpcPlanner
from tests.mp_planner.planning.synthetic import static_agent as _static_agent
from tests.mp_planner.planning.synthetic import straight_scene as _scene


def _min_clearance(plan, agent_xy) -> float:
    cover = DiscCover.of_box(5.0, 2.0, 2)
    ego = cover.centres(plan.states[:, :2], plan.states[:, 2])  # [N+1, 2, 2]
    other = cover.centres(agent_xy[None], np.zeros(1))[0]  # [2, 2]
    dist = np.linalg.norm(ego[:, :, None] - other[None, None], axis=-1)
    return float(dist.min() - 2 * cover.radius)


def test_free_road_tracks_route_and_speeds_up():
    planner = MpcPlanner()
    plan = planner.plan(_scene(), None)
    assert plan.variant in ("go", "brake") and plan.status in ("optimal", "optimal_inaccurate")
    assert np.abs(plan.states[:, 1]).max() < 0.05  # stays on the centreline
    assert plan.states[-1, 3] > 10.0  # accelerates towards 15 m/s


def test_static_obstacle_on_the_path_is_never_driven_through():
    planner = MpcPlanner()
    scene, agent = _scene(), np.array([25.0, 0.0])
    prediction = _static_agent(*agent)
    for _ in range(3):  # a few receding-horizon steps from the same state
        plan = planner.plan(scene, prediction)
        assert _min_clearance(plan, agent) > 0.0
        assert plan.states[-1, 0] < agent[0]  # it stops before the car, not through it


def test_infeasible_start_ends_in_a_counted_fallback_not_an_exception():
    planner = MpcPlanner()
    # 15 m/s needs 22.5 m to stop at 5 m/s²; the car ahead leaves 3 m between bumpers
    plan = planner.plan(_scene(speed=15.0), _static_agent(8.0))
    assert plan.variant in ("soft", "emergency")
    assert plan.variant == "emergency" or plan.slack_used > 0.0
    # braking as hard as the jerk limit allows, ramping down to the vehicle's full -5 m/s²
    step = planner.config.max_jerk * planner.model.dt
    a_max = planner.model.max_acceleration
    ramp = np.maximum(-step * np.arange(1, 6), -a_max)
    np.testing.assert_allclose(plan.controls[:5, 0], ramp, atol=1e-3)
    # slack may relax the collision rows, never push the ego out of its lane
    limit = planner.config.lateral_limit + 0.1
    assert np.abs(plan.states[:, 1]).max() <= limit + 1e-6


def test_prediction_shorter_than_the_horizon_is_an_error():
    with pytest.raises(ValueError, match="horizon"):
        MpcPlanner().plan(_scene(), _static_agent(30.0, horizon=5))


def test_direct_osqp_agrees_with_clarabel():
    from mp_planner.planning.mpc import MpcConfig

    plans = {}
    for solver in ("CLARABEL", "OSQP-direct"):
        planner = MpcPlanner(MpcConfig(solver=solver))
        for _ in range(3):  # receding-horizon steps, so the OSQP path updates in place
            plans[solver] = planner.plan(_scene(), _static_agent(25.0))
    a, b = plans["CLARABEL"], plans["OSQP-direct"]
    assert a.variant == b.variant
    assert b.cost == pytest.approx(a.cost, rel=1e-3)
    np.testing.assert_allclose(b.states, a.states, atol=0.05)


def test_garbage_solutions_are_rejected_not_used():
    planner = MpcPlanner()
    planner.plan(_scene(), None)
    prob = planner.problem
    assert prob._plausible()
    prob.x.value = prob.x.value + 1.0  # breaks the dynamics equality
    assert not prob._plausible()
    prob.x.value = np.full_like(prob.x.value, np.inf)
    assert not prob._plausible()


@pytest.mark.parametrize("speed", [2.0, 10.0, 25.0])
def test_steering_limit_meets_the_yaw_rate_and_lateral_acceleration_bounds(speed):
    planner = MpcPlanner()
    cfg, model = planner.config, planner.model
    delta = float(planner._steering_limit(np.array([speed]))[0])
    beta = np.arctan(0.5 * np.tan(delta))
    yaw_rate = speed * np.sin(beta) / (model.length / 2)
    bound = min(cfg.max_yaw_rate, cfg.max_lateral_acceleration_planned / speed)
    if delta < model.max_steering:
        assert yaw_rate == pytest.approx(bound, rel=1e-9)  # the tighter of the two binds exactly
    else:  # slow: the vehicle's own steering range binds first
        assert speed < 5.0 and yaw_rate <= bound


def test_hard_plans_stay_inside_nuplan_comfort():
    planner = MpcPlanner()
    a_min, a_max = planner.config.acceleration_range
    scene = _scene(speed=0.0)  # from standstill the speed error would ask for +5 m/s²
    plan = planner.plan(scene, None)
    assert plan.variant in ("go", "brake")
    assert plan.controls[:, 0].max() <= a_max + 1e-6
    assert plan.controls[:, 0].min() >= a_min - 1e-6
    # at 20 m/s, 1 m off the centreline: steering back stays within the yaw-rate bound
    planner.reset()
    scene = _scene(speed=20.0)
    scene = scene.__class__(**{**scene.__dict__, "xy": scene.xy + np.array([0.0, 1.0])})
    plan = planner.plan(scene, None)
    yaw_rate = np.diff(plan.states[:, 2]) / planner.model.dt
    lateral = plan.states[1:, 3] * yaw_rate
    assert np.abs(lateral).max() <= planner.config.max_lateral_acceleration_planned + 0.05
    assert np.abs(plan.states[-1, 1]) < 1.0  # and it does steer back


def test_an_unlikely_blocking_mode_is_dropped_first_within_the_risk_budget():
    from mp_planner.planning.mpc import MpcConfig
    from mp_planner.prediction import Prediction

    # one agent: an unlikely mode (π = 0.02 ≤ drop_fraction · ε = 0.025) standing on the
    # route 25 m ahead, four likelier modes far off it to the side, least likely of all 0.015
    horizon = 30
    spots = [(25.0, 0.0), (40.0, 30.0), (60.0, 30.0), (80.0, 30.0), (100.0, 30.0)]
    probs = np.array([[0.02, 0.015, 0.3, 0.3, 0.365]])
    means = np.stack([np.broadcast_to(np.array(s), (horizon, 2)) for s in spots])[None]
    prediction = Prediction(np.array([1]), probs, means.copy(), np.zeros((1, 5, horizon, 2, 2)))
    plan = MpcPlanner(MpcConfig(drop_blocking=True)).plan(_scene(), prediction)
    assert plan.states[-1, 0] > 30.0  # drives through the dropped mode's spot
    assert (plan.rows is None) or not (plan.rows.mode == 0).any()
    # least likely first would drop the 0.015 mode, keep the blocking one and stop before it
    plan = MpcPlanner(MpcConfig(drop_blocking=False)).plan(_scene(), prediction)
    assert plan.states[-1, 0] < 25.0
    assert (plan.rows.mode == 0).any()


def test_a_follower_with_one_stopping_mode_is_still_a_follower():
    from mp_planner.prediction import Prediction

    # 12 m behind, 15 m/s the ego's way (π = 0.9) or stopping (π = 0.1): the planner cannot
    # avoid being hit from behind, so it plans as if alone instead of fleeing the fast mode
    t = 0.2 * np.arange(1, 31)
    fast = np.stack([-12.0 + 15.0 * t, np.zeros(30)], axis=-1)
    stop = np.stack([np.full(30, -12.0), np.zeros(30)], axis=-1)
    prediction = Prediction(
        np.array([7]),
        np.array([[0.9, 0.1]]),
        np.stack([fast, stop])[None],
        np.zeros((1, 2, 30, 2, 2)),
    )
    plan = MpcPlanner().plan(_scene(), prediction)
    assert plan.rows is None and plan.variant in ("go", "brake")
    assert np.abs(plan.states[:, 1]).max() < 0.05  # no swerve


def _broken_solve(problem, fault: str):
    """What a failing solver does to ``problem``: raise, hand back 'optimal' with non-finite
    values, or report it infeasible."""
    import cvxpy as cp

    def solve(*args, **kwargs):
        if fault == "solver_error":
            raise cp.error.SolverError("injected failure")
        if fault == "nan_solution":
            for var in problem.variables():  # past cvxpy's own value check
                var.save_value(np.full(var.shape, np.nan))
        problem._status = "optimal" if fault == "nan_solution" else "infeasible"
        problem._value = 0.0

    return solve


@pytest.mark.parametrize("fault", ["solver_error", "nan_solution", "infeasible"])
def test_a_solver_failing_on_every_step_ends_in_fallbacks_not_an_exception(fault, monkeypatch):
    import envs
    from mp_planner.rollout import run_episode
    from policies import make_policy

    policy = make_policy("mpc-cv")
    for problem in (policy.planner.problem.hard, policy.planner.problem.soft):
        monkeypatch.setattr(problem, "solve", _broken_solve(problem, fault))
    env = envs.make("intersection", duration=2.0)
    result = run_episode(env, policy, seed=3)
    assert result.steps == 10 and result.fallback_rate == 1.0
    assert policy.last_plan.variant == "emergency" and policy.last_plan.status == "fallback"
