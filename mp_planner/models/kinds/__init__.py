"""Model kinds by registry: what each kind's head is, how it is trained and how its outputs
become a mixture. Nothing outside this package branches on a kind's name; a new output head is
one more module here that registers its kind.

- :mod:`.mixture` — the Gaussian-mixture heads: ``multipath`` (K anchors, the paper's μ,Σ
  model), ``multipath-mu`` (Σ = I), ``regression`` / ``regression-mu`` (one trajectory),
  ``min-of-k`` / ``min-of-k-mu`` (K trajectories, no anchors);
- :mod:`.cvae` — the conditional VAE (K samples from its prior).

This module is the registry only and imports no kind: the kinds import the heads
(:mod:`mp_planner.models.network`), which read the config, which reads this registry.
Importing :mod:`mp_planner.models` registers every kind, before any module of the package is
used; :data:`mp_planner.models.MODEL_KINDS` names them. A new kind is one more module here,
imported there.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch
    from torch import nn


class ModelKind:
    """One model kind.

    Attributes:
        name: the kind's name (``ModelConfig.kind``, the predictor and ``mpc-<name>`` policy).
        uses_anchors: the head adds fixed anchors [K, T, 2] to its offsets.
        has_covariance: Σ is learned (else the mixture's Σ is 0: point predictions).
        one_trajectory: K must be 1.
        draws_samples: predictions are samples (the predictor's ``samples=`` applies).
    """

    name: str
    uses_anchors: bool = False
    has_covariance: bool = False
    one_trajectory: bool = False
    draws_samples: bool = False

    @property
    def default_modes(self) -> int:
        """K when none is given."""
        return 1 if self.one_trajectory else 16

    def make_head(self, config, anchors: torch.Tensor | None) -> nn.Module:
        """The head of ``config`` (a :class:`~mp_planner.models.config.ModelConfig`, which
        reads this registry: hence no import of it here): ``head(feature [A, hidden],
        speed [A])`` -> the kind's outputs."""
        raise NotImplementedError

    def loss(
        self, model: nn.Module, batch: dict[str, torch.Tensor], assignment: str
    ) -> dict[str, torch.Tensor]:
        """The training loss on a collated batch (``model`` may be wrapped in DDP)."""
        raise NotImplementedError

    def mixture(
        self,
        net: nn.Module,
        batch: dict[str, torch.Tensor],
        generator: torch.Generator | None,
        samples: int | None,
    ) -> dict[str, torch.Tensor]:
        """``probs`` [A, K], ``means`` [A, K, T, 2], ``covariances`` [A, K, T, 2, 2]."""
        raise NotImplementedError


KINDS: dict[str, ModelKind] = {}
"""Every registered kind by name, in registration order."""


def register_kind(kind: ModelKind) -> ModelKind:
    if kind.name in KINDS:
        raise ValueError(f"model kind {kind.name!r} is registered already")
    KINDS[kind.name] = kind
    return kind


def get_kind(name: str) -> ModelKind:
    """The registered kind ``name``; ValueError names the known ones."""
    try:
        return KINDS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(KINDS)}") from None
