import numpy as np
import pytest

from mp_planner.data.storage import load_dataset
from mp_planner.data.windows import SceneWindows, collate_windows, cover_windows
from mp_planner.geometry import to_world_frame
from mp_planner.raster import RasterConfig


def test_cover_puts_every_point_in_exactly_one_window_within_reach():
    rng = np.random.default_rng(0)
    for method in ("centred", "sweep"):
        for spread in ((200, 200), (400, 10), (10, 400), (40, 300)):
            points = rng.uniform(-0.5, 0.5, size=(60, 2)) * spread
            windows = cover_windows(points, 30.0, method=method)
            members = np.concatenate([m for _, m in windows])
            assert sorted(members.tolist()) == list(range(60))
            for centre, m in windows:
                assert len(m) and np.abs(points[m] - centre).max() <= 30.0 + 1e-6
            # the first window is centred on point 0 (the "sweep" moves it unless all fit)
            if method == "centred":
                assert np.allclose(windows[0][0], points[0])
    with pytest.raises(ValueError, match="half_extent must be > 0"):
        cover_windows(points, 0.0)
    with pytest.raises(ValueError, match=r"one of \('centred', 'sweep'\), got 'tiles'"):
        cover_windows(points, 30.0, method="tiles")
    assert cover_windows(np.zeros((0, 2)), 30.0) == []


def test_cover_starts_on_the_given_centre_and_is_one_window_when_everything_fits():
    points = np.array([[5.0, 0.0], [-20.0, 25.0], [29.0, -29.0], [90.0, 0.0]])
    ego = np.array([1.0, -1.0])
    for method in ("centred", "sweep"):
        [(centre, members)] = cover_windows(points[:3], 30.0, centre=ego, method=method)
        assert np.allclose(centre, ego) and members.tolist() == [0, 1, 2]
    # centred: the ego's window first (without a point of its own), then the one left over
    (first, near), (second, far) = cover_windows(points, 30.0, centre=ego)
    assert np.allclose(first, ego) and near.tolist() == [0, 1, 2]
    assert np.allclose(second, points[3]) and far.tolist() == [3]
    # no point near the ego: no window on it
    assert [m.tolist() for _, m in cover_windows(points[3:], 30.0, centre=ego)] == [[0]]


def test_the_sweep_covers_a_line_of_traffic_with_the_fewest_windows():
    # cars every 7 m over 413 m of a 4-lane road: ⌈413 / 106⌉ = 4 windows of half side 53 m,
    # where a window centred on each first car left over needs 8
    x = np.arange(0.0, 414.0, 7.0)
    points = np.stack([x, np.resize([-6.0, -2.0, 2.0, 6.0], len(x))], axis=1)
    assert len(cover_windows(points, 53.0)) == 8
    sweep = cover_windows(points[::-1], 53.0, method="sweep")  # in any order
    assert len(sweep) == int(np.ceil(np.ptp(x) / 106.0)) == 4
    assert len(cover_windows(points[:, ::-1], 53.0, method="sweep")) == 4  # along y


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
    first = moved.offsets.copy()
    moved.set_epoch(1)  # another epoch, other offsets; the same again for epoch 0
    assert not np.allclose(moved.offsets, first) and np.abs(moved.offsets).max() <= 3.0
    moved.set_epoch(0)
    assert np.array_equal(moved.offsets, first)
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
    sweep = SceneWindows(ds, "train", cfg, half, cover="sweep")
    seen = np.concatenate([sweep[i]["sample"] for i in range(len(sweep))])
    assert sorted(seen.tolist()) == list(range(sweep.num_samples))
    assert len(sweep) <= len(plain)
    with pytest.raises(ValueError, match=r"jitter must be in \[0, half_extent = 24.0\) m"):
        SceneWindows(ds, "train", cfg, half, jitter=24.0)
