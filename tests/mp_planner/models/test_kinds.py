"""Model kinds by registry: every kind builds, trains a step and yields a mixture of the
common shapes; its flags are what the config reports."""

from __future__ import annotations

import pytest
import torch

from mp_planner.models import MODEL_KINDS
from mp_planner.models.kinds import KINDS, get_kind, register_kind
from mp_planner.models.kinds.mixture import MixtureKind
from mp_planner.models.network import PredictionNet
from mp_planner.models.outputs import mixture
from mp_planner.train import compute_loss
from tests.conftest import tiny_config


def _batch(config, agents: int = 3) -> dict[str, torch.Tensor]:
    h1, t = config.history + 1, config.horizon
    return {
        "raster": torch.rand(1, 13, 64, 64),
        "window": torch.zeros(agents, dtype=torch.int64),
        "pose": torch.randn(agents, 3),
        "history": torch.randn(agents, h1, 2),
        "history_valid": torch.ones(agents, h1, dtype=torch.bool),
        "speed": torch.rand(agents) * 10,
        "future": torch.randn(agents, t, 2),
        "future_valid": torch.ones(agents, t, dtype=torch.bool),
    }


@pytest.mark.parametrize("name", MODEL_KINDS)
def test_every_kind_builds_trains_and_gives_a_mixture(name):
    kind = get_kind(name)
    config = tiny_config(kind=name, num_modes=kind.default_modes if kind.one_trajectory else 4)
    assert (config.uses_anchors, config.has_covariance) == (kind.uses_anchors, kind.has_covariance)
    anchors = torch.randn(4, config.horizon, 2) if kind.uses_anchors else None
    net = PredictionNet(config, anchors)
    batch = _batch(config)
    loss = compute_loss(net, batch)["loss"]
    loss.backward()
    assert torch.isfinite(loss)
    out = mixture(net.eval(), batch, torch.Generator().manual_seed(0))
    k, t = config.num_modes, config.horizon
    assert out["probs"].shape == (3, k) and out["means"].shape == (3, k, t, 2)
    assert out["covariances"].shape == (3, k, t, 2, 2)
    assert torch.allclose(out["probs"].sum(-1), torch.ones(3))
    assert bool((out["covariances"] != 0).any()) == kind.has_covariance


def test_unknown_and_duplicate_kinds_are_errors():
    with pytest.raises(ValueError, match="unknown model 'transformer'; choose one of multipath"):
        get_kind("transformer")
    with pytest.raises(ValueError, match="'multipath' is registered already"):
        register_kind(KINDS["multipath"])
    assert type(KINDS["multipath"]) is MixtureKind and KINDS["cvae"].draws_samples
