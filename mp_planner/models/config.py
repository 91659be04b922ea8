"""``ModelConfig``: everything that fixes a prediction network's shape, stored in checkpoints.

The model kinds (:data:`mp_planner.models.MODEL_KINDS`, one module each in
:mod:`mp_planner.models.kinds`) share
the scene CNN, the per-agent crop and the agent feature; they differ in the output head and
the loss:

- ``multipath`` — K anchors, K logits and K × T × (μx, μy, log σx, log σy, ρ) offsets; the
  paper's μ,Σ model (hard-assignment NLL). ``multipath-mu`` freezes Σ = I (an L2 loss).
- ``regression`` / ``regression-mu`` — one trajectory, no anchors.
- ``min-of-k`` / ``min-of-k-mu`` — K trajectories without anchors; the loss trains the one
  closest to the ground truth and a classifier of that one (Cui et al.).
- ``cvae`` — a conditional VAE on the agent feature (4 fully connected layers of 32 units in
  encoder and decoder); predictions are K equally weighted samples.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

from mp_planner.models.kinds import get_kind
from mp_planner.raster import RasterConfig

__all__ = ["LOG_SIGMA_RANGE", "RHO_LIMIT", "WINDOW_COVERS", "ModelConfig"]

LOG_SIGMA_RANGE = (-3.0, 4.0)
"""Clamp of the predicted log σ (σ from 5 cm to 55 m): keeps Σ well conditioned."""
RHO_LIMIT = 0.95
"""|ρ| ≤ 0.95 (ρ = 0.95 · tanh(·)), so 1 − ρ² ≥ 0.0975."""
WINDOW_COVERS = ("centred", "sweep")
"""How a scene's agents are split into rasters (:func:`mp_planner.data.windows.cover_windows`)."""


def _model_raster() -> RasterConfig:
    return RasterConfig(size=128, resolution=1.0)


@dataclass(frozen=True)
class ModelConfig:
    """Shape of a prediction network.

    Attributes:
        kind: one of :data:`mp_planner.models.MODEL_KINDS`.
        num_modes: K — anchors (multipath), trajectories (min-of-k) or samples (cvae); 1 for
            regression.
        horizon: T, future steps (of the training data's dt; 0.2 s in the presets).
        history: H, past steps besides the current one.
        raster: input raster (the model's default sees 128 m × 128 m at 1 m/px).
        width: channels of the first ResNet stage (the depth multiplier: stage i has
            width · 2^i channels).
        depth: residual blocks per stage.
        stages: ResNet stages; the first keeps the stem's resolution, the others halve it.
        feature_channels: channels of the feature map after depth-to-space.
        upscale: depth-to-space factor applied to the last stage.
        crop_size: the agent crop is crop_size × crop_size cells (the paper: 11).
        crop_extent: metres covered by the crop's side, centred on the agent.
        head_channels: channels of the agent head's 4 conv layers (the paper: 8–16).
        hidden: size of the agent feature vector.
        cvae_latent: CVAE latent size; cvae_units: its fully connected width.
        heading_normalization: rotate crops and outputs to the agent's heading (off: keep the
            world axes; outputs in a world-aligned frame at the agent).
        road_context: feed the road channels (off: they are zeroed, agents only).
        anchor_speed_scale: anchors per unit of speed (seconds of travel): agent a's anchor k
            is s_a · a_k, s_a = max(its current speed, ``anchor_min_speed``) m/s, fitted by
            k-means on futures divided by s (off: the paper's anchors in metres). One straight
            anchor then fits constant speed at any speed; the hard assignment is unchanged
            (the nearest scaled anchor is the nearest anchor in the normalized space).
        anchor_min_speed: the floor of s, m/s (a standing agent's anchors are those of one
            driving this fast). 4 m/s: of floors 1, 2 and 4 on the README's dataset (K = 16,
            k-means on the train split), it left the val futures nearest to an anchor.
        window_cover: how the agents beyond the first window are split into rasters, in
            training and at inference alike (:func:`~mp_planner.data.windows.cover_windows`):
            ``"centred"`` (the shipped models') or ``"sweep"`` (fewer windows, so fewer CNN
            passes for spread-out traffic; a model trained with the other cover predicts
            worse with it, measured in docs/experiments/pixel_phase_and_sweep_cover.md).
    """

    kind: str = "multipath"
    num_modes: int = 16
    horizon: int = 30
    history: int = 5
    raster: RasterConfig = field(default_factory=_model_raster)
    width: int = 32
    depth: int = 1
    stages: int = 3
    feature_channels: int = 16
    upscale: int = 4
    crop_size: int = 11
    crop_extent: float = 22.0
    head_channels: int = 16
    hidden: int = 256
    cvae_latent: int = 8
    cvae_units: int = 32
    heading_normalization: bool = True
    road_context: bool = True
    anchor_speed_scale: bool = False
    anchor_min_speed: float = 4.0
    window_cover: str = "centred"

    def __post_init__(self) -> None:
        kind = get_kind(self.kind)  # ValueError naming the known kinds
        if kind.one_trajectory and self.num_modes != 1:
            raise ValueError(f"{self.kind} predicts one trajectory: num_modes must be 1")
        for name in ("num_modes", "horizon", "history", "width", "depth", "stages", "hidden"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("feature_channels", "upscale", "crop_size", "head_channels"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not self.anchor_min_speed > 0:
            raise ValueError(f"anchor_min_speed must be > 0 m/s, got {self.anchor_min_speed}")
        if self.anchor_speed_scale and not self.uses_anchors:
            raise ValueError(f"{self.kind} has no anchors to scale (anchor_speed_scale)")
        if self.window_cover not in WINDOW_COVERS:
            raise ValueError(
                f"window_cover must be one of {WINDOW_COVERS}, got {self.window_cover!r}"
            )
        if not self.crop_extent > 0:
            raise ValueError(f"crop_extent must be > 0 m, got {self.crop_extent}")
        extent = self.raster.size * self.raster.resolution
        if self.crop_extent >= extent:
            raise ValueError(f"crop_extent {self.crop_extent} m must be < the raster's {extent} m")
        if self.raster.size % (2**self.stages):
            raise ValueError(f"raster size {self.raster.size} must divide by 2^stages")

    @property
    def uses_anchors(self) -> bool:
        return get_kind(self.kind).uses_anchors

    @property
    def has_covariance(self) -> bool:
        """Whether Σ is learned (μ models and the CVAE have none)."""
        return get_kind(self.kind).has_covariance

    @property
    def window_half_extent(self) -> float:
        """Metres from a raster's centre within which an agent's crop stays on the raster."""
        return 0.5 * (self.raster.size * self.raster.resolution - self.crop_extent)

    def to_dict(self) -> dict:
        out = asdict(self)
        out["raster"] = asdict(self.raster)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown model config keys {unknown}; known: {sorted(known)}")
        data = dict(data)
        if isinstance(data.get("raster"), dict):
            data["raster"] = RasterConfig(**data["raster"])
        return cls(**data)
