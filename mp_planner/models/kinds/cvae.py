"""The ``cvae`` kind: a conditional VAE on the agent feature
(:class:`~mp_planner.models.network.CVAEHead`), trained by its negative ELBO; its K modes are
K equally weighted samples from the prior, with Σ = 0."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mp_planner.models.kinds import ModelKind, register_kind
from mp_planner.models.losses import cvae_loss


@dataclass(frozen=True)
class CvaeKind(ModelKind):
    name: str = "cvae"
    draws_samples: bool = True

    def make_head(self, config, anchors):
        from mp_planner.models.network import CVAEHead

        return CVAEHead(config)

    def loss(self, model, batch, assignment):
        head = getattr(model, "module", model).head
        return cvae_loss(head, model(batch)["feature"], batch["future"], batch["future_valid"])

    def mixture(self, net, batch, generator, samples):
        k = samples or net.config.num_modes
        means = net.head.sample(net(batch)["feature"], k, generator)
        probs = torch.full((len(means), k), 1.0 / k)
        return {"probs": probs, "means": means, "covariances": torch.zeros(*means.shape, 2)}


register_kind(CvaeKind())
