"""TorchRL view of :class:`~envs.driving_env.DrivingEnv`.

The env is wrapped with ``GymWrapper`` and an ``InitTracker`` (an ``is_init`` flag at the first
step of each episode, which stateful policies use to reset). The Scene in ``info`` is not copied
into the tensordict: collectors carry the fixed-size observation arrays only.
"""

from __future__ import annotations

from torchrl.envs import GymWrapper, InitTracker, TransformedEnv


def make_torchrl(name: str, device: str = "cpu", **kwargs) -> TransformedEnv:
    """A TorchRL env for scenario ``name``; ``kwargs`` go to :class:`DrivingEnv`."""
    from envs.driving_env import DrivingEnv

    base = GymWrapper(DrivingEnv(name, **kwargs), device=device)
    return TransformedEnv(base, InitTracker())
