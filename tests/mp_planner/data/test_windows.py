import numpy as np
import pytest

from mp_planner.data.storage import load_dataset
from mp_planner.data.windows import SceneWindows, collate_windows, cover_windows
from mp_planner.geometry import to_world_frame
from mp_planner.raster import RasterConfig


def test_cover_puts_every_point_in_exactly_one_window_within_reach():
    rng = np.random.default_rng(0)
    points = rng.uniform(-200, 200, size=(60, 2))
    windows = cover_windows(points, 30.0)
    members = np.concatenate([m for _, m in windows])
    assert sorted(members.tolist()) == list(range(60))
    assert np.allclose(windows[0][0], points[0])  # the first window is centred on point 0
    for centre, m in windows:
        assert np.abs(points[m] - centre).max() <= 30.0
    with pytest.raises(ValueError, match="half_extent must be > 0"):
        cover_windows(points, 0.0)


def test_windows_hold_every_sample_once_and_futures_return_to_the_world(dataset_dir):
    ds = load_dataset(dataset_dir)
    windows = SceneWindows(ds, "train", RasterConfig(size=64, resolution=1.0), 24.0)
    seen = np.concatenate([windows[i]["sample"] for i in range(len(windows))])
    assert sorted(seen.tolist()) == list(range(windows.num_samples))
    item = windows[0]
    scene, _, members = windows.windows[0]
    now = windows.scenes["agents"][scene, windows.samples["slot"][members], -1]
    back = to_world_frame(item["future"], now[:, :2], item["pose"][:, 2].astype(np.float64))
    truth = windows.samples["future"][members]
    valid = item["future_valid"]
    assert np.allclose(back[valid], truth[valid], atol=1e-3)
    # the pose is the agent's offset from the raster centre, which is within the half extent
    assert np.abs(item["pose"][:, :2]).max() <= 24.0 + 1.0
    batch = collate_windows([windows[0], windows[1]])
    assert batch["raster"].shape == (2, 13, 64, 64)
    assert batch["window"].tolist() == [0] * len(item["pose"]) + [1] * len(windows[1]["pose"])


def test_without_heading_normalization_the_output_frame_keeps_the_world_axes(dataset_dir):
    ds = load_dataset(dataset_dir)
    windows = SceneWindows(
        ds, "train", RasterConfig(size=64, resolution=1.0), 24.0, heading_normalization=False
    )
    item = windows[0]
    scene, _, members = windows.windows[0]
    now = windows.scenes["agents"][scene, windows.samples["slot"][members], -1]
    assert np.all(item["pose"][:, 2] == 0.0)
    valid = item["future_valid"]
    shifted = windows.samples["future"][members] - now[:, None, :2]
    assert np.allclose(item["future"][valid], shifted[valid], atol=1e-3)


def test_jittered_windows_move_their_rasters_and_keep_every_crop_on_them(dataset_dir):
    ds = load_dataset(dataset_dir)
    cfg, half = RasterConfig(size=64, resolution=1.0), 24.0
    plain = SceneWindows(ds, "train", cfg, half)
    moved = SceneWindows(ds, "train", cfg, half, jitter=3.0, seed=7)
    again = SceneWindows(ds, "train", cfg, half, jitter=3.0, seed=7)
    assert np.array_equal(moved.offsets, again.offsets)  # seeded: a resumed run sees the same
    assert np.abs(moved.offsets).max() <= 3.0 and np.ptp(moved.offsets) > 0.5
    assert np.all(plain.offsets == 0.0)
    seen = np.concatenate([moved[i]["sample"] for i in range(len(moved))])
    assert sorted(seen.tolist()) == list(range(moved.num_samples))
    for i in range(len(moved)):
        item = moved[i]
        scene, centre, members = moved.windows[i]
        # planned 3 m tighter, moved by at most 3 m: every agent within the half extent
        # (+ the raster's half-pixel snap) of the raster it is cropped from
        assert np.abs(item["pose"][:, :2]).max() <= half + 0.5 * cfg.resolution + 1e-4
        # the pose is the agent's offset from the moved raster's centre
        now = moved.scenes["agents"][scene, moved.samples["slot"][members], -1, :2]
        offset = now - (centre + moved.offsets[i])
        assert np.allclose(item["pose"][:, :2], offset, atol=0.5 * cfg.resolution + 1e-4)
    with pytest.raises(ValueError, match=r"jitter must be in \[0, half_extent = 24.0\) m"):
        SceneWindows(ds, "train", cfg, half, jitter=24.0)
