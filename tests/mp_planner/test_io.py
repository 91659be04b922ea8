"""File helpers: atomic writes leave nothing half-written; JSON is standard JSON."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from mp_planner.io import REPOSITORY, atomic_path, recorded_path, write_json_atomic


def _strict(text: str):
    def refuse(constant):
        raise ValueError(f"non-standard JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def test_json_has_null_where_python_would_write_nan_or_infinity(tmp_path):
    data = {"a": float("nan"), "b": [1.5, float("inf"), -float("inf")], "c": {"d": (2.0, "x")}}
    path = write_json_atomic(tmp_path / "out.json", data)
    back = _strict(path.read_text())
    assert back == {"a": None, "b": [1.5, None, None], "c": {"d": [2.0, "x"]}}
    # and None reads back as NaN where the code expects floats
    assert np.isnan(np.array([back["a"]], dtype=float)).all()


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "kept.json"
    write_json_atomic(path, {"v": 1})
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert _strict(path.read_text()) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.json"]


def test_the_committed_results_are_standard_json():
    from pathlib import Path

    docs = Path(__file__).parent.parent.parent / "docs"
    paths = sorted(docs.rglob("*.json"))  # docs/ and docs/experiments/
    assert any(p.parent.name == "experiments" for p in paths)
    for path in paths:
        _strict(path.read_text())  # raises on NaN / Infinity


def test_an_episode_record_reads_back_from_its_json_with_its_infinities():
    from dataclasses import asdict

    from mp_planner.io import finite_or_null
    from mp_planner.rollout import EpisodeResult

    values = dict.fromkeys(
        [f for f in EpisodeResult.__dataclass_fields__ if f not in ("failure", "collision_side")],
        1.0,
    )
    values.update(scenario="merge", policy="idm", outcome="success", steps=3, collided_with=-1)
    values.update(min_ttc_s=float("inf"), plan_ms_median=float("nan"))
    record = EpisodeResult(**values)
    back = EpisodeResult(**_strict(json.dumps(finite_or_null(asdict(record)), allow_nan=False)))
    assert back.min_ttc_s == float("inf") and np.isnan(back.plan_ms_median)
    assert back.mean_speed_mps == 1.0 and back.outcome == "success"


def test_recorded_paths_name_no_machine(tmp_path, monkeypatch):
    inside = REPOSITORY / "mp_planner" / "checkpoints" / "multipath.pt"
    monkeypatch.chdir(tmp_path)
    assert recorded_path(inside) == "mp_planner/checkpoints/multipath.pt"
    (tmp_path / "data" / "v1").mkdir(parents=True)
    assert recorded_path("data/v1") == "data/v1"  # relative to the working directory
    # outside both the working directory and the repository: a name and a content hash
    monkeypatch.chdir(REPOSITORY)
    dataset, run = tmp_path / "exp" / "v1", tmp_path / "exp" / "run.pt"
    assert not dataset.resolve().is_relative_to(REPOSITORY)
    dataset.mkdir(parents=True)
    (dataset / "meta.json").write_text('{"horizon": 30}\n')
    run.write_bytes(b"weights")
    meta_digest = hashlib.sha256(b'{"horizon": 30}\n').hexdigest()[:16]
    assert recorded_path(dataset) == f"v1 (sha256 {meta_digest})"
    assert recorded_path(run) == f"run.pt (sha256 {hashlib.sha256(b'weights').hexdigest()[:16]})"
    assert recorded_path(tmp_path / "missing.pt") == "missing.pt"
