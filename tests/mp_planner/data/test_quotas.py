"""Per-scenario quotas: exact shares, no repeat before a scenario's windows are used up,
deterministic per (seed, epoch), clear errors."""

import numpy as np
import pytest

from mp_planner.data.quotas import parse_quotas, quota_batches, quota_counts

SCENARIOS = ["intersection", "roundabout", "highway", "merge"]


def test_counts_follow_the_shares_and_sum_to_the_total():
    counts = quota_counts(np.array([0.5, 0.25, 0.125, 0.125]), 80)
    assert counts.tolist() == [40, 20, 10, 10]
    thirds = quota_counts(np.full(3, 1 / 3), 100)
    assert thirds.sum() == 100 and sorted(thirds.tolist()) == [33, 33, 34]


def test_an_epoch_holds_each_scenario_in_its_share_and_cycles_a_small_one():
    # 90 intersection windows, 6 highway ones (a starved scenario), equal shares
    window_scenario = np.array([0] * 90 + [2] * 6)
    batches = quota_batches(window_scenario, {0: 0.5, 2: 0.5}, 8, 6, seed=3, epoch=0)
    drawn = np.concatenate(batches)
    assert len(batches) == 6 and all(len(b) == 8 for b in batches)
    assert (window_scenario[drawn] == 2).sum() == 24 and (window_scenario[drawn] == 0).sum() == 24
    highway = [w for w in drawn if window_scenario[w] == 2]
    assert np.bincount(highway, minlength=96)[90:].tolist() == [4] * 6  # every one, 4 times
    intersection = [w for w in drawn if window_scenario[w] == 0]
    assert len(set(intersection)) == 24  # undersampled: without replacement


def test_batches_are_a_function_of_seed_and_epoch():
    window_scenario = np.repeat([0, 1, 2, 3], 25)
    shares = {s: 0.25 for s in range(4)}
    a = quota_batches(window_scenario, shares, 4, 10, seed=1, epoch=2)
    assert a == quota_batches(window_scenario, shares, 4, 10, seed=1, epoch=2)
    assert a != quota_batches(window_scenario, shares, 4, 10, seed=1, epoch=3)
    assert a != quota_batches(window_scenario, shares, 4, 10, seed=2, epoch=2)


def test_a_quota_for_a_scenario_without_windows_is_an_error():
    with pytest.raises(ValueError, match="scenario 1 has a quota"):
        quota_batches(np.zeros(10, int), {0: 0.5, 1: 0.5}, 2, 2, seed=0, epoch=0)


def test_parse_quotas():
    assert parse_quotas("data", SCENARIOS) is None
    assert parse_quotas("equal", SCENARIOS) == {s: 0.25 for s in SCENARIOS}
    weights = parse_quotas("highway=2, merge=2,intersection=1", SCENARIOS)
    assert weights == {"intersection": 0.2, "roundabout": 0.0, "highway": 0.4, "merge": 0.4}
    for bad, message in [
        ("parking=1", "names from"),
        ("highway", "names from"),
        ("highway=fast", "must be a number"),
        ("highway=-1", ">= 0"),
        ("highway=0", "at least one"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_quotas(bad, SCENARIOS)
