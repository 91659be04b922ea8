import pytest
import torch

from mp_planner.models.checkpoint import (
    CheckpointError,
    load_checkpoint,
    read_checkpoint,
    save_checkpoint,
)
from mp_planner.models.checkpoint import main as checkpoint_main
from mp_planner.models.network import PredictionNet
from tests.conftest import tiny_config


def _net(**overrides):
    config = tiny_config(**overrides)
    anchors = torch.randn(config.num_modes, config.horizon, 2) if config.uses_anchors else None
    return PredictionNet(config, anchors)


def test_round_trip_keeps_config_anchors_weights_and_meta(tmp_path):
    net = _net()
    path = save_checkpoint(tmp_path / "m.pt", net, {"steps": 3})
    loaded, meta = load_checkpoint(path)
    assert loaded.config == net.config and meta == {"steps": 3}
    for key, value in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key


def test_a_checkpoint_for_another_config_is_a_clear_error(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", _net())
    with pytest.raises(CheckpointError, match="num_modes = 4, but 16 was requested"):
        load_checkpoint(path, {"num_modes": 16})
    with pytest.raises(CheckpointError, match="horizon = 5, but 30 was requested"):
        load_checkpoint(path, {"horizon": 30})


@pytest.mark.parametrize("content", [b"", b"not a checkpoint at all", None])
def test_garbage_truncated_or_foreign_files_are_rejected(tmp_path, content):
    path = tmp_path / "bad.pt"
    if content is None:  # truncated
        good = save_checkpoint(tmp_path / "good.pt", _net())
        path.write_bytes(good.read_bytes()[:2000])
    else:
        path.write_bytes(content)
    with pytest.raises(CheckpointError, match="not a loadable checkpoint"):
        load_checkpoint(path)
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not an mp_planner checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        load_checkpoint(tmp_path / "missing.pt")


def test_pickled_code_is_not_executed(tmp_path):
    class Boom:
        def __reduce__(self):
            return (exec, ("raise SystemExit('pickled code ran')",))

    path = tmp_path / "evil.pt"
    torch.save({"format": "mp_planner-checkpoint", "payload": Boom()}, path)
    with pytest.raises(CheckpointError, match="not a loadable checkpoint"):
        load_checkpoint(path)


def test_half_checkpoint_loads_as_float32_within_float16_rounding(tmp_path):
    net = _net()
    path = save_checkpoint(tmp_path / "h.pt", net, {"steps": 3}, half=True)
    payload = read_checkpoint(path)
    assert payload["weights_dtype"] == "float16"
    parameters = dict(net.named_parameters())
    for key, value in payload["state_dict"].items():
        if value.is_floating_point():  # buffers (anchors, batch-norm statistics) stay float32
            assert value.dtype == (torch.float16 if key in parameters else torch.float32), key
    assert "head.anchors" in payload["state_dict"] and "head.anchors" not in parameters
    loaded, meta = load_checkpoint(path)
    assert meta == {"steps": 3}
    for key, value in net.state_dict().items():
        got = loaded.state_dict()[key]
        assert got.dtype == value.dtype, key
        # float16 keeps 11 significant bits: relative rounding error <= 2**-11
        assert torch.allclose(got, value, rtol=2**-11, atol=6e-8), key
    full = save_checkpoint(tmp_path / "f.pt", net)
    assert path.stat().st_size < 0.75 * full.stat().st_size


def test_weights_that_do_not_match_their_digest_are_rejected(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", _net())
    payload = torch.load(path, weights_only=True)
    key = next(k for k, v in payload["state_dict"].items() if v.is_floating_point())
    payload["state_dict"][key] = payload["state_dict"][key] + 1.0
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="do not match their recorded SHA-256 digest"):
        load_checkpoint(path)


def test_declared_and_stored_weight_dtypes_must_agree(tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", _net(), half=True)
    payload = torch.load(path, weights_only=True)
    payload["weights_dtype"] = "float32"
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match=r"is torch\.float16, the file says float32"):
        load_checkpoint(path)
    payload["weights_dtype"] = "int4"
    torch.save(payload, path)
    with pytest.raises(CheckpointError, match="stores weights as 'int4'"):
        load_checkpoint(path)


def test_a_weight_beyond_float16_range_is_refused_not_stored_as_inf(tmp_path):
    net = _net()
    with torch.no_grad():
        next(net.parameters()).view(-1)[0] = 1e6
    with pytest.raises(ValueError, match="exceeds float16's range"):
        save_checkpoint(tmp_path / "h.pt", net, half=True)
    assert not (tmp_path / "h.pt").exists()


def test_cli_prints_a_summary_and_rewrites_as_half(tmp_path, capsys):
    src = save_checkpoint(tmp_path / "m.pt", _net(), {"steps": 3})
    assert checkpoint_main([str(src)]) == 0
    assert "parameters stored as float32" in capsys.readouterr().out
    assert checkpoint_main([str(src), "--out", str(tmp_path / "h.pt"), "--half"]) == 0
    out = capsys.readouterr().out
    assert "largest relative parameter change" in out
    assert read_checkpoint(tmp_path / "h.pt")["weights_dtype"] == "float16"
    with pytest.raises(SystemExit):
        checkpoint_main([str(src), "--half"])
    assert "--half needs --out" in capsys.readouterr().err


def test_every_shipped_checkpoint_loads_with_its_digest_and_names_its_kind():
    """Each prediction file in mp_planner/checkpoints/ (all but the learned planner's
    ``ppo_*.pt``) is ``<kind>.pt`` or ``<kind>_<tag>.pt`` of a model kind, loads (its digest
    checked where it has one) and predicts 30 steps of 16 modes (one for the regressions)."""
    from pathlib import Path

    from mp_planner.models import MODEL_KINDS
    from mp_planner.models.checkpoint import checkpoint_kind

    folder = Path(__file__).parents[3] / "mp_planner" / "checkpoints"
    shipped = sorted(p for p in folder.glob("*.pt") if not p.name.startswith("ppo_"))
    assert shipped
    for path in shipped:
        kind = checkpoint_kind(path)
        assert kind in MODEL_KINDS and path.stem.split("_")[0] == kind, path
        modes = 1 if kind.startswith("regression") else 16
        net, _ = load_checkpoint(path, expect={"horizon": 30, "num_modes": modes})
        assert all(p.dtype == torch.float32 for p in net.parameters())
        if path.name != "multipath_v1.pt":  # the one file from before digests and float16
            payload = read_checkpoint(path)
            assert len(payload["weights_sha256"]) == 64, path
            assert all(
                v.dtype != torch.float32
                for k, v in payload["state_dict"].items()
                if k.endswith("weight") and v.dim() > 1
            ), path  # stored float16
