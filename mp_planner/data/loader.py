"""A torch ``Dataset`` over one split: what MultiPath trains on, one sample per item.

Each item (a dict of tensors, so torch's default collate batches it) holds:

- ``raster`` [C, S, S] float32 — the scene raster (:mod:`mp_planner.raster`), centred on the
  sample's agent (``centre="agent"``, default) or on the ego (``"ego"``);
- ``pose`` [3] float32 — the agent's current position in raster pixels (column, row, as
  floats: the crop centre) and its heading (radians, world frame);
- ``history`` [H+1, 2], ``history_valid`` [H+1] — past positions in the agent frame;
- ``future`` [T, 2], ``future_valid`` [T] — ground truth in the agent frame, masked where cut
  short (see :mod:`mp_planner.data.samples`);
- ``anchor`` int64 — the nearest anchor of the valid future steps (−1 without anchors);
- ``scenario`` int64 — index into the dataset's ``meta["scenarios"]``.

The agent frame is :func:`mp_planner.geometry.to_agent_frame` at the agent's current pose.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from mp_planner.anchors import nearest_anchor
from mp_planner.geometry import to_agent_frame
from mp_planner.raster import RasterConfig, Rasterizer
from mp_planner.types import POSITION, Feature

if TYPE_CHECKING:  # torchrl's storage; a predictor that only crops windows never loads it
    from mp_planner.data.storage import Dataset

CENTRES = ("agent", "ego")


class PredictionSamples(TorchDataset):
    """Args:
    dataset: a loaded :class:`~mp_planner.data.storage.Dataset`.
    split: ``"train"``, ``"val"`` or ``"test"``.
    anchors: [K, T, 2] agent-frame anchors for the assignment (None: ``anchor`` = −1).
    raster: raster size and resolution.
    centre: where rasters are centred, one of :data:`CENTRES`.
    """

    def __init__(
        self,
        dataset: Dataset,
        split: str = "train",
        anchors: np.ndarray | None = None,
        raster: RasterConfig | None = None,
        centre: str = "agent",
    ) -> None:
        if centre not in CENTRES:
            raise ValueError(f"centre must be one of {CENTRES}, got {centre!r}")
        data = dataset.split(split)
        self.scenarios = dataset.meta["scenarios"]
        self.centre = centre
        self.config = raster or RasterConfig()
        self.rasterizers = {
            name: Rasterizer(dataset.road_maps[name], self.config) for name in self.scenarios
        }
        self.scenes = {k: v.numpy() for k, v in data.scenes.items()}
        self.samples = {k: v.numpy() for k, v in data.samples.items()}
        if anchors is not None:
            horizon = self.samples["future"].shape[1]
            if anchors.ndim != 3 or anchors.shape[1:] != (horizon, 2):
                raise ValueError(f"anchors must be [K, {horizon}, 2], got {anchors.shape}")
        self.anchors = anchors

    def __len__(self) -> int:
        return len(self.samples["scene"])

    def __getitem__(self, index: int) -> dict[str, torch.Tensor]:
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} outside 0..{len(self) - 1}")
        scene, slot = int(self.samples["scene"][index]), int(self.samples["slot"][index])
        agents = self.scenes["agents"][scene]  # [N, H+1, 6]
        valid = self.scenes["agents_valid"][scene]
        scenario = int(self.scenes["scenario"][scene])
        rasterizer = self.rasterizers[self.scenarios[scenario]]
        origin = agents[slot, -1, POSITION].astype(float)
        heading = float(agents[slot, -1, Feature.HEADING])
        centre = origin if self.centre == "agent" else agents[0, -1, :2].astype(float)
        length = np.where(valid.any(axis=1), agents[:, :, Feature.LENGTH].max(axis=1), 0.0)
        width = np.where(valid.any(axis=1), agents[:, :, Feature.WIDTH].max(axis=1), 0.0)
        raster = rasterizer.render_arrays(
            agents[:, :, POSITION], agents[:, :, Feature.HEADING], length, width, valid, centre
        )
        row0, col0 = rasterizer.window(centre)
        res = self.config.resolution
        pose = np.array([origin[0] / res - col0 - 0.5, origin[1] / res - row0 - 0.5, heading])
        history = to_agent_frame(agents[slot, :, :2], origin, np.float64(heading))
        future_world = self.samples["future"][index]
        future_valid = self.samples["future_valid"][index]
        future = to_agent_frame(future_world, origin, np.float64(heading))
        future = np.where(future_valid[:, None], future, 0.0)
        history = np.where(valid[slot][:, None], history, 0.0)
        anchor = -1
        if self.anchors is not None:
            anchor = int(nearest_anchor(future[None], self.anchors, future_valid[None])[0])
        return {
            "raster": torch.from_numpy(raster),
            "pose": torch.tensor(pose, dtype=torch.float32),
            "history": torch.tensor(history, dtype=torch.float32),
            "history_valid": torch.from_numpy(valid[slot].copy()),
            "future": torch.tensor(future, dtype=torch.float32),
            "future_valid": torch.from_numpy(future_valid.copy()),
            "anchor": torch.tensor(anchor, dtype=torch.int64),
            "scenario": torch.tensor(scenario, dtype=torch.int64),
        }

    def agent_frame_futures(self, complete_only: bool = True) -> np.ndarray:
        """Every sample's future in its agent frame [M, T, 2] (only complete ones by
        default): the input of :mod:`mp_planner.anchors`."""
        return local_futures(self.scenes, self.samples, True, complete_only)

    def current_speeds(self, complete_only: bool = True) -> np.ndarray:
        """[M] the agents' speeds now (m/s), aligned with :meth:`agent_frame_futures`."""
        return current_speeds(self.scenes, self.samples, complete_only)


def local_futures(
    scenes: dict, samples: dict, rotate: bool = True, complete_only: bool = True
) -> np.ndarray:
    """Samples' futures [M, T, 2] relative to each agent's current position, rotated to its
    heading (``rotate``) or kept on the world axes; only complete futures by default.

    Args:
        scenes, samples: a split's arrays (numpy), as :class:`PredictionSamples` holds them.
    """
    pose = scenes["agents"][samples["scene"], samples["slot"], -1]  # [M, 6]
    heading = pose[:, 2].astype(np.float64) if rotate else np.zeros(len(pose))
    futures = to_agent_frame(samples["future"].astype(np.float64), pose[:, :2], heading)
    if complete_only:
        futures = futures[samples["future_valid"].all(axis=1)]
    return futures


def current_speeds(scenes: dict, samples: dict, complete_only: bool = True) -> np.ndarray:
    """[M] each sample's agent speed now, m/s, in the order of :func:`local_futures`."""
    agents = scenes["agents"][samples["scene"], samples["slot"], -1]
    speed = agents[..., Feature.SPEED].astype(np.float64)
    return speed[samples["future_valid"].all(axis=1)] if complete_only else speed
