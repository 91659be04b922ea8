import math

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from mp_planner.models.losses import gaussian_log_prob, mixture_loss, sequence_sq_distance


def test_gaussian_log_prob_equals_the_closed_form():
    sx, sy, rho = 1.5, 0.4, -0.6
    mean, x = np.array([1.0, -2.0]), np.array([2.2, -1.5])
    cov = np.array([[sx**2, rho * sx * sy], [rho * sx * sy, sy**2]])
    got = gaussian_log_prob(
        torch.tensor(x),
        torch.tensor(mean),
        torch.tensor([math.log(sx), math.log(sy)], dtype=torch.float64),
        torch.tensor(rho, dtype=torch.float64),
    )
    assert float(got) == pytest.approx(multivariate_normal(mean, cov).logpdf(x), abs=1e-9)


def _outputs(means, logits):
    k_shape = means.shape[:-1]
    return {
        "mean": means,
        "logits": logits,
        "log_sigma": torch.zeros(*k_shape, 2),
        "rho": torch.zeros(*k_shape),
    }


def test_hard_assignment_picks_the_nearest_anchor_over_valid_steps():
    anchors = torch.tensor(
        [[[0.0, 0.0], [0.0, 0.0]], [[5.0, 0.0], [10.0, 0.0]], [[5.0, 0.0], [-10.0, 0.0]]]
    )
    future = torch.tensor([[[4.0, 0.0], [-9.0, 0.0]], [[4.0, 0.0], [-9.0, 0.0]]])
    mask = torch.tensor([[True, True], [True, False]])  # 2nd agent: the last step is masked
    out = _outputs(anchors[None].repeat(2, 1, 1, 1), torch.zeros(2, 3))
    loss = mixture_loss(out, future, mask, anchors=anchors)
    # agent 0 matches anchor 2; agent 1 sees only step 0, where anchors 1 and 2 tie -> first
    assert loss["assigned"].tolist() == [2, 1]
    d = sequence_sq_distance(future, anchors[None], mask)
    assert d[1, 1] == d[1, 2] == 1.0


def test_hard_loss_is_class_plus_trajectory_nll_of_the_assigned_mode():
    anchors = torch.tensor([[[1.0, 0.0]], [[-1.0, 0.0]]])
    future = torch.tensor([[[0.8, 0.1]]])
    logits = torch.tensor([[0.3, -0.2]])
    out = _outputs(anchors[None], logits)
    loss = mixture_loss(out, future, torch.ones(1, 1, dtype=torch.bool), anchors=anchors)
    log_pi = torch.log_softmax(logits, -1)[0, 0]
    nll = math.log(2 * math.pi) + 0.5 * (0.2**2 + 0.1**2)
    assert float(loss["loss"]) == pytest.approx(float(-log_pi) + nll, abs=1e-6)


def test_soft_loss_is_the_mixture_nll():
    anchors = torch.tensor([[[1.0, 0.0]], [[-1.0, 0.0]]])
    future = torch.tensor([[[0.5, 0.0]]])
    logits = torch.tensor([[0.0, 0.0]])
    out = _outputs(anchors[None], logits)
    loss = mixture_loss(
        out, future, torch.ones(1, 1, dtype=torch.bool), assignment="soft", anchors=anchors
    )
    p = 0.5 * multivariate_normal([1, 0]).pdf([0.5, 0]) + 0.5 * multivariate_normal([-1, 0]).pdf(
        [0.5, 0]
    )
    assert float(loss["loss"]) == pytest.approx(-math.log(p), abs=1e-6)


def test_min_of_k_assigns_to_the_closest_prediction():
    means = torch.tensor([[[[0.0, 0.0]], [[3.0, 0.0]]]])
    out = _outputs(means, torch.zeros(1, 2))
    loss = mixture_loss(
        out,
        torch.tensor([[[2.5, 0.0]]]),
        torch.ones(1, 1, dtype=torch.bool),
        assign_to="predictions",
    )
    assert loss["assigned"].tolist() == [1]


def test_masked_steps_do_not_count():
    anchors = torch.zeros(1, 2, 2)
    out = _outputs(anchors[None], torch.zeros(1, 1))
    mask = torch.tensor([[True, False]])
    a = mixture_loss(out, torch.tensor([[[0.0, 0.0], [1e3, 0.0]]]), mask, anchors=anchors)
    b = mixture_loss(out, torch.tensor([[[0.0, 0.0], [0.0, 0.0]]]), mask, anchors=anchors)
    assert float(a["loss"]) == float(b["loss"])


def test_non_finite_loss_raises_instead_of_being_zeroed():
    anchors = torch.zeros(1, 1, 2)
    out = _outputs(anchors[None], torch.zeros(1, 1))
    with pytest.raises(FloatingPointError, match="loss is not finite"):
        mixture_loss(
            out,
            torch.tensor([[[float("nan"), 0.0]]]),
            torch.ones(1, 1, dtype=torch.bool),
            anchors=anchors,
        )
