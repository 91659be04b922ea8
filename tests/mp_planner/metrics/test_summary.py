from __future__ import annotations

import numpy as np
import pytest

from mp_planner.metrics.summary import mean_interval, wilson_interval


def test_wilson_interval_known_values():
    lo, hi = wilson_interval(0, 100)
    assert lo == 0.0 and hi == pytest.approx(0.0370, abs=1e-4)
    lo, hi = wilson_interval(50, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)


def test_mean_interval_ignores_non_finite_values():
    mean, lo, hi = mean_interval(np.array([1.0, 2.0, 3.0, np.inf]))
    assert mean == 2.0
    assert hi - mean == pytest.approx(1.959964 * 1.0 / np.sqrt(3))
    assert lo == pytest.approx(2 * mean - hi)
