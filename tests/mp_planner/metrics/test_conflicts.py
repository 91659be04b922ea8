"""Route conflicts on closed forms: the corridor, the windows, the AUC and the scores."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.metrics.conflicts import (
    CORRIDOR_HALF_WIDTH,
    auc,
    conflict_scores,
    conflict_windows,
    in_corridor,
    window_steps,
)

DT, T = 0.2, 30
PATH = np.column_stack([np.linspace(0.0, 30.0, 31), np.zeros(31)])  # 30 m east along y = 0


def test_the_corridor_is_the_path_widened_between_its_ends():
    w = CORRIDOR_HALF_WIDTH
    points = np.array([[10.0, w - 0.01], [10.0, -(w + 0.01)], [-0.5, 0.0], [30.5, 0.0], [0.0, 0]])
    assert in_corridor(points, PATH).tolist() == [True, False, False, False, True]
    standing = np.zeros((3, 2))  # an ego that never moves: a disc of the half width
    near = np.array([[w - 0.01, 0.0], [0.0, w + 0.01]])
    assert in_corridor(near, standing).tolist() == [True, False]


def test_windows_are_one_second_each():
    windows = window_steps(T, DT)
    assert windows.tolist() == np.repeat(np.arange(6), 5).tolist()
    assert window_steps(7, 0.5).tolist() == [0, 0, 1, 1, 2, 2, 3]


def _crossing(y0: float, speed: float) -> np.ndarray:
    """[T, 2] a car at x = 20 m crossing the path northwards from y0 at ``speed``."""
    t = DT * np.arange(1, T + 1)
    return np.column_stack([np.full(T, 20.0), y0 + speed * t])


def test_a_perfect_prediction_foresees_exactly_the_windows_the_car_is_on_the_path():
    # from 10 m south at 5 m/s: |y| ≤ 2.5 m from 1.5 s to 2.5 s, steps 8..12 → windows 1 and 2
    future = _crossing(-10.0, 5.0)[None]
    mask = np.ones((1, T), bool)
    predicted, observed = conflict_windows(
        np.ones((1, 1)), future[:, None], future, mask, PATH, window_steps(T, DT)
    )
    np.testing.assert_array_equal(observed[0], [0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(predicted, observed)


def test_the_predicted_probability_is_the_mass_of_the_modes_that_enter():
    cross, stay = _crossing(-10.0, 5.0), np.broadcast_to([20.0, -10.0], (T, 2))
    means = np.stack([cross, stay])[None]  # [1, 2, T, 2]
    mask = np.ones((1, T), bool)
    mask[0, 20:] = False  # the truth is unknown after 4 s
    predicted, observed = conflict_windows(
        np.array([[0.3, 0.7]]), means, stay[None], mask, PATH, window_steps(T, DT)
    )
    np.testing.assert_allclose(predicted[0], [0, 0.3, 0.3, 0, 0, 0])
    np.testing.assert_array_equal(observed[0][:4], [0, 0, 0, 0])
    assert np.isnan(observed[0][4:]).all()  # no valid step: not scored


def test_auc_is_the_mann_whitney_statistic_with_ties_counting_half():
    assert auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1])) == pytest.approx(0.75)
    assert auc(np.array([0.2, 0.2, 0.2]), np.array([0, 1, 1])) == pytest.approx(0.5)
    assert auc(np.array([0.9, 0.1]), np.array([1, 0])) == 1.0
    assert auc(np.array([0.9, 0.1]), np.array([1, 1])) is None
    # against the definition on random scores with ties
    rng = np.random.default_rng(0)
    score, label = rng.integers(0, 5, 200) / 4, rng.random(200) < 0.3
    pos, neg = score[label], score[~label]
    pairs = (pos[:, None] > neg).mean() + 0.5 * (pos[:, None] == neg).mean()
    assert auc(score, label) == pytest.approx(pairs)


def test_scores_of_a_perfect_and_of_an_uninformed_forecast():
    observed = np.array([[0.0, 1.0, np.nan], [1.0, 0.0, 0.0]])
    perfect = conflict_scores(np.nan_to_num(observed), observed)
    assert perfect["count"] == 5 and perfect["base_rate"] == pytest.approx(0.4)
    assert perfect["brier"] == 0.0 and perfect["auc"] == 1.0
    assert perfect["false_alarm@0.5"] == 0.0 and perfect["miss@0.5"] == 0.0
    even = conflict_scores(np.full((2, 3), 0.5), observed)
    assert even["brier"] == pytest.approx(0.25) and even["auc"] == pytest.approx(0.5)
    assert even["false_alarm@0.5"] == pytest.approx(0.6)  # every pair foreseen, 3 of 5 wrong
    never = conflict_scores(np.zeros((2, 3)), observed)
    assert never["false_alarm@0.025"] is None and never["miss@0.025"] == 1.0
    assert conflict_scores(np.zeros(2), np.full(2, np.nan)) == {
        "count": 0,
        "base_rate": None,
        "brier": None,
        "auc": None,
    }


def test_evaluate_scores_every_agent_but_the_ego_against_the_egos_corridor(dataset_dir):
    from mp_planner.data.storage import load_dataset
    from mp_planner.evaluate import evaluate_predictor, report
    from mp_planner.predictors import make_predictor

    dataset = load_dataset(dataset_dir)
    per_sample = evaluate_predictor(
        make_predictor("cv", horizon=int(dataset.meta["horizon"]), include_ego=True),
        dataset,
        progress=False,
    )
    slots = dataset.split("test").samples["slot"].numpy()[per_sample["sample"]]
    predicted, observed = per_sample["conflict_predicted"], per_sample["conflict_observed"]
    assert predicted.shape == observed.shape and predicted.shape[0] == len(slots)
    assert np.isnan(predicted[slots == 0]).all() and np.isnan(observed[slots == 0]).all()
    others = predicted[slots != 0]
    assert np.isin(others, [0.0, 1.0]).all()  # one certain mode: 0 or 1
    assert set(np.unique(observed[np.isfinite(observed)])) <= {0.0, 1.0}
    scores = report(per_sample, list(dataset.meta["scenarios"]))["conflicts"]
    assert sum(s["pooled"]["count"] for s in scores.values()) == int(np.isfinite(observed).sum())
    assert all(len(s["windows"]) == predicted.shape[1] for s in scores.values())
