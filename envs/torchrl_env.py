"""TorchRL view of :class:`~envs.driving_env.DrivingEnv`.

The env is wrapped with ``GymWrapper`` and an ``InitTracker`` (an ``is_init`` flag at the first
step of each episode, which stateful policies use to reset). The Scene in ``info`` is not copied
into the tensordict: collectors carry the fixed-size observation arrays only.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
from torchrl.envs import GymWrapper, InitTracker, TransformedEnv


def make_torchrl(
    name: str,
    device: str = "cpu",
    episode_seeds: list[int] | None = None,
    wrapper: Callable[[gym.Env], gym.Env] | None = None,
    **kwargs,
) -> TransformedEnv:
    """A TorchRL env for scenario ``name``; ``kwargs`` go to :class:`DrivingEnv`.

    With ``episode_seeds``, the env is wrapped in :class:`envs.seeded.SeededEpisodes`: the
    collector's i-th episode uses the i-th seed, and observations carry ``episode_seed`` and
    ``episode_step``. ``wrapper`` wraps the (seeded) gymnasium env last, before TorchRL's
    ``GymWrapper`` (the learned planner's :class:`mp_planner.rl.env.RlEnv`).
    """
    from envs.driving_env import DrivingEnv
    from envs.seeded import SeededEpisodes

    env = DrivingEnv(name, **kwargs)
    if episode_seeds is not None:
        env = SeededEpisodes(env, episode_seeds)
    if wrapper is not None:
        env = wrapper(env)
    base = GymWrapper(env, device=device)
    return TransformedEnv(base, InitTracker())
