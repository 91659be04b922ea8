from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mp_planner.planning.footprint import separating_rows
from mp_planner.planning.mpc import SINGLE, MpcConfig, MpcPlanner
from mp_planner.planning.rows import kept_agents
from mp_planner.prediction import Prediction
from mp_planner.types import Dynamics
from tests.mp_planner.planning.synthetic import static_agent as _static_agent
from tests.mp_planner.planning.synthetic import straight_scene as _scene

TREE = MpcConfig(decide=False)
"""The contingency tree planner (the table's ablation row), whose branches these tests read."""


def _min_gap(plan, agent_xy) -> float:
    """Smallest box separation between every branch's planned ego and a standing car."""
    states = plan.branch_states.reshape(-1, 4)
    _, _, gap = separating_rows(
        states[:, :2],
        states[:, 2],
        (2.5, 1.0),
        np.asarray(agent_xy)[None],
        np.zeros(1),
        np.array([[2.5, 1.0]]),
    )
    return float(gap.min())


def test_free_road_tracks_route_and_speeds_up():
    plan = MpcPlanner().plan(_scene(), None)
    assert plan.variant == "plan" and plan.status == "solved"
    assert np.abs(plan.states[:, 1]).max() < 0.05  # stays on the centreline
    assert plan.states[-1, 3] > 10.0  # accelerates towards 15 m/s


@pytest.mark.parametrize("branches", [1, 3])
def test_static_obstacle_on_the_path_is_never_driven_through(branches):
    planner = MpcPlanner(MpcConfig(decide=False, branches=branches))
    scene, agent = _scene(), np.array([25.0, 0.0])
    for _ in range(3):  # a few receding-horizon steps from the same state
        plan = planner.plan(scene, _static_agent(*agent))
        assert _min_gap(plan, agent) > 0.0
        assert plan.branch_states[:, -1, 0].max() < agent[0]  # every branch stops before it


def test_an_impossible_stop_is_a_soft_plan_that_brakes_not_an_exception():
    # the tree's; the deciding planner keeps the speed of its cheapest contact here (open:
    # docs/experiments/decide_rules.md, "Braking for a car ahead")
    planner = MpcPlanner(TREE)
    # 15 m/s needs 28 m to stop at 4 m/s²; the car ahead leaves 3 m between bumpers
    plan = planner.plan(_scene(speed=15.0), _static_agent(8.0))
    assert plan.variant == "soft" and plan.slack_used > 0.0
    step = planner.config.max_jerk * planner.model.dt  # braking as fast as the jerk limit lets
    np.testing.assert_allclose(plan.controls[0, 0], -step, atol=1e-3)
    limit = planner.config.lateral_limit + 0.1  # slack never pushes the ego out of its lane
    assert np.abs(plan.branch_states[..., 1]).max() <= limit + 1e-3


@pytest.mark.parametrize("decide", [False, True])
def test_prediction_shorter_than_the_horizon_is_an_error(decide):
    with pytest.raises(ValueError, match="prediction horizon 5 < planning horizon 15"):
        MpcPlanner(MpcConfig(decide=decide)).plan(_scene(), _static_agent(30.0, horizon=5))


def test_osqp_and_piqp_agree_over_receding_horizon_steps():
    plans = {}
    for solver in ("PIQP", "OSQP"):
        settings = (
            {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 100000} if solver == "OSQP" else {}
        )
        planner = MpcPlanner(MpcConfig(solver=solver, solver_settings=settings))
        for _ in range(3):  # updated in place step after step
            plans[solver] = planner.plan(_scene(), _static_agent(25.0))
    a, b = plans["PIQP"], plans["OSQP"]
    assert a.variant == b.variant
    # the branch that carries the weight (the others copy it at weight 1e-3: nearly flat)
    np.testing.assert_allclose(b.branch_states[0], a.branch_states[0], atol=0.05)


def test_garbage_solutions_are_rejected_not_used():
    planner = MpcPlanner()
    planner.plan(_scene(), None)
    data, solution = planner.last_data, planner.qp.last
    assert planner._plausible(data, solution)
    broken = replace(solution, states=solution.states + 1.0)  # breaks the dynamics
    assert not planner._plausible(data, broken)
    assert not planner._plausible(
        data, replace(solution, states=np.full_like(solution.states, np.inf))
    )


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


def test_plans_stay_inside_nuplan_comfort():
    planner = MpcPlanner()
    a_min, a_max = planner.config.acceleration_range
    plan = planner.plan(_scene(speed=0.0), None)  # the speed error would ask for +5 m/s²
    assert plan.variant == "plan"
    assert plan.branch_controls[..., 0].max() <= a_max + 1e-4
    assert plan.branch_controls[..., 0].min() >= a_min - 1e-4
    planner.reset()  # at 20 m/s, 1 m off the centreline: steering back stays comfortable
    scene = _scene(speed=20.0)
    scene = scene.__class__(**{**scene.__dict__, "xy": scene.xy + np.array([0.0, 1.0])})
    plan = planner.plan(scene, None)
    yaw_rate = np.diff(plan.states[:, 2]) / planner.model.dt
    lateral = plan.states[1:, 3] * yaw_rate
    assert np.abs(lateral).max() <= planner.config.max_lateral_acceleration_planned + 0.05
    assert np.abs(plan.states[-1, 1]) < 1.0  # and it does steer back


def _crossing(prob_cross: float, horizon: int = 30) -> Prediction:
    """A car 12 m to the left of the route 30 m ahead: it crosses the ego's lane at 2 s with
    probability ``prob_cross`` and otherwise waits where it is."""
    t = 0.2 * np.arange(1, horizon + 1)
    cross = np.stack([np.full(horizon, 30.0), 12.0 - 6.0 * t], axis=-1)
    wait = np.stack([np.full(horizon, 30.0), np.full(horizon, 12.0)], axis=-1)
    return Prediction(
        np.array([4]),
        np.array([[1.0 - prob_cross, prob_cross]]),
        np.stack([wait, cross])[None],
        np.zeros((1, 2, horizon, 2, 2)),
    )


def test_the_crossing_scenario_gets_its_own_branch_and_the_shared_steps_respect_it():
    planner = MpcPlanner(TREE)
    plan = planner.plan(_scene(speed=12.0), _crossing(0.2))
    tel = plan.telemetry
    assert tel.critical[1] == 4 and tel.conflicting_modes == 1
    np.testing.assert_allclose(plan.branch_weights[:2] / plan.branch_weights[:2].sum(), [0.8, 0.2])
    go, crossed = plan.branch_states[0], plan.branch_states[1]
    assert go[-1, 0] > 35.0  # nobody crosses: drive on past the crossing point
    assert crossed[-1, 0] < 30.0 - 2.5 - 1.0  # the crossing branch stays out of its way
    commit = plan.commit_steps
    np.testing.assert_allclose(go[: commit + 1], crossed[: commit + 1])  # shared first steps
    assert tel.risk_bound <= planner.config.epsilon + 1e-12
    # the single trajectory must satisfy both modes at once, on one path
    single = MpcPlanner(MpcConfig(**SINGLE)).plan(_scene(speed=12.0), _crossing(0.2))
    assert single.telemetry.critical == (-1,) and single.branch_states.shape[0] == 1


def test_a_follower_with_one_stopping_mode_is_still_a_follower():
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
    assert plan.rows is None and plan.variant == "plan"
    assert np.abs(plan.states[:, 1]).max() < 0.05  # no swerve


def test_far_agents_produce_no_rows_and_are_counted():
    prediction = _static_agent(30.0, 40.0)  # 40 m to the side of a straight road
    plan = MpcPlanner(TREE).plan(_scene(), prediction)
    assert plan.telemetry.modes == 1 and plan.telemetry.irrelevant_modes == 1
    assert plan.telemetry.rows == 0 and plan.rows is None


@pytest.mark.parametrize("fault", ["raise", "nan", "infeasible"])
def test_a_solver_failing_on_every_step_ends_in_fallbacks_not_an_exception(fault, monkeypatch):
    import envs
    from mp_planner.planning.tree_records import TreeSolution
    from mp_planner.rollout import run_episode
    from policies import make_policy

    policy = make_policy("mpc-cv")
    qp = policy.planner.qp
    real = qp.solve

    def broken(data):
        if fault == "raise":
            raise_ = real(data)
            return replace(raise_, status="piqp: PIQP_NUMERICS")
        solution: TreeSolution = real(data)
        if fault == "nan":
            return replace(solution, states=np.full_like(solution.states, np.nan))
        return replace(solution, status="piqp: PIQP_PRIMAL_INFEASIBLE")

    monkeypatch.setattr(qp, "solve", broken)
    env = envs.make("intersection", duration=2.0)
    result = run_episode(env, policy, seed=3)
    assert result.steps == 10 and result.fallback_rate == 1.0
    assert policy.last_plan.variant == "emergency" and policy.last_plan.status == "fallback"


def _uncertain_crossing(sigma: float, horizon: int = 30) -> Prediction:
    """One car 30 m ahead crossing the ego's lane from 12 m to the left at 6 m/s (π = 1), its
    position uncertain by ``sigma`` metres each way."""
    t = 0.2 * np.arange(1, horizon + 1)
    cross = np.stack([np.full(horizon, 30.0), 12.0 - 6.0 * t], axis=-1)
    cov = np.broadcast_to(np.eye(2) * sigma**2, (1, 1, horizon, 2, 2)).copy()
    return Prediction(np.array([4]), np.ones((1, 1)), cross[None, None], cov)


def test_the_planner_takes_the_timing_and_action_scale_of_the_scene():
    fast = Dynamics(dt=0.1, substeps=2, max_acceleration=4.0, max_steering=0.5)
    scene = _scene(speed=10.0)
    scene = replace(scene, dt=0.1, road_map=replace(scene.road_map, dynamics=fast))
    planner = MpcPlanner()
    assert planner.model.dt == 0.2
    plan = planner.plan(scene, None)
    assert (planner.model.dt, planner.model.substeps) == (0.1, 2)
    assert planner.model.max_acceleration == 4.0 and planner.model.max_steering == 0.5
    # 15 steps of 0.1 s at about 10 m/s: 1.5 s of road, not 3 s
    assert 14.0 < plan.states[-1, 0] < 18.0
    np.testing.assert_allclose(plan.action(planner.model)[0], plan.controls[0, 0] / 4.0)
    # a prediction at another step than the scene's is refused, naming both
    with pytest.raises(ValueError, match=r"prediction step 0.2 s differs from the planner's 0.1"):
        planner.plan(scene, _static_agent(30.0))


def _advanced(scene, plan):
    """The scene one step on: the ego where the plan's first step takes it."""
    x, y, psi, v = plan.states[1]
    return replace(
        scene,
        xy=np.broadcast_to([x, y], scene.xy.shape).copy(),
        heading=np.full_like(scene.heading, psi),
        speed=np.full_like(scene.speed, v),
    )


def test_a_reset_planner_plans_a_new_episode_exactly_as_a_fresh_one():
    """The QP solvers keep state between solves (PIQP's in-place update, OSQP's warm start):
    a reset must drop it, or an episode depends on the one before it in the same process."""

    def episode(planner, crossing_sigma):
        planner.reset()
        scene, plans = _scene(speed=8.0), []
        for _ in range(4):
            plan = planner.plan(scene, _uncertain_crossing(crossing_sigma))
            plans.append(plan.states)
            scene = _advanced(scene, plan)
        return np.stack(plans)

    for solver in ("PIQP", "OSQP"):
        used = MpcPlanner(MpcConfig(solver=solver))
        episode(used, 3.0)  # an earlier episode in the same planner
        np.testing.assert_array_equal(
            episode(used, 1.0), episode(MpcPlanner(MpcConfig(solver=solver)), 1.0)
        )


def test_the_nominal_heading_is_the_routes_tangent_whatever_the_previous_plan():
    """A previous plan that heads 0.1 rad off the straight route: the nominal (the
    linearization point and the heading the rows are built at) keeps the route's tangent."""
    planner = MpcPlanner()
    scene = _scene()
    first = planner.plan(scene, None)
    states = first.branch_states.copy()
    states[:, :, 2] += 0.1
    planner.previous = replace(first, branch_states=states)
    x0 = np.array([0.0, 0.0, 0.0, 10.0])
    nominals = planner._nominals(scene.route, x0, float(scene.route.project(x0[:2])[0]))
    np.testing.assert_allclose(nominals.states[:, 1:, 2], 0.0, atol=1e-9)
    assert nominals.states[0, 0, 2] == 0.0  # the current heading is the scene's


def test_a_car_coming_up_behind_in_the_next_lane_is_a_follower_too():
    """Two cars 8 m behind the ego at 12 m/s, one in its line and one a lane (3.5 m) to the
    side: both drive the ego's way from behind, so both are followers (left out)."""

    def car_behind(y: float) -> Prediction:
        t = np.arange(1, 31) * 0.2
        means = np.stack([-8.0 + 12.0 * t, np.full(30, y)], axis=-1)[None, None]
        return Prediction(np.array([1]), np.ones((1, 1)), means, np.zeros((1, 1, 30, 2, 2)))

    planner = MpcPlanner()
    assert planner.plan(_scene(speed=8.0), car_behind(0.0)).telemetry.agents == 0
    assert planner.plan(_scene(speed=8.0), car_behind(3.5)).telemetry.agents == 0


def _beside_the_lane(jitter: float, seed: int = 0):
    """The ego on a straight route and a car standing 3.6 m to its left, 12 m ahead, whose
    predicted mean jitters by ``jitter`` metres a step in random directions (a network's
    standing mode: centimetres, not motion)."""
    scene = _scene(speed=5.0)
    car = np.array([12.0, 3.6])
    two = replace(
        scene,
        track_ids=np.array([0, 1]),
        xy=np.stack([scene.xy[0], np.broadcast_to(car, (6, 2))]),
        heading=np.zeros((2, 6)),
        speed=np.stack([scene.speed[0], np.zeros(6)]),
        length=np.array([5.0, 5.0]),
        width=np.array([2.0, 2.0]),
        valid=np.ones((2, 6), dtype=bool),
    )
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-np.pi, np.pi, 30)
    wobble = jitter * np.column_stack([np.cos(angles), np.sin(angles)])
    means = (car + np.cumsum(wobble, axis=0) * 0.5)[None, None]  # [1, 1, 30, 2]
    pred = Prediction(np.array([1]), np.ones((1, 1)), means, np.zeros((1, 1, 30, 2, 2)))
    return two, pred


def test_a_standing_mode_keeps_the_cars_heading_below_standing_speed():
    scene, pred = _beside_the_lane(jitter=0.05)
    x0 = np.array([0.0, 0.0, 0.0, 5.0])
    old = kept_agents(scene, pred, x0, MpcConfig(standing_speed=0.005), 0.2)
    held = kept_agents(scene, pred, x0, MpcConfig(), 0.2)  # the default: 1 m/s
    # 2.5 cm a step is 0.125 m/s: above the old rule's 5 mm/s, so the box turns with the jitter
    assert np.abs(old.heading).max() > 0.5
    np.testing.assert_array_equal(held.heading, 0.0)  # the heading the car has now
    plan = MpcPlanner().plan(scene, pred)
    assert plan.variant == "plan" and plan.states[-1, 0] > 20.0  # it drives past the car
    assert _min_gap(plan, [12.0, 3.6]) > 0.0


def test_lane_conflicts_gives_a_mode_entering_the_lane_far_ahead_a_branch():
    """A car standing beside the lane 12 m ahead, 4 % likely to pull into the lane at 7 m/s
    from 1.6 s on — always beyond the ego's reach: only ``lane_conflicts`` counts that mode
    as conflicting, so the car becomes critical with a branch of 4 % weight for it."""
    scene, _ = _beside_the_lane(jitter=0.0)
    t = 0.2 * np.arange(1, 31)
    stand = np.broadcast_to([12.0, 3.6], (30, 2))
    pull_in = np.column_stack([12.0 + 7.0 * t, np.where(t >= 1.6 - 1e-9, 0.0, 3.6)])
    means = np.stack([stand, pull_in])[None]
    cov = np.broadcast_to(0.25 * np.eye(2), (1, 2, 30, 2, 2)).copy()  # σ 0.5 m: relevant
    pred = Prediction(np.array([1]), np.array([[0.96, 0.04]]), means, cov)
    plain = MpcPlanner(MpcConfig(decide=False, lane_conflicts=False)).plan(scene, pred)
    split = MpcPlanner(TREE).plan(scene, pred)  # the tree's default
    assert plain.telemetry.conflicting_modes == 0 and 1 not in plain.telemetry.critical
    assert split.telemetry.conflicting_modes == 1 and split.telemetry.critical[1] == 1
    assert split.branch_weights[1] == pytest.approx(0.04, abs=2e-3)


def test_standing_speed_must_be_a_speed():
    with pytest.raises(ValueError, match="standing_speed"):
        MpcConfig(standing_speed=-1.0)
