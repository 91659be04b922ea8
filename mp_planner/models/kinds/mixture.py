"""The Gaussian-mixture kinds: K logits and K × T × (μx, μy, log σx, log σy, ρ) offsets
(:class:`~mp_planner.models.network.MixtureHead`), trained by the hard-assignment NLL of
:func:`~mp_planner.models.losses.mixture_loss` (or its soft variant): to the nearest anchor
(MultiPath) or the nearest predicted mean (Min-of-K, regression)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mp_planner.models.kinds import ModelKind, register_kind
from mp_planner.models.losses import mixture_loss
from mp_planner.models.outputs import covariance_from


@dataclass(frozen=True)
class MixtureKind(ModelKind):
    name: str
    uses_anchors: bool = False
    has_covariance: bool = False
    one_trajectory: bool = False

    def make_head(self, config, anchors):
        from mp_planner.models.network import MixtureHead

        return MixtureHead(config, anchors)

    def loss(self, model, batch, assignment):
        out = model(batch)
        return mixture_loss(
            out,
            batch["future"],
            batch["future_valid"],
            assign_to="anchors" if self.uses_anchors else "predictions",
            assignment=assignment,
            learn_sigma=self.has_covariance,
            anchors=out["anchors"] if self.uses_anchors else None,
        )

    def mixture(self, net, batch, generator, samples):
        if samples is not None:
            raise ValueError(f"samples={samples}: only the CVAE draws samples, not {self.name}")
        out = net(batch)
        if self.has_covariance:
            cov = covariance_from(out["log_sigma"], out["rho"])
        else:
            cov = torch.zeros(*out["mean"].shape, 2)
        return {
            "probs": torch.softmax(out["logits"], dim=-1),
            "means": out["mean"],
            "covariances": cov,
        }


for _kind in (
    MixtureKind("multipath", uses_anchors=True, has_covariance=True),
    MixtureKind("multipath-mu", uses_anchors=True),
    MixtureKind("regression", has_covariance=True, one_trajectory=True),
    MixtureKind("regression-mu", one_trajectory=True),
    MixtureKind("min-of-k", has_covariance=True),
    MixtureKind("min-of-k-mu"),
):
    register_kind(_kind)
