"""Shared fixtures, and the hypothesis profile of the whole suite."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, settings

# No per-example deadline: a property's first example pays lazy imports (scipy.stats) and on a
# busy shared machine any example can take longer than hypothesis's 200 ms; the properties are
# about values, and the suite's time is watched by --durations in CI. Derandomized, so a run
# is repeatable; `pytest --hypothesis-profile explore` searches wider.
settings.register_profile(
    "mp_planner", deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("explore", deadline=None, max_examples=1000)
settings.load_profile("mp_planner")


def pytest_collection_modifyitems(config, items):
    if not items:
        raise pytest.UsageError("no tests collected")


SMALL_DATASET_ENV = {"duration": 2.0}  # 10 policy steps per episode
SMALL_DATASET_HORIZON = 5


def build_small_dataset(out, **overrides):
    """Builds the tiny merge dataset at ``out``: 10 idm episodes of 2 s (seeds 40-49), T = 5,
    no balancing; ``overrides`` go to :func:`mp_planner.data.build.build`."""
    from mp_planner.data.build import build

    settings = {
        "seed": 40,
        "env_kwargs": SMALL_DATASET_ENV,
        "horizon": SMALL_DATASET_HORIZON,
        "balance_cap": None,
        "progress": False,
        **overrides,
    }
    episodes = settings.pop("episodes", 10)
    build(str(out), ["merge"], episodes, **settings)
    return out


@pytest.fixture(scope="session")
def dataset_dir(tmp_path_factory):
    """The tiny merge dataset of :func:`build_small_dataset`, built once per pytest run."""
    return build_small_dataset(tmp_path_factory.mktemp("data") / "merge")


TINY_MODEL = {
    "width": 8,
    "hidden": 32,
    "feature_channels": 8,
    "head_channels": 8,
    "crop_extent": 16.0,
    "raster": {"size": 64, "resolution": 1.0},
}
"""ModelConfig overrides of a network small enough to train in seconds in tests."""


def tiny_config(**overrides):
    from mp_planner.models.config import ModelConfig
    from mp_planner.raster import RasterConfig

    values = {**TINY_MODEL, "horizon": SMALL_DATASET_HORIZON, "num_modes": 4, **overrides}
    values["raster"] = RasterConfig(**values["raster"])
    return ModelConfig(**values)


@pytest.fixture
def ray_cluster():
    """A local 2-CPU Ray head node, started and stopped by the test."""
    import os
    import shutil
    import socket
    import subprocess
    import sys
    from pathlib import Path

    ray_bin = shutil.which("ray") or str(Path(sys.executable).parent / "ray")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = [ray_bin, "start", "--head", "--num-cpus", "2", "--port", str(port)]
    start += ["--include-dashboard", "false", "--disable-usage-stats"]
    # Ray runs its workers at nice 15 by default: behind any busy process (another test, a
    # training job) they starve, which made this test take 5-7 minutes instead of ~30 s
    env = {**os.environ, "RAY_worker_niceness": "0"}
    started = subprocess.run(start, capture_output=True, text=True, timeout=120, env=env)
    if started.returncode != 0:
        pytest.fail(f"`ray start` failed:\n{started.stdout[-2000:]}\n{started.stderr[-2000:]}")
    try:
        yield f"127.0.0.1:{port}"
    finally:
        import ray

        ray.shutdown()
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, timeout=120)
