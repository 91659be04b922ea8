"""The generated tables of the README and docs/results.md agree with the committed results;
the study's join and rank correlations."""

from __future__ import annotations

import json

import pytest

from mp_planner import report


def test_the_readme_tables_are_what_the_committed_json_gives():
    assert report.main(["--check"]) == 0


def test_a_stale_or_unknown_block_is_found(tmp_path, capsys):
    (tmp_path / "docs").mkdir()
    groups = [
        {
            "policy": "idm",
            "scenario": "merge",
            "summary": {"collision_rate": 0.0, "success_rate": 1.0},
        },
        {
            "policy": "mpc-cv",
            "scenario": "merge",
            "summary": {"collision_rate": 0.1, "success_rate": 0.5},
        },
    ]
    (tmp_path / "docs" / "closed_loop.json").write_text(json.dumps(groups))
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- generated: closed-loop -->\nold\n<!-- end generated -->\nrest\n")
    assert report.main(["--root", str(tmp_path), "--check"]) == 1
    assert "block 'closed-loop' is stale" in capsys.readouterr().out
    assert report.main(["--root", str(tmp_path)]) == 0
    text = readme.read_text()
    assert "| `mpc-cv` | 10 / 50 |" in text and "| `idm` | 0 / 100 |" in text
    assert text.startswith("intro\n") and text.endswith("<!-- end generated -->\nrest\n")
    assert report.main(["--root", str(tmp_path), "--check"]) == 0
    readme.write_text("<!-- generated: nonsense -->\n<!-- end generated -->\n")
    with pytest.raises(ValueError, match="unknown generated block 'nonsense'"):
        report.main(["--root", str(tmp_path), "--check"])


def test_the_closed_loop_doc_blocks_are_drawn_from_the_table(tmp_path):
    (tmp_path / "docs").mkdir()
    summary = {
        "collision_rate": 0.02,
        "collision_rate_ci95": [0.005, 0.07],
        "success_rate": 0.9,
        "success_rate_ci95": [0.83, 0.94],
        "mean_speed_mps": 7.25,
        "fallback_rate": 0.0105,
        "slack_rate": 0.594,
        "chance_violation_rate": 0.045,
        "plan_ms_median": 8.94,
        "plan_ms_p99": 190.2,
        "failures": {"collision-ego-moving": 2, "timeout-in-junction": 8, "off-road": 0},
    }
    groups = [
        {
            "policy": "mpc-cv",
            "scenario": "merge",
            "episodes": 100,
            "summary": summary,
            "provenance": {"commit": "a3cdba3a4f4d"},
        }
    ]
    (tmp_path / "docs" / "closed_loop.json").write_text(json.dumps(groups))
    blocks = report.closed_loop_doc_blocks()
    assert blocks["closed-loop-intervals"](tmp_path).splitlines()[2] == (
        "| `mpc-cv` | 2 [0–7] / 90 [83–94], 7.2 (n = 100) |"
    )
    assert blocks["closed-loop-planner"](tmp_path).splitlines()[2] == (
        "| `mpc-cv` | merge | 1.05 | 59 | 4.5 | 8.9 / 190 | "
        "collision-ego-moving 2, timeout-in-junction 8 | a3cdba3 |"
    )


def test_the_prediction_and_bench_blocks_are_drawn_from_their_json(tmp_path):
    (tmp_path / "docs").mkdir()
    methods = {
        "multipath": {
            "per_scenario": {"merge": {"min_ade_5": 0.5, "ade": 1.25}},
            "training": {"steps": 24000, "batch_size": 16, "train_seconds": 9000.0},
        },
        "cvae": {
            "per_scenario": {"merge": {"min_ade_5": 0.75, "ade": 1.5}},
            "training": {"steps": 4000, "batch_size": 16, "train_seconds": None},
        },
        "linear": {"per_scenario": {"merge": {"min_ade_5": None, "ade": 2.0}}, "training": None},
    }
    (tmp_path / "docs" / "eval_all.json").write_text(json.dumps({"methods": methods}))
    assert report.prediction_block(tmp_path).splitlines() == [
        "| minADE_5 / ADE, m | merge | training |",
        "|---|---|---|",
        "| `multipath` | 0.50 / 1.25 | 24k × 16, 2.5 h |",
        "| `cvae` | 0.75 / 1.50 | 4k × 16 |",  # trained before wall time was recorded
        "| `linear` | 2.00 | – |",
    ]
    piqp = {"plan_ms_median": 5.25, "plan_ms_p99": 9.6, "solve_ms_median": 2.5}
    made_by = {"commit": "0123456789abcdef", "date": "2026-12-24", "cpu": "AMD EPYC"}
    made_by |= {"torch_cpu": "AVX2", "torch_threads": 1, "command": "python -m mp_planner.bench"}
    bench = {
        "provenance": made_by,
        "planner": {"merge": {"PIQP": piqp, "OSQP": {}}},
        "prediction": {
            "10": {"ms_per_scene": 16.5},
            "5": {"ms_per_scene": 12.25},
            "scaling": {},
            "in_range": {
                "agents": 20,
                "radius_m": 50.0,
                "options": {"fp32": {"ms_per_scene": 8.6}},
            },
        },
    }
    (tmp_path / "docs" / "bench.json").write_text(json.dumps(bench))
    lines = report.bench_block(tmp_path).splitlines()
    assert "| plan median / p99 | 5.2 / 10 |" in lines and "| solve median | 2.50 |" in lines
    assert "| MultiPath predict, agents | 5 | 10 |" in lines  # ordered by count, not as text
    assert "| ms a scene | 12.2 | 16.5 |" in lines
    assert lines[-3] == (
        "Closed-loop predict (only the 20 agents within 50 m, one raster, as the MPC policy "
        "calls it): 8.6 ms median."
    )
    assert lines[-1] == (  # one run made every figure, and the block says which
        "Every figure of `docs/bench.json` is of one run: commit 0123456, 2026-12-24, AMD EPYC "
        "(torch AVX2, 1 torch thread in the process; every predict runs on one), "
        "`python -m mp_planner.bench`."
    )
    # what the predictors run (the folded channels-last copy) wins over the plain module, and
    # a second checkpoint timed beside the first gets its own row
    prediction = bench["prediction"]
    prediction["in_range"]["options"]["folded_bn_channels_last"] = {"ms_per_scene": 7.5}
    prediction["compare"] = {
        "checkpoint": "mp_planner/checkpoints/swept.pt",
        "window_cover": "sweep",
        "agents": {"10": {"ms_per_scene": 9.25}},
    }
    (tmp_path / "docs" / "bench.json").write_text(json.dumps(bench))
    lines = report.bench_block(tmp_path).splitlines()
    assert "| ms a scene, `swept.pt` (sweep cover) | – | 9.2 |" in lines
    assert lines[-3].endswith("calls it): 7.5 ms median.")


def _episode(policy: str, scenario: str, seed: int, outcome: str, progress: float) -> dict:
    from dataclasses import asdict

    from mp_planner.rollout.episode import EpisodeResult

    nan = float("nan")
    result = EpisodeResult(
        scenario,
        policy,
        seed,
        outcome,
        50,
        5.0,
        progress,
        3.0,
        0.0,
        5.0,
        1.0,
        0.0,
        0.0,
        0.1,
        0.01,
        1.0,
        1.0,
        2.0,
        1.0,
        2.0,
        nan,
        1.0,
        failure=""
        if outcome == "success"
        else "collision-ego-moving"
        if outcome == "collision"
        else "timeout-slow",
    )
    return asdict(result)


def _methods(*ades: tuple[str, float]) -> dict:
    """``eval_all.json``'s methods: each (name, minADE_5 on merge; half that on highway)."""

    def per(ade: float) -> dict:
        return {"min_ade_5": ade, "ade": 2 * ade, "ll": -ade, "in_2sigma": 0.9, "miss_5": None}

    return {
        name: {"per_scenario": {"merge": per(ade), "highway": per(ade / 2)}} for name, ade in ades
    }


def _four_methods() -> dict:
    return _methods(("multipath", 0.5), ("min-of-k", 0.7), ("cvae", 1.1), ("cv", 2.0))


def _plant_store(root, methods: dict, episodes: int = 6):
    """A results store where predictor i of ``methods`` (ordered by minADE_5, best first)
    collides in i of ``episodes`` episodes and progresses less with every rank."""
    from mp_planner.rollout.episode import EpisodeResult
    from mp_planner.rollout.store import EpisodeKey, ResultStore

    store = ResultStore(root)
    ranked = sorted(methods, key=lambda m: methods[m]["per_scenario"]["merge"]["min_ade_5"])
    for rank, method in enumerate(ranked):
        for scenario in ("merge", "highway"):
            for seed in range(episodes):
                outcome = "collision" if seed < rank else "success"
                result = _episode(f"mpc-{method}", scenario, seed, outcome, 300 - 10 * rank)
                key = EpisodeKey(f"mpc-{method}", None, scenario, seed, {}, None, "src-x")
                store.put(key, EpisodeResult(**result))
    store.put(
        EpisodeKey("idm", None, "merge", 0, {}, None, "src-x"),
        EpisodeResult(**_episode("idm", "merge", 0, "success", 300)),
    )
    return store


def test_the_study_joins_the_store_with_the_open_loop_metrics_and_ranks_them(tmp_path, capsys):
    from mp_planner import study

    methods = _methods(
        ("multipath", 0.5), ("min-of-k", 0.7), ("cvae", 1.1), ("regression", 1.5), ("cv", 2.0)
    )
    store = _plant_store(tmp_path / "store", methods)
    (tmp_path / "docs").mkdir()
    evaluation = tmp_path / "docs" / "eval_all.json"
    evaluation.write_text(json.dumps({"methods": methods}))
    (tmp_path / "docs" / "results.md").write_text(
        "# Results\n<!-- generated: results-correlation -->\n<!-- end generated -->\n"
        "<!-- generated: results-closed-loop -->\n<!-- end generated -->\n"
        "<!-- generated: results-correlation-scenarios -->\n<!-- end generated -->\n"
        "<!-- generated: results-summary -->\n<!-- end generated -->\nfinding\n"
    )
    assert report.main(["--root", str(tmp_path), "--results", str(store.root)]) == 0
    summary = json.loads((tmp_path / "docs" / "results.json").read_text())
    assert len(summary["groups"]) == 5 * 2 + 1 and len(summary["join"]) == 5 * 2  # idm: no join
    corr = summary["correlations"]
    # collisions rise and progress falls with minADE_5 in both scenarios, in ranks exactly
    assert corr["min_ade_5"]["collision_rate"]["rho"] == pytest.approx(1.0)
    assert corr["min_ade_5"]["progress_m"]["rho"] == pytest.approx(-1.0)
    assert corr["ll"]["success_rate"]["rho"] == pytest.approx(1.0)
    assert corr["min_ade_5"]["collision_rate"]["lo"] == pytest.approx(1.0)
    assert corr["in_2sigma"]["collision_rate"]["rho"] is None  # constant coverage: no ranks
    assert corr["miss_5"]["collision_rate"]["rho"] is None  # nobody has it
    assert corr["min_ade_5"]["collision_rate"]["per_scenario"] == {
        "highway": pytest.approx(1.0),
        "merge": pytest.approx(1.0),
    }
    assert corr["miss_5"]["collision_rate"]["per_scenario"] == {}
    for png in ("results_tradeoff.png", "results_correlation.png"):
        assert (tmp_path / "docs" / png).read_bytes()[:4] == b"\x89PNG"
    text = (tmp_path / "docs" / "results.md").read_text()
    assert "| min_ade_5 | +1.00 [+1.00, +1.00] |" in text and text.endswith("finding\n")
    assert "| `mpc-cv` | 67 [30–90] / 33 [10–70] (n = 6) |" in text
    assert "| ρ | highway | merge |" in text
    assert "| `min_ade_5 → collision_rate` | +1.00 | +1.00 |" in text
    assert "| `miss_5 → success_rate` | – | – |" in text
    # the summary: the best predictor first; multipath collides in none of its 6 episodes
    summary = "| predictor | highway | merge |\n|---|---|---|\n| `multipath` | 0 / 100 · 0.25 |"
    assert summary in text
    assert "| `cv` | 67 / 33 · 1.00 | 67 / 33 · 2.00 |" in text
    assert report.main(["--root", str(tmp_path), "--check"]) == 0
    assert study.predictor_of("mpc-multipath-map") == "multipath-map"
    # a checkpoint's rows join evaluate's name for that file, not the shipped network's
    assert study.predictor_of("mpc-regression@runs/r.pt") == "regression (r)"
    assert study.predictor_of("mpc-cv+compact_rows=false") == "cv"
    assert study.predictor_of("mpc-multipath+horizon=20@m.pt") == "multipath (m)"
    assert study.predictor_of("mpc-multipath@ckpt/multipath_v1.pt") == "multipath (multipath_v1)"
    assert study.predictor_of("mpc-multipath@mp_planner/checkpoints/multipath.pt") == "multipath"
    assert study.predictor_of("mpc-oracle") is None and study.predictor_of("idm") is None


def test_the_planning_aware_metrics_come_from_the_conflicts_and_the_planners_own_sigma():
    from mp_planner import study

    divergence = {
        "merge": {
            "count": 3,
            "distance_mean": [0.1, 0.5, 1.5],
            "lag_mean": [0, 0, 0.7],
            "held_back": [0, 0, 0.4],
            "pushed_on": [0, 0, 0.1],
            "contact": 0.05,
        }
    }
    methods = {
        "multipath": {
            "per_scenario": {"merge": {"ade": 2.0, "min_ade_5": 1.0, "ll": -3.0}},
            "conflicts": {"merge": {"pooled": {"brier": 0.02, "auc": 0.97}}},
            "plan_divergence": {"merge": {"count": 3, "distance_mean": [9, 9, 9], "lag_mean": [9]}},
        },
        "multipath (raw Σ)": {"plan_divergence": divergence},  # what the planner is given
        "cv": {"per_scenario": {"merge": {"ade": 3.0}}},  # evaluated before these metrics
    }
    got = study.open_loop_metrics(methods, "multipath", "merge")
    assert got["conflict_brier"] == 0.02 and got["conflict_auc"] == 0.97
    assert got["plan_distance_3s"] == 1.5 and got["plan_lag_3s"] == 0.7
    assert got["plan_held_back_3s"] == 0.4 and got["plan_pushed_on_3s"] == 0.1
    assert got["plan_contact"] == 0.05
    assert got["min_ade_5"] == 1.0 and got["in_2sigma"] is None
    old = study.open_loop_metrics(methods, "cv", "merge")
    assert old["min_ade_5"] == 3.0 and all(old[m] is None for m in study.PLANNING_METRICS)
    mapped = study.open_loop_metrics(methods, "multipath-map", "merge")
    assert mapped["ade"] == 2.0 and all(mapped[m] is None for m in study.PLANNING_METRICS)
    assert set(study.open_loop_metrics(methods, "cvae", "merge").values()) == {None}


def test_the_join_ranks_predictors_on_the_default_planner_only():
    from mp_planner import study

    summary = {o: 0.1 for o in study.CLOSED_LOOP_OUTCOMES}
    groups = [
        {"policy": p, "scenario": "merge", "episodes": 3, "summary": summary}
        for p in ("mpc-multipath", "mpc-multipath+decide=false", "mpc-none", "idm")
    ]
    rows = study.join(groups, {"multipath": {"per_scenario": {"merge": {"ade": 1.0}}}})
    assert [r["policy"] for r in rows] == ["mpc-multipath"]


def test_the_discriminating_mean_is_over_the_scenarios_named_alone():
    """Minade ranks collisions exactly at the intersection and against them on the highway:
    the mean over every scenario is 0, over the intersection alone +1 (its interval too)."""
    from mp_planner import study

    rows = []
    for scenario, sign in (("intersection", 1.0), ("highway", -1.0)):
        for i in range(6):
            row = {m: None for m in study.OPEN_LOOP_METRICS}
            row |= {o: 0.5 for o in study.CLOSED_LOOP_OUTCOMES}
            row |= {"scenario": scenario, "predictor": f"p{i}", "min_ade_5": float(i)}
            rows.append(row | {"collision_rate": sign * i / 10})
    every = study.rank_correlations(rows, boot=200)["min_ade_5"]["collision_rate"]
    named = study.rank_correlations(rows, boot=200, scenarios=("intersection", "roundabout"))
    named = named["min_ade_5"]["collision_rate"]
    assert every["rho"] == pytest.approx(0.0) and every["scenarios"] == ["highway", "intersection"]
    assert named["rho"] == pytest.approx(1.0) and named["scenarios"] == ["intersection"]
    assert named["lo"] == pytest.approx(1.0) and named["per_scenario"] == {"intersection": 1.0}


def test_spearman_is_scipys_and_a_store_with_one_episode_twice_is_refused(tmp_path):
    import numpy as np
    from scipy.stats import spearmanr

    from mp_planner import study

    rng = np.random.default_rng(0)
    x, y = rng.normal(size=9), rng.normal(size=9)
    y[:3] = y[3]  # ties
    rho = study._spearman_rows(np.stack([x, x]), np.stack([y, np.ones(9)]))
    assert rho[0] == pytest.approx(spearmanr(x, y).statistic) and np.isnan(rho[1])
    records = [
        {
            "key": {
                "policy": "idm",
                "scenario": "merge",
                "seed": 0,
                "code": code,
                "env_config": {},
            },
            "result": _episode("idm", "merge", 0, "success", 1.0),
            "provenance": {},
        }
        for code in ("src-a", "src-b")
    ]
    with pytest.raises(ValueError, match="seed 0 twice"):
        study.summarize_store(records)


def test_a_study_run_in_pieces_adds_up_to_the_study_of_one_store(tmp_path, capsys):
    from mp_planner.rollout.episode import EpisodeResult
    from mp_planner.rollout.store import EpisodeKey, ResultStore

    methods = _four_methods()
    whole = _plant_store(tmp_path / "whole", methods)
    pieces = [ResultStore(tmp_path / "piece0"), ResultStore(tmp_path / "piece1")]
    for record in whole.records():  # two policies a piece, idm in the second
        piece = pieces[record["key"]["policy"] in ("mpc-cvae", "mpc-cv", "idm")]
        piece.put(EpisodeKey(**record["key"]), EpisodeResult(**record["result"]))
    summaries = {}
    for name, runs in (("whole", [["whole"]]), ("pieces", [["piece0"], ["piece1", "--add"]])):
        root = tmp_path / name / "root"
        (root / "docs").mkdir(parents=True)
        (root / "docs" / "eval_all.json").write_text(json.dumps({"methods": methods}))
        for store, *flags in runs:
            assert (
                report.main(["--root", str(root), "--results", str(tmp_path / store), *flags]) == 0
            )
        summaries[name] = json.loads((root / "docs" / "results.json").read_text())
    assert len(summaries["pieces"]["groups"]) == 4 * 2 + 1
    for part in ("groups", "join", "correlations", "discriminating"):
        assert summaries["pieces"][part] == summaries["whole"][part]
    with pytest.raises(SystemExit):  # --add without a store to add
        report.main(["--root", str(tmp_path / "whole" / "root"), "--add"])
    assert "give --results DIR" in capsys.readouterr().err
    empty = tmp_path / "empty" / "docs"
    empty.mkdir(parents=True)
    (empty / "eval_all.json").write_text(json.dumps({"methods": methods}))
    with pytest.raises(SystemExit):  # nothing committed yet to add to
        report.main(["--root", str(empty.parent), "--results", str(tmp_path / "piece1"), "--add"])
    assert "results.json to add the store to" in capsys.readouterr().err


def test_a_study_carries_a_rollout_jsons_groups_as_the_store_would_give_them(tmp_path, capsys):
    """The closed-loop table's runs (a rollout JSON) and a store of the other rows add up to
    the study of one store; only ``code`` differs (the JSON's commit, not a source digest)."""
    from mp_planner.rollout.episode import EpisodeResult
    from mp_planner.rollout.store import EpisodeKey, ResultStore
    from mp_planner.rollout.summary import groups_of

    methods = _four_methods()
    whole = _plant_store(tmp_path / "whole", methods)
    rest, table = ResultStore(tmp_path / "rest"), []
    for record in whole.records():
        if record["key"]["policy"] in ("mpc-cv", "mpc-multipath"):
            table.append(EpisodeResult(**record["result"]))
        else:
            rest.put(EpisodeKey(**record["key"]), EpisodeResult(**record["result"]))
    table = groups_of(["merge", "highway"], ["mpc-cv", "mpc-multipath"], 0, table, [], False)
    for group in table:
        group["provenance"]["commit"] = "5ff1bf64780bf411191a60d3600b967b03809a8b"
    (tmp_path / "table.json").write_text(json.dumps(table))
    summaries = {}
    for name, flags in (("whole", ["--results", "whole"]),
                        ("carried", ["--results", "rest", "--carry", "table.json"])):  # fmt: skip
        root = tmp_path / name / "root"
        (root / "docs").mkdir(parents=True)
        (root / "docs" / "eval_all.json").write_text(json.dumps({"methods": methods}))
        args = [str(tmp_path / f) if not f.startswith("--") else f for f in flags]
        assert report.main(["--root", str(root), *args]) == 0
        summaries[name] = json.loads((root / "docs" / "results.json").read_text())
    carried = {(g["policy"], g["scenario"]): g for g in summaries["carried"]["groups"]}
    assert carried[("mpc-cv", "merge")]["code"] == ["commit-5ff1bf64780b"]
    assert carried[("mpc-cv", "merge")]["seeds"] == [0, 5]
    for part in ("join", "correlations", "discriminating"):
        assert summaries["carried"][part] == summaries["whole"][part]
    for group, want in zip(
        summaries["carried"]["groups"], summaries["whole"]["groups"], strict=True
    ):
        assert {**group, "code": None, "provenance": None} == {
            **want,
            "code": None,
            "provenance": None,
        }
    table[0]["interrupted"] = True  # a run that stopped is no group of a study
    (tmp_path / "table.json").write_text(json.dumps(table))
    with pytest.raises(SystemExit):
        report.main(["--root", str(tmp_path / "carried" / "root"), "--results",
                     str(tmp_path / "rest"), "--carry", str(tmp_path / "table.json")])  # fmt: skip
    assert "not a whole run" in capsys.readouterr().err
    # the carried files alone are a study too: the table's groups, nothing else
    alone = tmp_path / "alone"
    (alone / "docs").mkdir(parents=True)
    (alone / "docs" / "eval_all.json").write_text(json.dumps({"methods": methods}))
    table[0]["interrupted"] = False
    (tmp_path / "table.json").write_text(json.dumps(table))
    assert report.main(["--root", str(alone), "--carry", str(tmp_path / "table.json")]) == 0
    groups = json.loads((alone / "docs" / "results.json").read_text())["groups"]
    assert sorted((g["policy"], g["scenario"]) for g in groups) == sorted(
        (p, s) for p in ("mpc-cv", "mpc-multipath") for s in ("merge", "highway")
    )


def test_the_summary_names_two_policies_of_one_predictor_by_policy():
    from mp_planner import study

    def row(policy, predictor, collision, min_ade):
        return {
            "policy": policy,
            "predictor": predictor,
            "scenario": "merge",
            "collision_rate": collision,
            "success_rate": None,  # not summarized: the cell says so, it does not fail
            "min_ade_5": min_ade,
            "ade": 2 * min_ade,
        }

    rows = [
        row("mpc-multipath", "multipath", 0.1, 0.5),
        row("mpc-multipath@runs/b.pt", "multipath", 0.2, 0.5),
        row("mpc-cv", "cv", 0.3, 2.0),
    ]
    text = study.summary_markdown(rows)
    assert "| `mpc-multipath` | 10 / – · 0.50 |" in text
    assert "| `mpc-multipath@runs/b.pt` | 20 / – · 0.50 |" in text
    assert text.splitlines()[-1] == "| `cv` | 30 / – · 2.00 |"  # the worst displacement last


def test_the_benchmarks_block_shows_one_run_and_says_what_it_skipped(tmp_path):
    (tmp_path / "docs").mkdir()
    made_by = {"commit": "89abcdef01234567", "date": "2026-12-24", "cpu": "AMD EPYC"}
    made_by |= {"torch_cpu": "AVX2", "torch_threads": 1, "command": "python -m mp_planner.bench"}
    step = {"policy_ms": 15.8, "predict_ms_median": 8.5, "plan_ms_median": 6.7, "ratio": 0.97}
    step |= {"solve_ms_median": 2.09, "solve_ms_p99": 14.1, "highway_env_ms": 16.4}
    piqp = {"plan_ms_median": 7.2, "plan_ms_p99": 18.2, "solve_ms_median": 2.12}
    piqp |= {"solve_ms_p99": 8.1, "failed_steps": 0, "agents_max": 3}
    decided = {"occupancy_ms_median": 3.1, "search_ms_median": 4.2, "plan_over_tree": 1.6}
    tree = piqp | {"plan_over_tree": 1.0, "position_gap_m_p99": 12.5}
    bench = {
        "provenance": made_by,
        "policy": {"highway": step},
        "env": {"highway": {"driving_env_ms": 18.5, "highway_env_ms": 17.5}},
        "planner": {"highway": {"PIQP": piqp}},
        "deciding": {"highway": {"deciding, PIQP": piqp | decided, "tree (+decide=false)": tree}},
        "prediction": {"20": {"ms_per_scene": 51.4, "windows": 6.5}},
        "rollouts": {"skipped": "Ray: not installed"},
        "training": {"skipped": "training from data needs --data DIR"},
    }
    (tmp_path / "docs" / "bench.json").write_text(json.dumps(bench))
    lines = report.benchmarks_block(tmp_path).splitlines()
    assert lines[0].startswith("Every figure of `docs/bench.json` is of one run: commit 89abcde")
    assert "| highway | 15.8 | 8.5 | 6.7 | 2.09 / 14.1 | 16.4 | 0.97 | 18.5 / 17.5 |" in lines
    assert "| highway | PIQP | 7.2 / 18.2 | 2.12 / 8.1 | 0 | – | 3 |" in lines
    assert "| highway | deciding, PIQP | 7.2 / 18.2 | 3.1 / 4.2 | 2.12 | 1.60 | – |" in lines
    assert "| highway | tree (+decide=false) | 7.2 / 18.2 | – | 2.12 | 1.00 | 12.500 |" in lines
    assert "| ms a scene / windows | 51.4 / 6.5 |" in lines
    assert "| rollouts | skipped: Ray: not installed |" in lines
    assert any(line.endswith("skipped: training from data needs --data DIR |") for line in lines)
