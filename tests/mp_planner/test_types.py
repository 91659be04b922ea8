"""Scene records: keeping a subset of the agents."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.data.storage import load_dataset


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
