"""The planner-centric metric: realized futures as certain modes, the plans' gaps in closed
form, a perfect predictor scoring 0 with the real planner, and the data's fixed scenes."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.metrics.plan_divergence import (
    TIMES,
    divergence_scores,
    motion_headings,
    plan_contact,
    plan_gaps,
    realized_prediction,
    scene_gaps,
)
from mp_planner.planning.mpc import MpcPlanner
from tests.mp_planner.planning.synthetic import static_agent, straight_scene

DT = 0.2
ROUTE = np.array([[0.0, 0.0], [200.0, 0.0]])


def test_a_realized_future_goes_on_at_its_last_velocity_and_fills_its_gaps():
    future = np.zeros((2, 4, 2))
    future[0, :, 0] = [1.0, 2.0, 3.0, 0.0]  # steps 1-3 valid, 1 m a step
    future[1, :, 0] = [5.0, 0.0, 7.0, 0.0]  # steps 1 and 3 valid
    mask = np.array([[True, True, True, False], [True, False, True, False]])
    pred = realized_prediction(np.array([7, 8]), future, mask, DT, steps=6)
    assert pred.track_ids.tolist() == [7, 8] and pred.probs.tolist() == [[1.0], [1.0]]
    np.testing.assert_allclose(pred.means[0, 0, :, 0], [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(pred.means[1, 0, :, 0], [5, 6, 7, 8, 9, 10])
    assert not pred.covariances.any()


def test_a_single_valid_step_holds_and_an_agent_without_one_is_refused():
    future = np.array([[[3.0, 4.0], [0.0, 0.0]]])
    held = realized_prediction(np.array([1]), future, np.array([[True, False]]), DT, steps=3)
    np.testing.assert_allclose(held.means[0, 0], [[3, 4]] * 3)
    with pytest.raises(ValueError, match="track 1"):
        realized_prediction(np.array([1]), future, np.zeros((1, 2), bool), DT, steps=3)


def test_the_gaps_of_a_plan_held_back_along_the_route_are_its_lag():
    steps = round(TIMES[-1] / DT) + 1
    knowing = np.zeros((steps, 4))
    knowing[:, 0] = 10.0 * DT * np.arange(steps)  # 10 m/s along x
    planned = knowing.copy()
    planned[:, 0] -= 2.0  # 2 m behind at every step
    distance, lag = plan_gaps(planned, knowing, ROUTE, DT)
    np.testing.assert_allclose(distance, 2.0)
    np.testing.assert_allclose(lag, 2.0)
    _, ahead = plan_gaps(knowing, planned, ROUTE, DT)
    np.testing.assert_allclose(ahead, -2.0)
    with pytest.raises(ValueError, match="do not both reach"):
        plan_gaps(planned[:5], knowing[:5], ROUTE, DT)


def test_the_scores_summarize_scenes_per_time():
    distance = np.array([[0.0, 1.0, 2.0], [2.0, 3.0, 4.0]])
    lag = np.array([[0.0, 1.0, 2.0], [-2.0, -3.0, -4.0]])
    scores = divergence_scores(distance, lag)
    assert scores["count"] == 2 and scores["times"] == list(TIMES)
    assert scores["distance_mean"] == [1.0, 2.0, 3.0]
    assert scores["lag_mean"] == [-1.0, -1.0, -1.0]
    assert scores["held_back"] == [0.0, 0.0, 0.5] and scores["pushed_on"] == [0.5, 0.5, 0.5]
    assert divergence_scores(np.zeros((0, 3)), np.zeros((0, 3))) == {"count": 0}
    contact, knowing = np.array([True, True]), np.array([False, True])
    scores = divergence_scores(distance, lag, contact, knowing)
    assert scores["contact"] == 0.5 and scores["contact_knowing"] == 0.5  # the prediction's: 1


def test_headings_follow_the_motion_and_hold_while_standing():
    means = np.array([[[1.0, 1.0], [1.0, 1.0], [1.0, 2.0]]])  # from (0, 0): diagonal, hold, up
    np.testing.assert_allclose(
        motion_headings(means, np.zeros((1, 2)), np.array([3.0])),
        [[np.pi / 4, np.pi / 4, np.pi / 2]],
    )
    standing = np.zeros((1, 3, 2))
    np.testing.assert_allclose(
        motion_headings(standing, np.zeros((1, 2)), np.array([1.2])), [[1.2, 1.2, 1.2]]
    )


def test_a_plan_through_where_a_car_was_makes_contact_and_one_beside_it_does_not():
    scene = straight_scene(speed=10.0)
    steps = round(TIMES[-1] / DT)
    states = np.zeros((steps + 1, 4))
    states[:, 0] = 10.0 * DT * np.arange(steps + 1)  # 10 m/s along x
    on_route = realized_prediction(
        np.array([1]), np.array([[[20.0, 0.0]] * 5]), np.ones((1, 5), bool), DT, steps
    )
    assert plan_contact(states, (5.0, 2.0), scene, on_route, steps)  # the ego reaches x = 20 at 2 s
    beside = realized_prediction(
        np.array([1]), np.array([[[20.0, 4.0]] * 5]), np.ones((1, 5), bool), DT, steps
    )
    assert not plan_contact(states, (5.0, 2.0), scene, beside, steps)  # 4 m aside: no overlap
    assert not plan_contact(states, (5.0, 2.0), scene, on_route, 5)  # not reached by 1 s


def test_a_perfect_predictor_scores_zero_and_a_car_that_was_not_there_holds_the_plan_back():
    planner, scene = MpcPlanner(), straight_scene(speed=10.0)
    ahead = static_agent(35.0)  # a car standing on the route 35 m ahead
    away = static_agent(35.0, y=40.0)  # the same car, 40 m off the route
    distance, lag, contact, knowing = scene_gaps(planner, scene, ahead, ahead)
    assert distance.tolist() == [0.0] * len(TIMES) and lag.tolist() == [0.0] * len(TIMES)
    assert not contact and not knowing
    distance, lag, contact, _ = scene_gaps(planner, scene, ahead, away)  # predicted, not there
    assert lag[-1] > 1.0 and distance[-1] == pytest.approx(abs(lag[-1]), rel=0.05)
    assert not contact
    close = static_agent(30.0)  # standing 30 m ahead: only a plan that knew it stops short
    _, lag, contact, knowing = scene_gaps(planner, scene, static_agent(30.0, y=40.0), close)
    assert lag[-1] < -1.0 and contact and not knowing


@pytest.fixture(scope="module")
def plan_dataset(tmp_path_factory):
    """Two 4-s idm merge episodes (the train split's) with the planner's 15-step horizon."""
    from tests.conftest import build_small_dataset

    return build_small_dataset(
        tmp_path_factory.mktemp("plans") / "merge",
        episodes=2,
        env_kwargs={"duration": 4.0},
        horizon=15,
    )


def test_evaluate_plans_in_fixed_scenes_and_a_short_horizon_is_refused(plan_dataset, dataset_dir):
    from mp_planner.data.storage import load_dataset
    from mp_planner.evaluate import evaluate_plans, plan_report, plan_scenes
    from mp_planner.predictors import make_predictor

    dataset = load_dataset(plan_dataset)
    train = dataset.split("train")
    picked = plan_scenes(train, 4)
    assert 0 < len(picked) <= 4 and np.all(np.diff(picked) > 0)
    assert plan_scenes(train, 4).tolist() == picked.tolist()  # fixed: the data's alone
    cv = make_predictor("cv", horizon=15, include_ego=True)
    per_scene = evaluate_plans(cv, dataset, "train", per_scenario=4, progress=False)
    assert per_scene["scene"].tolist() == picked.tolist()
    assert per_scene["distance"].shape == (len(picked), len(TIMES))
    assert np.isfinite(per_scene["distance"]).all() and (per_scene["distance"] >= 0).all()
    scores = plan_report(per_scene, list(dataset.meta["scenarios"]))
    assert scores["merge"]["count"] == len(picked)
    short = load_dataset(dataset_dir)  # T = 5 steps
    with pytest.raises(ValueError, match="horizon is 5 steps"):
        evaluate_plans(make_predictor("cv", horizon=5, include_ego=True), short, progress=False)


def test_evaluate_cli_prints_and_records_the_plan_divergence(plan_dataset, tmp_path, capsys):
    import json

    from mp_planner.evaluate import main as evaluate_main

    out, tree = tmp_path / "eval.json", tmp_path / "tree.json"
    common = [
        "--data",
        str(plan_dataset),
        "--split",
        "train",
        "--plan-scenes",
        "2",
        "--no-progress",
    ]
    assert evaluate_main([*common, "--predictor", "cv", "--json", str(out)]) == 0
    assert "plan divergence" in capsys.readouterr().out
    written = json.loads(out.read_text())
    assert written["plan_scenes"] == 2 and written["plan_options"] == {}
    assert written["methods"]["cv"]["plan_divergence"]["merge"]["count"] == 2
    tree_planner = ["--plan-options", "+decide=false"]  # its settings are recorded
    assert evaluate_main([*common, *tree_planner, "--linear", "--json", str(tree)]) == 0
    assert json.loads(tree.read_text())["plan_options"] == {"decide": False}
    with pytest.raises(SystemExit):  # divergences of two planners are not tabulated together
        evaluate_main([*common, *tree_planner, "--linear", "--include", str(out)])
    assert "plan_options {}, this run's is {'decide': False}" in capsys.readouterr().err
