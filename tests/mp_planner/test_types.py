"""Scene records: keeping a subset of the agents; the feature columns; the dynamics contract."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.data.storage import load_dataset
from mp_planner.types import AGENT_FEATURES, POSITION, Dynamics, Feature


def test_with_agents_keeps_their_rows_in_order_and_follows_the_ego(dataset_dir):
    scene = load_dataset(dataset_dir).scene("train", 5)
    keep = [3, 0, 1]
    cut = scene.with_agents(keep)
    assert cut.ego_index == 1 and cut.ego_track_id == scene.ego_track_id
    assert cut.track_ids.tolist() == scene.track_ids[keep].tolist()
    np.testing.assert_array_equal(cut.xy, scene.xy[keep])
    np.testing.assert_array_equal(cut.valid, scene.valid[keep])
    assert cut.road_map is scene.road_map and cut.step == scene.step
    for bad in ([1, 2], [0, 0, 1]):
        with pytest.raises(ValueError, match=r"the ego \(agent 0\) must be kept exactly once"):
            scene.with_agents(bad)


def test_agent_features_are_the_named_columns(dataset_dir):
    scene = load_dataset(dataset_dir).scene("train", 5)
    features = scene.agent_features()
    assert features.shape == (*scene.valid.shape, len(AGENT_FEATURES))
    assert AGENT_FEATURES == ("x", "y", "heading", "speed", "length", "width")
    np.testing.assert_array_equal(features[..., POSITION], scene.xy)
    np.testing.assert_array_equal(features[..., Feature.SPEED], scene.speed)
    np.testing.assert_array_equal(features[:, 0, Feature.WIDTH], scene.width)


def test_dynamics_refuse_impossible_values_naming_them():
    good = {"dt": 0.2, "substeps": 3, "max_acceleration": 5.0, "max_steering": 0.5}
    d = Dynamics(**good)
    assert d.substep == pytest.approx(1 / 15)
    np.testing.assert_array_equal(d.normalized(2.5, -1.0), np.float32([0.5, -1.0]))  # clipped
    for bad, match in (
        ({"dt": 0.0}, "Dynamics.dt must be > 0"),
        ({"substeps": 0}, "Dynamics.substeps must be an integer >= 1"),
        ({"max_steering": -1.0}, "Dynamics.max_steering must be > 0"),
    ):
        with pytest.raises(ValueError, match=match):
            Dynamics(**{**good, **bad})
