"""Trained networks as predictors: one forward pass for every agent of a scene.

Every model kind of :data:`~mp_planner.models.MODEL_KINDS` is a registered predictor
name (``make_predictor("multipath")``) that loads ``checkpoint`` (default:
``mp_planner/checkpoints/<kind>.pt``, where the package ships one — its README lists which;
train the others with ``python -m mp_planner.train``). The checkpoint's kind must match the
name.
"""

from __future__ import annotations

import weakref
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from mp_planner.data.windows import collate_windows, cover_windows, window_item
from mp_planner.models import MODEL_KINDS
from mp_planner.models.checkpoint import load_checkpoint
from mp_planner.models.kinds import get_kind
from mp_planner.models.network import inference_copy
from mp_planner.models.outputs import mixture, to_world
from mp_planner.prediction import Prediction
from mp_planner.predictors.base import PREDICTORS, Predictor
from mp_planner.raster import Rasterizer
from mp_planner.start_calibration import (
    recalibrate_starts,
    standing_agents,
    start_modes,
    start_step,
)
from mp_planner.types import Scene

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "checkpoints"


def scene_agents(scene: Scene) -> np.ndarray:
    """[A, H+1, 6] float32 agent features (:class:`~mp_planner.types.Feature`) of a scene."""
    return scene.agent_features().astype(np.float32)


@contextmanager
def torch_threads(count: int = 1):
    """Runs the block on ``count`` torch threads, then restores the count.

    A convolution's sums differ in their last bits with the number of threads, and in closed
    loop such bits can move a plan (and an episode) by a step; on a fixed count (one, by
    default) a seeded episode is the same whether it runs in this process, in a worker, or
    under any ``torch`` thread setting. (Rounding the outputs does not do it: among thousands
    of values a few always lie within the bit error of a rounding boundary.)
    """
    threads = torch.get_num_threads()
    if threads != count:
        torch.set_num_threads(count)
    try:
        yield
    finally:
        if threads != count:
            torch.set_num_threads(threads)


class NetworkPredictor(Predictor):
    """A trained :class:`~mp_planner.models.network.PredictionNet` behind the Predictor API.

    Args:
        checkpoint: path of the checkpoint (default: the package's ``<kind>.pt``).
        horizon: T; must equal the checkpoint's (None: take it).
        include_ego: predict the ego too.
        seed: seeds the CVAE's samples (deterministic predictions per scene).
        calibrated: scale Σ by the checkpoint's fitted ``meta["sigma_scale"]`` (the scene's
            scenario, else ``"default"``; see :mod:`mp_planner.calibrate`), if it has one.
        calibrated_starts: map the standing agents' start mass by the checkpoint's
            ``meta["start_map"]`` (:mod:`mp_planner.start_calibration`), if it has one: π,
            which the planner reads as they are (it plans with the raw Σ).
        samples: trajectories the CVAE draws per agent (default: its K); CVAE only.
        threads: torch threads of a forward pass (fixed, so that results do not depend on
            the process's thread setting).
        raster_shift: (x, y) metres every window's raster is moved from where the cover puts
            it, its agents and the road unmoved — a probe of how much the predictions depend
            on where the agents fall on the raster's pixel grid (``evaluate --raster-shift``);
            the windows are then planned ``max |shift|`` tighter so that every crop stays on
            its raster.

    Attributes:
        net: the checkpoint's module, as trained (what a checkpoint saves).
        inference_net: the one ``predict`` runs (:func:`~mp_planner.models.network.inference_copy`).
        sigma_scale: the applied scales by scenario (empty: raw Σ).
        start_map: the applied start maps by scenario (empty: the network's π).
    """

    kind: str = ""

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        horizon: int | None = None,
        include_ego: bool = False,
        seed: int = 0,
        calibrated: bool = True,
        samples: int | None = None,
        threads: int = 1,
        raster_shift: tuple[float, float] = (0.0, 0.0),
        calibrated_starts: bool = True,
    ) -> None:
        if int(threads) != threads or threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        self.threads = int(threads)
        shift = np.asarray(raster_shift, dtype=float)
        if shift.shape != (2,):
            raise ValueError(f"raster_shift must be (x, y) metres, got {raster_shift!r}")
        self.raster_shift = shift
        path = Path(checkpoint) if checkpoint is not None else CHECKPOINT_DIR / f"{self.kind}.pt"
        if checkpoint is None and not path.exists():
            raise FileNotFoundError(
                f"no {self.kind} checkpoint at {path}; train one with `python -m mp_planner.train "
                f"--model {self.kind} --data DIR --out {path}` or pass checkpoint=PATH"
            )
        expect = {"kind": self.kind} if self.kind else {}
        if horizon is not None:
            expect["horizon"] = int(horizon)
        self.net, self.meta = load_checkpoint(path, expect)
        self.inference_net = inference_copy(self.net)  # what predict runs; net is saved
        self.config = self.net.config
        reach = float(np.max(np.abs(self.raster_shift)))
        if not (np.isfinite(reach) and reach < self.config.window_half_extent):
            raise ValueError(
                f"raster_shift {tuple(shift.tolist())} m: each part must be finite and smaller "
                f"than the window half side {self.config.window_half_extent} m"
            )
        # the cover's half side: the windows planned max |shift| tighter, crops on their raster
        self._cover_half_extent = self.config.window_half_extent - reach
        if samples is not None and (
            not get_kind(self.config.kind).draws_samples or int(samples) < 1
        ):
            raise ValueError(
                f"samples={samples!r}: only a cvae checkpoint draws samples (>= 1); "
                f"{path} holds {self.config.kind}"
            )
        self.samples = samples
        super().__init__(self.config.horizon, include_ego)
        self.checkpoint = path
        self.seed = seed
        # the step the network was trained at (older checkpoints did not record it)
        self.dt: float | None = self.meta.get("data_meta", {}).get("dt")
        self.sigma_scale: dict[str, float] = (
            dict(self.meta.get("sigma_scale", {})) if calibrated else {}
        )
        self.start_map: dict[str, dict] = (
            dict(self.meta.get("start_map", {})) if calibrated_starts else {}
        )
        if self.start_map and self.dt is not None:
            start_step(self.dt, self.horizon)  # the horizon reaches the map's time
        self._rasterizers: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def _rasterizer(self, scene: Scene) -> Rasterizer:
        road = scene.road_map  # weakly keyed: a rasterizer (and its tiles) lives as its road
        if road not in self._rasterizers:
            self._rasterizers[road] = Rasterizer(road, self.config.raster)
        return self._rasterizers[road]

    def windows(self, scene: Scene) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
        """The agents ``predict`` predicts (indices [P] into the scene's agent axis: those of
        :meth:`agent_indices` present now) and the windows its network passes cover them with:
        (raster centre before the shift [2], members indexing the P agents), the first one
        centred on the ego (the closed-loop case: the only one)."""
        idx = np.array(self.agent_indices(scene), dtype=int)
        idx = idx[scene.valid[idx, -1]] if len(idx) else idx
        if len(idx) == 0:
            return idx, []
        return idx, cover_windows(
            scene.current_xy[idx],
            self._cover_half_extent,
            centre=scene.current_xy[scene.ego_index],
            method=self.config.window_cover,
        )

    def predict(self, scene: Scene) -> Prediction:
        if self.dt is not None and not np.isclose(scene.dt, self.dt):
            raise ValueError(
                f"{self.checkpoint} predicts steps of {self.dt} s (its training data's); the "
                f"scene steps {scene.dt} s"
            )
        idx, windows = self.windows(scene)
        t, k = self.horizon, self.samples or self.config.num_modes
        if len(idx) == 0:
            return Prediction(
                track_ids=scene.track_ids[idx],
                probs=np.zeros((0, k)),
                means=np.zeros((0, k, t, 2)),
                covariances=np.zeros((0, k, t, 2, 2)),
                dt=scene.dt,
            )
        agents = scene_agents(scene)
        items, order = [], []
        for centre, members in windows:
            items.append(
                window_item(
                    agents,
                    scene.valid,
                    idx[members],
                    centre + self.raster_shift,
                    self._rasterizer(scene),
                    self.config.heading_normalization,
                )
            )
            order.append(members)
        batch = collate_windows(items)
        generator = torch.Generator().manual_seed(self.seed + scene.step)
        with torch.inference_mode(), torch_threads(self.threads):
            out = mixture(self.inference_net, batch, generator, self.samples)
            origin = torch.from_numpy(agents[idx[np.concatenate(order)], -1, :2])
            means, cov = to_world(
                out["means"].double(),
                out["covariances"].double(),
                origin.double(),
                batch["pose"][:, 2].double(),
            )
        back = np.argsort(np.concatenate(order))  # window order -> agent order
        scale = self.sigma_scale.get(scene.scenario, self.sigma_scale.get("default", 1.0))
        probs, means = out["probs"].double().numpy()[back], means.numpy()[back]
        fit = self.start_map.get(scene.scenario, self.start_map.get("default"))
        if fit is not None:
            step = start_step(scene.dt, means.shape[2])
            starting = start_modes(means, scene.current_xy[idx], step)
            standing = standing_agents(scene.speed[idx, -1])
            probs = recalibrate_starts(probs, starting, standing, fit["intercept"], fit["slope"])
        return Prediction(
            track_ids=scene.track_ids[idx],
            probs=probs,
            means=means,
            covariances=scale * cov.numpy()[back],
            dt=scene.dt,
        )


def _register(kind: str) -> None:
    cls = type(f"{kind.title().replace('-', '')}Predictor", (NetworkPredictor,), {"kind": kind})
    cls.__doc__ = f"The trained ``{kind}`` network (see :class:`NetworkPredictor`)."
    PREDICTORS.register(kind)(cls)


for _kind in MODEL_KINDS:
    _register(_kind)
