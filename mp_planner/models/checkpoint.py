"""Checkpoints: config, anchors, weights, optimizer state and training metadata in one file.

A checkpoint is a ``torch.save`` of plain containers and tensors only, loaded with
``torch.load(weights_only=True)`` — no pickled code runs. Written atomically (temporary file,
then rename).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from mp_planner.io import atomic_path
from mp_planner.models.config import ModelConfig
from mp_planner.models.network import PredictionNet

FORMAT = "mp_planner-checkpoint"
VERSION = 1


class CheckpointError(ValueError):
    """A file that is not a usable checkpoint, or one that does not fit what was asked."""


def save_checkpoint(
    path: str | Path,
    net: PredictionNet,
    meta: dict | None = None,
    training_state: dict | None = None,
) -> Path:
    """Writes ``net`` (config, anchors in its state dict, weights), JSON-able ``meta`` and an
    optional ``training_state`` (optimizer, scheduler, step, RNG: tensors and numbers)."""
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": json.dumps(net.config.to_dict()),
        "state_dict": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "meta": json.dumps(meta or {}),
    }
    if training_state is not None:
        payload["training_state"] = training_state
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | Path) -> dict:
    """The raw payload of a checkpoint, validated; config and meta parsed.

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: not a checkpoint (corrupt, truncated, another format or version).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or unsafe files
        raise CheckpointError(f"{path} is not a loadable checkpoint: {err}") from err
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an mp_planner checkpoint")
    if payload.get("version") != VERSION:
        raise CheckpointError(
            f"{path} has checkpoint version {payload.get('version')}, this code reads {VERSION}"
        )
    payload = dict(payload)
    try:
        payload["config"] = ModelConfig.from_dict(json.loads(payload["config"]))
        payload["meta"] = json.loads(payload["meta"])
    except (KeyError, TypeError, ValueError) as err:  # JSONDecodeError is a ValueError
        raise CheckpointError(f"{path} holds no valid model config: {err}") from err
    if not isinstance(payload.get("state_dict"), dict):
        raise CheckpointError(f"{path} holds no state_dict")
    return payload


def checkpoint_kind(path: str | Path) -> str:
    """The model kind a checkpoint holds (which predictor or policy drives with it).

    Raises:
        FileNotFoundError, CheckpointError: as :func:`read_checkpoint`.
    """
    return read_checkpoint(path)["config"].kind


def load_checkpoint(path: str | Path, expect: dict | None = None) -> tuple[PredictionNet, dict]:
    """The network of a checkpoint (eval mode) and its meta.

    Args:
        expect: config values the caller needs, e.g. ``{"num_modes": 16, "horizon": 30}``;
            a mismatch is a :class:`CheckpointError` naming both values.
    """
    payload = read_checkpoint(path)
    config: ModelConfig = payload["config"]
    for key, want in (expect or {}).items():
        got = getattr(config, key)
        if got != want:
            raise CheckpointError(f"{path} has {key} = {got!r}, but {want!r} was requested")
    anchors = payload["state_dict"].get("head.anchors") if config.uses_anchors else None
    net = PredictionNet(config, anchors)
    try:
        net.load_state_dict(payload["state_dict"])
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit its config: {err}") from err
    net.eval()
    return net, payload["meta"]
