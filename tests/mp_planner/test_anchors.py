from __future__ import annotations

import numpy as np
import pytest

from mp_planner import anchors
from mp_planner.anchors import cli as anchors_cli

T = 30


def _three_modes(n_per_mode: int = 300, seed: int = 0):
    """Futures from three known modes (straight, left arc, stop), with small noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(1, T + 1)[:, None] * 0.2
    straight = np.hstack([10.0 * t, 0 * t])
    turn = np.hstack([8.0 * np.sin(t / 2) * 2, 8.0 * (1 - np.cos(t / 2)) * 2])
    stop = np.hstack([2.0 * np.minimum(t, 1.0), 0 * t])
    modes = np.stack([straight, turn, stop])  # [3, T, 2]
    futures = np.concatenate([m + rng.normal(0, 0.3, size=(n_per_mode, T, 2)) for m in modes])
    return modes, futures


def test_kmeans_recovers_three_known_modes():
    modes, futures = _three_modes()
    found = anchors.kmeans(futures, 3, seed=1)
    # each true mode has one anchor within 0.2 m ADE of it, and no anchor is shared
    ade = np.linalg.norm(modes[:, None] - found[None], axis=-1).mean(axis=-1)  # [3, 3]
    assert sorted(np.argmin(ade, axis=1).tolist()) == [0, 1, 2]
    assert ade.min(axis=1).max() < 0.2


def test_kmeans_and_uniform_are_deterministic_for_a_seed():
    _, futures = _three_modes()
    np.testing.assert_array_equal(anchors.kmeans(futures, 8, 3), anchors.kmeans(futures, 8, 3))
    np.testing.assert_array_equal(anchors.uniform(futures, 8, 3), anchors.uniform(futures, 8, 3))


def test_uniform_spreads_over_the_space_not_the_density():
    modes, futures = _three_modes()
    # one mode 50 times denser than the others: uniform still puts an anchor on every mode
    skewed = np.concatenate([futures[:300].repeat(50, axis=0), futures[300:]])
    found = anchors.uniform(skewed, 3, seed=0)
    ade = np.linalg.norm(modes[:, None] - found[None], axis=-1).mean(axis=-1)
    assert ade.min(axis=1).max() < 1.5


def test_more_anchors_never_fit_worse():
    _, futures = _three_modes()
    dists = [
        anchors.mean_nearest_distance(futures, anchors.kmeans(futures, k, 0)) for k in (1, 3, 9)
    ]
    assert dists[0] > dists[1] >= dists[2]


def test_enumerated_set_has_straight_lines_and_a_stationary_anchor():
    a = anchors.enumerated(T, orientations=4, distances=(10.0, 20.0))
    assert a.shape == (9, T, 2)
    np.testing.assert_allclose(a[-1], 0.0)
    np.testing.assert_allclose(a[0, -1], [10.0, 0.0], atol=1e-12)  # first: straight ahead
    np.testing.assert_allclose(np.linalg.norm(a[:-1, -1], axis=-1), [10, 20] * 4)
    steps = np.diff(np.concatenate([np.zeros((8, 1, 2)), a[:-1]], axis=1), axis=1)
    np.testing.assert_allclose(np.linalg.norm(steps, axis=-1).std(axis=1), 0.0, atol=1e-12)


def test_nearest_anchor_is_the_hard_assignment():
    a = anchors.enumerated(T, orientations=4, distances=(20.0,))
    future = a[1] + 0.1
    assert anchors.nearest_anchor(future[None], a).tolist() == [1]


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda f: anchors.kmeans(f, 0), "k must be in 1.."),
        (lambda f: anchors.uniform(f, 10_000), "k must be in 1.."),
        (lambda f: anchors.fit("spectral", f, 3), "unknown anchor method 'spectral'"),
        (lambda f: anchors.fit("enumerated", f, 16), "has 49 anchors, not k = 16"),
        (lambda f: anchors.kmeans(f[..., 0], 3), "futures must be"),
    ],
)
def test_bad_input_names_the_value(call, message):
    _, futures = _three_modes(50)
    with pytest.raises(ValueError, match=message):
        call(futures)


def test_masked_assignment_uses_only_the_observed_steps():
    a = anchors.enumerated(T, orientations=4, distances=(20.0,))
    future = a[1].copy()
    future[10:] = [-1e3, 0.0]  # garbage after the cut, far behind
    mask = np.zeros((1, T), bool)
    mask[0, :10] = True
    assert anchors.nearest_anchor(future[None], a, mask).tolist() == [1]
    assert anchors.nearest_anchor(future[None], a).tolist() != [1]


def test_cli_fits_saves_and_draws(dataset_dir, tmp_path, capsys):
    out, png = tmp_path / "a.pt", tmp_path / "a.png"
    argv = ["--data", str(dataset_dir), "--k", "4", "--out", str(out), "--png", str(png)]
    assert anchors_cli.main(argv) == 0
    saved, info = anchors.load_anchors(str(out))
    assert saved.shape == (4, 5, 2) and info["method"] == "kmeans" and info["dt"] == 0.2
    assert png.read_bytes()[:4] == b"\x89PNG"
    text = capsys.readouterr().out
    assert "ADE to the nearest anchor" in text and "\n   8" in text
    with pytest.raises(SystemExit):
        anchors_cli.main(["--data", str(tmp_path / "none"), "--out", str(out)])
    assert "no dataset directory at" in capsys.readouterr().err


def test_speed_scaled_anchors_fit_constant_speed_at_every_speed():
    # straight constant-speed futures at 5..30 m/s: one anchor per unit of speed fits them all
    t = 0.2 * np.arange(1, 11)
    speeds = np.linspace(5.0, 30.0, 26)
    futures = np.stack([np.column_stack([v * t, 0 * t]) for v in speeds])
    scales = anchors.speed_scales(speeds, 2.0)
    one = anchors.kmeans(futures / scales[:, None, None], 1)
    assert anchors.mean_nearest_distance(futures, one, scales) < 1e-9
    assert anchors.mean_nearest_distance(futures, anchors.kmeans(futures, 1)) > 5.0
    # below the floor the scale is the floor
    assert anchors.speed_scales(np.array([0.0, 1.0, 3.0]), 2.0).tolist() == [2.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="min_speed must be > 0"):
        anchors.speed_scales(speeds, 0.0)


def test_cli_fits_anchors_per_unit_of_speed_and_train_checks_them(dataset_dir, tmp_path, capsys):
    from mp_planner.train import main as train_main

    out = tmp_path / "per_speed.pt"
    argv = ["--data", str(dataset_dir), "--k", "4", "--out", str(out), "--speed-scale", "2"]
    assert anchors_cli.main(argv) == 0
    assert anchors.load_anchors(str(out))[1]["speed_scale"] == 2.0
    assert "per unit of speed (>= 2 m/s)" in capsys.readouterr().out
    # a model in metres refuses them
    with pytest.raises(SystemExit):
        train_main(
            [
                "--data",
                str(dataset_dir),
                "--out",
                str(tmp_path / "m.pt"),
                "--num-modes",
                "4",
                "--anchors",
                str(out),
                "--steps",
                "1",
                "--no-progress",
            ]
        )
    assert "fitted with --speed-scale 2.0, the model needs None" in capsys.readouterr().err
