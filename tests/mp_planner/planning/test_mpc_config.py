"""MpcConfig checks every setting where it is built: one line naming the value and what is
allowed, for range, type and consistency with the other settings."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.chance import allocate_risk
from mp_planner.planning.contingency import MIN_RISK
from mp_planner.planning.mpc import SINGLE, MpcConfig
from mp_planner.planning.tree_records import TreeWeights


def test_defaults_and_the_single_ablation_are_valid():
    MpcConfig()
    MpcConfig(**SINGLE)
    MpcConfig(search_steps=20)  # the default decides
    MpcConfig(decide=False, branches=1, epsilon=0.003)  # one branch, no charge: half is enough


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"epsilon": 2.0}, "epsilon must be in (0, 1), got 2.0"),
        ({"epsilon": 0.0}, "epsilon must be in (0, 1), got 0.0"),
        ({"drop_fraction": 1.0}, "drop_fraction must be in [0, 1), got 1.0"),
        ({"charge_fraction": -0.1}, "charge_fraction must be in [0, 1), got -0.1"),
        ({"horizon": 0}, "horizon must be an integer >= 1, got 0"),
        ({"horizon": 2.5}, "horizon must be an integer >= 1, got 2.5"),
        ({"branches": True}, "branches must be an integer >= 1, got True"),
        ({"commit_steps": 0}, "commit_steps must be an integer >= 1, got 0"),
        ({"max_rows": 0}, "max_rows must be an integer >= 1, got 0"),
        ({"search_steps": 0}, "search_steps must be an integer >= 1, got 0"),
        ({"agent_radius": float("nan")}, "agent_radius must be a finite number > 0, got nan"),
        ({"max_jerk": 0.0}, "max_jerk must be a finite number > 0, got 0.0"),
        ({"base_margin": -0.1}, "base_margin must be a finite number >= 0, got -0.1"),
        ({"standing_speed": -1.0}, "standing_speed must be a finite speed >= 0 m/s"),
        ({"compact_rows": 1}, "compact_rows must be true or false, got 1"),
        ({"acceleration_range": (1.0, 2.0)}, "acceleration_range must be (min, max)"),
        ({"solver": "osqp"}, "solver must be one of OSQP, PIQP, got 'osqp'"),
        ({"weights": TreeWeights(slack=-1.0)}, "weights.slack must be a finite number >= 0"),
        ({"decide": False, "search_steps": 20}, "search_steps=20 needs decide=true"),
        ({"branches": 2}, "branches=2 needs decide=false; with decide=true branches is unused"),
        ({"commit_steps": 5}, "commit_steps=5 needs decide=false"),
        ({"drop_fraction": 0.2}, "drop_fraction=0.2 needs decide=false"),
        ({"charge_fraction": 0.2}, "charge_fraction=0.2 needs decide=false"),
        ({"lane_conflicts": False}, "lane_conflicts=False needs decide=false"),
        ({"epsilon": 0.001}, "= 0.00025 leaves a kept mode less risk than 0.00135"),
    ],
)
def test_a_bad_setting_is_named_with_what_is_allowed(settings, message):
    with pytest.raises(ValueError) as err:
        MpcConfig(**settings)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "name",
    [
        "robust_heading",
        "plan_heading",
        "interval_rows",
        "terminal_steps",
        "overlap_tier",
        "yield_gate",
        "yield_clearance",
        "nested_scenarios",
        "passive_relief",
        "relief_min_speed",
        "early_drops",
        "followers_in_line",
    ],
)
def test_a_setting_that_left_the_planner_is_no_field(name):
    """The options no default or table row used left the code after 084d94c."""
    with pytest.raises(TypeError, match=f"unexpected keyword argument '{name}'"):
        MpcConfig(**{name: True})


@given(
    epsilon=st.floats(1e-4, 0.999),
    drop_fraction=st.floats(0.0, 0.999),
    charge_fraction=st.floats(0.0, 0.999),
    branches=st.sampled_from([1, 3]),
    probs=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=6).filter(lambda p: sum(p) > 0),
)
def test_an_accepted_budget_never_gives_a_kept_mode_less_than_the_relevance_risk(
    epsilon, drop_fraction, charge_fraction, branches, probs
):
    """The consistency rule of epsilon and the fractions is the planner's own: whatever the
    modes and the contingency charge (at most charge_fraction * epsilon), allocate_risk then
    gives each kept mode at least MIN_RISK, so build_tree's assertion cannot fire."""
    try:
        config = MpcConfig(
            epsilon=epsilon,
            drop_fraction=drop_fraction,
            charge_fraction=charge_fraction,
            branches=branches,
        )
    except ValueError:
        return
    charge = 0.0 if branches == 1 else config.charge_fraction * config.epsilon
    p = np.asarray(probs) / np.sum(probs)
    risks = allocate_risk(p, config.epsilon - charge, config.drop_fraction)
    assert (risks >= MIN_RISK).all()
