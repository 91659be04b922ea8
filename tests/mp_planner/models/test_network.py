import math

import numpy as np
import pytest
import torch

from mp_planner.models.config import LOG_SIGMA_RANGE, RHO_LIMIT, ModelConfig
from mp_planner.models.network import MixtureHead, PredictionNet, crop_agents
from mp_planner.models.outputs import covariance_from, to_world
from tests.conftest import tiny_config


def _coordinate_map(size: int, extent: float) -> torch.Tensor:
    """[1, 2, S, S]: channel 0 = world x, channel 1 = world y of each cell centre (metres,
    relative to the map centre)."""
    centres = (torch.arange(size) + 0.5) * extent / size - extent / 2
    ys, xs = torch.meshgrid(centres, centres, indexing="ij")
    return torch.stack([xs, ys])[None]


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 0.7, -2.5])
def test_crop_samples_the_agent_frame_grid(heading):
    extent, size, n, crop_extent = 64.0, 64, 5, 8.0
    features = _coordinate_map(size, extent)
    pose = torch.tensor([[6.0, -3.0, heading]])
    crop = crop_agents(features, torch.tensor([0]), pose, extent, crop_extent, n)[0]
    # crop cell (i, j) sits at agent-frame (u_j, v_i); bilinear sampling of a linear map is exact
    u = (torch.arange(n) + 0.5) * crop_extent / n - crop_extent / 2
    v_grid, u_grid = torch.meshgrid(u, u, indexing="ij")
    c, s = math.cos(heading), math.sin(heading)
    want_x = 6.0 + c * u_grid - s * v_grid
    want_y = -3.0 + s * u_grid + c * v_grid
    assert torch.allclose(crop[0], want_x, atol=1e-4)
    assert torch.allclose(crop[1], want_y, atol=1e-4)


def test_crops_of_many_agents_come_from_their_own_window():
    features = torch.stack([torch.full((1, 16, 16), 1.0), torch.full((1, 16, 16), 2.0)])
    pose = torch.zeros(3, 3)
    crops = crop_agents(features, torch.tensor([1, 0, 1]), pose, 16.0, 4.0, 3)
    assert crops[:, 0, 1, 1].tolist() == [2.0, 1.0, 2.0]


def test_to_world_rotates_means_and_covariances():
    means = torch.tensor([[[[1.0, 0.0], [2.0, 1.0]]]])  # [1, 1, 2, 2]
    cov = torch.tensor([[[[[4.0, 0.0], [0.0, 1.0]]] * 2]])  # [1, 1, 2, 2, 2]
    world, wcov = to_world(means, cov, torch.tensor([[10.0, 5.0]]), torch.tensor([math.pi / 2]))
    # a quarter turn maps agent +x onto world +y and agent +y onto world -x
    assert torch.allclose(world[0, 0], torch.tensor([[10.0, 6.0], [9.0, 7.0]]), atol=1e-6)
    assert torch.allclose(wcov[0, 0, 0], torch.tensor([[1.0, 0.0], [0.0, 4.0]]), atol=1e-6)


def test_to_world_equals_the_matrix_products_for_any_heading_and_correlation():
    g = torch.Generator().manual_seed(0)
    a, k, t = 5, 3, 4
    means = torch.randn(a, k, t, 2, generator=g, dtype=torch.float64)
    root = torch.randn(a, k, t, 2, 2, generator=g, dtype=torch.float64)
    cov = root @ root.transpose(-1, -2)
    origin = torch.randn(a, 2, generator=g, dtype=torch.float64)
    heading = 10 * torch.randn(a, generator=g, dtype=torch.float64)
    c, s = torch.cos(heading), torch.sin(heading)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)[:, None, None]
    world, wcov = to_world(means, cov, origin, heading)
    torch.testing.assert_close(world, (rot @ means[..., None])[..., 0] + origin[:, None, None])
    torch.testing.assert_close(wcov, rot @ cov @ rot.transpose(-1, -2))
    torch.testing.assert_close(wcov, wcov.transpose(-1, -2))  # still symmetric


def test_covariance_from_log_sigma_and_rho():
    cov = covariance_from(torch.tensor([math.log(2.0), math.log(3.0)]), torch.tensor(0.5))
    assert torch.allclose(cov, torch.tensor([[4.0, 3.0], [3.0, 9.0]]))


def test_head_clamps_log_sigma_and_rho_and_adds_anchors():
    config = ModelConfig(num_modes=2, horizon=3, hidden=4)
    anchors = torch.arange(12.0).reshape(2, 3, 2)
    head = MixtureHead(config, anchors)
    with torch.no_grad():
        head.out.weight.fill_(1e3)
    out = head(torch.tensor([[1.0, -1.0, 5.0, 5.0], [-9.0, -9.0, -9.0, -9.0]]))
    lo, hi = LOG_SIGMA_RANGE
    assert out["log_sigma"].min() >= lo and out["log_sigma"].max() <= hi
    assert out["rho"].abs().max() <= RHO_LIMIT
    zero = head(torch.zeros(1, 4))
    assert torch.allclose(zero["mean"][0], anchors)  # zero offsets: the anchors themselves
    assert out["logits"].shape == (2, 2) and out["mean"].shape == (2, 2, 3, 2)


def test_network_output_shapes_and_one_pass_for_all_agents():
    config = tiny_config()
    net = PredictionNet(config, torch.zeros(4, config.horizon, 2)).eval()
    a, h1 = 7, config.history + 1
    batch = {
        "raster": torch.rand(2, 13, 64, 64),
        "window": torch.tensor([0, 0, 0, 1, 1, 1, 1]),
        "pose": torch.randn(a, 3),
        "history": torch.randn(a, h1, 2),
        "history_valid": torch.ones(a, h1, dtype=torch.bool),
        "speed": torch.rand(a),
    }
    out = net(batch)
    assert out["logits"].shape == (a, 4)
    assert out["mean"].shape == (a, 4, config.horizon, 2)
    assert out["log_sigma"].shape == (a, 4, config.horizon, 2)
    assert out["rho"].shape == (a, 4, config.horizon)
    # an agent's output depends only on its own window
    batch2 = {**batch, "raster": batch["raster"].clone()}
    batch2["raster"][1] = torch.rand(13, 64, 64)
    out2 = net(batch2)
    assert torch.allclose(out["mean"][:3], out2["mean"][:3])
    assert not torch.allclose(out["mean"][3:], out2["mean"][3:])


def test_road_context_off_ignores_the_road_channels():
    config = tiny_config(road_context=False)
    net = PredictionNet(config, torch.zeros(4, config.horizon, 2)).eval()
    raster = torch.rand(1, 13, 64, 64)
    other = raster.clone()
    other[:, :7] = torch.rand(1, 7, 64, 64)
    assert torch.allclose(net.scene(raster), net.scene(other))


def test_right_of_way_adds_two_road_channels_that_road_context_off_also_zeroes():
    from tests.conftest import TINY_MODEL

    raster = {**TINY_MODEL["raster"], "right_of_way": True}
    config = tiny_config(raster=raster, road_context=False)
    net = PredictionNet(config, torch.zeros(4, config.horizon, 2)).eval()
    assert net.scene.stem[0].in_channels == 15
    image = torch.rand(1, 15, 64, 64)
    other = image.clone()
    other[:, :9] = torch.rand(1, 9, 64, 64)
    assert torch.allclose(net.scene(image), net.scene(other))
    assert ModelConfig.from_dict(config.to_dict()) == config
    older = config.to_dict()
    del older["raster"]["right_of_way"]  # a checkpoint written before the channels
    assert ModelConfig.from_dict(older).raster.right_of_way is False


def test_config_errors_name_the_bad_value():
    with pytest.raises(ValueError, match="unknown model 'multipth'"):
        ModelConfig(kind="multipth")
    with pytest.raises(ValueError, match="num_modes must be 1"):
        ModelConfig(kind="regression", num_modes=16)
    with pytest.raises(ValueError, match="num_modes must be an integer >= 1, got 0"):
        ModelConfig(num_modes=0)
    with pytest.raises(ValueError, match="unknown model config keys"):
        ModelConfig.from_dict({"kind": "multipath", "colour": 3})
    with pytest.raises(ValueError, match="needs anchors"):
        PredictionNet(ModelConfig())


def test_config_round_trips_through_a_dict():
    config = tiny_config(heading_normalization=False)
    assert ModelConfig.from_dict(config.to_dict()) == config
    assert np.isclose(config.window_half_extent, 0.5 * (64 - 16))


def test_speed_scaled_anchors_are_the_anchors_times_the_agents_speed():
    config = ModelConfig(num_modes=2, horizon=3, hidden=4, anchor_speed_scale=True)
    anchors = torch.arange(12.0).reshape(2, 3, 2)
    head = MixtureHead(config, anchors)
    speed = torch.tensor([10.0, 0.5])  # the second below anchor_min_speed (4 m/s)
    out = head(torch.zeros(2, 4), speed)
    assert torch.allclose(out["mean"][0], 10.0 * anchors)
    assert torch.allclose(out["mean"][1], config.anchor_min_speed * anchors)
    assert torch.equal(out["anchors"], out["mean"])  # zero offsets: the scaled anchors
    with pytest.raises(ValueError, match="need the agents' speeds"):
        head(torch.zeros(2, 4))
    with pytest.raises(ValueError, match="regression has no anchors to scale"):
        ModelConfig(kind="regression", num_modes=1, anchor_speed_scale=True)
    with pytest.raises(ValueError, match="anchor_min_speed must be > 0"):
        ModelConfig(anchor_speed_scale=True, anchor_min_speed=0.0)


def test_folding_batch_norms_keeps_the_function_and_leaves_the_net_alone():
    from mp_planner.models.network import fold_batch_norms

    torch.manual_seed(0)
    config = tiny_config()
    net = PredictionNet(config, torch.randn(4, config.horizon, 2)).eval()
    for m in net.modules():  # non-trivial statistics, as after training
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1), m.running_var.uniform_(0.5, 2)
            m.weight.data.uniform_(0.5, 2), m.bias.data.uniform_(-1, 1)
    folded = fold_batch_norms(net)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    assert sum(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules()) > 0
    raster = torch.rand(2, 13, 64, 64)
    with torch.no_grad():
        a, b = net.scene(raster), folded.scene(raster)
    assert torch.allclose(a, b, atol=1e-5) and not torch.equal(a, b)


def test_the_inference_copy_is_folded_and_channels_last_with_the_same_function():
    from mp_planner.models.network import inference_copy

    torch.manual_seed(0)
    config = tiny_config()
    net = PredictionNet(config, torch.randn(4, config.horizon, 2)).eval()
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1), m.running_var.uniform_(0.5, 2)
    keys = set(net.state_dict())
    fast = inference_copy(net)
    assert set(net.state_dict()) == keys  # the trained module is left as a checkpoint saves it
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fast.modules())
    convs = [m for m in fast.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs and all(c.weight.is_contiguous(memory_format=torch.channels_last) for c in convs)
    raster = torch.rand(2, 13, 64, 64)
    with torch.no_grad():
        assert torch.allclose(net.scene(raster), fast.scene(raster), atol=1e-5)
