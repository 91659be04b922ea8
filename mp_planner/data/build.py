"""``python -m mp_planner.data build``: gathers episodes with TorchRL collectors and labels them.

One scenario at a time: W = 1 uses ``torchrl.collectors.Collector``, W > 1
``MultiSyncCollector`` with one env per worker. Episode i of a scenario uses seed S + i
(:class:`envs.seeded.SeededEpisodes`; worker w plays the episodes i ≡ w mod W), so the
dataset depends on S and N only, not on W. The ego is driven by a registered policy
(``idm`` by default) through :class:`policies.torchrl_policy.CollectorPolicy`. Frames are
grouped by episode seed and step; an episode is labelled (:mod:`mp_planner.data.samples`) once
its last frame arrives, and its split is :func:`mp_planner.data.storage.split_of` of i.
"""

from __future__ import annotations

import functools
import importlib.metadata
import itertools
import multiprocessing
import signal
import time
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

import envs
from envs.seeded import PADDING_SEED
from mp_planner.data.balance import BalanceGrid, future_shape, stratified_selection
from mp_planner.data.partial import PartialBuild
from mp_planner.data.samples import EpisodeObservations, label_episode
from mp_planner.data.storage import SPLITS, SplitData, episodes_to_split, split_of, write_dataset
from policies import make_policy
from policies.torchrl_policy import CollectorPolicy

FRAMES_PER_BATCH = 200  # per worker


def _make_env(scenario: str, seeds: list[int], env_kwargs: dict):
    if multiprocessing.parent_process() is not None:
        # a collector worker: a terminal's Ctrl-C reaches the whole process group; the main
        # process handles it (keeps the finished episodes, shuts the collector down), so the
        # workers do not die mid-step with tracebacks of their own
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return envs.make_torchrl(scenario, episode_seeds=seeds, **env_kwargs)


def road_map_of(scenario: str, env_kwargs: dict, seed: int):
    """The scenario's RoadMap (static: the same for every seed of a config)."""
    probe = envs.make(scenario, **env_kwargs)
    probe.reset(seed=seed)
    road_map = probe.road_map
    probe.close()
    return road_map


def _batches(collector):
    """The collector's batches. A RayCollector over a policy without weights warns at its first
    batch that no weights were synchronized (there are none to send): that one warning is
    silenced, for that one call."""
    batches = iter(collector)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "RayCollector iteration started before", UserWarning)
        first = next(batches, None)
    if first is not None:
        yield first
        yield from batches


def collect_episodes(
    scenario: str,
    seeds: list[int],
    workers: int = 1,
    policy: str = "idm",
    env_kwargs: dict | None = None,
    progress: bool = True,
    ray_address: str | None = None,
):
    """Yields ``(seed, EpisodeObservations)`` for every seed of ``seeds``, in completion order.

    With ``ray_address``, the W workers are TorchRL's ``RayCollector`` remote collectors on
    that Ray cluster (every node needs this project installed); the seeds, and so the
    dataset, are the same as without.
    """
    from torchrl.collectors import Collector, MultiSyncCollector

    env_kwargs = env_kwargs or {}
    road_map = road_map_of(scenario, env_kwargs, seeds[0])
    schedules = [seeds[w::workers] for w in range(workers)]
    makers = [functools.partial(_make_env, scenario, s, env_kwargs) for s in schedules if s]
    actor = CollectorPolicy(make_policy(policy), road_map)
    if ray_address is not None:
        from torchrl.collectors.distributed import RayCollector

        with warnings.catch_warnings():
            # the idm policy is no nn.Module and has no weights: torchrl warns that it will
            # send none, which is what is meant
            warnings.filterwarnings("ignore", "The policy is not an nn.Module", UserWarning)
            collector = RayCollector(
                makers,
                actor,
                frames_per_batch=FRAMES_PER_BATCH * len(makers),
                total_frames=2**62,  # torchrl 0.14's RayCollector yields nothing for -1 (endless)
                ray_init_config={"address": ray_address},
                num_collectors=len(makers),
                sync=True,
                weight_sync_schemes={},  # the idm policy has no weights to send
            )
    elif len(makers) == 1:
        collector = Collector(makers[0], actor, frames_per_batch=FRAMES_PER_BATCH, total_frames=-1)
    else:
        collector = MultiSyncCollector(
            makers, actor, frames_per_batch=FRAMES_PER_BATCH * len(makers), total_frames=-1
        )
    pending: dict[int, dict[int, tuple]] = defaultdict(dict)  # seed -> step -> arrays
    wanted = set(seeds)
    bar = tqdm(total=len(seeds), desc=f"{scenario} episodes", disable=not progress)
    try:
        for batch in _batches(collector):
            flat = batch.reshape(-1)
            seed_col = flat["episode_seed"][:, 0].numpy()
            step_col = flat["episode_step"][:, 0].numpy()
            done = flat["next", "done"].reshape(len(flat)).numpy()
            keys = ("track_ids", "agents", "agents_valid")
            cur = {k: flat[k].numpy() for k in keys}
            nxt = {k: flat["next", k].numpy() for k in keys}
            for i in np.flatnonzero(seed_col != PADDING_SEED):
                seed, step = int(seed_col[i]), int(step_col[i])
                if seed not in wanted:
                    continue
                pending[seed][step] = tuple(cur[k][i] for k in keys)
                if done[i]:
                    pending[seed][step + 1] = tuple(nxt[k][i] for k in keys)
                    frames = pending.pop(seed)
                    order = sorted(frames)
                    if order != list(range(len(order))):
                        raise RuntimeError(f"episode {seed} of {scenario} lost frames: {order}")
                    ids, agents, valid = (np.stack([frames[t][j] for t in order]) for j in range(3))
                    wanted.discard(seed)
                    bar.update()
                    yield seed, EpisodeObservations(ids, agents, valid.astype(bool))
            if not wanted:
                break
    finally:
        bar.close()
        collector.shutdown()


def build(
    out: str,
    scenarios: list[str],
    episodes: int,
    seed: int = 0,
    workers: int = 1,
    policy: str = "idm",
    env_kwargs: dict | None = None,
    horizon: int = 30,
    balance_cap: float | None = 0.05,
    grid: BalanceGrid | None = None,
    overwrite: bool = False,
    progress: bool = True,
    ray_address: str | None = None,
    fresh: bool = False,
) -> dict:
    """Builds a dataset at ``out``; returns its meta (also written to ``meta.json``).

    ``balance_cap`` (None: off) balances the train split only; val and test keep every sample.
    Every finished episode is kept in a :class:`~mp_planner.data.partial.PartialBuild` until
    the dataset is written, so an interrupted build resumes when rerun with the same
    arguments (``fresh``: discard such episodes and start over).

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is False (checked before collecting).
        ValueError: unfinished episodes of a build with other arguments are there.
    """
    grid = grid or BalanceGrid()
    env_kwargs = env_kwargs or {}
    if Path(out).exists() and not overwrite:
        raise FileExistsError(f"{out} exists; choose another --out or pass --overwrite")
    make_policy(policy)  # an unknown policy fails here, before any collector starts
    partial = PartialBuild(
        out,
        {
            "scenarios": list(scenarios),
            "episodes": episodes,
            "seed": seed,
            "policy": policy,
            "env_kwargs": env_kwargs,
            "horizon": horizon,
        },
        fresh=fresh,
    )
    labelled: dict[str, list] = {name: [] for name in SPLITS}
    counts: dict[str, dict] = {}
    shape = None
    start = time.perf_counter()
    total_samples = resumed = 0
    for index, scenario in enumerate(scenarios):
        seeds = [seed + i for i in range(episodes)]
        counts[scenario] = {name: {"episodes": 0, "scenes": 0, "samples": 0} for name in SPLITS}
        done = sorted(set(partial.done_seeds(scenario)) & set(seeds))
        missing = [s for s in seeds if s not in done]
        resumed += len(done)
        if done and progress:
            print(f"{scenario}: {len(done)} episodes kept in {partial.path}, {len(missing)} to go")
        stored = ((s, partial.load(scenario, s)) for s in done)
        collected = (
            collect_episodes(scenario, missing, workers, policy, env_kwargs, progress, ray_address)
            if missing
            else ()
        )
        for ep_seed, ep in itertools.chain(stored, _labelled(collected, horizon)):
            if ep_seed not in done:
                partial.save(scenario, ep_seed, ep)
            shape = ep.agents.shape[1:]
            split = split_of(ep_seed - seed)
            labelled[split].append((index, ep_seed, ep))
            c = counts[scenario][split]
            c["episodes"] += 1
            c["scenes"] += len(ep.scene_step)
            c["samples"] += len(ep.sample_slot)
            total_samples += len(ep.sample_slot)
    collect_s = time.perf_counter() - start
    splits: dict[str, SplitData] = {}
    balance: dict[str, object] = {"cap": balance_cap, "grid": grid.__dict__}
    for name in SPLITS:
        labelled[name].sort(key=lambda item: (item[0], item[1]))  # by scenario, then seed
        data = episodes_to_split(labelled[name], horizon, shape)
        if name == "train" and balance_cap is not None and len(data.samples):
            cells = _cells(data, grid)
            keep = stratified_selection(cells, balance_cap, seed)
            balance["train_before"] = grid.histogram(cells)
            balance["train_after"] = grid.histogram(cells[keep])
            balance["train_samples_before"] = len(cells)
            balance["train_samples_after"] = len(keep)
            data = _drop_unused_scenes(SplitData(data.scenes, data.samples[torch.from_numpy(keep)]))
        splits[name] = data
    meta = {
        "scenarios": list(scenarios),
        "episodes_per_scenario": episodes,
        "seed": seed,
        "seeds": [seed, seed + episodes - 1],
        "policy": policy,
        "env_kwargs": env_kwargs,
        "dt": envs.DT,
        "history": int(shape[1] - 1),
        "horizon": horizon,
        "max_agents": int(shape[0]),
        "counts": counts,
        "split_counts": {
            name: {"scenes": len(s.scenes), "samples": len(s.samples)} for name, s in splits.items()
        },
        "balance": balance,
        "workers": workers,
        "ray": ray_address is not None,
        "collect_seconds": collect_s,
        "resumed_episodes": resumed,
        "samples_per_second": total_samples / collect_s,
        "versions": {
            p: importlib.metadata.version(p)
            for p in ("torch", "torchrl", "tensordict", "gymnasium", "highway-env")
        },
    }
    road_maps = {name: road_map_of(name, env_kwargs, seed) for name in scenarios}
    write_dataset(out, splits, meta, road_maps, overwrite=overwrite)
    partial.discard()
    return meta


def _labelled(collected, horizon: int):
    """(seed, LabelledEpisode) of each collected (seed, EpisodeObservations)."""
    for ep_seed, obs in collected:
        yield ep_seed, label_episode(obs, horizon)


def _drop_unused_scenes(data: SplitData) -> SplitData:
    """Keeps only the scenes some sample points at (balancing drops most of some scenes'
    samples), renumbering ``samples["scene"]``."""
    used, remap = torch.unique(data.samples["scene"], return_inverse=True)
    samples = data.samples.clone()
    samples["scene"] = remap
    return SplitData(data.scenes[used], samples)


def _cells(data: SplitData, grid: BalanceGrid) -> np.ndarray:
    """Balancing cell of every sample of ``data``."""
    samples, scenes = data.samples, data.scenes
    scene, slot = samples["scene"].numpy(), samples["slot"].numpy()
    pose = scenes["agents"].numpy()[scene, slot, -1]  # [M, 6]
    kappa, dist = future_shape(
        samples["future"].numpy(), samples["future_valid"].numpy(), pose[:, :2], pose[:, 2]
    )
    return grid.cells(kappa, dist)
