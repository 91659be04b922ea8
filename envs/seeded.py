"""``SeededEpisodes``: a wrapper that gives episode i of a schedule the seed it lists.

Collectors reset their envs themselves, without seeds; datasets must still be reproducible
("episode i of a scenario uses seed S + i"). Wrapped, every reset without an explicit seed
takes the next seed of the schedule, and the observation gains two int64 entries:
``episode_seed`` [1] (−1 once the schedule is used up: padding episodes that keep a collector
running until its other workers finish, to be discarded) and ``episode_step`` [1] (policy
steps since that reset).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

PADDING_SEED = -1
_PADDING_BASE = 2**31 - 1  # the simulator's seed for padding episodes (never a dataset seed)


class SeededEpisodes(gym.Wrapper):
    """Args: env: a Dict-observation env; seeds: the schedule, used in order."""

    def __init__(self, env: gym.Env, seeds: list[int]) -> None:
        super().__init__(env)
        if not isinstance(env.observation_space, spaces.Dict):
            raise TypeError(
                f"SeededEpisodes needs a Dict observation space, got {env.observation_space}"
            )
        self.seeds = [int(s) for s in seeds]
        if any(s < 0 for s in self.seeds):
            raise ValueError(f"episode seeds must be >= 0, got {self.seeds}")
        self._next = 0
        self._seed = PADDING_SEED
        self._step = 0
        big = np.iinfo(np.int64).max
        self.observation_space = spaces.Dict(
            {
                **env.observation_space.spaces,
                "episode_seed": spaces.Box(-1, big, shape=(1,), dtype=np.int64),
                "episode_step": spaces.Box(0, big, shape=(1,), dtype=np.int64),
            }
        )

    def _observe(self, obs: dict) -> dict:
        return {
            **obs,
            "episode_seed": np.array([self._seed], dtype=np.int64),
            "episode_step": np.array([self._step], dtype=np.int64),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None:
            if self._next < len(self.seeds):
                seed = self._seed = self.seeds[self._next]
            else:
                self._seed = PADDING_SEED
                seed = _PADDING_BASE - self._next
            self._next += 1
        else:
            self._seed = int(seed)
        self._step = 0
        obs, info = self.env.reset(seed=seed, options=options)
        return self._observe(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._step += 1
        return self._observe(obs), reward, terminated, truncated, info
