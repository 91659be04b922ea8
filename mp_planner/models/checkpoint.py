"""Checkpoints: config, anchors, weights, optimizer state and training metadata in one file.

A checkpoint is a ``torch.save`` of plain containers and tensors only, loaded with
``torch.load(weights_only=True)`` — no pickled code runs. Written atomically (temporary file,
then rename). The weights carry a SHA-256 digest, checked on load (files written before the
digest existed load unchecked). Shipped checkpoints store their parameters as float16
(``half=True``: half the bytes; buffers stay float32); they load into the float32 network.

``python -m mp_planner.models.checkpoint PATH`` prints what a checkpoint holds;
``--out DST --half`` rewrites it with float16 weights and prints the largest relative change.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import torch

from mp_planner.io import atomic_path
from mp_planner.models.config import ModelConfig
from mp_planner.models.network import PredictionNet

FORMAT = "mp_planner-checkpoint"
VERSION = 1
#: how floating-point weights may be stored (they always load as float32)
WEIGHT_DTYPES = {"float32": torch.float32, "float16": torch.float16}


class CheckpointError(ValueError):
    """A file that is not a usable checkpoint, or one that does not fit what was asked."""


def weights_digest(state_dict: dict[str, torch.Tensor]) -> str:
    """SHA-256 hex digest of a state dict's names, dtypes, shapes and bytes (as stored)."""
    digest = hashlib.sha256()
    for key in sorted(state_dict):
        tensor = state_dict[key].detach().cpu().contiguous()
        digest.update(f"{key}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def _stored_weights(net: PredictionNet, half: bool) -> dict[str, torch.Tensor]:
    """The state dict as written: float32 parameters cast to float16 when ``half``.

    Buffers (anchors in metres, batch-norm statistics: a few thousand numbers) stay float32:
    float16's spacing at 64 m is 6 cm.

    Raises:
        ValueError: a weight outside float16's range (it would be stored as ±inf).
    """
    parameters = {key for key, _ in net.named_parameters()}
    stored = {}
    for key, value in net.state_dict().items():
        value = value.detach().cpu().clone()
        if half and key in parameters and value.dtype == torch.float32:
            value = value.to(torch.float16)
            if not torch.isfinite(value).all():
                raise ValueError(f"weight {key} exceeds float16's range (±65504); save it as fp32")
        stored[key] = value
    return stored


def save_checkpoint(
    path: str | Path,
    net: PredictionNet,
    meta: dict | None = None,
    training_state: dict | None = None,
    half: bool = False,
) -> Path:
    """Writes ``net`` (config, anchors in its state dict, weights, their digest), JSON-able
    ``meta`` and an optional ``training_state`` (optimizer, scheduler, step, RNG: tensors and
    numbers). ``half``: float32 weights are stored as float16 (for shipping, not training)."""
    state_dict = _stored_weights(net, half)
    payload = {
        "format": FORMAT,
        "version": VERSION,
        "config": json.dumps(net.config.to_dict()),
        "state_dict": state_dict,
        "weights_dtype": "float16" if half else "float32",
        "weights_sha256": weights_digest(state_dict),
        "meta": json.dumps(meta or {}),
    }
    if training_state is not None:
        payload["training_state"] = training_state
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def load_tagged(
    path: str | Path,
    fmt: str,
    version: int,
    noun: str = "checkpoint",
    kind: str = "an mp_planner checkpoint",
) -> dict:
    """The dict saved at ``path`` with ``"format": fmt`` and ``"version": version``, read with
    ``weights_only=True`` (no pickled code runs): every checkpoint file of the product.

    Raises:
        FileNotFoundError: no such file (``noun`` names what was looked for).
        CheckpointError: not loadable (corrupt, truncated, pickled code), not of ``fmt``
            (``kind`` names it), or of another version.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no {noun} at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for corrupt or unsafe files
        raise CheckpointError(f"{path} is not a loadable checkpoint: {err}") from err
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise CheckpointError(f"{path} is not {kind}")
    if payload.get("version") != version:
        raise CheckpointError(
            f"{path} has checkpoint version {payload.get('version')}, this code reads {version}"
        )
    return payload


def read_checkpoint(path: str | Path) -> dict:
    """The raw payload of a checkpoint, validated; config and meta parsed.

    Raises:
        FileNotFoundError: no such file.
        CheckpointError: not a checkpoint (corrupt, truncated, another format or version).
    """
    payload = dict(load_tagged(path, FORMAT, VERSION))
    try:
        payload["config"] = ModelConfig.from_dict(json.loads(payload["config"]))
        payload["meta"] = json.loads(payload["meta"])
    except (KeyError, TypeError, ValueError) as err:  # JSONDecodeError is a ValueError
        raise CheckpointError(f"{path} holds no valid model config: {err}") from err
    if not isinstance(payload.get("state_dict"), dict):
        raise CheckpointError(f"{path} holds no state_dict")
    _check_weights(path, payload)
    return payload


def _check_weights(path: Path, payload: dict) -> None:
    """Raises :class:`CheckpointError` unless the stored weights are what the file declares:
    their digest (when recorded), float dtype (the declared one, or float32 for buffers of a
    float16 file) and finite values."""
    state_dict = payload["state_dict"]
    if not all(isinstance(value, torch.Tensor) for value in state_dict.values()):
        raise CheckpointError(f"{path}: its state_dict holds something other than tensors")
    recorded = payload.get("weights_sha256")
    if recorded is not None and weights_digest(state_dict) != recorded:
        raise CheckpointError(
            f"{path}: its weights do not match their recorded SHA-256 digest (corrupt file?)"
        )
    name = payload.get("weights_dtype", "float32")
    if name not in WEIGHT_DTYPES:
        raise CheckpointError(
            f"{path} stores weights as {name!r}; this code reads {sorted(WEIGHT_DTYPES)}"
        )
    for key, value in state_dict.items():
        if not value.is_floating_point():
            continue
        if value.dtype not in (WEIGHT_DTYPES[name], torch.float32):
            raise CheckpointError(f"{path}: weight {key} is {value.dtype}, the file says {name}")
        if not torch.isfinite(value).all():
            raise CheckpointError(f"{path}: weight {key} holds NaN or inf")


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
    return _network(read_checkpoint(path), path, expect)


def float32_weights(payload: dict) -> dict[str, torch.Tensor]:
    """The state dict of a payload read by :func:`read_checkpoint`, float16-stored weights
    cast back to float32: what the float32 network loads."""
    return {
        key: value.float() if value.is_floating_point() else value
        for key, value in payload["state_dict"].items()
    }


def _network(payload: dict, path: str | Path, expect: dict | None) -> tuple[PredictionNet, dict]:
    """:func:`load_checkpoint` of a payload already read by :func:`read_checkpoint`."""
    config: ModelConfig = payload["config"]
    state_dict = float32_weights(payload)
    for key, want in (expect or {}).items():
        got = getattr(config, key)
        if got != want:
            raise CheckpointError(f"{path} has {key} = {got!r}, but {want!r} was requested")
    anchors = state_dict.get("head.anchors") if config.uses_anchors else None
    net = PredictionNet(config, anchors)
    try:
        net.load_state_dict(state_dict)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: weights do not fit its config: {err}") from err
    net.eval()
    return net, payload["meta"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.models.checkpoint",
        description="Print what a checkpoint holds; with --out, rewrite it without its training "
        "state (and with --half, with float16 weights, as the package ships them).",
    )
    parser.add_argument("path", help="checkpoint to read")
    parser.add_argument("--out", default=None, help="write the network and meta here")
    parser.add_argument("--half", action="store_true", help="store the weights as float16")
    args = parser.parse_args(argv)
    if args.half and args.out is None:
        parser.error("--half needs --out DST")
    try:
        payload = read_checkpoint(args.path)
        net, meta = _network(payload, args.path, None)
    except (FileNotFoundError, CheckpointError) as err:
        parser.error(str(err))
    params = sum(value.numel() for value in net.parameters())
    print(
        f"{args.path}: {payload['config'].kind}, {params:,} parameters stored as "
        f"{payload.get('weights_dtype', 'float32')}, training state: "
        f"{'yes' if 'training_state' in payload else 'no'}, meta keys: {sorted(meta)}"
    )
    print(json.dumps(payload["config"].to_dict(), sort_keys=True))
    if args.out is None:
        return 0
    try:
        out = save_checkpoint(args.out, net, meta, half=args.half)
    except ValueError as err:
        parser.error(str(err))
    written, _ = load_checkpoint(out)
    with torch.no_grad():  # each tensor's largest change against its largest magnitude
        change = max(
            float((a - b).abs().max() / a.abs().max().clamp_min(1e-12))
            for a, b in zip(net.parameters(), written.parameters(), strict=True)
        )
    print(
        f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB); largest relative parameter change "
        f"{change:.3g}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
