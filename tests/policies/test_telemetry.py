"""A policy's step telemetry: one record, the same for every consumer (rollout, bench)."""

from __future__ import annotations

import math

import numpy as np

import envs
from policies import make_policy


def _one_step(name: str):
    policy, env = make_policy(name), envs.make("merge")
    obs, _ = env.reset(seed=0)
    policy.reset(obs, env.road_map)
    before = policy.telemetry()
    policy.act(obs)
    env.close()
    return policy, before, policy.telemetry()


def test_a_policy_without_a_planner_leaves_an_empty_record():
    policy, _, step = _one_step("idm")
    assert not policy.plans and step.plan is None and step.prediction is None
    assert math.isnan(step.plan_ms) and math.isnan(step.predict_ms)


def test_an_mpc_step_leaves_its_plan_prediction_and_timings():
    policy, before, step = _one_step("mpc-cv")
    assert policy.plans and before.plan is None  # nothing before the first step
    assert step.plan is policy.last_plan and step.prediction is policy.last_prediction
    assert step.plan_ms == policy.plan_ms[-1] > 0 and np.isfinite(step.predict_ms)
