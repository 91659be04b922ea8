"""Training curves from the CSV logs."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.rl.cli import main
from mp_planner.rl.curves import episode_weighted, read_log
from mp_planner.rl.train import LOG_COLUMNS


def test_episode_weighted_means_over_a_window():
    values = np.array([1.0, np.nan, 3.0, 5.0])
    episodes = np.array([1, 0, 3, 1])
    np.testing.assert_allclose(episode_weighted(values, episodes, 2), [1.0, 1.0, 3.0, 3.5])
    np.testing.assert_allclose(episode_weighted(values, episodes, 10), [1.0, 1.0, 2.5, 3.0])
    assert np.isnan(episode_weighted(np.array([np.nan]), np.array([0]), 3)[0])


def write_log(path, rows):
    lines = [",".join(LOG_COLUMNS)]
    for frames, episodes, ret, success in rows:
        cells = dict.fromkeys(LOG_COLUMNS, "0")
        cells |= {"frames": frames, "episodes": episodes, "return_mean": ret}
        cells |= {"success_rate": success, "collision_rate": "" if ret == "" else 0.1}
        lines.append(",".join(str(cells[c]) for c in LOG_COLUMNS))
    path.write_text("\n".join(lines) + "\n")


def test_plot_draws_every_log_and_refuses_other_files(tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_log(a, [(100, 2, 5.0, 0.5), (200, 0, "", "")])
    write_log(b, [(100, 1, 1.0, 0.0)])
    assert np.isnan(read_log(a)["return_mean"][1])
    out = tmp_path / "curves.png"
    assert main(["plot", str(a), str(b), "--out", str(out)]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    with pytest.raises(SystemExit) as exit_info:
        main(["plot", str(bad), "--out", str(tmp_path / "c.png")])
    assert exit_info.value.code == 2
    assert "is not a training log" in capsys.readouterr().err
