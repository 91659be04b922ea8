"""Planner options in a policy spec (``NAME+KEY=VALUE``): every option string either parses
and builds the policy, or raises one ValueError line naming the value and what is allowed."""

from __future__ import annotations

from dataclasses import fields

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mp_planner.planning.mpc import MpcConfig
from policies import make_policy, parse_policy_spec

DEFAULTS = {
    f.name: f.default for f in fields(MpcConfig) if isinstance(f.default, bool | int | float | str)
}
TYPED = {  # mostly allowed values of each type, with the edges and a few beyond them
    bool: ["true", "false", "TRUE", "0", "1", "yes"],
    int: ["0", "1", "2", "3", "5", "15", "-1", "2.5"],
    float: ["0", "1e-9", "0.01", "0.05", "0.3", "0.5", "0.9", "1", "2", "5", "-1", "nan", "inf"],
    str: ["PIQP", "OSQP", "piqp", ""],
}
JUNK = ["", "=", "x", "1,2"]


@st.composite
def option_specs(draw) -> str:
    name = draw(st.sampled_from(["mpc-cv", "mpc-none", "mpc-cv-single", "idm"]))
    items = []
    for _ in range(draw(st.integers(0, 3))):
        key = draw(st.sampled_from([*DEFAULTS, "moon"]))
        pool = TYPED.get(type(DEFAULTS.get(key)), JUNK)
        items.append((key, draw(st.sampled_from([*pool, *pool, "x", "="]))))
    return name + "".join(f"+{k}={v}" for k, v in items)


@settings(max_examples=150)
@given(spec=option_specs())
def test_every_option_string_builds_the_policy_or_names_the_value(spec):
    try:
        parsed = parse_policy_spec(spec)
    except ValueError as err:
        assert str(err) and "\n" not in str(err)
        return
    policy = make_policy(str(parsed))  # what passed the parse builds: predictor and QP
    for key, value in parsed.options:
        assert getattr(policy.config, key) == value


@pytest.mark.parametrize(
    "spec, message",
    [
        ("mpc-cv+epsilon=2", "epsilon must be in (0, 1), got 2.0 (in policy 'mpc-cv+epsilon=2')"),
        ("mpc-cv+horizon=0", "horizon must be an integer >= 1, got 0"),
        ("mpc-cv+solver=osqp", "solver must be one of OSQP, PIQP, got 'osqp'"),
        ("mpc-cv+decide=false+search_steps=20", "search_steps=20 needs decide=true"),
        ("mpc-cv+branches=2", "branches=2 needs decide=false"),
        ("mpc-cv+epsilon=0.003", "= 0.00075 leaves a kept mode less risk than 0.00135"),
    ],
)
def test_range_and_consistency_are_checked_where_the_spec_is_parsed(spec, message):
    with pytest.raises(ValueError) as err:
        parse_policy_spec(spec)
    assert message in str(err.value)


LEFT_THE_PLANNER = (
    "robust_heading=true",
    "plan_heading=true",
    "interval_rows=true",
    "terminal_steps=15",
    "overlap_tier=true",
    "yield_gate=true",
    "yield_clearance=1.0",
    "nested_scenarios=true",
    "passive_relief=true",
    "relief_min_speed=0.0",
    "early_drops=true",
    "followers_in_line=true",
)
"""Options the planner once had (the last commit with them: 084d94c); their measurements are
in docs/experiments/."""


@pytest.mark.parametrize("option", LEFT_THE_PLANNER)
def test_an_option_that_left_the_planner_is_refused_as_unknown(option):
    spec = f"mpc-multipath+{option}"
    with pytest.raises(ValueError) as err:
        parse_policy_spec(spec)
    message = str(err.value)
    assert message.startswith(f"option {option!r} in policy {spec!r}: write KEY=VALUE")
    settable = message.split("KEY one of ")[1].split(", ")
    assert "horizon" in settable and option.partition("=")[0] not in settable
    assert "\n" not in message


def test_the_single_ablation_is_checked_with_its_own_overrides():
    # one branch: no contingency charge, so a budget too small for the tree is enough here
    assert make_policy("mpc-cv-single+epsilon=0.003").config.epsilon == 0.003
    with pytest.raises(ValueError, match="leaves a kept mode less risk"):
        parse_policy_spec("mpc-cv+epsilon=0.003")
    with pytest.raises(ValueError, match="sets branches=1 itself"):
        parse_policy_spec("mpc-cv-single+branches=3")
