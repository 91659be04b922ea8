"""``rl-ppo@CHECKPOINT``: the learned planner, a PPO actor trained by ``mp_planner.rl``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mp_planner.rl.env import env_action
from mp_planner.rl.features import ObservationEncoder
from mp_planner.types import RoadMap
from policies.base import Observation, Policy, register_policy, required_dynamics

TRAIN_COMMAND = "python -m mp_planner.rl train --scenario NAME --out PATH"


@register_policy("rl-ppo")
class RlPpoPolicy(Policy):
    """Drives a trained PPO actor deterministically (its squashed mean: TorchRL's
    ``DETERMINISTIC`` exploration), with the observation and the action mapping it was trained
    with (:class:`mp_planner.rl.features.ObservationEncoder`,
    :func:`mp_planner.rl.env.env_action`).

    Args:
        checkpoint: the file ``python -m mp_planner.rl train`` (or ``export``) wrote.

    Raises:
        ValueError: no checkpoint given (none is shipped yet), or not a learned-planner one.
        FileNotFoundError: no file at ``checkpoint``.
    """

    takes_checkpoint = True

    def __init__(self, checkpoint: str | None = None) -> None:
        if checkpoint is None:
            raise ValueError(
                f"rl-ppo drives a trained checkpoint: write rl-ppo@PATH (train one with "
                f"`{TRAIN_COMMAND}`)"
            )
        import torch

        from mp_planner.rl.agent import (
            actor_weights,
            load_checkpoint,
            make_actor,
            observation_kind,
        )

        state = load_checkpoint(checkpoint)
        self.checkpoint = checkpoint
        self.trained_on: str = state["scenario"]
        self.action_kind: str = state["action"]
        self.encoder = ObservationEncoder(observation_kind(state))
        self.actor = make_actor(self.action_kind, self.encoder.kind)
        self.actor.load_state_dict(actor_weights(state))
        self.actor.eval()
        self._torch = torch
        self.dynamics = None

    @classmethod
    def checkpoint_file(cls, checkpoint: str | None) -> Path | None:
        return None if checkpoint is None else Path(checkpoint)

    def reset(self, observation: Observation, road_map: RoadMap) -> None:
        self.dynamics = required_dynamics(road_map, "rl-ppo")
        self.encoder.reset(observation, road_map)

    def command(self, observation: Observation) -> np.ndarray:
        """The actor's deterministic action in [-1, 1] (1 or 2 values) for ``observation``."""
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        vector = self._torch.from_numpy(self.encoder(observation))
        with (
            self._torch.inference_mode(),
            set_exploration_type(ExplorationType.DETERMINISTIC),
        ):
            out = self.actor(TensorDict({"observation": vector}))
        return out["action"].numpy().astype(np.float64)

    def act(self, observation: Observation) -> np.ndarray:
        if self.dynamics is None:
            raise RuntimeError("RlPpoPolicy.act called before reset()")
        return env_action(self.action_kind, self.command(observation), observation, self.dynamics)
