import numpy as np
import pytest
import torch

from mp_planner.data.storage import load_dataset
from mp_planner.data.windows import collate_windows, window_item
from mp_planner.models import MODEL_KINDS
from mp_planner.models.checkpoint import save_checkpoint
from mp_planner.models.network import PredictionNet
from mp_planner.models.outputs import mixture
from mp_planner.predictors import make_predictor
from mp_planner.predictors.learned import scene_agents
from mp_planner.raster import Rasterizer
from tests.conftest import tiny_config


@pytest.fixture
def checkpoint(tmp_path):
    torch.manual_seed(0)
    config = tiny_config()
    net = PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    return save_checkpoint(tmp_path / "mp.pt", net)


def _spread_scene(dataset_dir):
    """A dataset scene whose agents are moved far apart, so that they need several windows."""
    from dataclasses import replace

    scene = load_dataset(dataset_dir).scene("train", 5)
    shift = np.zeros_like(scene.xy)
    shift[1:, :, 0] = 80.0 * np.arange(1, scene.num_agents)[:, None]
    return replace(scene, xy=scene.xy + shift)


def test_predictions_of_every_agent_in_one_call_match_a_manual_world_transform(
    dataset_dir, checkpoint
):
    scene = _spread_scene(dataset_dir)
    predictor = make_predictor("multipath", checkpoint=checkpoint, include_ego=True)
    pred = predictor.predict(scene).validate()
    assert pred.track_ids.tolist() == scene.track_ids.tolist()
    assert pred.means.shape == (scene.num_agents, 4, 5, 2)
    # by hand for the last agent: its own window, the output frame rotated back to the world
    a = scene.num_agents - 1
    item = window_item(
        scene_agents(scene),
        scene.valid,
        np.array([a]),
        scene.current_xy[a],
        Rasterizer(scene.road_map, predictor.config.raster),
    )
    out = mixture(predictor.net, collate_windows([item]))
    h = scene.heading[a, -1]
    rot = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
    world = out["means"][0].double().numpy() @ rot.T + scene.current_xy[a]
    assert np.allclose(pred.means[a], world, atol=1e-3)
    assert np.allclose(pred.probs[a], out["probs"][0].numpy(), atol=1e-6)


def test_a_model_trained_on_swept_windows_predicts_on_the_same_windows(dataset_dir, tmp_path):
    from dataclasses import replace

    from mp_planner.data.windows import cover_windows

    torch.manual_seed(0)
    config = replace(tiny_config(), window_cover="sweep")
    net = PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    path = save_checkpoint(tmp_path / "sweep.pt", net)
    scene = _spread_scene(dataset_dir)
    predictor = make_predictor("multipath", checkpoint=path)
    assert predictor.config.window_cover == "sweep"
    pred = predictor.predict(scene).validate()
    idx = np.array(predictor.agent_indices(scene))
    ego = scene.current_xy[scene.ego_index]
    windows = cover_windows(scene.current_xy[idx], config.window_half_extent, ego, "sweep")
    # not the centred cover's windows (those centre on an agent): the sweep's are in use
    centred = cover_windows(scene.current_xy[idx], config.window_half_extent, ego)
    assert not np.allclose(windows[0][0], centred[0][0])
    raster = Rasterizer(scene.road_map, config.raster)
    for centre, members in windows:  # each window by hand: the same means
        item = window_item(scene_agents(scene), scene.valid, idx[members], centre, raster)
        out = mixture(predictor.net, collate_windows([item]))
        for row, a in enumerate(idx[members]):
            h = scene.heading[a, -1]
            rot = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
            world = out["means"][row].double().numpy() @ rot.T + scene.current_xy[a]
            assert np.allclose(
                pred.means[list(pred.track_ids).index(scene.track_ids[a])], world, atol=1e-3
            )


def test_a_raster_shift_moves_every_window_and_nothing_else(dataset_dir, checkpoint):
    from mp_planner.data.windows import cover_windows

    scene = _spread_scene(dataset_dir)
    shift = np.array([0.0, 1.0])
    moved = make_predictor("multipath", checkpoint=checkpoint, raster_shift=tuple(shift))
    pred = moved.predict(scene)
    idx = np.array(moved.agent_indices(scene))
    ego = scene.current_xy[scene.ego_index]
    # planned 1 m tighter, each window moved 1 m: every crop stays on its raster
    windows = cover_windows(scene.current_xy[idx], moved.config.window_half_extent - 1.0, ego)
    raster = Rasterizer(scene.road_map, moved.config.raster)
    for centre, members in windows:
        item = window_item(scene_agents(scene), scene.valid, idx[members], centre + shift, raster)
        out = mixture(moved.inference_net, collate_windows([item]))  # what predict runs
        rows = [list(pred.track_ids).index(t) for t in scene.track_ids[idx[members]]]
        assert np.allclose(pred.probs[rows], out["probs"].numpy(), atol=1e-5)
        # the agents stay where they are: their outputs return to their own positions
        h = scene.heading[idx[members], -1]
        c, s_ = np.cos(h)[:, None, None], np.sin(h)[:, None, None]
        local = out["means"].double().numpy()
        world = np.stack(
            [c * local[..., 0] - s_ * local[..., 1], s_ * local[..., 0] + c * local[..., 1]], -1
        )
        world += scene.current_xy[idx[members]][:, None, None]
        assert np.allclose(pred.means[rows], world, atol=1e-3)
    plain = make_predictor("multipath", checkpoint=checkpoint).predict(scene)
    assert not np.allclose(pred.probs, plain.probs, rtol=0, atol=1e-7)  # the grid moved
    for zero in ((0.0, 0.0), (-0.0, 0.0)):
        same = make_predictor("multipath", checkpoint=checkpoint, raster_shift=zero).predict(scene)
        assert np.array_equal(same.means, plain.means)
    with pytest.raises(ValueError, match=r"smaller than the window half side 24.0 m"):
        make_predictor("multipath", checkpoint=checkpoint, raster_shift=(24.0, 0.0))


def test_the_ego_is_left_out_unless_asked(dataset_dir, checkpoint):
    scene = load_dataset(dataset_dir).scene("train", 5)
    pred = make_predictor("multipath", checkpoint=checkpoint).predict(scene)
    assert scene.ego_track_id not in pred.track_ids.tolist()
    assert len(pred.track_ids) == scene.num_agents - 1


def test_a_scene_at_another_step_than_the_training_datas_is_refused(dataset_dir, tmp_path):
    from dataclasses import replace

    torch.manual_seed(0)
    config = tiny_config()
    net = PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    path = save_checkpoint(tmp_path / "dt.pt", net, {"data_meta": {"dt": 0.2}})
    scene = load_dataset(dataset_dir).scene("train", 5)
    predictor = make_predictor("multipath", checkpoint=path)
    assert predictor.predict(scene).dt == 0.2
    with pytest.raises(ValueError, match=r"predicts steps of 0.2 s .* the scene steps 0.1 s"):
        predictor.predict(replace(scene, dt=0.1))


def test_the_shipped_checkpoint_records_its_step():
    assert make_predictor("multipath").dt == 0.2


@pytest.mark.parametrize("kind", MODEL_KINDS)
def test_every_model_kind_ships_a_checkpoint_that_predicts_a_scene(kind, dataset_dir):
    """So that every ``mpc-<kind>`` policy drives on a fresh clone: the package's own
    checkpoint loads (its kind and weights checked), predicts a dataset scene, and its
    test-split evaluation ships beside it."""
    from mp_planner.predictors import learned

    predictor = make_predictor(kind)
    pred = predictor.predict(load_dataset(dataset_dir).scene("train", 5)).validate()
    assert predictor.config.kind == kind and np.isfinite(pred.means).all()
    assert (learned.CHECKPOINT_DIR / f"{kind}_eval.json").is_file()


def test_a_checkpoint_of_another_kind_or_horizon_is_refused(checkpoint):
    from mp_planner.models.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="kind = 'multipath', but 'cvae' was requested"):
        make_predictor("cvae", checkpoint=checkpoint)
    with pytest.raises(CheckpointError, match="horizon = 5, but 30 was requested"):
        make_predictor("multipath", checkpoint=checkpoint, horizon=30)


def test_a_missing_default_checkpoint_says_how_to_train_one(tmp_path, monkeypatch):
    from mp_planner.predictors import learned

    monkeypatch.setattr(learned, "CHECKPOINT_DIR", tmp_path)  # a package that ships none
    with pytest.raises(FileNotFoundError, match=r"python -m mp_planner\.train --model regression"):
        make_predictor("regression")


def test_with_a_radius_only_the_agents_near_the_ego_are_predicted_in_one_window(
    dataset_dir, tmp_path, monkeypatch
):
    from mp_planner.predictors import learned

    torch.manual_seed(0)
    config = tiny_config(raster={"size": 128, "resolution": 1.0})  # windows of half side 56 m
    net = PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    checkpoint = save_checkpoint(tmp_path / "wide.pt", net)
    scene = load_dataset(dataset_dir).scene("train", 5)  # agents 25 to 73 m from the ego
    everyone = make_predictor("multipath", checkpoint=checkpoint).predict(scene)
    near = make_predictor("multipath", checkpoint=checkpoint)
    near.radius = 40.0
    windows = []

    def counting(items):
        windows.append(len(items))
        return collate_windows(items)

    monkeypatch.setattr(learned, "collate_windows", counting)
    pred = near.predict(scene)
    offset = scene.current_xy - scene.current_xy[scene.ego_index]
    inside = [a for a in range(scene.num_agents) if a != scene.ego_index]
    inside = [a for a in inside if np.hypot(*offset[a]) <= 40.0]
    assert inside and len(inside) < scene.num_agents - 1  # the scene has both kinds
    assert pred.track_ids.tolist() == scene.track_ids[inside].tolist()
    assert windows == [1]  # one ego-centred raster for all of them
    # the same predictions as among every agent's (up to float32 sums over other batches)
    rows = [everyone.track_ids.tolist().index(t) for t in pred.track_ids]
    assert np.allclose(pred.means, everyone.means[rows], atol=1e-3)
    assert np.allclose(pred.probs, everyone.probs[rows], atol=1e-5)


def test_a_radius_must_be_a_positive_distance(checkpoint):
    predictor = make_predictor("multipath", checkpoint=checkpoint)
    for bad in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="radius must be a distance > 0 m or None"):
            predictor.radius = bad
    predictor.radius = None
    assert predictor.radius is None
