"""Which predicted modes constrain which branch of the contingency plan, and with what risk.

Relevance. A mode whose 3σ tube never comes within reach of the ego over the horizon — farther
from the ego's current centre than it can drive by step t (v₀ t + ½ a_max t²), or farther
from its route than the lane limit lets the ego's centre go — gets no rows: every reachable
ego position satisfies its rows at any risk ε_k ≥ 1.35e-3 (Φ⁻¹(1 − 1.35e-3) = 3), so dropping
them changes neither the plan nor the bound below.

Conflict. A relevant mode *conflicts* when its mean footprint enters the ego's lane band ahead
of the ego within the distance the ego can reach: it may take the space the ego drives into.
A mode that stays out of the band, stays behind, or stops before it does not. With
``lane_ahead`` given, a mode whose mean is in the ego's lane ahead at any step of the horizon
conflicts too, however far ahead: those are the modes whose rows hold the ego behind them (the
rows' "stay on this side" case), so only a branch of their own frees the others of them.

Scenarios. Up to B − 1 *critical* agents (conflicting mass q_j = Σ_{k conflicting} π_jk in
(0, 1)) get a branch each: branch g carries agent j_g's conflicting modes; branch 0 carries
none of the critical agents' conflicting modes ("nobody critical takes the ego's space"). Every
branch carries every other kept, relevant mode: the clear modes of the critical agents and
every mode of the others. The shared steps (the trunk) carry every kept, relevant mode. Branch
weights are the scenarios' probabilities under independent agents: w₀ = Π_g (1 − q_g),
w_g = q_g Π_{h≠g} (1 − q_h), normalized.

Bound (per agent j, per step t, as for the single trajectory: every row is a chance
constraint on its own). Assume the ego observes by the end of the trunk which scenario
happens, and then follows that branch, and that the agents' modes are independent. For mode
k of agent j let V_k be the event that the realized agent violates k's row at t. If k's rows
are on the branch the ego follows, P(V_k | k) ≤ ε_k (the Gaussian tightening). That holds for
every mode that every branch carries. The one exception is a conflicting mode of a critical
agent j_g: it is on branch g only, which the ego follows unless another critical agent h
conflicts too (probability ≤ Σ_{h≠g} q_h by the union bound). So

    P(collision row of j violated) = Σ_k π_jk P(V_k | k)
                                  ≤ Σ_k π_jk ε_k + q_j Σ_{h≠j critical} q_h,

and the planner allocates each critical agent the budget ε − c_j with the charge
c_j = q_j Σ_{h≠j} q_h (``allocate_risk`` keeps Σ_k π_jk ε_k ≤ ε − c_j), the others ε; a
critical set is only accepted while every c_j ≤ ``charge_fraction`` · ε. Hence every agent's
bound is Σ_k π_jk ε_k + c_j ≤ ε, the mixture bound of the single trajectory. (q_j counts the
dropped conflicting modes too, so it bounds the conflicting mass whatever is dropped.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.planning.chance import allocate_risk

RELEVANCE_SIGMAS = 3.0
MIN_RISK = 1.35e-3  # Φ(−3): the smallest ε_k for which the relevance test is exact
UNUSED_WEIGHT = 1.0e-3  # a branch without a critical agent: a copy of branch 0, nearly free


@dataclass(frozen=True)
class ModeGeometry:
    """Where the predicted modes go relative to the ego, for the tests above.

    Attributes:
        relevant: [A, K] the 3σ tube comes within reach of the ego.
        conflict: [A, K] the mean footprint enters the ego's band ahead.
    """

    relevant: np.ndarray
    conflict: np.ndarray


def mode_geometry(
    means: np.ndarray,
    covariances: np.ndarray,
    agent_radius: np.ndarray,
    agent_half_width: np.ndarray,
    route_s: np.ndarray,
    route_d: np.ndarray,
    ego_s: float,
    ego_speed: float,
    ego_radius: float,
    ego_half_length: float,
    ego_half_width: float,
    band: float,
    max_acceleration: float,
    dt: float,
    margin: np.ndarray,
    lane_ahead: np.ndarray | None = None,
) -> ModeGeometry:
    """Relevance and conflict of every mode (see the module docstring).

    Args:
        means: [A, K, N, 2] predicted centres relative to the ego's current centre, metres,
            over the horizon N.
        covariances: [A, K, N, 2, 2] m².
        agent_radius: [A] circumradius of each agent's box; agent_half_width: [A], metres.
        route_s, route_d: [A, K, N] arc length and lateral offset of each mean on the route.
        ego_s: the ego's arc length now; ego_speed: m/s.
        ego_radius, ego_half_length, ego_half_width: the ego's box, metres.
        band: how far the ego's centre may leave the route (lane limit + slack cap), metres.
        max_acceleration: m/s²; dt: s.
        margin: [A, K, N] base margin + substep margin bound, metres.
        lane_ahead: [A, K, N] bool, the mean in the ego's lane ahead (None: not used).
    """
    n = means.shape[2]
    t = dt * np.arange(1, n + 1)
    reach = ego_speed * t + 0.5 * max_acceleration * t**2  # [N] how far it can get
    sigma = np.sqrt(np.maximum(np.linalg.eigvalsh(covariances)[..., -1], 0.0))  # [A, K, N]
    clearance = ego_radius + agent_radius[:, None, None] + margin + RELEVANCE_SIGMAS * sigma
    near_ego = np.linalg.norm(means, axis=-1) <= reach + clearance
    near_route = np.abs(route_d) <= band + clearance
    relevant = (near_ego & near_route).any(axis=-1)
    ahead = (route_s >= ego_s - ego_half_length) & (
        route_s <= ego_s + reach + ego_half_length + agent_radius[:, None, None]
    )
    in_band = np.abs(route_d) <= band + ego_half_width + agent_half_width[:, None, None]
    enters = ahead & in_band & near_ego
    if lane_ahead is not None:
        enters = enters | lane_ahead
    conflict = relevant & enters.any(axis=-1)
    return ModeGeometry(relevant=relevant, conflict=conflict)


@dataclass(frozen=True)
class ScenarioTree:
    """Which modes constrain which branch, with the branch weights and per-mode risks.

    Attributes:
        member: [B, A, K] mode (a, k) has rows on branch b's own (post-trunk) nodes.
        trunk: [A, K] mode has rows on the shared nodes (every kept, relevant mode).
        weight: [B] branch probabilities (sum 1).
        risks: [A, K] ε_k (1: dropped).
        charge: [A] c_j of the bound (0 for agents without a branch of their own).
        critical: [B] agent index of branch b's scenario (−1 for branch 0 and unused ones).
        conflict_mass: [A] q_j.
    """

    member: np.ndarray
    trunk: np.ndarray
    weight: np.ndarray
    risks: np.ndarray
    charge: np.ndarray
    critical: np.ndarray
    conflict_mass: np.ndarray

    def bound(self, probs: np.ndarray) -> np.ndarray:
        """[A] Σ_k π_k ε_k + c_j over the constrained modes: the bound on each agent's risk.

        Modes without rows (dropped or irrelevant) count with their whole mass only if
        dropped; irrelevant ones are implied by the reachable set (module docstring).
        """
        return np.sum(probs * np.minimum(self.risks, 1.0), axis=1) + self.charge


def build_tree(
    probs: np.ndarray,
    geometry: ModeGeometry,
    branches: int,
    epsilon: float,
    drop_fraction: float,
    charge_fraction: float = 0.5,
) -> ScenarioTree:
    """Scenario branches over the most critical agents (module docstring).

    Args:
        probs: [A, K] π; geometry: from :func:`mode_geometry`.
        branches: B ≥ 1 (1: the single trajectory, every mode on it).
        epsilon: per-agent risk budget; drop_fraction: share of it dropped modes may use.
        charge_fraction: largest share of ε a critical agent's charge may take.
    """
    a, k = probs.shape
    conflict = geometry.conflict
    q = np.sum(np.where(conflict, probs, 0.0), axis=1)  # [A] includes droppable modes
    critical: list[int] = []
    if branches > 1:
        for j in np.argsort(-q, kind="stable"):
            if not 0.0 < q[j] < 1.0 or len(critical) == branches - 1:
                continue
            trial = [*critical, int(j)]
            charges = [q[g] * (q[trial].sum() - q[g]) for g in trial]
            if max(charges) <= charge_fraction * epsilon:
                critical = trial
    charge = np.zeros(a)
    for g in critical:
        charge[g] = q[g] * (q[critical].sum() - q[g])
    risks = (
        np.stack(
            [
                allocate_risk(probs[j], epsilon - charge[j], drop_fraction, conflict[j])
                for j in range(a)
            ]
        )
        if a
        else np.zeros((0, k))
    )
    if a and (risks < MIN_RISK).any():
        raise AssertionError("a kept mode's risk fell below the relevance test's 3σ")
    trunk = (risks < 1.0) & geometry.relevant
    is_critical = np.zeros(a, dtype=bool)
    is_critical[critical] = True
    shared = trunk & ~(conflict & is_critical[:, None])  # on every branch
    member = np.broadcast_to(shared, (branches, a, k)).copy()
    weight = np.full(branches, UNUSED_WEIGHT)
    crit = np.full(branches, -1)
    stay = np.prod(1.0 - q[critical]) if critical else 1.0
    weight[0] = stay
    for g, j in enumerate(critical, start=1):
        member[g, j] |= trunk[j] & conflict[j]
        weight[g] = q[j] * stay / (1.0 - q[j])
        crit[g] = j
    weight = weight / weight.sum()
    return ScenarioTree(member, trunk, weight, risks, charge, crit, q)
