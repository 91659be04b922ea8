import pytest
import torch

from mp_planner.models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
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
