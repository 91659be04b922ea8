from __future__ import annotations

import numpy as np
import pytest

from mp_planner.data.samples import EpisodeObservations, label_episode


def _episode(steps: int = 8, history: int = 2) -> EpisodeObservations:
    """Track 0 (ego) moves +1 m/step for all steps; track 1 leaves after step 4; track 2 appears
    at step 3 in slot 2; slot 3 is always unused."""
    n = 4
    ids = np.full((steps, n), -1, dtype=np.int64)
    agents = np.zeros((steps, n, history + 1, 6), dtype=np.float32)
    valid = np.zeros((steps, n, history + 1), dtype=bool)
    for t in range(steps):
        ids[t, 0] = 0
        agents[t, 0, -1, :2] = [t, 0.0]
        valid[t, 0, -1] = True
        if t <= 4:
            ids[t, 1] = 1
            agents[t, 1, -1, :2] = [100.0, 10.0 * t]
            valid[t, 1, -1] = True
        if t >= 3:
            ids[t, 2] = 2
            agents[t, 2, -1, :2] = [-5.0 * t, 3.0]
            valid[t, 2, -1] = True
    return EpisodeObservations(ids, agents, valid)


def test_futures_are_the_later_positions_of_the_same_track_and_masked_past_the_end():
    labelled = label_episode(_episode(), horizon=3)
    for m in range(len(labelled.sample_slot)):
        t = labelled.scene_step[labelled.sample_scene[m]]
        track = labelled.track_ids[labelled.sample_scene[m], labelled.sample_slot[m]]
        for k in range(3):
            if labelled.future_valid[m, k]:
                expected = {0: [t + k + 1, 0.0], 1: [100.0, 10.0 * (t + k + 1)]}.get(
                    int(track), [-5.0 * (t + k + 1), 3.0]
                )
                np.testing.assert_allclose(labelled.future[m, k], expected)
    ego = labelled.sample_slot == 0
    # the ego at t = 5 (L = 7): t+1, t+2 exist, t+3 is past the episode
    at5 = ego & (labelled.scene_step[labelled.sample_scene] == 5)
    assert labelled.future_valid[at5].tolist() == [[True, True, False]]


def test_a_vehicle_that_leaves_is_masked_and_one_with_no_future_is_dropped():
    labelled = label_episode(_episode(), horizon=3)
    steps = labelled.scene_step[labelled.sample_scene]
    track1 = labelled.sample_slot == 1
    assert steps[track1].tolist() == [0, 1, 2, 3]  # at t = 4 it has no future: dropped
    assert labelled.future_valid[track1 & (steps == 3)].tolist() == [[True, False, False]]
    assert (labelled.sample_slot != 3).all()  # unused slots never become samples
    assert steps.max() < 7  # the last observation is no scene (nothing after it)


def test_bad_episode_arrays_name_the_shapes():
    ep = _episode()
    with pytest.raises(ValueError, match="inconsistent episode arrays"):
        EpisodeObservations(ep.track_ids[:, :2], ep.agents, ep.agents_valid)
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        label_episode(ep, horizon=0)
