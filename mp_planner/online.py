"""Online training data: TorchRL collectors feed a TorchRL ``ReplayBuffer`` of scene windows.

A background thread drives every scenario with :func:`mp_planner.data.build.collect_episodes`
(``Collector`` for one worker, ``MultiSyncCollector`` for more), labels each finished episode
(:func:`mp_planner.data.samples.label_episode`), cuts its scenes into windows
(:mod:`mp_planner.data.windows`) and adds them to the buffer, while the trainer samples
batches from it. Scenarios are collected in turns of one episode; episode i of a scenario uses
seed ``seed + i``, as in ``data build``.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from torchrl.data import ListStorage, ReplayBuffer
from tqdm import tqdm

from mp_planner.data.build import collect_episodes, road_map_of
from mp_planner.data.samples import label_episode
from mp_planner.data.windows import add_futures, collate_windows, plan_windows, window_item
from mp_planner.models.config import ModelConfig
from mp_planner.raster import Rasterizer


def episode_windows(
    episode, horizon: int, config: ModelConfig, rasterizer: Rasterizer, scenario: int
):
    """Every window of one episode's labelled scenes, with futures (see :class:`SceneWindows`)."""
    ep = label_episode(episode, horizon)
    items = []
    for scene, centre, members in plan_windows(
        ep.sample_scene, ep.sample_slot, ep.agents, config.window_half_extent, config.window_cover
    ):
        slots = ep.sample_slot[members]
        item = window_item(
            ep.agents[scene],
            ep.agents_valid[scene],
            slots,
            centre,
            rasterizer,
            config.heading_normalization,
        )
        add_futures(item, ep.agents[scene], slots, ep.future[members], ep.future_valid[members])
        item["scenario"] = np.full(len(members), scenario, dtype=np.int64)
        items.append(item)
    return items


class OnlineWindows:
    """Collects in the background and serves training batches from a replay buffer.

    Args:
        scenarios: scenario names; frames: environment frames to collect per scenario;
        workers: collector workers per scenario; config: the model (raster, horizon);
        capacity: buffer size in windows (oldest replaced first); seed: first episode seed.
    """

    def __init__(
        self,
        scenarios: list[str],
        frames: int,
        workers: int,
        config: ModelConfig,
        capacity: int = 20_000,
        seed: int = 0,
        progress: bool = True,
        env_kwargs: dict | None = None,
    ) -> None:
        if not scenarios:
            raise ValueError("online training needs at least one scenario")
        self.buffer = ReplayBuffer(
            storage=ListStorage(max_size=capacity), collate_fn=collate_windows
        )
        self.config = config
        self.frames = {s: 0 for s in scenarios}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._bar = tqdm(
            total=frames * len(scenarios), desc="collected frames", disable=not progress, position=1
        )
        self._thread = threading.Thread(
            target=self._collect,
            args=(scenarios, frames, workers, seed, env_kwargs or {}),
            daemon=True,
        )
        self._thread.start()

    def _collect(self, scenarios, frames, workers, seed, env_kwargs) -> None:
        try:
            rasterizers = {
                s: Rasterizer(road_map_of(s, env_kwargs, seed), self.config.raster)
                for s in scenarios
            }
            streams = {
                s: collect_episodes(
                    s, list(range(seed, seed + 10**6)), workers, "idm", env_kwargs, progress=False
                )
                for s in scenarios
            }
            try:
                while not self._stop.is_set() and streams:
                    for index, name in enumerate(scenarios):
                        if name not in streams:
                            continue
                        _, episode = next(streams[name])
                        items = episode_windows(
                            episode, self.config.horizon, self.config, rasterizers[name], index
                        )
                        if items:
                            with self._lock:
                                self.buffer.extend(items)
                        steps = len(episode.track_ids) - 1
                        self.frames[name] += steps
                        self._bar.update(steps)
                        if self.frames[name] >= frames:
                            streams.pop(name).close()
                        if self._stop.is_set():
                            break
            finally:
                for stream in streams.values():
                    stream.close()
        except BaseException as err:  # re-raised in the training thread by batches()
            self._error = err

    @property
    def collecting(self) -> bool:
        return self._thread.is_alive()

    def batches(self, batch_size: int, min_windows: int = 64):
        """Endless training batches of ``batch_size`` windows, once ``min_windows`` are in."""
        while True:
            if self._error is not None:
                raise RuntimeError("online collection failed") from self._error
            with self._lock:
                ready = len(self.buffer) >= min(min_windows, batch_size) and (
                    len(self.buffer) >= min_windows or not self.collecting
                )
                batch = self.buffer.sample(batch_size) if ready else None
            if batch is not None:
                yield batch
            elif not self.collecting:
                raise RuntimeError("collection ended before the buffer held one batch")
            else:
                time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=120)
        self._bar.close()
