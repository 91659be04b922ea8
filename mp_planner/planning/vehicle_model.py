"""The kinematic bicycle that highway-env integrates, at the policy step, and its linearization.

State x = (x [m], y [m], ψ [rad], v [m/s]); input u = (a [m/s²], δ [rad]). highway-env's
``Vehicle.step`` integrates, with explicit Euler at the simulation step h (1/15 s in the
presets),

    β = atan(½ tan δ),  ẋ = v cos(ψ + β),  ẏ = v sin(ψ + β),  ψ̇ = v sin β / (L/2),  v̇ = a,

and holds u for the whole policy step (``substeps`` simulation steps). The model repeats
exactly that, so with the same inputs it reproduces the simulator (up to highway-env's speed
clip at ±40 m/s, which a planner never reaches).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.types import Dynamics

STATE_DIM = 4
INPUT_DIM = 2


@dataclass(frozen=True)
class BicycleModel:
    """Discrete-time bicycle over one policy step.

    Attributes:
        length: vehicle length L, metres (highway-env uses it as the wheelbase).
        dt: policy step, seconds.
        substeps: Euler steps per policy step.
        max_acceleration: |a| bound, m/s² (ContinuousAction's range).
        max_steering: |δ| bound, rad (ContinuousAction's range).

    The defaults are the presets' (:mod:`envs.scenarios`); a planner takes the values of the
    env it drives from the scene (:meth:`from_dynamics`).
    """

    length: float = 5.0
    dt: float = 0.2
    substeps: int = 3
    max_acceleration: float = 5.0
    max_steering: float = np.pi / 4

    @classmethod
    def from_dynamics(cls, dynamics: Dynamics, length: float = 5.0) -> BicycleModel:
        """The model of a simulator with ``dynamics`` for a vehicle ``length`` metres long."""
        return cls(
            length=float(length),
            dt=dynamics.dt,
            substeps=dynamics.substeps,
            max_acceleration=dynamics.max_acceleration,
            max_steering=dynamics.max_steering,
        )

    def matches(self, dynamics: Dynamics, length: float) -> bool:
        """Whether this model is the one :meth:`from_dynamics` would build."""
        return self == BicycleModel.from_dynamics(dynamics, length)

    @property
    def h(self) -> float:
        """Simulation step, seconds."""
        return self.dt / self.substeps

    def _derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        beta = np.arctan(0.5 * np.tan(u[..., 1]))
        psi, v = x[..., 2], x[..., 3]
        return np.stack(
            [
                v * np.cos(psi + beta),
                v * np.sin(psi + beta),
                v * np.sin(beta) / (self.length / 2),
                u[..., 0],
            ],
            axis=-1,
        )

    def step(self, state: np.ndarray, control: np.ndarray) -> np.ndarray:
        """State after one policy step.

        Args:
            state: [..., 4] (x, y, ψ, v).
            control: [..., 2] (a, δ), held for the step.

        Returns:
            [..., 4].
        """
        x = np.asarray(state, dtype=float)
        u = np.asarray(control, dtype=float)
        for _ in range(self.substeps):
            x = x + self.h * self._derivative(x, u)
        return x

    def rollout(self, state: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """States [N + 1, 4] from ``state`` [4] under ``controls`` [N, 2]."""
        states = [np.asarray(state, dtype=float)]
        for u in np.asarray(controls, dtype=float):
            states.append(self.step(states[-1], u))
        return np.stack(states)

    def _substep_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians [..., 4, 4] and [..., 4, 2] of one Euler substep x + h f(x, u)."""
        h, half = self.h, self.length / 2
        tan_d = np.tan(u[..., 1])
        beta = np.arctan(0.5 * tan_d)
        dbeta = 0.5 / np.cos(u[..., 1]) ** 2 / (1.0 + 0.25 * tan_d**2)
        psi, v = x[..., 2], x[..., 3]
        c, s = np.cos(psi + beta), np.sin(psi + beta)
        jx = np.broadcast_to(np.eye(STATE_DIM), (*x.shape[:-1], 4, 4)).copy()
        jx[..., 0, 2] = -h * v * s
        jx[..., 0, 3] = h * c
        jx[..., 1, 2] = h * v * c
        jx[..., 1, 3] = h * s
        jx[..., 2, 3] = h * np.sin(beta) / half
        ju = np.zeros((*x.shape[:-1], 4, 2))
        ju[..., 0, 1] = -h * v * s * dbeta
        ju[..., 1, 1] = h * v * c * dbeta
        ju[..., 2, 1] = h * v * np.cos(beta) * dbeta / half
        ju[..., 3, 0] = h
        return jx, ju

    def linearize(
        self, states: np.ndarray, controls: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Affine model x' ≈ A x + B u + c of one policy step about each (state, control).

        Args:
            states: [N, 4] linearization states.
            controls: [N, 2] linearization inputs.

        Returns:
            A [N, 4, 4], B [N, 4, 2], c [N, 4], exact at the linearization points.
        """
        x = np.asarray(states, dtype=float)
        u = np.asarray(controls, dtype=float)
        a_mat = np.broadcast_to(np.eye(STATE_DIM), (*x.shape[:-1], 4, 4)).copy()
        b_mat = np.zeros((*x.shape[:-1], 4, 2))
        xi = x
        for _ in range(self.substeps):
            jx, ju = self._substep_jacobians(xi, u)
            a_mat = jx @ a_mat
            b_mat = jx @ b_mat + ju
            xi = xi + self.h * self._derivative(xi, u)
        offset = xi - np.einsum("nij,nj->ni", a_mat, x) - np.einsum("nij,nj->ni", b_mat, u)
        return a_mat, b_mat, offset
