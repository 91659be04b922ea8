"""Shared fixtures."""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config, items):
    if not items:
        raise pytest.UsageError("no tests collected")


SMALL_DATASET_ENV = {"duration": 2.0}  # 10 policy steps per episode
SMALL_DATASET_HORIZON = 5


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory):
    """A tiny merge dataset: 10 idm episodes of 2 s (seeds 40-49), T = 5, no balancing."""
    from mp_planner.data.build import build

    out = tmp_path_factory.mktemp("data") / "merge"
    build(
        str(out),
        ["merge"],
        10,
        seed=40,
        env_kwargs=SMALL_DATASET_ENV,
        horizon=SMALL_DATASET_HORIZON,
        balance_cap=None,
        progress=False,
    )
    return out
