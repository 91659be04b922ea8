"""PPO for the learned planner, from TorchRL's own parts.

One iteration: a ``Collector`` (one worker) or ``MultiSyncCollector`` (W workers, one process
and one torch thread each) gathers ``frames_per_batch`` steps of :class:`~mp_planner.rl.env.RlEnv`
over ``envs.make_torchrl`` with the current actor; ``GAE`` computes advantages and value
targets; the batch goes into a ``ReplayBuffer`` (``LazyTensorStorage``,
``SamplerWithoutReplacement``) and ``ClipPPOLoss`` is minimized over ``epochs`` passes of
``minibatch`` samples by Adam; the collector then takes the new weights.

Episodes are seeded: worker w runs seeds ``seed + w + W·k`` for k = 0, 1, …, so a run (and a
resumed one) never meets the table's seeds 10000–10099 when ``seed`` is above them. After every
iteration the checkpoint is rewritten (:mod:`mp_planner.rl.agent`) and a row is appended to
the CSV log; ``resume=True`` continues from the checkpoint's iteration with its weights,
optimizer, seed schedule and RNG. ``init=RUN`` starts a new run (its own reward, seeds, log and
budget) from the actor's and critic's weights of another training checkpoint with the same
action — a curriculum: a policy that already drives through, trained on under a heavier
collision penalty, has the states in which going pays to learn from.
"""

from __future__ import annotations

import csv
import functools
import math
import time
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mp_planner.io import recorded_path
from mp_planner.rl.agent import (
    load_checkpoint,
    make_actor,
    make_critic,
    observation_kind,
    save_checkpoint,
)
from mp_planner.rl.env import ACTIONS, RewardConfig
from mp_planner.rl.features import feature_count

SCHEDULE = 100_000
"""Seeds in each worker's schedule: at 20 or more steps an episode, 2 M frames a worker."""
LOSS_TERMS = ("loss_objective", "loss_critic", "entropy")
"""ClipPPOLoss's outputs the log keeps (their means over an iteration's gradient steps)."""
LOG_COLUMNS = (
    "iteration",
    "frames",
    "episodes",
    "return_mean",
    "success_rate",
    "collision_rate",
    "loss_objective",
    "loss_critic",
    "entropy",
    "eval_success_rate",
    "eval_collision_rate",
    "wall_s",
)
"""The CSV log's columns: per iteration, the episodes that ended in it (their mean return,
success and collision shares; empty where none ended), the losses' means over its updates,
the evaluation's success and collision shares where one ran (:func:`evaluate`; else empty),
and the wall time since training started (resumes included)."""
EVAL_SEED = 20_000
"""The evaluation's first episode seed (the tuning seeds: never the table's)."""


@dataclass(frozen=True)
class PpoConfig:
    """PPO settings (defaults: the usual ones for continuous control with small MLPs).

    Attributes:
        frames: environment steps to train for in all (a resume continues to it).
        frames_per_batch: steps a collection gathers, all workers together.
        epochs: passes over each batch.
        minibatch: samples per gradient step.
        lr: Adam's learning rate.
        gamma, lmbda: the discount and GAE's λ.
        clip: PPO's ratio clip ε.
        entropy: the entropy bonus's weight.
        max_grad_norm: gradients are clipped to this norm.
    """

    frames: int = 200_000
    frames_per_batch: int = 2048
    epochs: int = 8
    minibatch: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    lmbda: float = 0.95
    clip: float = 0.2
    entropy: float = 1e-3
    max_grad_norm: float = 0.5

    def __post_init__(self) -> None:
        for name in ("frames", "frames_per_batch", "epochs", "minibatch"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if self.minibatch > self.frames_per_batch:
            raise ValueError(
                f"minibatch {self.minibatch} must be <= frames_per_batch {self.frames_per_batch}"
            )
        for name, low, high in (("lr", 0, 1), ("gamma", 0, 1), ("lmbda", 0, 1), ("clip", 0, 1)):
            value = getattr(self, name)
            if not (math.isfinite(value) and low < value <= high):
                raise ValueError(f"{name} must be in ({low}, {high}], got {value!r}")
        for name in ("entropy", "max_grad_norm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")


def worker_seeds(seed: int, worker: int, workers: int, start: int) -> list[int]:
    """Worker ``worker``'s episode seeds from its ``start``-th episode on."""
    return [seed + worker + workers * k for k in range(start, start + SCHEDULE)]


def make_env(scenario: str, seeds: list[int], action: str, reward: dict, observation: str):
    """One collector worker's TorchRL env (run in the worker: one torch thread)."""
    from torchrl.envs.libs.gym import default_info_dict_reader

    import envs
    from mp_planner.rl.env import RlEnv

    torch.set_num_threads(1)
    env = envs.make_torchrl(
        scenario,
        episode_seeds=seeds,
        wrapper=functools.partial(
            RlEnv, action=action, reward=RewardConfig(**reward), observation=observation
        ),
    )
    env.base_env.set_info_dict_reader(default_info_dict_reader(["success", "crashed"]))
    return env


def episode_ends(
    reward: np.ndarray, done: np.ndarray, carry: np.ndarray
) -> tuple[list[tuple[int, int, float]], np.ndarray]:
    """The episodes that end in a batch: ``reward``, ``done`` [W, T] per worker and step,
    ``carry`` [W] each worker's return so far of the episode under way when the batch began.
    Returns ((worker, step, return) for each ending, the new carry [W])."""
    ends, carry = [], carry.astype(np.float64).copy()
    for w in range(reward.shape[0]):
        for t in range(reward.shape[1]):
            carry[w] += reward[w, t]
            if done[w, t]:
                ends.append((w, t, float(carry[w])))
                carry[w] = 0.0
    return ends, carry


def evaluate(checkpoint: Path, scenario: str, episodes: int) -> tuple[float, float]:
    """(success share, collision share) of ``rl-ppo@checkpoint`` driving ``episodes`` episodes
    of ``scenario`` from :data:`EVAL_SEED` on, deterministically, in this process (the
    rollout's own episode loop; leaving the road counts as a collision, as in training)."""
    import envs
    from mp_planner.rollout.episode import run_episode
    from policies import make_policy

    policy, env = make_policy(f"rl-ppo@{checkpoint}"), envs.make(scenario)
    outcomes = [run_episode(env, policy, EVAL_SEED + i).outcome for i in range(episodes)]
    env.close()
    success = sum(o == "success" for o in outcomes) / episodes
    return success, sum(o in ("collision", "off_road") for o in outcomes) / episodes


def train(
    scenario: str,
    out: str | Path,
    config: PpoConfig | None = None,
    workers: int = 1,
    seed: int = 100_000,
    action: str = "acceleration",
    reward: RewardConfig | None = None,
    observation: str = "nearest",
    resume: bool = False,
    init: str | Path | None = None,
    log: str | Path | None = None,
    progress: bool = True,
    eval_every: int = 10,
    eval_episodes: int = 20,
) -> dict:
    """Trains PPO on ``scenario`` into ``out`` (module docstring); returns the checkpoint state.
    Every ``eval_every`` iterations (0: never) and after the last, the saved checkpoint drives
    ``eval_episodes`` evaluation episodes (:func:`evaluate`), logged beside the iteration.

    Raises:
        ValueError: bad settings, or a resume whose checkpoint was trained with others
            (scenario, action, observation, reward, workers, seed), or an ``init``
            checkpoint that is exported or has another action or observation, or ``init``
            with ``resume``.
        FileExistsError: ``out`` or the log exists and ``resume`` is False.
    """
    from torchrl.collectors import Collector, MultiSyncCollector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value import GAE

    from mp_planner.rollout.summary import provenance

    config = config or PpoConfig()
    reward = reward or RewardConfig()
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}; choose one of {', '.join(ACTIONS)}")
    feature_count(observation)  # ValueError naming the kinds
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    for name, value in (("eval_every", eval_every), ("eval_episodes", eval_episodes)):
        if int(value) != value or value < 0:
            raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
    if config.frames_per_batch % workers:
        raise ValueError(
            f"frames_per_batch {config.frames_per_batch} must divide among {workers} workers"
        )
    if init is not None and resume:
        raise ValueError("init starts a new run from another's weights; resume continues this one")
    out = Path(out)
    log = Path(log) if log is not None else out.with_suffix(".csv")
    if out.exists() and not resume:
        raise FileExistsError(f"{out} exists: pass --resume to continue it, or another --out")
    if log.exists() and not resume:
        raise FileExistsError(f"{log} exists: a new run writes a new log (pass another --log)")
    if log.exists():
        with log.open(newline="") as f:
            header = next(csv.reader(f), [])
        if tuple(header) != LOG_COLUMNS:
            raise ValueError(f"{log} is a log with other columns ({header}); pass another --log")
    torch.manual_seed(seed)
    actor, critic = make_actor(action, observation), make_critic(observation)
    optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=config.lr)
    settings = {
        "scenario": scenario,
        "action": action,
        "observation": observation,
        "reward": asdict(reward),
        "workers": workers,
        "seed": seed,
    }
    if resume:
        state = load_checkpoint(out)
        if state.get("exported"):
            raise ValueError(
                f"--resume {out}: an exported checkpoint drives but holds no optimizer; "
                "resume the training checkpoint it came from"
            )
        trained = {**state, "observation": observation_kind(state)}
        for key, value in settings.items():
            if trained[key] != value:
                raise ValueError(
                    f"--resume {out}: it was trained with {key} {trained[key]!r}, this run has "
                    f"{value!r}"
                )
        actor.load_state_dict(state["actor"])
        critic.load_state_dict(state["critic"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"])
        _catch_up_log(log, state["log"])
    else:
        state = {
            **settings,
            "init": (
                _warm_start(init, action, observation, actor, critic) if init is not None else None
            ),
            "ppo": asdict(config),
            "iteration": 0,
            "frames": 0,
            "episodes": [0] * workers,
            "train_seconds": 0.0,
            "log": [],
        }
    state["ppo"] = asdict(config)  # a resume may extend the budget (frames)
    # what trained it: the commit and versions of the first run and of every resume
    state["provenance"] = [
        *state.get("provenance", []),
        {**provenance(), "frames": state["frames"]},
    ]
    remaining = config.frames - state["frames"]
    if remaining <= 0:
        return state
    makers = [
        functools.partial(
            make_env,
            scenario,
            worker_seeds(seed, w, workers, state["episodes"][w]),
            action,
            asdict(reward),
            observation,
        )
        for w in range(workers)
    ]
    batches = math.ceil(remaining / config.frames_per_batch) * config.frames_per_batch
    kwargs = {"frames_per_batch": config.frames_per_batch, "total_frames": batches}
    collector = (
        Collector(makers[0], actor, **kwargs)
        if workers == 1
        else MultiSyncCollector(makers, actor, **kwargs)
    )
    collector.set_seed(seed + state["frames"])
    advantage = GAE(gamma=config.gamma, lmbda=config.lmbda, value_network=critic, average_gae=True)
    loss_module = ClipPPOLoss(
        actor, critic, clip_epsilon=config.clip, entropy_coeff=config.entropy, critic_coeff=1.0
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(config.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=config.minibatch,
    )
    carry = np.zeros(workers)
    recent: deque = deque(maxlen=50)  # (return, success, crashed) of the latest episodes
    bar = tqdm(
        total=config.frames, initial=state["frames"], desc=f"ppo {scenario}", disable=not progress
    )
    started = time.perf_counter() - state["train_seconds"]
    try:
        for batch in collector:
            batch = batch.reshape(workers, -1)
            done = batch["next", "done"][..., 0].numpy()
            ends, carry = episode_ends(batch["next", "reward"][..., 0].numpy(), done, carry)
            success = batch["next", "success"].numpy()
            crashed = batch["next", "crashed"].numpy()
            for w, t, value in ends:
                state["episodes"][w] += 1
                recent.append((value, bool(success[w, t]), bool(crashed[w, t])))
            with torch.no_grad():
                advantage(batch)
            buffer.empty()
            buffer.extend(batch.reshape(-1))
            losses = []
            for _ in range(config.epochs):
                for _ in range(config.frames_per_batch // config.minibatch):
                    sample = buffer.sample()
                    terms = loss_module(sample)
                    total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                    optimizer.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), config.max_grad_norm)
                    optimizer.step()
                    losses.append([float(terms[k].detach()) for k in LOSS_TERMS])
            collector.update_policy_weights_()
            state["iteration"] += 1
            state["frames"] += batch.numel()
            state["train_seconds"] = time.perf_counter() - started
            mean = dict(zip(LOSS_TERMS, np.mean(losses, axis=0).tolist(), strict=True))
            outcomes = np.array([[v, success[w, t], crashed[w, t]] for w, t, v in ends], float)
            means = outcomes.mean(0).tolist() if ends else ["", "", ""]
            row = {  # plain floats: the checkpoint is read back with weights_only
                "iteration": state["iteration"],
                "frames": state["frames"],
                "episodes": len(ends),
                **dict(zip(("return_mean", "success_rate", "collision_rate"), means, strict=True)),
                **mean,
                "wall_s": state["train_seconds"],
            }
            state["rng"] = torch.get_rng_state()
            state["actor"], state["critic"] = actor.state_dict(), critic.state_dict()
            state["optimizer"] = optimizer.state_dict()
            last = state["frames"] >= config.frames
            row["eval_success_rate"] = row["eval_collision_rate"] = ""
            if eval_episodes and ((eval_every and state["iteration"] % eval_every == 0) or last):
                save_checkpoint(out, {**state, "log": [*state["log"], row]})
                row["eval_success_rate"], row["eval_collision_rate"] = evaluate(
                    out, scenario, eval_episodes
                )
            state["log"].append(row)
            save_checkpoint(out, state)
            _append_log(log, row)
            bar.update(batch.numel())
            if recent:
                bar.set_postfix(
                    ret=f"{np.mean([r[0] for r in recent]):.1f}",
                    success=f"{np.mean([r[1] for r in recent]):.0%}",
                    crash=f"{np.mean([r[2] for r in recent]):.0%}",
                )
            if last:
                break
    finally:
        bar.close()
        collector.shutdown()
    return state


def _warm_start(init: str | Path, action: str, observation: str, actor, critic) -> dict:
    """Loads ``init``'s actor and critic weights into ``actor`` and ``critic``; returns what
    the new checkpoint records of where they came from (its path as
    :func:`~mp_planner.io.recorded_path` names it, scenario, reward, frames)."""
    state = load_checkpoint(init)
    if state.get("exported"):
        raise ValueError(
            f"--init {init}: an exported checkpoint holds no critic; pass the training "
            "checkpoint it came from"
        )
    if state["action"] != action:
        raise ValueError(
            f"--init {init}: it was trained with action {state['action']!r}, this "
            f"run has {action!r}"
        )
    if observation_kind(state) != observation:
        raise ValueError(
            f"--init {init}: it was trained on the observation {observation_kind(state)!r}, "
            f"this run has {observation!r}"
        )
    actor.load_state_dict(state["actor"])
    critic.load_state_dict(state["critic"])
    return {
        "path": recorded_path(init),  # no machine's path in a shipped checkpoint
        "scenario": state["scenario"],
        "reward": state["reward"],
        "frames": state["frames"],
    }


def _catch_up_log(path: Path, rows: list[dict]) -> None:
    """Appends to the CSV log the checkpoint's rows past its last one. The checkpoint is
    written before the CSV row of its iteration (and before that iteration's evaluation), so a
    run stopped in between resumes with a log one row short, which this restores (without
    the evaluation that did not finish)."""
    last = 0
    if path.exists():
        with path.open(newline="") as f:
            last = max((int(row["iteration"]) for row in csv.DictReader(f)), default=0)
    for row in rows:
        if row["iteration"] > last:
            _append_log(path, row)


def _append_log(path: Path, row: dict) -> None:
    new = not path.exists()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=LOG_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow({k: row[k] for k in LOG_COLUMNS})
