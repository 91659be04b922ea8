"""Bad input to every command-line entry point: exit code 2 and a message naming the value.

Also the shared argparse types of :mod:`mp_planner.cli`.
"""

from __future__ import annotations

import argparse
import json
import shutil

import pytest
import torch

from mp_planner import calibrate, evaluate, rollout, toy, train
from mp_planner.anchors.cli import main as anchors_main
from mp_planner.bench import cli as bench_cli
from mp_planner.cli import (
    json_object,
    metre_pair,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)
from mp_planner.data.__main__ import main as data_main
from mp_planner.models.checkpoint import save_checkpoint
from mp_planner.models.network import PredictionNet
from tests.conftest import tiny_config

SHIPPED = "mp_planner/checkpoints/multipath.pt"  # horizon 30, K = 16


@pytest.mark.parametrize(
    "parse, text, message",
    [
        (positive_int, "0", "must be >= 1, got 0"),
        (positive_int, "2.5", "expected a whole number, got '2.5'"),
        (non_negative_int, "-1", "must be >= 0, got -1"),
        (positive_float, "0", "must be a finite number > 0, got 0"),
        (positive_float, "nan", "must be a finite number > 0, got nan"),
        (positive_float, "inf", "must be a finite number > 0, got inf"),
        (positive_float, "fast", "expected a number, got 'fast'"),
        (non_negative_float, "-0.1", "must be a finite number >= 0, got -0.1"),
        (json_object, "{bad", "not valid JSON"),
        (json_object, "[1, 2]", "expected a JSON object, got '[1, 2]'"),
        (metre_pair, "1", "expected two finite numbers X,Y, got '1'"),
        (metre_pair, "1,x", "expected two finite numbers X,Y, got '1,x'"),
        (metre_pair, "0,nan", "expected two finite numbers X,Y, got '0,nan'"),
    ],
)
def test_argument_types_name_the_bad_value(parse, text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=message.replace("[", r"\[")):
        parse(text)


def test_argument_types_accept_their_edge_values():
    assert positive_int("1") == 1 and non_negative_int("0") == 0
    assert positive_float("1e-9") == 1e-9 and non_negative_float("0") == 0.0
    assert json_object('{"a": 1}') == {"a": 1}
    assert metre_pair("-0.5,2") == (-0.5, 2.0)


@pytest.fixture(scope="module")
def files(tmp_path_factory, dataset_dir):
    """A tiny multipath checkpoint (T = 5), a garbage one, a truncated one, an incomplete
    dataset directory and one of another format version."""
    root = tmp_path_factory.mktemp("cli")
    config = tiny_config()
    net = PredictionNet(config, torch.randn(config.num_modes, config.horizon, 2))
    tiny = save_checkpoint(root / "tiny.pt", net)
    short = tiny_config(history=3)
    save_checkpoint(root / "h3.pt", PredictionNet(short, torch.randn(4, 5, 2)))
    (root / "garbage.pt").write_bytes(b"not a checkpoint")
    (root / "truncated.pt").write_bytes(tiny.read_bytes()[:3000])
    (root / "half" / "train").mkdir(parents=True)
    old = root / "old"
    shutil.copytree(dataset_dir, old)
    meta = json.loads((old / "meta.json").read_text())
    (old / "meta.json").write_text(json.dumps({**meta, "format_version": 99}))
    return {"root": root, "data": str(dataset_dir)}


CASES = [
    # rollout
    (rollout.main, ["--seed", "-1"], "--seed: must be >= 0, got -1"),
    (rollout.main, ["--duration", "0"], "--duration: must be a finite number > 0, got 0"),
    (rollout.main, ["--workers", "0"], "--workers: must be >= 1, got 0"),
    (rollout.main, ["--env-config", "[1]"], "expected a JSON object"),
    (rollout.main, ["--policy", "mpc-regression@{root}/garbage.pt"], "not a loadable checkpoint"),
    (rollout.main, ["--policy", "mpc-multipath@{root}/truncated.pt"], "not a loadable checkpoint"),
    (rollout.main, ["--policy", f"mpc-regression@{SHIPPED}"], "kind = 'multipath'"),
    (rollout.main, ["--policy", "mpc-multipath@{root}/tiny.pt"], "predicts 5 steps, fewer than"),
    # data
    (data_main, ["build", "--out", "{root}/x", "--scenarios", "moon"], "unknown scenario 'moon'"),
    (data_main, ["build", "--out", "{root}/x", "--episodes", "0"], "--episodes: must be >= 1"),
    (data_main, ["build", "--out", "{root}/x", "--seed", "-5"], "--seed: must be >= 0, got -5"),
    (data_main, ["build", "--out", "{root}/x", "--balance-cap", "2"], "must be in (0, 1]"),
    (data_main, ["build", "--out", "{data}"], "exists; choose another --out or pass --overwrite"),
    (data_main, ["info", "{root}/none"], "no dataset directory at"),
    (data_main, ["info", "{root}/half"], "not a complete dataset (no meta.json)"),
    (data_main, ["info", "{root}/old"], "format version 99; this code reads version 1"),
    (data_main, ["show", "{data}", "--index", "99999", "--png", "{root}/s.png"], "outside"),
    # train
    (train.main, ["--data", "{data}", "--out", "{root}/m.pt", "--model", "gpt"], "invalid choice"),
    (train.main, ["--data", "{data}", "--out", "{root}/m.pt", "--lr", "nan"], "--lr: must be a"),
    (train.main, ["--online", "--out", "{root}/m.pt", "--scenarios", "mars"], "unknown scenario"),
    (train.main, ["--data", "{root}/old", "--out", "{root}/m.pt"], "format version 99"),
    (train.main, ["--data", "{data}", "--out", "{root}/m.pt", "--num-modes", "0"], "must be >= 1"),
    (
        train.main,
        ["--data", "{data}", "--out", "{root}/m.pt", "--config", '{"horizon": 50}'],
        "model horizon 50 differs from the data's T = 5",
    ),
    (
        train.main,
        ["--data", "{data}", "--out", "{root}/m.pt", "--config", '{"bogus": 1}'],
        "unknown --config key(s) ['bogus']; known:",
    ),
    (
        train.main,
        ["--data", "{data}", "--out", "{root}/tiny.pt", "--resume", "--num-modes", "16"],
        "--resume: {root}/tiny.pt has K = 4 modes, not --num-modes 16",
    ),
    (
        train.main,
        ["--data", "{data}", "--out", "{root}/tiny.pt", "--resume", "--config", '{"width": 9}'],
        "--resume: {root}/tiny.pt has width = 8, not 9",
    ),
    (
        train.main,
        ["--data", "{data}", "--out", "{root}/garbage.pt", "--resume"],
        "--resume: {root}/garbage.pt is not a loadable checkpoint",
    ),
    (
        train.main,
        ["--data", "{data}", "--out", "{root}/m.pt", "--anchors", "{root}/garbage.pt"],
        "--anchors: {root}/garbage.pt is not a loadable anchors file",
    ),
    # evaluate
    (
        evaluate.main,
        ["--data", "{data}", "--linear", "--metrics", "ade,auc"],
        "unknown metric 'auc'",
    ),
    (evaluate.main, ["--data", "{data}", "--predictor", "psychic"], "unknown predictor 'psychic'"),
    (evaluate.main, ["--data", "{data}", "--checkpoint", SHIPPED], "horizon = 30, but 5 was"),
    (evaluate.main, ["--data", "{data}", "--checkpoint", "{root}/truncated.pt"], "not a loadable"),
    (evaluate.main, ["--data", "{data}", "--checkpoint", "{root}/h3.pt"], "reads H = 3 past steps"),
    (evaluate.main, ["--data", "{data}", "--linear", "--max-scenes", "0"], "must be >= 1"),
    (evaluate.main, ["--data", "{data}", "--linear", "--plan-scenes", "-1"], "must be >= 0"),
    (
        evaluate.main,
        ["--data", "{data}", "--linear", "--plan-options", "+epsilon=2"],
        "--plan-options: epsilon",
    ),
    (
        evaluate.main,
        ["--data", "{data}", "--linear", "--plan-options", "decide=false"],
        "'decide=false': write +KEY=VALUE",
    ),
    (
        evaluate.main,
        ["--data", "{data}", "--checkpoint", "{root}/tiny.pt", "--raster-shift", "0,60"],
        "tiny.pt: raster_shift (0.0, 60.0) m: each part must be finite and smaller",
    ),
    # the others
    (calibrate.main, ["--checkpoint", SHIPPED], "--checkpoint needs --data DIR and --out PATH"),
    (calibrate.main, ["--episodes", "0"], "--episodes: must be >= 1"),
    (anchors_main, ["--data", "{data}", "--out", "{root}/a.pt", "--k", "0"], "--k: must be >= 1"),
    (anchors_main, ["--data", "{data}", "--out", "{root}/a.pt", "--method", "x"], "invalid choice"),
    (toy.main, ["--seed", "-1"], "--seed: must be >= 0, got -1"),
    (bench_cli.main, ["--only", "everything"], "invalid choice: 'everything'"),
    (bench_cli.main, ["--memory-duration", "-4"], "must be a finite number > 0, got -4"),
]


@pytest.mark.parametrize(
    "main, argv, message", CASES, ids=[f"{m.__module__}:{' '.join(a)}" for m, a, _ in CASES]
)
def test_bad_input_exits_2_naming_the_value(main, argv, message, files, capsys):
    def fill(text: str) -> str:
        return text.replace("{root}", str(files["root"])).replace("{data}", files["data"])

    with pytest.raises(SystemExit) as exc:
        main([fill(a) for a in argv])
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert fill(message) in err
