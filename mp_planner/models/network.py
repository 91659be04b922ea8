"""The prediction networks: scene CNN, per-agent rotated crops, agent heads.

Shapes: B windows (rasters) in a batch, A agents over all of them, K modes, T future steps,
H + 1 history steps, C raster channels, S raster pixels per side.

Pipeline (the paper's Fig. 2):

1. :class:`SceneEncoder` — a ResNet (``stages`` stages of ``depth`` basic blocks, stage i with
   ``width · 2^i`` channels; the depth multiplier) on the raster [B, C, S, S], then
   depth-to-space (:class:`torch.nn.PixelShuffle`) back to a finer feature map [B, F, S', S'].
2. :func:`crop_agents` — per agent, a ``crop_size²`` grid of the feature map at the agent's
   position, rotated to its heading by differentiable bilinear warping (``affine_grid`` /
   ``grid_sample``), for all agents of all windows in one call: [A, F, n, n].
3. :class:`AgentEncoder` — 4 conv layers (kernel 3, ``head_channels``), flattened and joined
   with the agent's own history in its frame (positions, validity, speed) into the agent
   feature [A, hidden]. The history vector is our addition: at 1 m/px, slow agents move less
   than a pixel per step and the boxes alone cannot tell their speed.
4. A head: :class:`MixtureHead` (MultiPath, Regression, Min-of-K) or :class:`CVAEHead`.

Outputs are in each agent's output frame (:func:`mp_planner.data.windows.window_item`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mp_planner.models.config import LOG_SIGMA_RANGE, RHO_LIMIT, ModelConfig
from mp_planner.models.kinds import get_kind
from mp_planner.raster import channel_names, road_channels

POSITION_SCALE = 10.0  # [m] history positions are fed to the network divided by this
SPEED_SCALE = 10.0  # [m/s]


class BasicBlock(nn.Module):
    """ResNet basic block: two 3 × 3 convs with batch norm and an identity (or 1 × 1) skip."""

    def __init__(self, cin: int, cout: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.skip = (
            nn.Identity()
            if stride == 1 and cin == cout
            else nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + self.skip(x))


class SceneEncoder(nn.Module):
    """Raster [B, C, S, S] -> feature map [B, feature_channels, S', S'] with
    S' = S / 2^stages · upscale (the stem halves, each stage after the first halves)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        cin = len(channel_names(config.history, config.raster.right_of_way))
        w = config.width
        self.stem = nn.Sequential(
            nn.Conv2d(cin, w, 3, 2, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True)
        )
        blocks, c = [], w
        for i in range(config.stages):
            cout = w * 2**i
            for j in range(config.depth):
                blocks.append(BasicBlock(c, cout, stride=2 if (i > 0 and j == 0) else 1))
                c = cout
        self.blocks = nn.Sequential(*blocks)
        r = config.upscale
        self.to_space = nn.Sequential(
            nn.Conv2d(c, config.feature_channels * r * r, 1), nn.PixelShuffle(r)
        )
        self.road_context = config.road_context
        self.road_count = len(road_channels(config.raster.right_of_way))

    def forward(self, raster: torch.Tensor) -> torch.Tensor:
        if not self.road_context:
            raster = torch.cat(
                [
                    torch.zeros_like(raster[:, : self.road_count]),
                    raster[:, self.road_count :],
                ],
                dim=1,
            )
        return self.to_space(self.blocks(self.stem(raster)))


def crop_agents(
    features: torch.Tensor,
    window: torch.Tensor,
    pose: torch.Tensor,
    raster_extent: float,
    crop_extent: float,
    crop_size: int,
) -> torch.Tensor:
    """Rotated crops of a feature map, all agents at once.

    Args:
        features: [B, F, S', S'] feature maps covering ``raster_extent`` metres, world-aligned
            (columns along +x, rows along +y).
        window: [A] int64, the map of each agent.
        pose: [A, 3] agent position relative to the map's centre (metres) and the crop's
            heading (radians).
        crop_extent: metres covered by the crop's side.

    Returns:
        [A, F, crop_size, crop_size]; crop column j runs along the heading (forward), row i
        along the frame's +y, both centred on the agent.
    """
    half = 0.5 * raster_extent
    c, s = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    scale = crop_extent / raster_extent
    theta = torch.stack(
        [
            torch.stack([c * scale, -s * scale, pose[:, 0] / half], dim=1),
            torch.stack([s * scale, c * scale, pose[:, 1] / half], dim=1),
        ],
        dim=1,
    )  # [A, 2, 3]: output (u, v) in [-1, 1]² -> input normalized (x, y)
    n, channels = crop_size, features.shape[1]
    grid = F.affine_grid(theta, [len(pose), channels, n, n], False)  # [A, n, n, 2]
    # each map is sampled once for all of its agents (their grids stacked along the rows):
    # indexing features[window] copied a whole map per agent, the pass's costliest copy
    order = torch.argsort(window, stable=True)
    counts = torch.bincount(window, minlength=len(features)).tolist()
    pieces, start = [], 0
    for b, m in enumerate(counts):
        if m:
            stacked = grid[order[start : start + m]].reshape(1, m * n, n, 2)
            sampled = F.grid_sample(
                features[b : b + 1], stacked, mode="bilinear", align_corners=False
            )  # [1, F, m·n, n]
            pieces.append(sampled.reshape(channels, m, n, n).transpose(0, 1))
            start += m
    return torch.cat(pieces)[torch.argsort(order)]


class AgentEncoder(nn.Module):
    """Crop [A, F, n, n] + history -> agent feature [A, hidden]."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        c = config.head_channels
        layers, cin = [], config.feature_channels
        for i in range(4):
            layers += [nn.Conv2d(cin, c, 3, 2 if i == 3 else 1, 1), nn.ReLU(inplace=True)]
            cin = c
        self.convs = nn.Sequential(*layers)
        n = (config.crop_size - 1) // 2 + 1
        history_dim = 3 * (config.history + 1) + 1
        self.fc = nn.Sequential(nn.Linear(c * n * n + history_dim, config.hidden), nn.ReLU())

    def forward(self, crops, history, history_valid, speed) -> torch.Tensor:
        own = torch.cat(
            [
                history.flatten(1) / POSITION_SCALE,
                history_valid.float(),
                speed[:, None] / SPEED_SCALE,
            ],
            dim=1,
        )
        return self.fc(torch.cat([self.convs(crops).flatten(1), own], dim=1))


class MixtureHead(nn.Module):
    """Agent feature -> K logits and K × T × 5 (μx, μy, log σx, log σy, ρ).

    Means are ``anchors + offset`` (anchors: a [K, T, 2] buffer, zero for the anchor-free
    kinds; with ``anchor_speed_scale`` each agent's are scaled by its speed, see
    :class:`~mp_planner.models.config.ModelConfig`). log σ is clamped to
    :data:`LOG_SIGMA_RANGE` by a scaled tanh (its gradient never vanishes at a hard clip)
    and ρ = :data:`RHO_LIMIT` · tanh(·).
    """

    def __init__(self, config: ModelConfig, anchors: torch.Tensor | None = None) -> None:
        super().__init__()
        k, t = config.num_modes, config.horizon
        self.k, self.t = k, t
        self.out = nn.Linear(config.hidden, k + k * t * 5)
        if anchors is None:
            anchors = torch.zeros(k, t, 2)
        if tuple(anchors.shape) != (k, t, 2):
            raise ValueError(f"anchors must be [{k}, {t}, 2], got {tuple(anchors.shape)}")
        self.register_buffer("anchors", anchors.float().clone())
        self.speed_scale, self.min_speed = config.anchor_speed_scale, config.anchor_min_speed
        nn.init.zeros_(self.out.bias)
        self.out.weight.data.mul_(0.1)

    def agent_anchors(self, speed: torch.Tensor | None) -> torch.Tensor:
        """The anchors in metres: [1, K, T, 2], or [A, K, T, 2] scaled by ``speed`` [A] m/s."""
        if not self.speed_scale:
            return self.anchors[None]
        if speed is None:
            raise ValueError("speed-scaled anchors need the agents' speeds")
        return self.anchors[None] * speed.clamp(min=self.min_speed)[:, None, None, None]

    def forward(
        self, feature: torch.Tensor, speed: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        raw = self.out(feature)
        logits, rest = raw[:, : self.k], raw[:, self.k :].reshape(-1, self.k, self.t, 5)
        lo, hi = LOG_SIGMA_RANGE
        mid, span = 0.5 * (hi + lo), 0.5 * (hi - lo)
        anchors = self.agent_anchors(speed)
        return {
            "logits": logits,  # [A, K]
            "anchors": anchors,  # [1 or A, K, T, 2] metres
            "mean": anchors + rest[..., :2] * POSITION_SCALE,  # [A, K, T, 2]
            "log_sigma": mid + span * torch.tanh((rest[..., 2:4] - mid) / span),  # [A, K, T, 2]
            "rho": RHO_LIMIT * torch.tanh(rest[..., 4]),  # [A, K, T]
        }


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class CVAEHead(nn.Module):
    """Conditional VAE on the agent feature: encoder q(z | feature, future) and decoder
    p(future | feature, z), each 4 fully connected layers of ``cvae_units``; prior N(0, I)."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        u, z, t = config.cvae_units, config.cvae_latent, config.horizon
        self.t, self.z = t, z
        self.encoder = _mlp([config.hidden + 2 * t, u, u, u, 2 * z])
        self.decoder = _mlp([config.hidden + z, u, u, u, 2 * t])

    def posterior(self, feature, future) -> tuple[torch.Tensor, torch.Tensor]:
        stats = self.encoder(torch.cat([feature, future.flatten(1) / POSITION_SCALE], dim=1))
        return stats[:, : self.z], stats[:, self.z :].clamp(-10.0, 10.0)  # mean, log variance

    def decode(self, feature, z) -> torch.Tensor:
        """[A, z] latents -> [A, T, 2] trajectories (output frame, metres)."""
        return self.decoder(torch.cat([feature, z], dim=1)).reshape(-1, self.t, 2) * POSITION_SCALE

    def forward(self, feature: torch.Tensor, speed: torch.Tensor | None = None) -> dict:
        """The agent feature itself: the CVAE's loss and sampling work from it."""
        return {"feature": feature}

    def sample(self, feature, num: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """[A, num, T, 2] trajectories from the prior."""
        a = len(feature)
        z = torch.randn(a * num, self.z, generator=generator, device=feature.device)
        return self.decode(feature.repeat_interleave(num, dim=0), z).reshape(a, num, self.t, 2)


class PredictionNet(nn.Module):
    """The whole network: :meth:`forward` maps a batch of windows to per-agent outputs.

    Args:
        config: the model's shape.
        anchors: [K, T, 2] output-frame anchors (multipath kinds only).
    """

    def __init__(self, config: ModelConfig, anchors: torch.Tensor | None = None) -> None:
        super().__init__()
        if config.uses_anchors and anchors is None:
            raise ValueError(f"{config.kind} needs anchors [K, T, 2]")
        if not config.uses_anchors and anchors is not None:
            raise ValueError(f"{config.kind} takes no anchors")
        self.config = config
        self.scene = SceneEncoder(config)
        self.agent = AgentEncoder(config)
        self.head = get_kind(config.kind).make_head(config, anchors)

    def agent_features(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """[A, hidden] agent features of a collated batch (:func:`collate_windows`)."""
        cfg = self.config
        features = self.scene(batch["raster"])
        extent = cfg.raster.size * cfg.raster.resolution
        crops = crop_agents(
            features, batch["window"], batch["pose"], extent, cfg.crop_extent, cfg.crop_size
        )
        return self.agent(crops, batch["history"], batch["history_valid"], batch["speed"])

    def forward(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The head's outputs: mixture outputs (:class:`MixtureHead`) or, for the CVAE,
        ``{"feature"}``."""
        return self.head(self.agent_features(batch), batch["speed"])


def fold_batch_norms(net: nn.Module) -> nn.Module:
    """A copy of ``net`` for inference with every batch norm folded into the convolution
    before it (``torch.nn.utils.fusion.fuse_conv_bn_eval``): one op fewer per conv, the
    same function up to float rounding. The copy is in eval mode; ``net`` is unchanged."""
    import copy

    from torch.nn.utils.fusion import fuse_conv_bn_eval

    folded = copy.deepcopy(net).eval()
    for module in folded.modules():
        if isinstance(module, BasicBlock):
            module.conv1 = fuse_conv_bn_eval(module.conv1, module.bn1)
            module.conv2 = fuse_conv_bn_eval(module.conv2, module.bn2)
            module.bn1, module.bn2 = nn.Identity(), nn.Identity()
        if isinstance(module, nn.Sequential):
            for i in range(len(module) - 1):
                conv, bn = module[i], module[i + 1]
                if isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d):
                    module[i], module[i + 1] = fuse_conv_bn_eval(conv, bn), nn.Identity()
    return folded


def inference_copy(net: nn.Module) -> nn.Module:
    """The module a predictor runs: ``net`` with its batch norms folded
    (:func:`fold_batch_norms`) and its weights in channels-last (NHWC) layout, in eval mode;
    ``net`` itself is unchanged (it is what a checkpoint saves). Measured by the bench's
    closed-loop predict (docs/benchmarks.md): × 0.88–0.93 the time of the plain module, means
    within 2e-5 m and probabilities within 1e-6 of it."""
    return fold_batch_norms(net).to(memory_format=torch.channels_last)


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
