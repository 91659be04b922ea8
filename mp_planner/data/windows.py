"""Scene windows: what the MultiPath network reads, one raster for many agents.

One forward pass serves every agent of a scene (the paper): the scene raster is encoded once
and each agent's features are cropped from it. A raster covers ``size × resolution`` metres,
so an agent far from the ego (highway traffic spreads over hundreds of metres) may lie
outside one raster. A scene is therefore covered by one or more *windows*
(:func:`cover_windows`): one centred on the ego (or the first agent) when every agent lies
within :attr:`~mp_planner.models.config.ModelConfig.window_half_extent` of it (so that its
crop stays on the raster), else as the model's ``window_cover`` says. Training items and the
predictor's inference batches are built the same way (:func:`window_item`).

Per window the item holds (numpy, P agents of the window):

- ``raster`` [C, S, S] float32, world-aligned, centred on the window;
- ``pose`` [P, 3] — each agent's position relative to the raster's centre (metres, world
  axes) and the heading of its output frame (the agent's heading with heading normalization,
  else 0);
- ``history`` [P, H+1, 2], ``history_valid`` [P, H+1] — past positions in the output frame;
- ``speed`` [P] m/s, current speed.

:class:`SceneWindows` adds ``future`` [P, T, 2] and ``future_valid`` [P, T] (output frame)
and ``scenario`` [P]; :func:`collate_windows` concatenates agents over windows and adds
``window`` [A], the index of each agent's raster in the batch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from mp_planner.data.loader import current_speeds, local_futures
from mp_planner.geometry import to_agent_frame
from mp_planner.models.config import WINDOW_COVERS
from mp_planner.raster import Rasterizer
from mp_planner.types import POSITION, Feature

if TYPE_CHECKING:  # torchrl's storage; a predictor that only crops windows never loads it
    from mp_planner.data.storage import Dataset

AGENT_KEYS = ("pose", "history", "history_valid", "speed")
EDGE_TOLERANCE = 1e-6
"""[m] a point this far beyond a window's edge still belongs to it (floating-point rounding)."""


def cover_windows(
    points: np.ndarray,
    half_extent: float,
    centre: np.ndarray | None = None,
    method: str = "centred",
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Greedy cover of ``points`` [P, 2] by world-aligned squares of half side ``half_extent``
    (metres).

    When every point lies within ``half_extent`` of ``centre`` (default points[0]; the
    predictor passes the ego, so that the closed-loop case is one ego-centred raster), that is
    the one window, whatever the method. Otherwise:

    - ``"centred"`` (the shipped models' cover): the first window centred on ``centre`` with
      every point within reach of it (none: no window), then a window centred on the first
      point left over, and so on — half of each lies behind what earlier ones covered;
    - ``"sweep"``: windows laid along the axis of greater spread, each one's near edge on the
      lowest point left over; across the axis centred on the points of its slab, or on as many
      of them as one window holds. On a line of traffic that is max(1, ⌈spread / (2 ·
      half_extent)⌉) windows, the fewest possible.

    Returns:
        (centre [2], member indices) per window, in order; every point belongs to exactly one
        window, within ``half_extent`` (+ ``EDGE_TOLERANCE``) of its centre along both axes.
    """
    if half_extent <= 0:
        raise ValueError(f"half_extent must be > 0 m, got {half_extent}")
    if method not in WINDOW_COVERS:
        raise ValueError(f"window cover must be one of {WINDOW_COVERS}, got {method!r}")
    points = np.asarray(points, dtype=float)
    if not len(points):
        return []
    first = points[0] if centre is None else np.asarray(centre, dtype=float).reshape(2)
    if method == "sweep":
        if np.max(np.abs(points - first)) <= half_extent:
            return [(first.copy(), np.arange(len(points)))]
        return _sweep(points, half_extent, np.arange(len(points)))
    out, left = [], np.arange(len(points))
    while len(left):
        inside = np.max(np.abs(points[left] - first), axis=1) <= half_extent
        if inside.any():
            out.append((first.copy(), left[inside]))
        left = left[~inside]
        if len(left):
            first = points[left[0]].copy()
    return out


def _sweep(points: np.ndarray, half_extent: float, left: np.ndarray) -> list:
    """The ``"sweep"`` cover of ``points[left]`` (see :func:`cover_windows`)."""
    along = int(np.argmax(np.ptp(points[left], axis=0)))
    across = 1 - along
    side = 2.0 * half_extent
    left = left[np.argsort(points[left, along], kind="stable")]
    out = []
    while len(left):
        start = points[left[0], along]
        slab = left[points[left, along] <= start + side]
        low, high = points[slab, across].min(), points[slab, across].max()
        centre = np.empty(2)
        centre[along] = start + half_extent
        if high - low <= side:
            centre[across] = 0.5 * (low + high)
        else:  # as many of the slab as one window holds, the first point among them
            first = points[left[0], across]
            centre[across] = np.clip(low + half_extent, first - half_extent, first + half_extent)
        # the first point lies on the window's edge: a rounding error must not leave it out
        inside = np.max(np.abs(points[left] - centre), axis=1) <= half_extent + EDGE_TOLERANCE
        out.append((centre, np.sort(left[inside])))
        left = left[~inside]
    return out


def window_item(
    agents: np.ndarray,
    valid: np.ndarray,
    slots: np.ndarray,
    centre: np.ndarray,
    rasterizer: Rasterizer,
    heading_normalization: bool = True,
) -> dict[str, np.ndarray]:
    """The network input of one window (see the module docstring).

    Args:
        agents: [N, H+1, 6] the scene's agents (:data:`~mp_planner.types.AGENT_FEATURES`).
        valid: [N, H+1] bool.
        slots: [P] the agents (indices on N) to predict in this window; valid now.
        centre: [2] world point the raster is centred on, metres.
    """
    length = np.where(valid.any(axis=1), agents[:, :, Feature.LENGTH].max(axis=1), 0.0)
    width = np.where(valid.any(axis=1), agents[:, :, Feature.WIDTH].max(axis=1), 0.0)
    raster = rasterizer.render_arrays(
        agents[:, :, POSITION], agents[:, :, Feature.HEADING], length, width, valid, centre
    )
    row0, col0 = rasterizer.window(np.asarray(centre, dtype=float))
    cfg = rasterizer.config
    raster_centre = (np.array([col0, row0], dtype=float) + cfg.size / 2) * cfg.resolution
    now = agents[slots, -1]  # [P, 6]
    heading = (
        now[:, Feature.HEADING].astype(np.float64)
        if heading_normalization
        else np.zeros(len(slots))
    )
    origin = now[:, :2].astype(np.float64)
    history = to_agent_frame(agents[slots, :, :2].astype(np.float64), origin, heading)
    history_valid = valid[slots]
    return {
        "raster": raster,
        "pose": np.column_stack([origin - raster_centre, heading]).astype(np.float32),
        "history": np.where(history_valid[..., None], history, 0.0).astype(np.float32),
        "history_valid": history_valid.copy(),
        "speed": now[:, Feature.SPEED].astype(np.float32),
    }


def add_futures(
    item: dict[str, np.ndarray], agents: np.ndarray, slots: np.ndarray, future, future_valid
) -> dict[str, np.ndarray]:
    """Adds ``future`` [P, T, 2] (world) in the item's output frames, and ``future_valid``."""
    now = agents[slots, -1]
    local = to_agent_frame(
        np.asarray(future, dtype=np.float64),
        now[:, :2].astype(np.float64),
        item["pose"][:, 2].astype(np.float64),
    )
    item["future"] = np.where(future_valid[..., None], local, 0.0).astype(np.float32)
    item["future_valid"] = np.asarray(future_valid, dtype=bool).copy()
    return item


def samples_by_scene(sample_scene: np.ndarray) -> list[np.ndarray]:
    """The sample indices of each scene [M] -> one array per scene present, scenes ascending,
    samples in their original order within a scene."""
    order = np.argsort(sample_scene, kind="stable")
    if not len(order):
        return []
    return np.split(order, np.flatnonzero(np.diff(sample_scene[order])) + 1)


def plan_windows(
    sample_scene: np.ndarray,
    sample_slot: np.ndarray,
    agents: np.ndarray,
    half_extent: float,
    cover: str = "centred",
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(scene, centre, sample indices) of every window covering the samples' scenes.

    Args:
        sample_scene, sample_slot: [M] each sample's scene and slot; agents: [S, N, H+1, 6].
        cover: the :func:`cover_windows` method.
    """
    out = []
    for group in samples_by_scene(sample_scene):
        scene = int(sample_scene[group[0]])
        # the ego (slot 0) first when it is a sample, so that the first window is ego-centred
        group = group[np.argsort(sample_slot[group], kind="stable")]
        xy = agents[scene, sample_slot[group], -1, :2]
        for centre, members in cover_windows(xy, half_extent, method=cover):
            out.append((scene, centre, group[members]))
    return out


def collate_windows(items: list[dict[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    """Batches windows: ``raster`` [B, C, S, S]; agent fields concatenated to [A, ...];
    ``window`` [A] int64, the raster of each agent."""
    out = {"raster": torch.from_numpy(np.stack([it["raster"] for it in items]))}
    counts = [len(it["pose"]) for it in items]
    out["window"] = torch.repeat_interleave(torch.arange(len(items)), torch.tensor(counts))
    for key in items[0]:
        if key != "raster":
            out[key] = torch.from_numpy(np.concatenate([it[key] for it in items]))
    return out


class SceneWindows(TorchDataset):
    """The windows of one split's scenes, each with the futures of its samples.

    Args:
        dataset: a loaded :class:`~mp_planner.data.storage.Dataset`.
        split: ``"train"``, ``"val"`` or ``"test"``.
        rasterizer_config: the model's raster.
        half_extent: the window half side, metres (the model's ``window_half_extent``).
        heading_normalization: output frame rotated to each agent's heading.
        jitter: each window's raster centre is moved by a seeded offset drawn uniformly from
            [−jitter, jitter]² metres (training augmentation; the windows are planned with
            ``half_extent − jitter`` so that every crop stays on its raster). Without it the
            highway's windows sit on lane centres and every agent is a whole number of lanes
            (4 px) from the raster centre, and the network learns that phase: a raster moved
            by one pixel across the road spoils its highway predictions (measured in
            docs/experiments/pixel_phase_and_sweep_cover.md).
        seed: the offsets' seed; they are drawn again for each epoch (:meth:`set_epoch`),
            from (seed, epoch), so that a resumed run sees the windows of an uninterrupted one.
        cover: the :func:`cover_windows` method (the model's ``window_cover``).
    """

    def __init__(
        self,
        dataset: Dataset,
        split: str,
        rasterizer_config,
        half_extent: float,
        heading_normalization: bool = True,
        jitter: float = 0.0,
        seed: int = 0,
        cover: str = "centred",
    ) -> None:
        if not 0.0 <= jitter < half_extent:
            raise ValueError(f"jitter must be in [0, half_extent = {half_extent}) m, got {jitter}")
        data = dataset.split(split)
        self.scenarios = list(dataset.meta["scenarios"])
        self.heading_normalization = heading_normalization
        self.rasterizers = {
            name: Rasterizer(dataset.road_maps[name], rasterizer_config) for name in self.scenarios
        }
        self.scenes = {k: v.numpy() for k, v in data.scenes.items()}
        self.samples = {k: v.numpy() for k, v in data.samples.items()}
        self.horizon = self.samples["future"].shape[1]
        self.windows = plan_windows(
            self.samples["scene"],
            self.samples["slot"],
            self.scenes["agents"],
            half_extent - jitter,
            cover,
        )
        self.jitter, self.seed = float(jitter), int(seed)
        self.set_epoch(0)

    def set_epoch(self, epoch: int) -> None:
        """Draws the windows' offsets of ``epoch``: ``offsets`` [W, 2] metres (zeros without
        jitter). Call it before a DataLoader's workers copy the dataset."""
        rng = np.random.default_rng([self.seed, int(epoch)])
        self.offsets = rng.uniform(-self.jitter, self.jitter, size=(len(self.windows), 2))

    @property
    def num_samples(self) -> int:
        return len(self.samples["scene"])

    @property
    def window_scenarios(self) -> np.ndarray:
        """[W] the scenario index (into ``scenarios``) of each window."""
        scene = np.array([w[0] for w in self.windows], dtype=np.int64)
        return self.scenes["scenario"][scene].astype(np.int64)

    def __len__(self) -> int:
        return len(self.windows)

    def __getitem__(self, index: int) -> dict[str, np.ndarray]:
        scene, centre, members = self.windows[index]
        centre = centre + self.offsets[index]
        agents = self.scenes["agents"][scene]
        valid = self.scenes["agents_valid"][scene]
        scenario = int(self.scenes["scenario"][scene])
        slots = self.samples["slot"][members]
        item = window_item(
            agents,
            valid,
            slots,
            centre,
            self.rasterizers[self.scenarios[scenario]],
            self.heading_normalization,
        )
        add_futures(
            item,
            agents,
            slots,
            self.samples["future"][members],
            self.samples["future_valid"][members],
        )
        item["scenario"] = np.full(len(members), scenario, dtype=np.int64)
        item["sample"] = members.astype(np.int64)
        return item

    def output_frame_futures(self, complete_only: bool = True) -> np.ndarray:
        """Every sample's future in its output frame [M, T, 2] (complete ones by default):
        what the anchors are fitted to."""
        futures = local_futures(
            self.scenes, self.samples, self.heading_normalization, complete_only
        )
        return futures.astype(np.float32)

    def current_speeds(self, complete_only: bool = True) -> np.ndarray:
        """[M] the agents' speeds now (m/s), aligned with :meth:`output_frame_futures`."""
        return current_speeds(self.scenes, self.samples, complete_only)
