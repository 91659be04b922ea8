"""Losses of the prediction models, all in the agents' output frames.

Shapes: A agents, K modes, T steps. ``mask`` [A, T] marks the valid future steps; masked steps
contribute nothing. Every loss checks that it is finite and raises otherwise — a NaN is a bug
to find, never a value to zero.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

LOG_2PI = math.log(2.0 * math.pi)
ASSIGNMENTS = ("hard", "soft")


def gaussian_log_prob(
    target: torch.Tensor, mean: torch.Tensor, log_sigma: torch.Tensor, rho: torch.Tensor
) -> torch.Tensor:
    """log N(target | mean, Σ) of bivariate Gaussians, nats, per step.

    Σ = [[σx², ρ σx σy], [ρ σx σy, σy²]]. Shapes broadcast: target/mean [..., 2],
    log_sigma [..., 2], rho [...]; returns [...].
    """
    d = (target - mean) / torch.exp(log_sigma)
    one_m_rho2 = 1.0 - rho**2
    z = d[..., 0] ** 2 + d[..., 1] ** 2 - 2.0 * rho * d[..., 0] * d[..., 1]
    return -LOG_2PI - log_sigma.sum(-1) - 0.5 * torch.log(one_m_rho2) - 0.5 * z / one_m_rho2


def sequence_sq_distance(
    future: torch.Tensor, trajectories: torch.Tensor, mask: torch.Tensor
) -> torch.Tensor:
    """Σ_t mask · ||future_t − traj_kt||²: [A, T, 2] vs [A or 1, K, T, 2] -> [A, K]."""
    diff = future[:, None] - trajectories
    return ((diff**2).sum(-1) * mask[:, None].float()).sum(-1)


def check_finite(value: torch.Tensor, name: str) -> torch.Tensor:
    if not torch.isfinite(value).all():
        raise FloatingPointError(f"{name} is not finite: {value}")
    return value


def mixture_loss(
    outputs: dict[str, torch.Tensor],
    future: torch.Tensor,
    mask: torch.Tensor,
    assign_to: str = "anchors",
    assignment: str = "hard",
    learn_sigma: bool = True,
    anchors: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The MultiPath loss and its anchor-free relatives.

    Hard assignment (the paper): k̂ = the anchor (``assign_to="anchors"``) or the predicted
    mean (``"predictions"``, Min-of-K) nearest the ground truth in state-sequence space over the
    valid steps, then −log π_k̂ − Σ_t log N(s_t | μ_k̂t, Σ_k̂t). Soft assignment: the mixture
    NLL −log Σ_k π_k Π_t N(...). With ``learn_sigma=False`` Σ is frozen to the identity, which
    makes the trajectory term 0.5 · squared error + const (the μ models).

    Returns:
        ``loss`` (mean over agents), ``nll_class`` and ``nll_traj`` (its parts, hard only) and
        ``assigned`` [A].
    """
    if assignment not in ASSIGNMENTS:
        raise ValueError(f"assignment must be one of {ASSIGNMENTS}, got {assignment!r}")
    mean, logits = outputs["mean"], outputs["logits"]
    log_sigma = outputs["log_sigma"] if learn_sigma else torch.zeros_like(outputs["log_sigma"])
    rho = outputs["rho"] if learn_sigma else torch.zeros_like(outputs["rho"])
    step_ll = gaussian_log_prob(future[:, None], mean, log_sigma, rho)  # [A, K, T]
    traj_ll = (step_ll * mask[:, None].float()).sum(-1)  # [A, K]
    log_pi = F.log_softmax(logits, dim=-1)
    if assign_to == "anchors":
        if anchors is None:
            raise ValueError("assign_to='anchors' needs the anchors")
        anchors = anchors if anchors.ndim == 4 else anchors[None]  # [1 or A, K, T, 2]
        assigned = sequence_sq_distance(future, anchors, mask).argmin(-1)
    elif assign_to == "predictions":
        assigned = sequence_sq_distance(future, mean.detach(), mask).argmin(-1)
    else:
        raise ValueError(f"assign_to must be 'anchors' or 'predictions', got {assign_to!r}")
    rows = torch.arange(len(future))
    nll_class = -log_pi[rows, assigned]
    nll_traj = -traj_ll[rows, assigned]
    if assignment == "hard":
        loss = (nll_class + nll_traj).mean()
    else:
        loss = -torch.logsumexp(log_pi + traj_ll, dim=-1).mean()
    return {
        "loss": check_finite(loss, "loss"),
        "nll_class": nll_class.mean().detach(),
        "nll_traj": nll_traj.mean().detach(),
        "assigned": assigned,
    }


def cvae_loss(
    head, feature: torch.Tensor, future: torch.Tensor, mask: torch.Tensor, beta: float = 1.0
) -> dict[str, torch.Tensor]:
    """The CVAE's negative ELBO with a unit-variance Gaussian decoder: 0.5 Σ_t ||s_t − ŝ_t||²
    over valid steps + β KL(q(z | x, s) ‖ N(0, I)), mean over agents."""
    z_mean, z_logvar = head.posterior(feature, future)
    z = z_mean + torch.randn_like(z_mean) * torch.exp(0.5 * z_logvar)
    recon = head.decode(feature, z)
    rec = 0.5 * (((recon - future) ** 2).sum(-1) * mask.float()).sum(-1)
    kl = 0.5 * (torch.exp(z_logvar) + z_mean**2 - 1.0 - z_logvar).sum(-1)
    loss = (rec + beta * kl).mean()
    return {
        "loss": check_finite(loss, "loss"),
        "recon": rec.mean().detach(),
        "kl": kl.mean().detach(),
    }
