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
    ``heading`` [A] radians."""
    c, s = torch.cos(heading), torch.sin(heading)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # [A, 2, 2]
    rot = rot[:, None, None]
    world = (rot @ means[..., None])[..., 0] + origin[:, None, None]
    cov = rot @ covariances @ rot.transpose(-1, -2)
    return world, cov
