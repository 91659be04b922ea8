from __future__ import annotations

import numpy as np
import pytest

import envs
from mp_planner.predictors import PREDICTORS, make_predictor


@pytest.fixture(scope="module")
def scene():
    env = envs.make("highway")
    _, info = env.reset(seed=0)
    return info["scene"]


def test_cv_means_closed_form(scene):
    pred = make_predictor("cv", horizon=10).predict(scene).validate()
    assert pred.num_modes == 1 and pred.horizon == 10
    assert scene.ego_track_id not in pred.track_ids.tolist()
    a = 1  # the first non-ego agent of the scene is the first predicted agent
    h, v = scene.heading[a, -1], scene.speed[a, -1]
    expected = scene.current_xy[a] + 2.0 * v * np.array([np.cos(h), np.sin(h)])  # t = 2 s
    np.testing.assert_allclose(pred.means[0, 0, 9], expected)


def test_cv_covariance_rule(scene):
    predictor = make_predictor("cv", sigma_rule=(0.5, 1.0, 0.2))
    cov = predictor.covariances(np.array([0.0, np.pi / 2]), dt=0.2)
    t = 0.2 * np.arange(1, 31)
    np.testing.assert_allclose(cov[0, :, 0, 0], (0.5 + t) ** 2)  # heading +x: long = x
    np.testing.assert_allclose(cov[0, :, 1, 1], (0.5 + 0.2 * t) ** 2)
    np.testing.assert_allclose(cov[1, :, 1, 1], (0.5 + t) ** 2, atol=1e-12)  # heading +y
    np.testing.assert_allclose(cov[..., 0, 1], 0.0, atol=1e-12)
    zero = make_predictor("cv", sigma_scale=0.0).predict(scene)
    assert np.all(zero.covariances == 0.0)


def test_registry_and_bad_arguments():
    assert "cv" in PREDICTORS
    with pytest.raises(ValueError, match="horizon"):
        make_predictor("cv", horizon=0)
    with pytest.raises(ValueError, match="sigma_rule"):
        make_predictor("cv", sigma_rule=(0.0, -1.0, 0.0))


def test_rule_follows_the_scene_scenario(scene):
    from mp_planner.predictors.constant_velocity import DEFAULT_SIGMA_RULE, SIGMA_RULES

    predictor = make_predictor("cv")
    assert predictor.rule_for("highway") == SIGMA_RULES["highway"]
    assert predictor.rule_for("somewhere") == DEFAULT_SIGMA_RULE
    pred = predictor.predict(scene)
    expected = predictor.covariances(scene.heading[1:, -1], 0.2, "highway")
    np.testing.assert_allclose(pred.covariances[:, 0], expected)
