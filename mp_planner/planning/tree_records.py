"""The tree QP's records (:mod:`.tree_qp`): its shape, the data of one step, the cost weights,
the limits and the solution."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TreeShape:
    """Sizes of the tree: horizon N, commitment C (1 ≤ C ≤ N), branches B, rows per node R."""

    horizon: int
    commit: int
    branches: int
    rows: int

    def __post_init__(self) -> None:
        if not 1 <= self.commit <= self.horizon:
            raise ValueError(f"commit steps must lie in [1, {self.horizon}], got {self.commit}")
        if self.branches < 1 or self.rows < 1:
            raise ValueError(f"branches and rows must be >= 1, got {self.branches}, {self.rows}")

    @property
    def nodes(self) -> int:
        return self.commit + self.branches * (self.horizon - self.commit)

    def node(self, branch: int, step: int) -> int:
        """Node index of ``step`` (1..N) on ``branch``."""
        if step <= self.commit:
            return step - 1
        return self.commit + branch * (self.horizon - self.commit) + step - self.commit - 1

    def path(self, branch: int) -> np.ndarray:
        """[N] node indices of steps 1..N along ``branch``."""
        return np.array([self.node(branch, k) for k in range(1, self.horizon + 1)])

    def parents(self) -> np.ndarray:
        """[V] parent node of each node, −1 for the first (whose parent is x₀)."""
        parent = np.full(self.nodes, -1)
        for b in range(self.branches):
            p = self.path(b)
            parent[p[1:]] = p[:-1]
        return parent

    def steps(self) -> np.ndarray:
        """[V] the step (1..N) of each node."""
        step = np.zeros(self.nodes, dtype=int)
        for b in range(self.branches):
            step[self.path(b)] = np.arange(1, self.horizon + 1)
        return step


@dataclass
class TreeData:
    """One step's values of the QP, per node v / edge v (see the module docstring).

    Attributes:
        x0: [4] current state (ego-centred frame).
        a_mats, b_mats, offsets: [V, 4, 4], [V, 4, 2], [V, 4] dynamics of edge v.
        weight: [V] cost weight of each node (summed probability of the branches through it).
        lane_normal, lane_offset: [V, 2], [V] lateral direction of the reference and nᵀp_ref.
        heading_ref, speed_ref: [V] rad, m/s.
        steering_limit: [V] |δ| bound of edge v, rad.
        row_normals: [V, R, 2]; row_bounds: [V, R] (−inf: inactive).
        u_prev: [2] control applied last step.
        lateral_limit, lateral_cap: metres (how far off the reference the centre may be, and
            how much further with slack).
    """

    x0: np.ndarray
    a_mats: np.ndarray
    b_mats: np.ndarray
    offsets: np.ndarray
    weight: np.ndarray
    lane_normal: np.ndarray
    lane_offset: np.ndarray
    heading_ref: np.ndarray
    speed_ref: np.ndarray
    steering_limit: np.ndarray
    row_normals: np.ndarray
    row_bounds: np.ndarray
    u_prev: np.ndarray
    lateral_limit: float
    lateral_cap: float


@dataclass(frozen=True)
class TreeWeights:
    """Cost weights per node (scaled by the node's probability) and the slack penalties."""

    lateral: float = 1.0  # [1/m2]
    heading: float = 2.0  # [1/rad2]
    speed: float = 0.5  # [s2/m2]
    acceleration: float = 0.02  # [s4/m2]
    steering: float = 0.5  # [1/rad2]
    acceleration_rate: float = 0.1
    steering_rate: float = 5.0
    slack: float = 300.0  # [1/m] per node, on its worst collision row
    lateral_slack: float = 1000.0  # [1/m] leaving the lane costs more than a collision row


@dataclass(frozen=True)
class TreeLimits:
    """Hard bounds: acceleration range [m/s²], jerk [m/s³], steering rate [rad/s], dt [s]."""

    acceleration_range: tuple[float, float]
    max_jerk: float
    max_steering_rate: float
    dt: float


@dataclass
class TreeSolution:
    """states [V, 4], controls [V, 2], collision and lane slack [V] (metres); status; solve
    seconds."""

    states: np.ndarray
    controls: np.ndarray
    slack: np.ndarray
    lateral_slack: np.ndarray
    status: str
    seconds: float
    cost: float
