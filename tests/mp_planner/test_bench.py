from __future__ import annotations

import json

from mp_planner import bench


def test_bench_quick_writes_every_figure(tmp_path):
    out = tmp_path / "bench.json"
    assert bench.main(["--quick", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert set(report["env"]) == {"highway", "intersection", "roundabout", "merge"}
    for figures in report["env"].values():
        assert figures["driving_env_ms"] > 0 and figures["highway_env_ms"] > 0
    collector = report["collector"]["intersection"]
    assert collector["collector_1_worker_frames_per_s"] > 0
    assert collector["multisync_2_workers_frames_per_s"] > 0
    assert report["raster"]["highway"]["ms_per_scene"] > 0
    assert report["raster"]["highway"]["agents"] >= 20
    assert set(report["policy"]) == set(report["env"])
    for figures in report["policy"].values():
        assert figures["policy_ms"] > 0 and figures["ratio"] > 0
        assert 0 < figures["solve_ms_median"] <= figures["solve_ms_p99"]
