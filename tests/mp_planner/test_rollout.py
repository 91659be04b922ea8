from __future__ import annotations

import json
import os

import pytest

from mp_planner import rollout

SUMMARY_KEYS = {
    "collision_rate",
    "offroad_rate",
    "success_rate",
    "mean_speed_mps",
    "progress_m",
    "min_ttc_s",
    "ttc_below_0_95_frac",
    "min_distance_m",
    "jerk_rms",
    "comfort_violation_frac",
    "fallback_rate",
    "slack_rate",
    "plan_ms_median",
    "plan_ms_p99",
    "predict_ms_median",
}


def test_rollout_cli_writes_results(tmp_path, capsys):
    out = tmp_path / "r.json"
    argv = ["--scenario", "merge", "--episodes", "2", "--json", str(out), "--no-progress"]
    assert rollout.main(argv) == 0
    groups = json.loads(out.read_text())
    assert isinstance(groups, list) and len(groups) == 1  # one shape, however many groups
    data = groups[0]
    assert {"scenario", "policy", "episodes", "seed", "summary", "per_episode"} <= set(data)
    assert [e["seed"] for e in data["per_episode"]] == [10000, 10001]
    summary = data["summary"]
    assert set(summary) >= SUMMARY_KEYS
    assert sum(
        summary[k] for k in ("collision_rate", "offroad_rate", "success_rate", "timeout_rate")
    ) == pytest.approx(1.0)
    lo, hi = summary["success_rate_ci95"]
    assert lo <= summary["success_rate"] <= hi
    assert summary["progress_m"] > 250.0  # merge: from x = 30 m past the ramp's end at 310 m
    assert "merge" in capsys.readouterr().out


def test_rollout_compare_runs_policies_on_the_same_seeds(tmp_path):
    out = tmp_path / "c.json"
    argv = [
        "--scenario",
        "merge",
        "--compare",
        "idm,stand-still",
        "--episodes",
        "1",
        "--duration",
        "2",
        "--json",
        str(out),
        "--no-progress",
    ]
    assert rollout.main(argv) == 0
    groups = json.loads(out.read_text())
    assert [g["policy"] for g in groups] == ["idm", "stand-still"]
    assert groups[0]["per_episode"][0]["seed"] == groups[1]["per_episode"][0]["seed"]
    for g in groups:
        assert set(g["summary"]) >= SUMMARY_KEYS


def test_default_policy_is_multipath_and_compares_with_cv_on_the_same_seeds(tmp_path):
    out = tmp_path / "mp.json"
    argv = ["--scenario", "roundabout", "--episodes", "2", "--duration", "2", "--no-progress"]
    assert rollout.build_parser().parse_args([]).policy == ["mpc-multipath"]
    assert rollout.main([*argv, "--compare", "mpc-multipath,mpc-cv", "--json", str(out)]) == 0
    groups = json.loads(out.read_text())
    assert [g["policy"] for g in groups] == ["mpc-multipath", "mpc-cv"]
    for g in groups:
        assert [e["seed"] for e in g["per_episode"]] == [10000, 10001]
        assert g["summary"]["predict_ms_median"] > 0


def test_rollout_drives_with_a_checkpoint_given_by_path(tmp_path):
    from tests.policies.test_mpc_network import _checkpoint

    path = _checkpoint(tmp_path / "reg.pt", "regression", 1)
    out = tmp_path / "ck.json"
    argv = ["--scenario", "merge", "--policy", "mpc-cv", "--checkpoint", str(path)]
    argv += ["--episodes", "1", "--duration", "1", "--json", str(out), "--no-progress"]
    assert rollout.main(argv) == 0
    assert [g["policy"] for g in json.loads(out.read_text())] == [
        "mpc-cv",
        f"mpc-regression@{path}",
    ]


def test_rollout_gif(tmp_path):
    gif = tmp_path / "ep.gif"
    argv = [
        "--scenario",
        "merge",
        "--policy",
        "mpc-cv",
        "--episodes",
        "1",
        "--duration",
        "1",
        "--gif",
        str(gif),
        "--no-progress",
    ]
    assert rollout.main(argv) == 0
    assert gif.stat().st_size > 0


def test_list_policies(capsys):
    assert rollout.main(["--list-policies"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("idm ") for line in lines)
    # every description starts in one column, past the longest name (none runs into it)
    starts = {len(line) - len(line.split(maxsplit=1)[1]) for line in lines}
    assert len(starts) == 1


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scenario", "moon"], "unknown scenario 'moon'"),
        (["--episodes", "-3"], "must be >= 1"),
        (["--env-config", "{bad"], "not valid JSON"),
        (["--scenario", "merge", "--env-config", '{"lanes": 3}'], "lanes"),
        (["--policy", "autopilot"], "autopilot"),
        (["--policy", "mpc-regression@/no/such.pt"], "no checkpoint file '/no/such.pt'"),
        (["--checkpoint", "/no/such.pt"], "no checkpoint at /no/such.pt"),
        (["--policy", "mpc-cv+moon=1"], "option 'moon=1' in policy 'mpc-cv+moon=1'"),
    ],
)
def test_rollout_cli_bad_input_exits_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        rollout.main([*argv, "--no-progress"])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


FAULT = """
import os

if os.environ.get("MP_PLANNER_TEST_FAIL_SEED"):
    from mp_planner.rollout import runner

    real = runner.run_episode

    def fails_on_seed_2(env, policy, seed, *args, **kwargs):
        # read at each call: a rerun that unsets it must run clean, also in a pool forked
        # from this (already planted) process
        if seed == int(os.environ.get("MP_PLANNER_TEST_FAIL_SEED", -1)):
            fault = os.environ.get("MP_PLANNER_TEST_FAULT")
            if fault.startswith("kill"):  # SIGKILL this worker while it holds the episode
                import signal
                import threading

                once = os.environ.get("MP_PLANNER_TEST_KILL_ONCE")
                kill = lambda: os.kill(os.getpid(), signal.SIGKILL)  # noqa: E731
                if once is not None and not os.path.exists(once):
                    open(once, "w").close()
                    # at once, not on a timer: a 2 s idm episode can end within the timer's
                    # delay, and the kill then lands after the result (no broken pool) or
                    # while the pool shuts down, which hung the suite
                    kill()
                elif once is None:  # every time: on a timer, so that the episode beside it
                    threading.Timer(0.2, kill).start()  # can finish first
            else:
                raise {"interrupt": KeyboardInterrupt}.get(fault, RuntimeError)("injected fault")
        return real(env, policy, seed, *args, **kwargs)

    runner.run_episode = fails_on_seed_2
"""


def _plant_fault(monkeypatch, tmp_path, fault: str = "error") -> None:
    """Seed 2 raises, in this process and in spawned workers (a ``sitecustomize`` module on
    their PYTHONPATH plants it at start-up)."""
    (tmp_path / "sitecustomize.py").write_text(FAULT)
    monkeypatch.setenv("PYTHONPATH", f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    monkeypatch.setenv("MP_PLANNER_TEST_FAIL_SEED", "2")
    monkeypatch.setenv("MP_PLANNER_TEST_FAULT", fault)
    # restored afterwards
    monkeypatch.setattr(rollout.runner, "run_episode", rollout.runner.run_episode)
    exec(FAULT, {})  # the same fault in this process, for the serial path


@pytest.mark.parametrize("workers", [1, 2])
def test_an_episode_that_raises_is_reported_with_its_seed_and_the_others_finish(
    workers, monkeypatch, tmp_path, capsys
):
    """Seed 2 raises: in this process (1 worker), or inside a spawned worker process."""
    _plant_fault(monkeypatch, tmp_path)
    out = tmp_path / "r.json"
    argv = ["--scenario", "merge", "--policy", "idm", "--episodes", "4", "--seed", "0"]
    argv += ["--duration", "1", "--workers", str(workers), "--json", str(out), "--no-progress"]
    assert rollout.main(argv) == 1
    err = capsys.readouterr().err
    assert "merge idm seed 2: RuntimeError: injected fault" in err
    assert "fails_on_seed_2" in err  # the worker's traceback comes back
    (report,) = json.loads(out.read_text())
    assert [e["seed"] for e in report["per_episode"]] == [0, 1, 3]
    assert [f["seed"] for f in report["failed"]] == [2] and report["summary"]["episodes"] == 3
    failures = []
    finished = rollout.rollout(
        ["merge"], ["idm"], 4, 0, {"duration": 1.0}, workers, False, failures
    )
    assert [r.seed for r in finished] == [0, 1, 3] and [f.seed for f in failures] == [2]
    with pytest.raises(rollout.RolloutError, match="merge idm seed 2: RuntimeError"):
        rollout.rollout(["merge"], ["idm"], 4, 0, {"duration": 1.0}, workers, progress=False)


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_keeps_and_writes_the_finished_episodes(workers, monkeypatch, tmp_path, capsys):
    """A KeyboardInterrupt in episode seed 2 (what Ctrl-C raises there): serially the run
    stops with seeds 0 and 1 finished; with workers, the episodes in other processes go on."""
    _plant_fault(monkeypatch, tmp_path, "interrupt")
    out = tmp_path / "r.json"
    argv = ["--scenario", "merge", "--policy", "idm", "--episodes", "4", "--seed", "0"]
    argv += ["--duration", "1", "--workers", str(workers), "--json", str(out), "--no-progress"]
    assert rollout.main(argv) == 130
    assert "interrupted:" in capsys.readouterr().err
    (report,) = json.loads(out.read_text())
    seeds = [e["seed"] for e in report["per_episode"]]
    assert report["interrupted"] is True and report["failed"] == [] and 2 not in seeds
    assert seeds == ([0, 1] if workers == 1 else [0, 1, 3])


_TIMING = {
    "wall_s",
    "policy_ms_median",
    "policy_ms_p99",
    "plan_ms_median",
    "plan_ms_p99",
    "predict_ms_median",
}


def _records(results) -> list[dict]:
    from dataclasses import asdict

    return [{k: v for k, v in asdict(r).items() if k not in _TIMING} for r in results]


def _two_multipath_episodes(duration: float) -> dict:
    """rollout() arguments: two intersection episodes of mpc-multipath (seeds 20011, 20012)."""
    return dict(
        scenarios=["intersection"],
        policy_names=["mpc-multipath"],
        episodes=2,
        seed=20011,
        env_kwargs={"duration": duration},
        progress=False,
    )


def test_a_seeded_episode_is_the_same_with_one_or_two_workers_and_any_thread_count():
    import torch

    tasks = _two_multipath_episodes(6.0)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        two_threads = rollout.rollout(**tasks, workers=1)
        torch.set_num_threads(1)
        one_thread = rollout.rollout(**tasks, workers=1)
    finally:
        torch.set_num_threads(threads)
    in_workers = rollout.rollout(**tasks, workers=2)  # one torch thread each
    assert _records(two_threads) == _records(one_thread) == _records(in_workers)


def test_every_failed_episode_has_a_failure_class_and_the_json_its_provenance(tmp_path):
    out = tmp_path / "r.json"
    code = rollout.main(
        [
            "--scenario",
            "merge",
            "--policy",
            "stand-still",
            "--episodes",
            "1",
            "--duration",
            "3",
            "--json",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    (group,) = json.loads(out.read_text())
    episode = group["per_episode"][0]
    assert episode["outcome"] == "timeout" and episode["failure"].startswith("timeout-")
    assert group["summary"]["failures"][episode["failure"]] == 1
    made_by = group["provenance"]
    assert made_by["highway-env"] and made_by["torch"] and made_by["piqp"]
    assert isinstance(made_by["torch_cpu"], str) and made_by["torch_cpu"]  # "AVX2", ...
    assert isinstance(made_by["cpu"], str) and made_by["cpu"]  # "AMD EPYC", ...
    assert made_by["commit"] is None or len(made_by["commit"]) == 40


def _store_argv(store, episodes: int = 4, workers: int = 2) -> list[str]:
    argv = ["--scenario", "merge", "--policy", "idm", "--episodes", str(episodes), "--seed", "0"]
    return [*argv, "--duration", "2", "--workers", str(workers), "--results", str(store)]


def test_a_rerun_with_results_runs_only_the_missing_episodes(tmp_path, capsys):
    """In this process; the pool path writes through the same ``record`` (the kill tests)."""
    workers = 1
    store = tmp_path / "store"
    assert rollout.main([*_store_argv(store, 2, workers), "--no-progress"]) == 0
    first = {p.name: p.stat().st_mtime_ns for p in (store / "episodes").iterdir()}
    assert len(first) == 2
    out = tmp_path / "r.json"
    assert rollout.main([*_store_argv(store, 3, workers), "--json", str(out)]) == 0
    assert "2 of 3 episodes already stored; running the other 1" in capsys.readouterr().out
    now = {p.name: p.stat().st_mtime_ns for p in (store / "episodes").iterdir()}
    assert len(now) == 3 and all(now[name] == t for name, t in first.items())  # not rewritten
    (group,) = json.loads(out.read_text())
    assert [e["seed"] for e in group["per_episode"]] == [0, 1, 2]  # stored ones in the table
    stored = {r["result"]["seed"]: r for r in rollout.ResultStore(store).records()}
    assert sorted(stored) == [0, 1, 2] and stored[2]["provenance"]["highway-env"]
    assert stored[2]["key"]["duration"] == 2.0 and stored[2]["key"]["policy"] == "idm"


def test_an_episode_key_differs_in_every_field_and_a_tampered_record_is_refused(tmp_path):
    from dataclasses import replace

    from mp_planner.rollout.store import EpisodeKey, ResultStore

    key = EpisodeKey("idm", None, "merge", 3, {"vehicles_count": 5}, 2.0, "abc")
    changes = dict(
        policy="mpc-cv",
        checkpoint_sha256="0" * 64,
        scenario="highway",
        seed=4,
        env_config={"vehicles_count": 6},
        duration=3.0,
        code="abd",
    )
    digests = {replace(key, **{name: value}).digest for name, value in changes.items()}
    assert len(digests | {key.digest}) == len(changes) + 1
    assert EpisodeKey("idm", None, "merge", 3, {"vehicles_count": 5}, 2.0, "abc").digest == (
        key.digest
    )
    (result,) = rollout.rollout(["merge"], ["idm"], 1, 3, {"duration": 1.0}, progress=False)
    store = ResultStore(tmp_path / "s")
    with pytest.raises(ValueError, match="does not match its key"):
        store.put(replace(key, seed=4), result)
    path = store.put(key, result)
    assert _records([store.get(key)]) == _records([result])  # NaN timings aside
    record = json.loads(path.read_text())
    record["key"]["seed"] = 5
    path.write_text(json.dumps(record))
    with pytest.raises(ValueError, match="holds another episode"):
        store.get(key)
    path.write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        store.get(key)


def test_a_checkpoint_policy_is_keyed_by_the_checkpoint_bytes(tmp_path):
    from mp_planner.rollout.store import ResultStore, checkpoint_sha256, file_sha256
    from tests.policies.test_mpc_network import _checkpoint

    path = _checkpoint(tmp_path / "reg.pt", "regression", 1)
    spec = f"mpc-regression@{path}"
    assert checkpoint_sha256(spec) == file_sha256(path) and checkpoint_sha256("idm") is None
    keys = ResultStore(tmp_path / "s").keys([("merge", spec, 0)])
    before = keys[("merge", spec, 0)]
    path.write_bytes(path.read_bytes() + b"\0")
    after = ResultStore(tmp_path / "s").keys([("merge", spec, 0)])[("merge", spec, 0)]
    assert before.checkpoint_sha256 != after.checkpoint_sha256 and before.digest != after.digest


def test_a_worker_killed_mid_episode_costs_no_other_episode(monkeypatch, tmp_path, capsys):
    """SIGKILL of the worker running seed 2 (once): the pool breaks, the episodes not
    finished run again on a fresh pool, and every episode ends in the store."""
    _plant_fault(monkeypatch, tmp_path, "kill")
    monkeypatch.setenv("MP_PLANNER_TEST_KILL_ONCE", str(tmp_path / "killed-once"))
    store = tmp_path / "store"
    assert rollout.main([*_store_argv(store), "--no-progress"]) == 0
    assert (tmp_path / "killed-once").exists()  # the worker was killed
    assert "a worker process died" in capsys.readouterr().out
    seeds = sorted(r["result"]["seed"] for r in rollout.ResultStore(store).records())
    assert seeds == [0, 1, 2, 3]


@pytest.mark.slow  # 85 s under xdist (three pools of two workers); the single kill is default
def test_an_episode_that_kills_its_worker_every_time_fails_alone_and_a_rerun_completes(
    monkeypatch, tmp_path, capsys
):
    _plant_fault(monkeypatch, tmp_path, "kill")
    store = tmp_path / "store"
    out = tmp_path / "r.json"
    assert rollout.main([*_store_argv(store), "--json", str(out), "--no-progress"]) == 1
    assert "seed 2: BrokenProcessPool: its worker process died in two pools" in (
        capsys.readouterr().err
    )
    (group,) = json.loads(out.read_text())
    finished = [e["seed"] for e in group["per_episode"]]
    failed = [f["seed"] for f in group["failed"]]
    assert 2 in failed and sorted(finished + failed) == [0, 1, 2, 3]
    assert len(finished) >= 2  # at most the one episode beside it fails with it
    monkeypatch.delenv("MP_PLANNER_TEST_FAIL_SEED")  # workers read it when they start
    assert rollout.main([*_store_argv(store), "--no-progress"]) == 0
    assert f"{len(finished)} of 4 episodes already stored" in capsys.readouterr().out
    assert len(rollout.ResultStore(store)) == 4


def test_ray_tasks_give_the_same_episodes_as_local_workers(ray_cluster, tmp_path):
    tasks = _two_multipath_episodes(2.0)
    local = rollout.rollout(**tasks, workers=2)
    store = rollout.ResultStore(tmp_path / "store")
    on_ray = rollout.rollout(**tasks, ray_address=ray_cluster, store=store)
    assert _records(on_ray) == _records(local) and len(store) == 2


def test_planner_options_key_their_own_stored_episodes_under_the_canonical_spec(tmp_path):
    store = tmp_path / "store"
    argv = ["--scenario", "merge", "--episodes", "1", "--duration", "1", "--no-progress"]
    for policy in ("mpc-none", "mpc-none+max_rows=5+compact_rows=0"):
        assert rollout.main([*argv, "--policy", policy, "--results", str(store)]) == 0
    policies = sorted(r["key"]["policy"] for r in rollout.ResultStore(store).records())
    assert policies == ["mpc-none", "mpc-none+compact_rows=false+max_rows=5"]


def test_a_library_caller_gets_the_canonical_spec_however_it_orders_the_options(tmp_path):
    store = rollout.ResultStore(tmp_path / "store")
    for spec in (
        "mpc-none+max_rows=5+compact_rows=0",
        "mpc-none+compact_rows=false+max_rows=5",
    ):
        (result,) = rollout.rollout(
            ["merge"], [spec], 1, 0, {"duration": 1.0}, progress=False, store=store
        )
        assert result.policy == "mpc-none+compact_rows=false+max_rows=5"
    assert len(store) == 1  # the second ordering found the first one's episode


def test_a_library_caller_with_a_bad_spec_is_told_before_anything_runs():
    with pytest.raises(ValueError, match="max_rows"):
        rollout.rollout(["merge"], ["mpc-none+max_rows=x"], 1, 0, progress=False)


def test_a_trace_records_every_policy_step_and_constant_velocity_modes_in_closed_form():
    import numpy as np

    import envs
    from policies import make_policy

    env, policy = envs.make("merge", duration=1.0), make_policy("mpc-cv")
    trace: list = []
    result = rollout.run_episode(env, policy, 3, trace=trace)
    env.close()
    assert [s.step for s in trace] == list(range(result.steps))
    assert np.allclose([s.time_s for s in trace], np.arange(result.steps) * envs.DT)
    assert all(s.variant in ("plan", "soft", "emergency") and s.slack_m >= 0.0 for s in trace)
    traced = [a for s in trace for a in s.agents]
    assert traced  # merge traffic is predicted from the first step
    for agent in traced:
        (mode,) = agent.modes  # constant velocity: one mode, certain
        assert mode.probability == 1.0
        travelled = np.linalg.norm(np.subtract(mode.means[0], agent.xy))
        assert abs(travelled - 0.4 * agent.speed) < 0.02  # 0.4 s at its own speed


def test_the_cli_writes_the_first_episode_as_a_trace(tmp_path):
    path = tmp_path / "trace.json"
    argv = ["--scenario", "merge", "--policy", "idm", "--episodes", "1", "--duration", "1"]
    assert rollout.main([*argv, "--no-progress", "--trace", str(path)]) == 0
    traced = json.loads(path.read_text())
    assert traced["episode"]["policy"] == "idm" and traced["episode"]["steps"] == 5
    assert len(traced["steps"]) == 5
    assert all(s["variant"] is None and s["agents"] == [] for s in traced["steps"])
