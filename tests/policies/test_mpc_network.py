"""Network policies: the MPC driven by a trained predictor, by name or by checkpoint path."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import envs
from mp_planner.models.checkpoint import save_checkpoint
from mp_planner.models.network import PredictionNet
from mp_planner.rollout import run_episode
from policies import POLICIES, make_policy, parse_policy_spec
from tests.conftest import tiny_config


def _checkpoint(path, kind: str, num_modes: int):
    torch.manual_seed(0)
    config = tiny_config(kind=kind, num_modes=num_modes, horizon=15)
    anchors = torch.randn(num_modes, 15, 2) * 5 if config.uses_anchors else None
    return save_checkpoint(path, PredictionNet(config, anchors).eval())


@pytest.fixture(scope="module")
def multipath_ckpt(tmp_path_factory):
    return _checkpoint(tmp_path_factory.mktemp("ckpt") / "mp.pt", "multipath", 4)


def test_every_model_kind_is_an_mpc_policy_and_multipath_has_a_map_ablation():
    from mp_planner.models import MODEL_KINDS

    for kind in MODEL_KINDS:
        assert POLICIES[f"mpc-{kind}"].takes_checkpoint
    assert POLICIES["mpc-multipath-map"].map_only
    assert not POLICIES["mpc-multipath"].map_only


def test_a_policy_from_a_checkpoint_path_drives_and_keeps_its_path_as_name(tmp_path):
    path = _checkpoint(tmp_path / "reg.pt", "regression", 1)
    spec = f"mpc-regression@{path}"
    policy = make_policy(spec)
    env = envs.make("merge", duration=1.0)
    result = run_episode(env, policy, seed=3)
    assert result.policy == spec
    assert result.steps == 5
    assert np.isfinite(result.predict_ms_median) and result.predict_ms_median > 0
    assert policy.last_prediction.num_modes == 1


def test_map_ablation_plans_around_one_certain_mode(multipath_ckpt):
    env = envs.make("merge", duration=1.0)
    full, best = (
        make_policy(f"{n}@{multipath_ckpt}") for n in ("mpc-multipath", "mpc-multipath-map")
    )
    for policy in (full, best):
        obs, _ = env.reset(seed=5)
        policy.reset(obs, env.road_map)
        policy.act(obs)
    assert full.last_prediction.num_modes == 4
    assert best.last_prediction.num_modes == 1
    np.testing.assert_array_equal(best.last_prediction.covariances, 0.0)
    # the same network saw the same scene: the kept mode is the full mixture's most likely one
    np.testing.assert_allclose(
        best.last_prediction.means, full.last_prediction.most_likely().means, atol=1e-9
    )


@pytest.mark.parametrize(
    "spec, message",
    [
        ("mpc-moon", "unknown policy 'mpc-moon'"),
        ("idm@a.pt", "takes no checkpoint"),
        ("mpc-cvae@", "empty checkpoint path"),
    ],
)
def test_bad_policy_specs_name_the_problem(spec, message):
    with pytest.raises(ValueError, match=message):
        parse_policy_spec(spec)


def test_a_checkpoint_of_another_kind_is_refused(multipath_ckpt):
    with pytest.raises(ValueError, match="kind = 'multipath', but 'regression'"):
        make_policy(f"mpc-regression@{multipath_ckpt}")


def test_the_planner_takes_the_raw_covariance_of_a_calibrated_checkpoint(tmp_path):
    torch.manual_seed(0)
    config = tiny_config(horizon=15)
    net = PredictionNet(config, torch.randn(4, 15, 2)).eval()
    path = save_checkpoint(tmp_path / "cal.pt", net, meta={"sigma_scale": {"default": 3.0}})
    assert make_policy(f"mpc-multipath@{path}").predictor.sigma_scale == {}
