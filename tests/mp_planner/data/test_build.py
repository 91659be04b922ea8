"""The dataset builder end to end on tiny merge datasets (collectors, labels, splits, storage)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import envs
from mp_planner.data import build as build_module
from mp_planner.data import storage
from mp_planner.data.__main__ import main as data_main
from mp_planner.data.loader import PredictionSamples
from mp_planner.data.storage import DatasetError, load_dataset
from policies import make_policy
from tests.conftest import SMALL_DATASET_ENV as ENV
from tests.conftest import SMALL_DATASET_HORIZON as HORIZON
from tests.conftest import build_small_dataset


def _assert_same_data(a, b) -> None:
    """Every split, part, key and value of two datasets are equal."""
    assert set(a.splits) == set(b.splits)
    for name in a.splits:
        for part in ("scenes", "samples"):
            ta, tb = getattr(a.split(name), part), getattr(b.split(name), part)
            assert set(ta.keys()) == set(tb.keys())
            for key in ta.keys():  # noqa: SIM118 (iterating a TensorDict walks its rows)
                assert torch.equal(ta[key], tb[key]), (name, part, key)


def _independent_positions(seed: int) -> list[dict[int, np.ndarray]]:
    """track id -> position at every step of an idm episode, from a fresh env."""
    env = envs.make("merge", **ENV)
    policy = make_policy("idm")
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    steps = []
    while True:
        ids, agents = obs["track_ids"], obs["agents"]
        steps.append({int(t): agents[i, -1, :2].copy() for i, t in enumerate(ids) if t >= 0})
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        if term or trunc:
            ids, agents = obs["track_ids"], obs["agents"]
            steps.append({int(t): agents[i, -1, :2].copy() for i, t in enumerate(ids) if t >= 0})
            return steps


def test_futures_equal_an_independent_rollout_with_the_same_seed(dataset_dir):
    data = load_dataset(dataset_dir).split("train")
    scenes, samples = data.scenes, data.samples
    checked = 0
    for seed in (40, 43):
        truth = _independent_positions(seed)
        rows = np.flatnonzero(scenes["episode"].numpy() == seed)
        for m in np.flatnonzero(np.isin(samples["scene"].numpy(), rows)):
            scene = int(samples["scene"][m])
            t = int(scenes["step"][scene])
            track = int(scenes["track_ids"][scene, int(samples["slot"][m])])
            for k in range(HORIZON):
                later = t + k + 1
                present = later < len(truth) and track in truth[later]
                assert bool(samples["future_valid"][m, k]) == present
                if present:
                    np.testing.assert_array_equal(
                        samples["future"][m, k].numpy(), truth[later][track]
                    )
                    checked += 1
    assert checked > 100


def test_no_episode_is_in_two_splits_and_meta_counts_match(dataset_dir):
    ds = load_dataset(dataset_dir)
    seen = {}
    for name, split in ds.splits.items():
        for seed in np.unique(split.scenes["episode"].numpy()).tolist():
            assert seed not in seen, f"episode {seed} in {seen.get(seed)} and {name}"
            seen[seed] = name
    assert sorted(seen) == list(range(40, 50))
    assert [seen[48], seen[49]] == ["val", "test"]
    for name, split in ds.splits.items():
        assert ds.meta["split_counts"][name]["samples"] == len(split.samples)
    assert ds.meta["horizon"] == HORIZON and ds.meta["history"] == 5


def test_two_workers_build_the_same_dataset(dataset_dir, tmp_path):
    out = build_small_dataset(tmp_path / "w2", workers=2)
    _assert_same_data(load_dataset(dataset_dir), load_dataset(out))


def test_an_interrupted_write_leaves_nothing_loadable(tmp_path, monkeypatch):
    out = tmp_path / "broken"
    calls = []

    def failing_dump(td, path, scratch):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_dump(td, path, scratch)

    real_dump = storage._dump
    monkeypatch.setattr(storage, "_dump", failing_dump)
    with pytest.raises(KeyboardInterrupt):
        build_small_dataset(out, episodes=1)
    assert not out.exists()
    # the temporary dataset directory is gone; only the finished-episode cache is left
    assert [p.name for p in tmp_path.iterdir()] == [".broken.partial"]
    with pytest.raises(FileNotFoundError, match="no dataset directory"):
        load_dataset(out)
    (out / "train").mkdir(parents=True)  # a directory without a complete meta.json
    with pytest.raises(DatasetError, match="not a complete dataset"):
        load_dataset(out)
    with pytest.raises(DatasetError, match="not a complete dataset"):
        load_dataset(tmp_path / ".broken.partial")


def test_an_interrupted_collection_resumes_to_the_uninterrupted_dataset(
    dataset_dir, tmp_path, monkeypatch
):
    out = tmp_path / "resumed"
    labelled = []

    def interrupt_after_three(obs, horizon):
        if len(labelled) == 3:
            raise KeyboardInterrupt  # what Ctrl-C raises in the main process
        labelled.append(obs)
        return real_label(obs, horizon)

    real_label = build_module.label_episode
    monkeypatch.setattr(build_module, "label_episode", interrupt_after_three)
    with pytest.raises(KeyboardInterrupt):
        build_small_dataset(out)
    monkeypatch.undo()
    assert not out.exists()
    partial = tmp_path / ".resumed.partial"
    assert len(list((partial / "merge").glob("*.npz"))) == 3
    with pytest.raises(ValueError, match=r"other arguments .*horizon=5"):
        build_small_dataset(out, horizon=4)  # another build's episodes are never mixed in
    meta = build_small_dataset(out) and load_dataset(out).meta
    assert meta["resumed_episodes"] == 3
    assert not partial.exists()
    _assert_same_data(load_dataset(dataset_dir), load_dataset(out))


def test_half_written_or_foreign_version_datasets_are_refused(dataset_dir, tmp_path):
    import shutil

    meta = json.loads((dataset_dir / "meta.json").read_text())
    old = tmp_path / "old"
    shutil.copytree(dataset_dir, old)
    (old / "meta.json").write_text(json.dumps({**meta, "format_version": 0}))
    with pytest.raises(DatasetError, match="format version 0; this code reads version 1"):
        load_dataset(old)
    half = tmp_path / "half"
    shutil.copytree(dataset_dir, half)
    shutil.rmtree(half / "val" / "samples")
    with pytest.raises(DatasetError, match="val/samples is missing"):
        load_dataset(half)
    truncated = tmp_path / "truncated"
    shutil.copytree(dataset_dir, truncated)
    big = max((truncated / "train" / "scenes").rglob("*.memmap"), key=lambda p: p.stat().st_size)
    big.write_bytes(big.read_bytes()[:100])
    with pytest.raises(DatasetError, match="train/scenes"):
        load_dataset(truncated)


def test_road_maps_keep_the_lanes_right_of_way(dataset_dir):
    stored = load_dataset(dataset_dir).road_maps["merge"]
    env = envs.make("merge", **ENV)
    env.reset(seed=0)
    live = env.road_map
    assert [ln.priority for ln in stored.lanes] == [ln.priority for ln in live.lanes]
    assert all(isinstance(ln.priority, int) for ln in stored.lanes)
    older = storage.road_map_to_json(live)
    for lane in older["lanes"]:
        del lane["priority"]  # a dataset written before lanes carried it
    assert {ln.priority for ln in storage.road_map_from_json(older).lanes} == {None}


def test_loader_items_and_batches(dataset_dir):
    from mp_planner.anchors import enumerated

    ds = load_dataset(dataset_dir)
    anchors = enumerated(HORIZON, orientations=8, distances=(5.0, 10.0))
    samples = PredictionSamples(ds, "train", anchors=anchors)
    item = samples[0]
    size = samples.config.size
    assert item["raster"].shape == (13, size, size)
    assert item["history"].shape == (6, 2) and item["future"].shape == (HORIZON, 2)
    np.testing.assert_allclose(item["history"][-1].numpy(), 0.0, atol=1e-5)  # agent frame origin
    # the crop centre is the raster centre, up to snapping the window to the pixel grid
    np.testing.assert_allclose(item["pose"][:2].numpy(), size / 2 - 0.5, atol=0.5 + 1e-6)
    col, row = (round(float(v)) for v in item["pose"][:2])
    assert item["raster"][-1, row, col] == 1.0  # the agent's own box at the crop centre
    # agent frame: the future of a forward-driving agent lies ahead (+x)
    forward = [i for i in range(len(samples)) if samples[i]["future_valid"].all()][:20]
    assert all(samples[i]["future"][-1, 0] > 0 for i in forward)
    assert 0 <= int(item["anchor"]) < len(anchors)
    batch = next(iter(torch.utils.data.DataLoader(samples, batch_size=4)))
    assert batch["raster"].shape == (4, 13, size, size) and batch["anchor"].shape == (4,)


def test_cli_info_and_show(dataset_dir, tmp_path, capsys):
    assert data_main(["info", str(dataset_dir)]) == 0
    text = capsys.readouterr().out
    assert "merge" in text and "balancing: off" in text
    png = tmp_path / "s.png"
    assert data_main(["show", str(dataset_dir), "--index", "3", "--png", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit):
        data_main(["show", str(dataset_dir), "--index", "999999", "--png", str(png)])
    assert "outside the train split" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        data_main(["build", "--scenarios", "mall", "--out", str(tmp_path / "x")])
    assert "unknown scenario 'mall'" in capsys.readouterr().err
    meta = json.loads((dataset_dir / "meta.json").read_text())
    assert meta["complete"] is True and meta["versions"]["torchrl"].startswith("0.14")


def test_ray_collection_gives_the_same_dataset(dataset_dir, ray_cluster, tmp_path):
    out = build_small_dataset(tmp_path / "ray", workers=2, ray_address=ray_cluster)
    ray_data = load_dataset(out)
    assert ray_data.meta["ray"] is True
    _assert_same_data(load_dataset(dataset_dir), ray_data)


def test_balanced_train_split_keeps_only_referenced_scenes(tmp_path):
    from mp_planner.data.balance import BalanceGrid

    out = tmp_path / "balanced"
    grid = BalanceGrid(curvature_bins=5, distance_bins=10, max_distance=30.0)
    build_small_dataset(out, episodes=2, balance_cap=0.2, grid=grid)
    ds = load_dataset(out)
    train = ds.split("train")
    bal = ds.meta["balance"]
    assert bal["train_samples_after"] == len(train.samples) < bal["train_samples_before"]
    kept = np.bincount(train.samples["scene"].numpy(), minlength=len(train.scenes))
    assert (kept > 0).all()  # no scene without a sample
    after = np.array(bal["train_after"])
    assert after.max() <= 0.2 * after.sum()


def test_a_build_that_fails_before_any_episode_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="unknown policy 'autopilot'"):
        build_small_dataset(tmp_path / "x", policy="autopilot")
    assert list(tmp_path.iterdir()) == []  # no dataset, no finished-episode cache
