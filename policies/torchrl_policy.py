"""A :class:`~policies.base.Policy` as a TorchRL collector policy (TensorDict in, action out)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase

from mp_planner.types import RoadMap
from policies.base import Policy

OBSERVATION_KEYS = ("agents", "agents_valid", "track_ids", "ego", "route", "yield_distance")


class CollectorPolicy:
    """Calls ``policy`` on one env's tensordict, resetting it where ``is_init`` is set.

    Args:
        policy: the ego policy (one instance per env: policies keep per-episode state).
        road_map: the scenario's road map (``envs.make(name).road_map`` after a reset).
    """

    def __init__(self, policy: Policy, road_map: RoadMap) -> None:
        self.policy = policy
        self.road_map = road_map

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        if td.batch_size != torch.Size([]):
            raise ValueError(
                f"CollectorPolicy drives one env; got a tensordict with batch size "
                f"{tuple(td.batch_size)} (use one collector worker per env)"
            )
        obs = {key: td.get(key).cpu().numpy() for key in OBSERVATION_KEYS}
        if bool(td.get("is_init", torch.tensor(False))):
            self.policy.reset(obs, self.road_map)
        action = np.asarray(self.policy.act(obs), dtype=np.float32)
        td.set("action", torch.as_tensor(action))
        return td
