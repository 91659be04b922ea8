from __future__ import annotations

import functools

import pytest
import torch
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs.utils import check_env_specs

import envs
from policies import CollectorPolicy, make_policy


@pytest.mark.parametrize("scenario", envs.SCENARIOS)
def test_check_env_specs(scenario):
    env = envs.make_torchrl(scenario)
    check_env_specs(env, seed=0)
    env.close()


def _idm_collector_policy(scenario: str) -> CollectorPolicy:
    env = envs.make(scenario)
    env.reset(seed=0)
    return CollectorPolicy(make_policy("idm"), env.road_map)


def test_collector_runs_idm_policy():
    collector = Collector(
        functools.partial(envs.make_torchrl, "merge"),
        _idm_collector_policy("merge"),
        frames_per_batch=100,
        total_frames=300,
    )
    frames, episodes_done = 0, 0
    for batch in collector:
        frames += batch.numel()
        episodes_done += int(batch["next", "done"].sum())
        assert torch.isfinite(batch["action"]).all()
        assert batch["action"].abs().max() <= 1.0
    collector.shutdown()
    assert frames == 300
    assert episodes_done >= 1  # merge episodes end after ~70 steps with the idm ego


def _random_policy(td):
    td.set("action", torch.rand(2) * 2 - 1)
    return td


def test_multisync_collector_two_workers():
    collector = MultiSyncCollector(
        [functools.partial(envs.make_torchrl, "roundabout")] * 2,
        _random_policy,
        frames_per_batch=80,
        total_frames=160,
    )
    frames = sum(batch.numel() for batch in collector)
    collector.shutdown()
    assert frames == 160
