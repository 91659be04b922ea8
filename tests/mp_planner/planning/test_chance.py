from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.chance import allocate_risk, normal_quantile, tightening


def test_tightening_hand_computation():
    # Σ = diag(4, 1), n = (1, 0): sqrt(nᵀΣn) = 2; ε = 0.05: Φ⁻¹(0.95) = 1.644854
    value = tightening(np.array(0.05), np.array([1.0, 0.0]), np.diag([4.0, 1.0]))
    assert value == pytest.approx(2 * 1.6448536, rel=1e-6)
    n = np.array([0.6, 0.8])  # nᵀΣn = 0.36·4 + 0.64·1 = 2.08
    assert tightening(0.5, n, np.diag([4.0, 1.0])) == pytest.approx(0.0, abs=1e-12)
    assert tightening(0.1, n, np.diag([4.0, 1.0])) == pytest.approx(
        1.2815516 * np.sqrt(2.08), rel=1e-6
    )


def test_normal_quantile_rejects_out_of_range():
    with pytest.raises(ValueError, match=r"\(0, 1\)"):
        normal_quantile(1.0)


@given(
    weights=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=16).filter(lambda w: sum(w) > 0),
    epsilon=st.floats(1e-4, 0.5),
    drop_fraction=st.floats(0.0, 0.99),
    blocking=st.lists(st.booleans(), min_size=16, max_size=16),
)
def test_risk_allocation_respects_the_budget(weights, epsilon, drop_fraction, blocking):
    probs = np.asarray(weights) / np.sum(weights)
    risks = allocate_risk(probs, epsilon, drop_fraction, np.array(blocking[: len(probs)]))
    assert np.all((risks > 0) & (risks <= 1.0))
    assert float(probs @ risks) <= epsilon * (1 + 1e-9)
    dropped = risks == 1.0
    assert probs[dropped].sum() <= drop_fraction * epsilon + 1e-12  # only what fits is dropped
    assert not dropped.all()


def test_risk_allocation_closed_form():
    risks = allocate_risk(np.array([0.01, 0.19, 0.8]), epsilon=0.05, drop_fraction=0.5)
    # drops the 0.01 mode (fits in 0.025); the rest (0.04) spread over 0.99 of mass
    np.testing.assert_allclose(risks, [1.0, 0.04 / 0.99, 0.04 / 0.99])


def test_blocking_modes_are_dropped_first_and_a_mode_too_big_is_skipped():
    probs = np.array([0.005, 0.01, 0.02, 0.03, 0.935])
    # the 0.03 mode blocks but does not fit in 0.025; the 0.02 one blocks and fits; then 0.005
    risks = allocate_risk(probs, 0.05, 0.5, drop_first=np.array([0, 0, 1, 1, 0], bool))
    np.testing.assert_array_equal(risks == 1.0, [True, False, True, False, False])
    kept = probs[[1, 3, 4]].sum()
    np.testing.assert_allclose(risks[[1, 3, 4]], (0.05 - 0.025) / kept)
    # without blocking modes: the least likely first (0.005 + 0.01, then 0.02 does not fit)
    plain = allocate_risk(probs, 0.05, 0.5)
    np.testing.assert_array_equal(plain == 1.0, [True, True, False, False, False])


# --- properties (hypothesis): random valid inputs and the degenerate ones ---

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
angles = st.floats(-10.0, 10.0)


@st.composite
def covariances(draw):
    """A symmetric PSD 2x2 matrix: rotated diag(a, b) with a, b >= 0 (0 allowed: degenerate)."""
    a, b = draw(st.floats(0.0, 100.0)), draw(st.floats(0.0, 100.0))
    t = draw(angles)
    r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return r @ np.diag([a, b]) @ r.T


@given(risk=st.floats(1e-6, 0.5), angle=angles, cov=covariances(), scale=st.floats(0.0, 50.0))
def test_tightening_is_the_exact_gaussian_quantile_and_scales_with_sigma(risk, angle, cov, scale):
    from scipy.stats import norm

    normal = np.array([np.cos(angle), np.sin(angle)])
    value = float(tightening(risk, normal, cov))
    sigma = float(np.sqrt(max(normal @ cov @ normal, 0.0)))
    assert value >= -1e-12 and np.isfinite(value)  # ε <= 0.5: never a loosening
    if sigma > 1e-6:  # P(nᵀ(X − μ) > tightening) = ε exactly
        assert norm.sf(value / sigma) == pytest.approx(risk, rel=1e-6, abs=1e-12)
    scaled = float(tightening(risk, normal, scale**2 * cov))  # σ -> scale · σ
    # nᵀΣn of a near-singular Σ is rounding noise of order 1e-16 · trace(Σ); its square root
    # is what the two sides may differ by (hypothesis found 1.8e-9 for a 1e-9 tolerance)
    noise = abs(norm.isf(risk)) * np.sqrt(4e-16 * np.trace(cov) * max(scale, 1.0) ** 2)
    assert scaled == pytest.approx(scale * value, rel=1e-9, abs=max(1e-9, noise))
    assert float(tightening(risk, normal, np.zeros((2, 2)))) == 0.0  # a certain prediction


@given(risk_lo=st.floats(1e-6, 0.5), risk_hi=st.floats(1e-6, 0.5), angle=angles, cov=covariances())
def test_tightening_shrinks_as_the_risk_grows(risk_lo, risk_hi, angle, cov):
    lo, hi = sorted((risk_lo, risk_hi))
    normal = np.array([np.cos(angle), np.sin(angle)])
    assert tightening(hi, normal, cov) <= tightening(lo, normal, cov) + 1e-12


@given(
    probs=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8).filter(lambda w: sum(w) > 0),
    epsilon=st.floats(1e-4, 0.5),
)
def test_risk_allocation_edge_cases_one_hot_and_uniform(probs, epsilon):
    k = len(probs)
    one_hot = np.eye(k)[int(np.argmax(probs))]
    risks = allocate_risk(one_hot, epsilon)
    assert float(one_hot @ risks) <= epsilon * (1 + 1e-9)  # the certain mode is never dropped
    assert risks[int(np.argmax(one_hot))] == pytest.approx(min(epsilon, 0.5))
    uniform = allocate_risk(np.full(k, 1.0 / k), epsilon)
    assert float(np.full(k, 1.0 / k) @ uniform) <= epsilon * (1 + 1e-9)
