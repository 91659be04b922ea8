"""The ``Prediction`` record: a Gaussian mixture over each agent's future, world frame.

For agent a, mode k and future step t (t = 1..T, ``dt`` seconds apart, step 1 being ``dt``
after the scene's current step):

    p(s_a) = Σ_k π_ak Π_t N(s_at | μ_akt, Σ_akt)

with mixture weights fixed over time, as in MultiPath. Positions are metres in the world frame
of :mod:`mp_planner.types`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.types import ArrayRecord

LOG_2PI = float(np.log(2.0 * np.pi))


def logsumexp(x: np.ndarray, axis: int) -> np.ndarray:
    """log Σ exp(x) along ``axis``, stable for large magnitudes; -inf where all are -inf."""
    m = np.max(x, axis=axis, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):  # log 0 = -inf where every term is -inf, as documented
        out = np.log(np.sum(np.exp(x - m_safe), axis=axis, keepdims=True)) + m_safe
    return np.squeeze(out, axis=axis)


@dataclass(frozen=True, eq=False)
class Prediction(ArrayRecord):
    """Multimodal futures of A agents.

    Attributes:
        track_ids: [A] int64, the agents' track ids in the scene predicted from.
        probs: [A, K] mixture weights π, each row summing to 1.
        means: [A, K, T, 2] μ, metres.
        covariances: [A, K, T, 2, 2] Σ, m², symmetric positive semi-definite.
        dt: seconds between steps.
    """

    track_ids: np.ndarray
    probs: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    dt: float = 0.2

    @classmethod
    def deterministic(cls, track_ids: np.ndarray, means: np.ndarray, dt: float) -> Prediction:
        """One certain trajectory per agent: K = 1, π = 1, Σ = 0; ``means`` [A, T, 2]."""
        a, t = means.shape[:2]
        return cls(
            track_ids=track_ids,
            probs=np.ones((a, 1)),
            means=means[:, None],
            covariances=np.zeros((a, 1, t, 2, 2)),
            dt=dt,
        )

    @property
    def num_agents(self) -> int:
        return self.probs.shape[0]

    @property
    def num_modes(self) -> int:
        return self.probs.shape[1]

    @property
    def horizon(self) -> int:
        """T, future steps."""
        return self.means.shape[2]

    def validate(self, atol: float = 1e-5, context: str = "") -> Prediction:
        """Checks shapes, finiteness, π on the simplex and Σ symmetric PSD; returns self.

        Args:
            context: prefixed to the error, e.g. ``"merge step 3"``.

        Raises:
            ValueError: naming the first agent, mode and step that breaks an invariant.
        """
        try:
            return self._check(atol)
        except ValueError as err:
            if not context:
                raise
            raise ValueError(f"{context}: {err}") from err

    def _check(self, atol: float) -> Prediction:
        a, k = self.probs.shape
        if self.track_ids.shape != (a,):
            raise ValueError(f"track_ids has shape {self.track_ids.shape}, expected ({a},)")
        if self.means.ndim != 4 or self.means.shape[:2] != (a, k) or self.means.shape[3] != 2:
            raise ValueError(f"means has shape {self.means.shape}, expected ({a}, {k}, T, 2)")
        t = self.means.shape[2]
        if self.covariances.shape != (a, k, t, 2, 2):
            raise ValueError(
                f"covariances has shape {self.covariances.shape}, expected ({a}, {k}, {t}, 2, 2)"
            )
        for name in ("probs", "means", "covariances"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                where = f"mode {idx[1]}" + (f", look-ahead step {idx[2]}" if len(idx) > 2 else "")
                raise ValueError(
                    f"{name} of agent {self.track_ids[idx[0]]} is not finite ({where})"
                )
        if (self.probs < -atol).any():
            raise ValueError(
                f"negative mode probability at {tuple(np.argwhere(self.probs < -atol)[0])}"
            )
        sums = self.probs.sum(axis=1)
        off = np.flatnonzero(np.abs(sums - 1.0) > atol)
        if len(off):
            raise ValueError(f"probs of agent {off[0]} sum to {sums[off[0]]}, not 1")
        cov = self.covariances
        asym = np.abs(cov[..., 0, 1] - cov[..., 1, 0]) > atol
        if asym.any():
            raise ValueError(
                f"covariance not symmetric at (agent, mode, step) {tuple(np.argwhere(asym)[0])}"
            )
        # a symmetric 2x2 matrix is PSD iff its trace and determinant are >= 0
        det = cov[..., 0, 0] * cov[..., 1, 1] - cov[..., 0, 1] * cov[..., 1, 0]
        scale = np.maximum(1.0, np.abs(cov[..., 0, 0] + cov[..., 1, 1])) ** 2
        not_psd = (cov[..., 0, 0] < -atol) | (cov[..., 1, 1] < -atol) | (det < -atol * scale)
        if not_psd.any():
            raise ValueError(
                f"covariance not positive semi-definite at (agent, mode, step) "
                f"{tuple(np.argwhere(not_psd)[0])}"
            )
        return self

    def top(self, k: int) -> Prediction:
        """The ``k`` most likely modes of each agent, most likely first.

        The weights are kept as they are (not renormalized), so they may sum to less than 1;
        such a Prediction describes part of the mixture and does not ``validate()``.
        """
        if not 1 <= k <= self.num_modes:
            raise ValueError(f"k must be in [1, {self.num_modes}], got {k}")
        order = np.argsort(-self.probs, axis=1, kind="stable")[:, :k]  # [A, k]
        rows = np.arange(self.num_agents)[:, None]
        return Prediction(
            track_ids=self.track_ids,
            probs=self.probs[rows, order],
            means=self.means[rows, order],
            covariances=self.covariances[rows, order],
            dt=self.dt,
        )

    def most_likely(self) -> Prediction:
        """The most likely mode of each agent as a certain prediction (K = 1, π = 1, Σ = 0).

        The MAP-trajectory ablation: what a planner sees when it trusts one mode and ignores
        the mixture's uncertainty.
        """
        best = np.argmax(self.probs, axis=1) if self.num_agents else np.zeros(0, dtype=int)
        return Prediction.deterministic(
            self.track_ids, self.means[np.arange(self.num_agents), best], self.dt
        )

    def occupancy(self, t: int, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Probability mass of each agent in the cells of a regular grid at step ``t``.

        The paper's point: a Gaussian mixture gives an occupancy grid in closed form. The mass
        of a cell of side h is approximated by h² · N(centre | μ, Σ + h²/12 · I) — the
        density smoothed by the cell's own uniform spread (variance h²/12 per axis), which also
        gives point predictions (Σ = 0) a proper grid.

        Args:
            t: step, 0-based (t = 0 is ``dt`` after the scene).
            xs: [Nx] cell centres along world x, metres, equally spaced.
            ys: [Ny] cell centres along world y, same spacing.

        Returns:
            [A, Ny, Nx] mass per cell; each agent's grid sums to ≈ 1 when it covers the mixture
            (within 2 % for a point prediction, whose smoothed density is narrow for the grid).
        """
        if not 0 <= t < self.horizon:
            raise ValueError(f"t must be in [0, {self.horizon - 1}], got {t}")
        xs, ys = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
        steps = np.concatenate([np.diff(xs), np.diff(ys)])
        if len(xs) < 2 or len(ys) < 2 or not np.allclose(steps, steps[0]) or steps[0] <= 0:
            raise ValueError("xs and ys must be >= 2 increasing, equally spaced cell centres")
        h = float(steps[0])
        cov = self.covariances[:, :, t] + (h * h / 12.0) * np.eye(2)  # [A, K, 2, 2]
        det = cov[..., 0, 0] * cov[..., 1, 1] - cov[..., 0, 1] * cov[..., 1, 0]
        dx = xs[None, None, None, :] - self.means[:, :, t, 0, None, None]  # [A, K, 1, Nx]
        dy = ys[None, None, :, None] - self.means[:, :, t, 1, None, None]  # [A, K, Ny, 1]
        c = cov[..., None, None, :, :]
        q = (c[..., 1, 1] * dx**2 - 2 * c[..., 0, 1] * dx * dy + c[..., 0, 0] * dy**2) / det[
            ..., None, None
        ]
        density = np.exp(-0.5 * q) / (2 * np.pi * np.sqrt(det))[..., None, None]
        return h * h * np.einsum("ak,akyx->ayx", self.probs, density)

    def log_prob(
        self, trajectories: np.ndarray, mask: np.ndarray | None = None, jitter: float = 0.0
    ) -> np.ndarray:
        """log p(trajectory) of each agent under the whole mixture, nats.

        Args:
            trajectories: [A, T, 2] realized positions, metres.
            mask: [A, T] bool, steps to score (default: all).
            jitter: m², added to each Σ's diagonal (Σ = 0 has no density).

        Returns:
            [A] log-likelihoods; divide by 2 × (scored steps) for the paper's per-dimension LL.

        Raises:
            ValueError: a scored Σ (plus jitter) is singular.
        """
        if trajectories.shape != (self.num_agents, self.horizon, 2):
            raise ValueError(
                f"trajectories has shape {trajectories.shape}, "
                f"expected ({self.num_agents}, {self.horizon}, 2)"
            )
        if mask is None:
            mask = np.ones(trajectories.shape[:2], dtype=bool)
        cov = self.covariances + jitter * np.eye(2)
        det = cov[..., 0, 0] * cov[..., 1, 1] - cov[..., 0, 1] * cov[..., 1, 0]  # [A, K, T]
        scored = np.broadcast_to(mask[:, None, :], det.shape)
        if (det[scored] <= 0).any():
            raise ValueError("a scored covariance is singular: pass jitter > 0 for Σ = 0")
        safe_det = np.where(scored, det, 1.0)
        diff = trajectories[:, None] - self.means  # [A, K, T, 2]
        # Σ⁻¹ of a 2x2 matrix in closed form
        q = (
            cov[..., 1, 1] * diff[..., 0] ** 2
            - 2 * cov[..., 0, 1] * diff[..., 0] * diff[..., 1]
            + cov[..., 0, 0] * diff[..., 1] ** 2
        ) / safe_det
        step_ll = -0.5 * (q + np.log(safe_det) + 2 * LOG_2PI)  # [A, K, T]
        per_mode = np.sum(np.where(scored, step_ll, 0.0), axis=-1)  # [A, K]
        with np.errstate(divide="ignore"):
            log_pi = np.log(self.probs)
        return logsumexp(log_pi + per_mode, axis=1)
