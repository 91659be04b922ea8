"""The learned planner's networks and checkpoint file.

Actor: an MLP from the observation vector to the (loc, scale) of a tanh-squashed Gaussian over
the action in [-1, 1] (TorchRL's ``ProbabilisticActor`` with ``TanhNormal``); its deterministic
action — what the ``rl-ppo`` policy drives with — is the squashed mean. Critic: an MLP to the
state value (``ValueOperator``). Both are :data:`HIDDEN` wide, tanh activations.

The checkpoint (``torch.save``, read back with ``weights_only=True``) holds both networks, the
optimizer, what shaped them (scenario, action and observation kinds, reward weights, sizes;
one without an observation kind was trained on ``"nearest"``: :func:`observation_kind`), the
training state a resume needs (frames, episodes used of each worker's seed schedule, RNG) and
the log rows.
:func:`export_checkpoint` keeps what driving needs (the actor, optionally float16, what shaped
it and the log): the file that ships.
"""

from __future__ import annotations

from pathlib import Path

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from mp_planner.io import atomic_path
from mp_planner.models.checkpoint import load_tagged
from mp_planner.rl.env import action_size
from mp_planner.rl.features import feature_count

HIDDEN = (128, 128)
"""Hidden layer widths of the actor and the critic."""
FORMAT = "mp_planner-rl-ppo"
VERSION = 1


def make_actor(
    action: str, observation: str = "nearest", hidden: tuple[int, ...] = HIDDEN
) -> ProbabilisticActor:
    """The policy network for an action of kind ``action`` (:data:`~mp_planner.rl.env.ACTIONS`)
    from an observation of kind ``observation`` (:data:`~mp_planner.rl.features.OBSERVATIONS`)."""
    n = action_size(action)
    body = nn.Sequential(
        MLP(
            in_features=feature_count(observation),
            out_features=2 * n,
            num_cells=list(hidden),
            activation_class=nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    module = TensorDictModule(body, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0},
        return_log_prob=True,
    )


def make_critic(observation: str = "nearest", hidden: tuple[int, ...] = HIDDEN) -> ValueOperator:
    """The state-value network from an observation of kind ``observation``."""
    mlp = MLP(
        in_features=feature_count(observation),
        out_features=1,
        num_cells=list(hidden),
        activation_class=nn.Tanh,
    )
    return ValueOperator(mlp, in_keys=["observation"])


def save_checkpoint(path: str | Path, state: dict) -> Path:
    """Writes ``state`` (plus the format tag) to ``path`` atomically: a reader sees the old
    file or the new one, never half of one."""
    with atomic_path(path) as tmp:
        torch.save({"format": FORMAT, "version": VERSION, **state}, tmp)
    return Path(path)


def load_checkpoint(path: str | Path) -> dict:
    """The checkpoint at ``path`` (:func:`mp_planner.models.checkpoint.load_tagged`: read
    with ``weights_only=True``, no pickled code runs).

    Raises:
        FileNotFoundError: no file there.
        CheckpointError: unreadable, or not a learned-planner checkpoint of this version.
    """
    return load_tagged(
        path,
        FORMAT,
        VERSION,
        noun="learned-planner checkpoint",
        kind="a learned-planner checkpoint",
    )


TRAINING_ONLY = ("critic", "optimizer", "rng")
"""What an exported checkpoint leaves out: it drives, it does not resume."""


def export_checkpoint(source: str | Path, out: str | Path, half: bool = False) -> Path:
    """Writes the driving part of the training checkpoint ``source`` to ``out``: without
    :data:`TRAINING_ONLY`, the actor's weights float16 with ``half`` (upcast when loaded)."""
    state = load_checkpoint(source)
    if state.get("exported"):
        raise ValueError(f"{source} is already an exported checkpoint")
    kept = {k: v for k, v in state.items() if k not in (*TRAINING_ONLY, "format", "version")}
    if half:
        kept["actor"] = {
            k: v.half() if v.is_floating_point() else v for k, v in state["actor"].items()
        }
    return save_checkpoint(out, {**kept, "exported": True, "half": half})


def actor_weights(state: dict) -> dict:
    """The actor's state dict of a checkpoint, float32 (an exported half one upcast)."""
    return {k: v.float() if v.is_floating_point() else v for k, v in state["actor"].items()}


def observation_kind(state: dict) -> str:
    """The observation kind a checkpoint was trained on (files written before there was a
    choice hold none: ``"nearest"``)."""
    return state.get("observation", "nearest")
