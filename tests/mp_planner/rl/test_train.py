"""PPO training with TorchRL: a tiny run on merge that resumes, logs and drives."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from tensordict import TensorDict

import envs
from mp_planner.io import recorded_path
from mp_planner.models.checkpoint import CheckpointError
from mp_planner.rl.agent import TRAINING_ONLY, load_checkpoint
from mp_planner.rl.cli import main
from mp_planner.rl.env import RewardConfig
from mp_planner.rl.features import feature_count, observation_vector
from mp_planner.rl.train import PpoConfig, episode_ends, train, worker_seeds
from mp_planner.rollout.episode import run_episode
from policies import make_policy

TINY = {"frames_per_batch": 128, "minibatch": 64, "epochs": 1}


def test_episode_ends_carry_returns_across_batches():
    reward = np.array([[1.0, 2.0, 3.0], [0.5, 0.5, 0.5]])
    done = np.array([[False, True, False], [False, False, False]])
    ends, carry = episode_ends(reward, done, np.array([10.0, 1.0]))
    assert ends == [(0, 1, 13.0)]
    np.testing.assert_allclose(carry, [3.0, 2.5])


def test_worker_seed_schedules_interleave():
    assert worker_seeds(100, 1, 3, 2)[:3] == [107, 110, 113]
    assert worker_seeds(100, 0, 1, 0)[:2] == [100, 101]


def test_ppo_settings_are_checked():
    with pytest.raises(ValueError, match="minibatch 512 must be <= frames_per_batch 256"):
        PpoConfig(frames_per_batch=256, minibatch=512)
    with pytest.raises(ValueError, match="gamma must be in"):
        PpoConfig(gamma=1.5)


def test_a_tiny_run_resumes_logs_and_drives(tmp_path):
    out = tmp_path / "ppo.pt"
    first = train(
        "merge", out, PpoConfig(frames=128, **TINY), seed=30000, progress=False, eval_episodes=2
    )
    assert first["frames"] == 128 and first["iteration"] == 1
    with pytest.raises(FileExistsError, match="pass --resume"):
        train("merge", out, PpoConfig(frames=256, **TINY), seed=30000, progress=False)
    with pytest.raises(FileExistsError, match="a new run writes a new log"):
        train("merge", tmp_path / "b.pt", PpoConfig(**TINY), log=tmp_path / "ppo.csv")
    with pytest.raises(ValueError, match="a log with other columns"):
        (tmp_path / "other.csv").write_text("x,y\n")
        train("merge", out, PpoConfig(**TINY), seed=30000, resume=True, log=tmp_path / "other.csv")
    with pytest.raises(ValueError, match="trained with seed 30000"):
        train("merge", out, PpoConfig(frames=256, **TINY), seed=1, resume=True, progress=False)
    # a run stopped after its checkpoint was written and before its CSV row: the resume
    # restores the row from the checkpoint
    log_text = (tmp_path / "ppo.csv").read_text().splitlines(keepends=True)
    (tmp_path / "ppo.csv").write_text(log_text[0])
    resumed = train(
        "merge",
        out,
        PpoConfig(frames=256, **TINY),
        seed=30000,
        resume=True,
        progress=False,
        eval_episodes=0,
    )
    assert resumed["frames"] == 256 and resumed["iteration"] == 2
    state = load_checkpoint(out)
    assert state["frames"] == 256 and len(state["log"]) == 2
    assert [p["frames"] for p in state["provenance"]] == [0, 128]  # the run and its resume
    assert all(len(p["commit"]) == 40 for p in state["provenance"])
    assert sum(state["episodes"]) == sum(r["episodes"] for r in state["log"])
    with (tmp_path / "ppo.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["frames"]) for r in rows] == [128, 256]
    # the first run's last iteration was evaluated (2 episodes: shares in halves), not the resume's
    assert float(rows[0]["eval_success_rate"]) in (0.0, 0.5, 1.0)
    assert rows[1]["eval_success_rate"] == "" and state["log"][1]["eval_success_rate"] == ""
    assert float(rows[1]["wall_s"]) > float(rows[0]["wall_s"])
    # the checkpoint drives like any policy
    policy = make_policy(f"rl-ppo@{out}")
    result = run_episode(envs.make("merge", duration=2.0), policy, seed=20000)
    assert result.steps == 10
    # exported (float16): the actor alone, which drives as the training file does, and which
    # no resume takes
    shipped = tmp_path / "shipped.pt"
    assert main(["export", str(out), str(shipped), "--half"]) == 0
    small = load_checkpoint(shipped)
    assert small["exported"] and not set(TRAINING_ONLY) & set(small)
    assert shipped.stat().st_size < out.stat().st_size / 3
    with pytest.raises(ValueError, match="an exported checkpoint drives but holds no optimizer"):
        train("merge", shipped, PpoConfig(frames=512, **TINY), seed=30000, resume=True)
    # a new run warm-started from the training checkpoint: its own reward and seeds, the
    # weights it began from (a learning rate of 1e-12 leaves them where they were), its origin
    with pytest.raises(ValueError, match="an exported checkpoint holds no critic"):
        train("merge", tmp_path / "w.pt", PpoConfig(**TINY), init=shipped)
    with pytest.raises(ValueError, match="trained with action 'acceleration', this run has 'raw'"):
        train("merge", tmp_path / "w.pt", PpoConfig(**TINY), action="raw", init=out)
    with pytest.raises(ValueError, match="init starts a new run"):
        train("merge", out, PpoConfig(**TINY), seed=30000, resume=True, init=out)
    warm = train(
        "merge",
        tmp_path / "warm.pt",
        PpoConfig(frames=128, lr=1e-12, **TINY),
        seed=40000,
        reward=RewardConfig(collision=100.0),
        init=out,
        progress=False,
        eval_episodes=0,
    )
    assert warm["init"] == {
        "path": recorded_path(out),  # tmp_path: outside the repository, a name and a hash
        "scenario": "merge",
        "reward": state["reward"],
        "frames": 256,
    }
    assert str(tmp_path) not in warm["init"]["path"]
    assert warm["frames"] == 128 and warm["reward"]["collision"] == 100.0
    for name, weights in state["actor"].items():
        torch.testing.assert_close(warm["actor"][name], weights, atol=1e-6, rtol=0)
    for name, weights in state["critic"].items():
        torch.testing.assert_close(warm["critic"][name], weights, atol=1e-6, rtol=0)
    half = make_policy(f"rl-ppo@{shipped}")
    # deterministically: the squashed mean of the actor's Gaussian
    env = envs.make("merge")
    obs, _ = env.reset(seed=20001)
    vector = torch.from_numpy(observation_vector(obs))
    loc = policy.actor.module[0](TensorDict({"observation": vector}))["loc"].detach().numpy()
    np.testing.assert_allclose(policy.command(obs), np.tanh(loc), atol=1e-6)
    np.testing.assert_allclose(half.command(obs), policy.command(obs), atol=2e-2)


def test_a_crossing_run_records_its_observation_and_drives_with_it(tmp_path):
    out = tmp_path / "crossing.pt"
    kwargs = {"seed": 30000, "progress": False, "eval_episodes": 0}
    state = train(
        "intersection", out, PpoConfig(frames=128, **TINY), observation="crossing", **kwargs
    )
    assert state["observation"] == "crossing"
    assert state["actor"]["module.0.module.0.0.weight"].shape[1] == feature_count("crossing")
    with pytest.raises(ValueError, match="trained with observation 'crossing', this run has"):
        train("intersection", out, PpoConfig(frames=256, **TINY), resume=True, **kwargs)
    with pytest.raises(ValueError, match="trained on the observation 'crossing', this run has"):
        train("intersection", tmp_path / "w.pt", PpoConfig(**TINY), init=out)
    policy = make_policy(f"rl-ppo@{out}")
    assert policy.encoder.kind == "crossing"
    result = run_episode(envs.make("intersection", duration=1.0), policy, seed=20000)
    assert result.steps == 5


def test_the_policy_needs_a_learned_planner_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="rl-ppo drives a trained checkpoint"):
        make_policy("rl-ppo")
    foreign = tmp_path / "foreign.pt"
    foreign.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a loadable checkpoint"):
        make_policy(f"rl-ppo@{foreign}")
    with pytest.raises(FileNotFoundError, match="no learned-planner checkpoint"):
        make_policy(f"rl-ppo@{tmp_path / 'missing.pt'}")


def test_every_shipped_learned_planner_is_an_exported_half_actor():
    from pathlib import Path

    shipped = sorted((Path(__file__).parents[3] / "mp_planner" / "checkpoints").glob("ppo_*.pt"))
    assert shipped
    for path in shipped:
        state = load_checkpoint(path)
        assert state["exported"] and state["half"] and not set(TRAINING_ONLY) & set(state)
        assert path.stem == f"ppo_{state['scenario']}", path
        assert path.stat().st_size < 200_000
