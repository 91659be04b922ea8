"""The paper's toy experiment (Sec. "Toy experiment: 3-way intersection", Fig. 3).

Generator: three paths from a common start — left, middle, right — chosen with probabilities
{0.3, 0.5, 0.2} (the *intent* uncertainty). Each sample's path is perturbed by the paper's
control noise y = sin(ωt + φ), ω ~ U(0, 2) rad/s, φ ~ U(−π, π), applied as a lateral offset
along the path's left normal, shifted to start at zero so that every sample leaves the common
start: d(t) = sin(ωt + φ) − sin φ metres. Each waypoint then gets i.i.d. Gaussian observation
noise of σ_n = 0.1 m per coordinate, so that the trajectory density exists in R^{2T}.
T = 15 steps of 0.2 s (3 s), as the product's step; the paths drive 10 m/s and the side ones
turn ±60° at a constant yaw rate.

Reference likelihoods (nats per dimension, the paper's LL: log p / 2T):

- *Bayes optimum*: E log p(y) of the generator itself, p(y) = Σ_b π_b E_{ω,φ} N(y; f_b(ω, φ),
  σ_n² I), the inner expectation by a tensor quadrature over ω (midpoint rule) and φ
  (periodic trapezoid rule). Along the path the noise does not depend on (ω, φ), so only the
  T lateral residuals enter the quadrature. Reported with its Monte Carlo error (over test
  samples) and its quadrature error (the change from the half grid);
- *per-step Gaussian optimum*: the same mixture with each branch and step replaced by the
  moment-matched Gaussian N(c_bt + E[d_t] n_bt, Var[d_t] n nᵀ + σ_n² I) — the best that any
  mixture of per-step independent Gaussians with the true weights reaches, the family
  MultiPath's output belongs to. Closed form: E[d_t] = 0, Var[d_t] = 1 − sin(2t) / (2t).

Models, the driving models' own heads and losses on a trivial input (a constant agent
feature: the scene CNN has nothing to see): MultiPath with K = 3 anchors, each the average of
one branch's samples (as the paper); Regression μ,Σ; Min-of-K (K = 5) μ,Σ; a CVAE, whose LL
is that of a Gaussian kernel density estimate on its samples (the paper's KDE), with the
bandwidth picked on validation samples.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.special import logsumexp
from tqdm import tqdm

from mp_planner.cli import non_negative_int
from mp_planner.io import write_json_atomic
from mp_planner.metrics.prediction import mixture_log_prob
from mp_planner.models.config import ModelConfig
from mp_planner.models.losses import cvae_loss, mixture_loss
from mp_planner.models.network import CVAEHead, MixtureHead
from mp_planner.models.outputs import covariance_from

BRANCHES = ("left", "middle", "right")
TRUE_PROBS = np.array([0.3, 0.5, 0.2])
HORIZON = 15  # T steps
DT = 0.2  # [s]
SPEED = 10.0  # [m/s]
TURN = math.radians(60.0)  # heading change of the side paths over the horizon
OMEGA_RANGE = (0.0, 2.0)  # [rad/s]
NOISE_SIGMA = 0.1  # σ_n [m] per coordinate and waypoint


@dataclass(frozen=True)
class ToySamples:
    """Trajectories of the generator.

    Attributes:
        futures: [M, T, 2] positions at t = DT, ..., T·DT (metres; the start is the origin).
        branch: [M] index into :data:`BRANCHES`.
        omega: [M] rad/s; phase: [M] rad.
    """

    futures: np.ndarray
    branch: np.ndarray
    omega: np.ndarray
    phase: np.ndarray


def times() -> np.ndarray:
    """[T] seconds of the future steps."""
    return DT * np.arange(1, HORIZON + 1)


def centre_paths() -> tuple[np.ndarray, np.ndarray]:
    """The three unperturbed paths [3, T, 2] (metres) and their left normals [3, T, 2]."""
    t_fine = np.linspace(0.0, HORIZON * DT, 20 * HORIZON + 1)
    paths, normals = [], []
    for turn in (TURN, 0.0, -TURN):
        heading = turn * t_fine / t_fine[-1]
        step = np.diff(t_fine)[0] * SPEED
        direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        xy = np.concatenate(
            [[[0.0, 0.0]], np.cumsum(0.5 * (direction[1:] + direction[:-1]) * step, 0)]
        )
        at = np.searchsorted(t_fine, times() - 1e-9)
        paths.append(xy[at])
        normals.append(np.stack([-np.sin(heading[at]), np.cos(heading[at])], axis=-1))
    return np.stack(paths), np.stack(normals)


def lateral_offset(omega: np.ndarray, phase: np.ndarray, t: np.ndarray) -> np.ndarray:
    """d(t) = sin(ωt + φ) − sin φ [..., T] for ω, φ [...] and t [T]."""
    omega, phase = np.asarray(omega)[..., None], np.asarray(phase)[..., None]
    return np.sin(omega * t + phase) - np.sin(phase)


def sample(count: int, seed: int, probs: np.ndarray = TRUE_PROBS) -> ToySamples:
    """``count`` trajectories of the generator (seeded)."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    rng = np.random.default_rng(seed)
    branch = rng.choice(len(BRANCHES), size=count, p=probs)
    omega = rng.uniform(*OMEGA_RANGE, size=count)
    phase = rng.uniform(-np.pi, np.pi, size=count)
    paths, normals = centre_paths()
    d = lateral_offset(omega, phase, times())  # [M, T]
    futures = paths[branch] + d[..., None] * normals[branch]
    futures = futures + rng.normal(0.0, NOISE_SIGMA, size=futures.shape)
    return ToySamples(futures, branch, omega, phase)


# -- reference likelihoods -------------------------------------------------------------------


def quadrature_grid(omega_nodes: int, phase_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (ω [G], φ [G]) of the tensor rule; every node has weight 1 / G."""
    lo, hi = OMEGA_RANGE
    omega = lo + (hi - lo) * (np.arange(omega_nodes) + 0.5) / omega_nodes
    phase = -np.pi + 2.0 * np.pi * np.arange(phase_nodes) / phase_nodes
    om, ph = np.meshgrid(omega, phase, indexing="ij")
    return om.ravel(), ph.ravel()


def _residuals(futures: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per branch: lateral [3, M, T] and along-path [3, M, T] residuals from its centre path."""
    paths, normals = centre_paths()
    diff = futures[None] - paths[:, None]  # [3, M, T, 2]
    lateral = np.einsum("bmti,bti->bmt", diff, normals)
    tangent = np.stack([normals[..., 1], -normals[..., 0]], axis=-1)
    along = np.einsum("bmti,bti->bmt", diff, tangent)
    return lateral, along


def _gauss_log(sq: np.ndarray, dims: int, sigma: float) -> np.ndarray:
    return -0.5 * sq / sigma**2 - dims * math.log(math.sqrt(2.0 * math.pi) * sigma)


def _log_mean_kernel(points: np.ndarray, centres: np.ndarray, sigma: float, chunk: int):
    """log mean_g N(points_m; centres_g, σ² I) [M] for points [M, D] and centres [G, D], in
    chunks of points (‖y − x‖² = ‖y‖² − 2 yᵀx + ‖x‖², one matrix product per chunk)."""
    c2 = np.sum(centres**2, axis=1)
    out = np.empty(len(points))
    for start in range(0, len(points), chunk):
        y = points[start : start + chunk]
        sq = np.maximum(np.sum(y**2, 1)[:, None] - 2.0 * y @ centres.T + c2[None], 0.0)
        out[start : start + chunk] = logsumexp(_gauss_log(sq, points.shape[1], sigma), axis=1)
    return out - math.log(len(centres))


def bayes_log_density(
    futures: np.ndarray,
    omega_nodes: int = 256,
    phase_nodes: int = 256,
    probs: np.ndarray = TRUE_PROBS,
    chunk: int = 256,
) -> np.ndarray:
    """log p(y) [M] of the generator for trajectories [M, T, 2], nats (whole trajectory)."""
    om, ph = quadrature_grid(omega_nodes, phase_nodes)
    offsets = lateral_offset(om, ph, times())  # [G, T]
    lateral, along = _residuals(futures)
    out = np.stack(
        [
            math.log(probs[b])
            + _log_mean_kernel(lateral[b], offsets, NOISE_SIGMA, chunk)  # over (ω, φ)
            + _gauss_log(np.sum(along[b] ** 2, 1), HORIZON, NOISE_SIGMA)
            for b in range(3)
        ]
    )
    return logsumexp(out, axis=0)


def offset_moments(omega_nodes: int = 256, phase_nodes: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """E[d_t] and Var[d_t] [T] by the quadrature (closed form: 0 and 1 − sin 2t / 2t)."""
    om, ph = quadrature_grid(omega_nodes, phase_nodes)
    d = lateral_offset(om, ph, times())
    return d.mean(axis=0), d.var(axis=0)


def per_step_gaussian_mixture(omega_nodes: int = 256, phase_nodes: int = 256):
    """The moment-matched mixture: (probs [1, 3], means [1, 3, T, 2], covariances
    [1, 3, T, 2, 2]) with the true weights."""
    paths, normals = centre_paths()
    mean_d, var_d = offset_moments(omega_nodes, phase_nodes)
    means = paths + mean_d[None, :, None] * normals
    cov = var_d[None, :, None, None] * np.einsum("bti,btj->btij", normals, normals)
    cov = cov + NOISE_SIGMA**2 * np.eye(2)
    return TRUE_PROBS[None], means[None], cov[None]


def mixture_ll(probs, means, covariances, futures: np.ndarray) -> np.ndarray:
    """Per-sample log p / 2T [M] of one mixture (shared by every sample) over [M, T, 2]."""
    m = len(futures)
    full = np.ones((m, HORIZON), dtype=bool)
    bc = np.broadcast_to
    return mixture_log_prob(
        bc(probs, (m, *probs.shape[1:])),
        bc(means, (m, *means.shape[1:])),
        bc(covariances, (m, *covariances.shape[1:])),
        futures,
        full,
    ) / (2.0 * HORIZON)


def kde_ll(samples: np.ndarray, futures: np.ndarray, bandwidth: float, chunk: int = 512):
    """Per-sample log p / 2T [M] of an isotropic Gaussian KDE on ``samples`` [S, T, 2]."""
    x = samples.reshape(len(samples), -1)
    y = futures.reshape(len(futures), -1)
    return _log_mean_kernel(y, x, bandwidth, chunk) / x.shape[1]


# -- models ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ToyRun:
    """Sizes of one run (``quick`` for the tests)."""

    train: int = 20_000
    test: int = 4_000
    anchor_samples: int = 100_000
    steps: int = 3_000
    batch: int = 1024
    lr: float = 1e-2
    cvae_samples: int = 4_000
    omega_nodes: int = 256
    phase_nodes: int = 256
    min_of_k_seeds: int = 5

    @staticmethod
    def quick() -> ToyRun:
        return ToyRun(
            train=4_000,
            test=1_000,
            anchor_samples=20_000,
            steps=800,
            cvae_samples=1_000,
            omega_nodes=128,
            phase_nodes=128,
            min_of_k_seeds=2,
        )


HIDDEN = 16


def _feature(count: int) -> torch.Tensor:
    """The trivial input: the same agent feature for every sample."""
    return torch.ones(count, HIDDEN)


def _head_config(kind: str, modes: int) -> ModelConfig:
    return ModelConfig(kind=kind, num_modes=modes, horizon=HORIZON, hidden=HIDDEN)


def branch_anchors(samples: ToySamples) -> np.ndarray:
    """[3, T, 2] anchors: the average of each branch's samples (the paper's K = 3 set)."""
    return np.stack([samples.futures[samples.branch == b].mean(0) for b in range(3)])


def _fit(head: torch.nn.Module, loss_of, futures: np.ndarray, run: ToyRun, seed: int, bar=None):
    """Adam on ``loss_of(head, features [B, hidden], futures [B, T, 2], mask [B, T])``, the
    learning rate annealed to 0 by a cosine (so the last iterate settles instead of jittering
    with the minibatch noise)."""
    opt = torch.optim.Adam(head.parameters(), lr=run.lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=run.steps)
    data = torch.as_tensor(futures, dtype=torch.float32)
    mask = torch.ones(run.batch, HORIZON, dtype=torch.bool)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(run.steps):
        idx = torch.randint(len(data), (run.batch,), generator=gen)
        loss = loss_of(head, _feature(run.batch), data[idx], mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
        schedule.step()
        if bar is not None:
            bar.update()
    return head


def train_mixture(
    kind: str, modes: int, futures: np.ndarray, run: ToyRun, seed: int, anchors=None, bar=None
) -> MixtureHead:
    """One mixture head (multipath with ``anchors``, regression, min-of-k) on the trivial
    input, trained with the driving models' loss (:func:`mixture_loss`, hard assignment)."""
    torch.manual_seed(seed)
    anchor_t = None if anchors is None else torch.as_tensor(anchors, dtype=torch.float32)
    assign_to = "anchors" if anchors is not None else "predictions"

    def loss_of(head, feature, future, mask):
        return mixture_loss(head(feature), future, mask, assign_to=assign_to, anchors=anchor_t)[
            "loss"
        ]

    head = MixtureHead(_head_config(kind, modes), anchor_t)
    return _fit(head, loss_of, futures, run, seed, bar)


@torch.no_grad()
def head_mixture(head: MixtureHead) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(probs [1, K], means [1, K, T, 2], covariances [1, K, T, 2, 2]) of a trained head."""
    out = head(_feature(1))
    cov = covariance_from(out["log_sigma"], out["rho"])
    probs = torch.softmax(out["logits"], -1)
    return probs.double().numpy(), out["mean"].double().numpy(), cov.double().numpy()


def train_cvae(futures: np.ndarray, run: ToyRun, seed: int, bar=None) -> CVAEHead:
    """The driving models' CVAE head on the trivial input (its negative ELBO)."""
    torch.manual_seed(seed)

    def loss_of(head, feature, future, mask):
        return cvae_loss(head, feature, future, mask)["loss"]

    return _fit(CVAEHead(_head_config("cvae", 1)), loss_of, futures, run, seed, bar)


def min_ade(means: np.ndarray, probs: np.ndarray, futures: np.ndarray, top: int) -> float:
    """Mean over samples of the smallest ADE among the ``top`` most likely of K trajectories
    (all of them when K < top); means [K, T, 2], probs [K], futures [M, T, 2]."""
    order = np.argsort(-probs, kind="stable")[:top]
    err = np.linalg.norm(futures[:, None] - means[order][None], axis=-1).mean(-1)  # [M, k]
    return float(err.min(1).mean())


def mode_use(means: np.ndarray, futures: np.ndarray, share: float = 0.01) -> int:
    """How many of K trajectories [K, T, 2] are the nearest one for ≥ ``share`` of samples."""
    d = np.sum((futures[:, None] - means[None]) ** 2, axis=(-1, -2))
    counts = np.bincount(d.argmin(1), minlength=len(means))
    return int(np.sum(counts >= share * len(futures)))


def _ll_summary(per_sample: np.ndarray) -> dict[str, float]:
    return {
        "ll": float(per_sample.mean()),
        "ll_mc_error": float(per_sample.std(ddof=1) / math.sqrt(len(per_sample))),
    }


def run_experiment(run: ToyRun, seed: int = 0, progress: bool = True) -> tuple[dict, dict]:
    """Everything the JSON and the figure show: (results, arrays for the figure)."""
    train = sample(run.train, seed)
    test = sample(run.test, seed + 1)
    val = sample(max(run.test // 2, 200), seed + 2)
    anchors = branch_anchors(sample(run.anchor_samples, seed + 3))
    total = run.steps * (3 + run.min_of_k_seeds)
    bar = tqdm(total=total, disable=not progress, unit="step", desc="toy training")

    results: dict = {"true_probs": TRUE_PROBS.tolist(), "run": run.__dict__, "seed": seed}
    # references
    bayes = bayes_log_density(test.futures, run.omega_nodes, run.phase_nodes) / (2 * HORIZON)
    half = bayes_log_density(test.futures, run.omega_nodes // 2, run.phase_nodes // 2) / (
        2 * HORIZON
    )
    gauss = mixture_ll(*per_step_gaussian_mixture(run.omega_nodes, run.phase_nodes), test.futures)
    results["reference"] = {
        "bayes": {
            **_ll_summary(bayes),
            "quadrature_error": float(abs(bayes.mean() - half.mean())),
            "nodes": [run.omega_nodes, run.phase_nodes],
        },
        "per_step_gaussian": _ll_summary(gauss),
    }
    methods: dict = {}
    figure: dict = {"samples": test, "anchors": anchors}

    mp = train_mixture("multipath", 3, train.futures, run, seed, anchors=anchors, bar=bar)
    mix = head_mixture(mp)
    methods["multipath"] = {
        **_ll_summary(mixture_ll(*mix, test.futures)),
        "min_ade_3": min_ade(mix[1][0], mix[0][0], test.futures, 3),
        "probs": mix[0][0].tolist(),
    }
    figure["multipath"] = mix

    reg = head_mixture(train_mixture("regression", 1, train.futures, run, seed, bar=bar))
    methods["regression"] = {
        **_ll_summary(mixture_ll(*reg, test.futures)),
        "min_ade_3": min_ade(reg[1][0], reg[0][0], test.futures, 3),
    }
    figure["regression"] = reg

    uses, mok_runs = [], []
    for s in range(run.min_of_k_seeds):
        mok = head_mixture(
            train_mixture("min-of-k", 5, train.futures, run, seed + 100 + s, bar=bar)
        )
        uses.append(mode_use(mok[1][0], test.futures))
        mok_runs.append(mok)
        if s == 0:
            methods["min-of-k"] = {
                **_ll_summary(mixture_ll(*mok, test.futures)),
                "min_ade_3": min_ade(mok[1][0], mok[0][0], test.futures, 3),
                "probs": mok[0][0].tolist(),
            }
            figure["min-of-k"] = mok
    methods["min-of-k"]["modes_used_per_seed"] = uses
    methods["min-of-k"]["ll_per_seed"] = [
        float(mixture_ll(*m, test.futures).mean()) for m in mok_runs
    ]

    cvae = train_cvae(train.futures, run, seed, bar=bar)
    bar.close()
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        draws = cvae.sample(_feature(1), run.cvae_samples, gen)[0].double().numpy()  # [S, T, 2]
    bandwidths = NOISE_SIGMA * np.geomspace(0.5, 20.0, 12)
    val_ll = [float(kde_ll(draws, val.futures, h).mean()) for h in bandwidths]
    h_best = float(bandwidths[int(np.argmax(val_ll))])
    methods["cvae"] = {
        **_ll_summary(kde_ll(draws, test.futures, h_best)),
        "min_ade_3": float(
            np.mean(
                [min_ade(draws[i : i + 3], np.ones(3), test.futures, 3) for i in range(0, 300, 3)]
            )
        ),
        "kde_bandwidth_m": h_best,
    }
    figure["cvae"] = draws
    figure["cvae_bandwidth"] = h_best
    results["methods"] = methods
    results["checks"] = {
        "probs_max_error": float(
            np.abs(np.array(methods["multipath"]["probs"]) - TRUE_PROBS).max()
        ),
        "multipath_gap_to_per_step_gaussian": float(
            results["reference"]["per_step_gaussian"]["ll"] - methods["multipath"]["ll"]
        ),
        "multipath_gap_to_bayes": float(
            results["reference"]["bayes"]["ll"] - methods["multipath"]["ll"]
        ),
    }
    return results, figure


# -- figure and CLI --------------------------------------------------------------------------

ELLIPSE_EVERY = 3  # an ellipse every 3 steps (0.6 s)


def draw_figure(figure: dict, results: dict):
    """The paper's Fig. 3 panels: samples; MultiPath; regression; CVAE + KDE; Min-of-K."""
    import matplotlib

    from mp_planner.viz import draw_gaussian_path, new_figure

    fig = new_figure(figsize=(16, 3.6), dpi=100)
    axes = fig.subplots(1, 5, sharex=True, sharey=True)
    paths, _ = centre_paths()
    samples: ToySamples = figure["samples"]
    cmap = matplotlib.colormaps["plasma"]
    steps = list(range(ELLIPSE_EVERY - 1, HORIZON, ELLIPSE_EVERY))
    methods = results["methods"]
    ax = axes[0]
    for i in range(min(150, len(samples.futures))):
        f = samples.futures[i]
        ax.plot(f[:, 0], f[:, 1], color="0.5", lw=0.5, alpha=0.4)
    for p in paths:
        ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=2)
    ax.set_title(f"(a) samples, π = {', '.join(f'{p:.1f}' for p in TRUE_PROBS)}", fontsize=9)

    def mixture_panel(ax, key, title):
        probs, means, cov = (x[0] for x in figure[key])
        for k in np.argsort(probs):
            pi = float(probs[k])
            draw_gaussian_path(ax, means[k], cov[k], cmap(0.85 * (1 - pi)), pi, steps)
            if pi >= 0.01:
                ax.annotate(f"{pi:.2f}", means[k, -1], fontsize=7)
        ax.set_title(f"{title}, LL {methods[key]['ll']:.2f}", fontsize=9)

    for a in figure["anchors"]:
        axes[1].plot(a[:, 0], a[:, 1], color="0.8", lw=3, zorder=1)
    mixture_panel(axes[1], "multipath", "(b) MultiPath K=3")
    mixture_panel(axes[2], "regression", "(c) Regression μ,Σ")
    ax = axes[3]
    draws = figure["cvae"]
    xs = np.linspace(-2, 32, 170)
    ys = np.linspace(-24, 24, 240)
    gx, gy = np.meshgrid(xs, ys)
    points = draws[: min(len(draws), 1000)].reshape(-1, 2)
    h = figure["cvae_bandwidth"]
    density = np.zeros_like(gx)
    for chunk in np.array_split(points, max(1, len(points) // 2000)):
        d2 = (gx[..., None] - chunk[:, 0]) ** 2 + (gy[..., None] - chunk[:, 1]) ** 2
        density += np.exp(-0.5 * d2 / h**2).sum(-1)
    ax.contourf(gx, gy, np.log1p(density), levels=12, cmap="Greens")
    for d in draws[:40]:
        ax.plot(d[:, 0], d[:, 1], color="tab:green", lw=0.6, alpha=0.6)
    ax.set_title(f"(d) CVAE samples + KDE, LL {methods['cvae']['ll']:.2f}", fontsize=9)
    mixture_panel(axes[4], "min-of-k", "(e) Min-of-K K=5")
    for ax in axes:
        ax.set_aspect("equal")
        ax.set_xlim(-2, 32)
        ax.set_ylim(-24, 24)
        ax.tick_params(labelsize=7)
    ref = results["reference"]
    fig.suptitle(
        f"3-way intersection toy: Bayes-optimal LL {ref['bayes']['ll']:.2f}, best per-step "
        f"Gaussian mixture {ref['per_step_gaussian']['ll']:.2f} (nats per dimension)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def format_table(results: dict) -> str:
    ref, methods = results["reference"], results["methods"]
    lines = [f"{'method':22s} {'LL':>8s} {'± MC':>6s} {'minADE_3':>9s}  π"]
    lines.append("-" * 70)
    lines.append(
        f"{'Bayes optimum':22s} {ref['bayes']['ll']:8.3f} {ref['bayes']['ll_mc_error']:6.3f}"
        f" {'':9s}  quadrature error {ref['bayes']['quadrature_error']:.1e}"
    )
    g = ref["per_step_gaussian"]
    lines.append(f"{'per-step Gaussian opt.':22s} {g['ll']:8.3f} {g['ll_mc_error']:6.3f}")
    for name, m in methods.items():
        probs = " ".join(f"{p:.3f}" for p in m.get("probs", []))
        lines.append(
            f"{name:22s} {m['ll']:8.3f} {m['ll_mc_error']:6.3f} {m['min_ade_3']:9.3f}  {probs}"
        )
    uses = methods["min-of-k"]["modes_used_per_seed"]
    lines.append(f"Min-of-K modes used (of 5) per seed: {uses}")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.toy",
        description=(
            "The paper's 3-way intersection toy experiment: trains MultiPath (K = 3 anchors), "
            "Regression μ,Σ, Min-of-K (K = 5) and a CVAE on generated trajectories and compares "
            "their likelihoods with the generator's Bayes optimum and the best per-step "
            "Gaussian mixture (nats per dimension)."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--png", type=Path, default=None, help="draw the Fig. 3 panels here")
    parser.add_argument(
        "--quick", action="store_true", help="small sizes (under 2 minutes on 2 cores)"
    )
    parser.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of data and training"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    run = ToyRun.quick() if args.quick else ToyRun()
    torch.set_num_threads(min(2, torch.get_num_threads()))
    results, figure = run_experiment(run, args.seed, progress=not args.no_progress)
    print(format_table(results))
    if args.json is not None:
        write_json_atomic(args.json, results)
        print(f"wrote {args.json}")
    if args.png is not None:
        from mp_planner.viz import save_figure

        save_figure(draw_figure(figure, results), args.png)
        print(f"wrote {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
