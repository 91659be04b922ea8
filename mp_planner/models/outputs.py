"""From network outputs to Gaussian mixtures, and from the output frame to the world.

Every model kind yields the same arrays (A agents, K modes, T steps), output frame:
``probs`` [A, K], ``means`` [A, K, T, 2] metres, ``covariances`` [A, K, T, 2, 2] m².
Kinds without a learned Σ (the μ models, the CVAE) give Σ = 0: point predictions, whose
likelihood is undefined (the evaluation marks it so). The CVAE's K modes are K samples from
its prior, equally weighted.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from mp_planner.models.network import PredictionNet


def covariance_from(log_sigma: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """[..., 2] log σ and [...] ρ -> [..., 2, 2] Σ."""
    sx, sy = torch.exp(log_sigma[..., 0]), torch.exp(log_sigma[..., 1])
    cxy = rho * sx * sy
    return torch.stack(
        [torch.stack([sx**2, cxy], dim=-1), torch.stack([cxy, sy**2], dim=-1)], dim=-2
    )


@torch.no_grad()
def mixture(
    net: PredictionNet,
    batch: dict[str, torch.Tensor],
    generator: torch.Generator | None = None,
    samples: int | None = None,
) -> dict[str, torch.Tensor]:
    """The mixture of every agent of a collated batch, output frame (see the module doc), as
    the net's kind makes it (:mod:`mp_planner.models.kinds`).

    ``samples``: how many trajectories the CVAE draws (default: its config's K); only the
    CVAE takes it.
    """
    from mp_planner.models.kinds import get_kind

    return get_kind(net.config.kind).mixture(net, batch, generator, samples)


def to_world(
    means: torch.Tensor, covariances: torch.Tensor, origin: torch.Tensor, heading: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Output-frame [A, K, T, 2] means and [A, K, T, 2, 2] Σ into the world:
    μ_w = R(ψ) μ + p, Σ_w = R(ψ) Σ R(ψ)ᵀ, for agents at ``origin`` [A, 2] with frame
    ``heading`` [A] radians.

    Written out element by element: batched 2 × 2 matrix products (``@`` over A·K·T tiny
    matrices) took twice as long, a twentieth of a closed-loop predict, for the same floats
    (checked bit for bit on the shipped models' predictions)."""
    c, s = torch.cos(heading)[:, None, None], torch.sin(heading)[:, None, None]  # [A, 1, 1]
    x, y = means[..., 0], means[..., 1]
    world = torch.stack([c * x - s * y, s * x + c * y], dim=-1) + origin[:, None, None]
    a, b = covariances[..., 0, 0], covariances[..., 0, 1]
    e, d = covariances[..., 1, 0], covariances[..., 1, 1]
    r00, r01, r10, r11 = c * a - s * e, c * b - s * d, s * a + c * e, s * b + c * d  # R Σ
    cov = torch.stack(  # (R Σ) Rᵀ
        [
            torch.stack([r00 * c - r01 * s, r00 * s + r01 * c], dim=-1),
            torch.stack([r10 * c - r11 * s, r10 * s + r11 * c], dim=-1),
        ],
        dim=-2,
    )
    return world, cov
