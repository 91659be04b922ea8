"""The MPC policy's input gates (a non-finite prediction is an error naming step and agent),
and the predictors it plans around."""

from __future__ import annotations

import re

import numpy as np
import pytest

import envs
from mp_planner.predictors.constant_velocity import ConstantVelocityPredictor
from policies import make_policy
from policies.mpc import MpcPolicy


class _NanAfter(ConstantVelocityPredictor):
    """Constant velocity, until step ``bad_step``, where one agent's mean turns NaN."""

    bad_step = 3

    def predict(self, scene):
        prediction = super().predict(scene)
        if scene.step == self.bad_step and prediction.num_agents:
            prediction.means[0, 0, 4, 1] = np.nan
        return prediction


def test_a_non_finite_prediction_raises_naming_the_step_and_agent():
    policy = MpcPolicy(_NanAfter(horizon=30))
    env = envs.make("merge")
    obs, _ = env.reset(seed=2)
    policy.reset(obs, env.road_map)
    for _ in range(_NanAfter.bad_step):
        obs, *_ = env.step(policy.act(obs))
    message = r"merge step 3: means of agent \d+ is not finite \(mode 0, look-ahead step 4\)"
    with pytest.raises(ValueError, match=message):
        policy.act(obs)


def test_a_predictor_shorter_than_the_planner_is_refused_at_construction():
    with pytest.raises(ValueError, match="predicts 10 steps, fewer than the planner's horizon"):
        MpcPolicy(ConstantVelocityPredictor(horizon=10))


def test_mpc_linear_plans_around_the_least_squares_line_of_each_agent():
    from mp_planner.predictors.linear import LinearPredictor

    policy = make_policy("mpc-linear")
    assert isinstance(policy.predictor, LinearPredictor)
    env = envs.make("merge")
    obs, _ = env.reset(seed=2)
    policy.reset(obs, env.road_map)
    for _ in range(3):
        obs, *_ = env.step(policy.act(obs))
    prediction = policy.telemetry().prediction
    assert prediction.num_modes == 1 and np.all(prediction.covariances == 0)
    assert policy.telemetry().plan.status == "solved"


def test_the_policy_predicts_only_the_agents_its_planner_can_meet():
    from mp_planner.planning.mpc import MpcConfig
    from policies.mpc import RADIUS_MARGIN

    policy = MpcPolicy(ConstantVelocityPredictor(horizon=30), MpcConfig(agent_radius=15.0))
    assert policy.predictor.radius == 15.0 + RADIUS_MARGIN
    env = envs.make("highway")
    obs, info = env.reset(seed=2)
    policy.reset(obs, env.road_map)
    policy.act(obs)
    scene = info["scene"]
    distance = np.hypot(*(scene.current_xy - scene.current_xy[scene.ego_index]).T)
    in_range = {int(t) for t, d in zip(scene.track_ids, distance, strict=True) if 0 < d <= 25.0}
    far = {int(t) for t, d in zip(scene.track_ids, distance, strict=True) if d > 25.0}
    assert far, "the test needs an agent out of range"
    assert set(policy.telemetry().prediction.track_ids.tolist()) == in_range
    own = ConstantVelocityPredictor(horizon=30)
    own.radius = 80.0
    assert MpcPolicy(own).predictor.radius == 80.0  # a radius of its own is left alone


def test_planner_options_in_the_spec_set_the_config_and_keep_the_spec_as_name():

    spec = "mpc-cv-single+horizon=20+compact_rows=false+epsilon=0.1"
    policy = make_policy(spec)
    assert policy.name == spec
    config = policy.config
    assert (config.horizon, config.compact_rows, config.epsilon) == (20, False, 0.1)
    assert config.branches == 1  # the -single overrides still apply on top
    assert policy.predictor.horizon == 20  # built for the planner's horizon
    assert make_policy("mpc-cv").config.horizon == 15


def test_a_spec_is_written_canonically_whatever_the_order_and_spelling_of_its_options():
    from policies import parse_policy_spec

    a = parse_policy_spec("mpc-multipath+max_rows=15+compact_rows=1@x.pt")
    b = parse_policy_spec("mpc-multipath+compact_rows=TRUE+max_rows=15@x.pt")
    assert a == b
    assert str(a) == "mpc-multipath+compact_rows=true+max_rows=15@x.pt"
    assert a.options == (("compact_rows", True), ("max_rows", 15))
    assert str(parse_policy_spec("idm")) == "idm"


@pytest.mark.parametrize(
    "spec, message",
    [
        ("idm+epsilon=0.1", "policy 'idm' takes no options"),
        ("mpc-cv+moon=1", "KEY one of"),
        ("mpc-cv+epsilon", "write KEY=VALUE"),
        ("mpc-cv+acceleration_range=1", "KEY one of"),  # a tuple: not settable from a spec
        (
            "mpc-cv+max_rows=1.5",
            "max_rows='1.5' in policy 'mpc-cv+max_rows=1.5' is not an integer",
        ),
        ("mpc-cv+compact_rows=yes", "is not a boolean (true or false)"),
        ("mpc-cv+epsilon=nan", "is not a finite number"),
        ("mpc-cv+epsilon=0.1+epsilon=0.2", "given twice"),
    ],
)
def test_bad_planner_options_name_the_option_and_what_is_allowed(spec, message):
    from policies import parse_policy_spec

    with pytest.raises(ValueError, match=re.escape(message)):
        parse_policy_spec(spec)
