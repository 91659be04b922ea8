"""On-disk prediction datasets: TorchRL memmap storages per split, and ``meta.json``.

Layout of a dataset directory::

    meta.json              counts, dt, H, T, seeds, versions, balancing histograms
    road_maps.json         every scenario's lanes (so the loader rasterizes without envs)
    train/scenes/ …        LazyMemmapStorage dump: one row per scene
    train/samples/ …       one row per sample, pointing at its scene
    val/…, test/…

Scene rows: ``track_ids`` [N] int64, ``agents`` [N, H+1, 6] float32
(:data:`~mp_planner.types.AGENT_FEATURES`), ``agents_valid`` [N, H+1] bool, ``scenario``
(index into ``meta["scenarios"]``), ``episode`` (the episode's seed) and ``step``, int64.
Sample rows: ``scene`` (row in the split's scenes) and ``slot`` int64, ``future`` [T, 2]
float32 (world, metres) and ``future_valid`` [T] bool — vectors, not rasters: the loader
rasterizes.

Writing is atomic: everything goes to a hidden temporary directory beside the target, which is
renamed into place only once ``meta.json`` is written; :func:`load_dataset` refuses a
directory without a complete ``meta.json``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage

from mp_planner.data.samples import LabelledEpisode
from mp_planner.types import POSITION, Feature, Lane, RoadMap, Scene

SPLITS = ("train", "val", "test")
FORMAT_VERSION = 1


class DatasetError(ValueError):
    """A directory that holds no complete, readable dataset of this format version."""


def split_of(episode_index: int) -> str:
    """The split of the i-th episode of a scenario: i mod 10 in 0–7 train, 8 val, 9 test
    (by episode, never by sample; an episode keeps its split as a dataset grows)."""
    return SPLITS[0] if episode_index % 10 < 8 else SPLITS[1 + episode_index % 10 - 8]


@dataclass
class SplitData:
    """Scenes [S] and samples [M] of one split, as TensorDicts."""

    scenes: TensorDictBase
    samples: TensorDictBase


def episodes_to_split(
    episodes: list[tuple[int, int, LabelledEpisode]], horizon: int, agents_shape: tuple
) -> SplitData:
    """Concatenates labelled episodes, given as (scenario index, seed, episode)."""
    n, h1, f = agents_shape
    parts_scenes, parts_samples, offset = [], [], 0
    for scenario, seed, ep in episodes:
        s = len(ep.scene_step)
        parts_scenes.append(
            {
                "track_ids": ep.track_ids,
                "agents": ep.agents,
                "agents_valid": ep.agents_valid,
                "scenario": np.full(s, scenario, dtype=np.int64),
                "episode": np.full(s, seed, dtype=np.int64),
                "step": ep.scene_step,
            }
        )
        parts_samples.append(
            {
                "scene": ep.sample_scene + offset,
                "slot": ep.sample_slot,
                "future": ep.future,
                "future_valid": ep.future_valid,
            }
        )
        offset += s
    empty_scenes = {
        "track_ids": np.zeros((0, n), np.int64),
        "agents": np.zeros((0, n, h1, f), np.float32),
        "agents_valid": np.zeros((0, n, h1), bool),
        "scenario": np.zeros(0, np.int64),
        "episode": np.zeros(0, np.int64),
        "step": np.zeros(0, np.int64),
    }
    empty_samples = {
        "scene": np.zeros(0, np.int64),
        "slot": np.zeros(0, np.int64),
        "future": np.zeros((0, horizon, 2), np.float32),
        "future_valid": np.zeros((0, horizon), bool),
    }

    def stack(parts: list[dict], empty: dict) -> TensorDict:
        cols = {k: np.concatenate([p[k] for p in parts]) if parts else v for k, v in empty.items()}
        size = len(next(iter(cols.values())))
        return TensorDict(
            {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in cols.items()}, [size]
        )

    return SplitData(stack(parts_scenes, empty_scenes), stack(parts_samples, empty_samples))


def road_map_to_json(road_map: RoadMap) -> dict:
    """A RoadMap as plain JSON values (polylines as lists of [x, y])."""
    return {
        "scenario": road_map.scenario,
        "allow_lane_changes": road_map.allow_lane_changes,
        "lanes": [
            {
                "key": list(lane.key),
                "centerline": lane.centerline.tolist(),
                "left_boundary": lane.left_boundary.tolist(),
                "right_boundary": lane.right_boundary.tolist(),
                "line_types": list(lane.line_types),
                "width": lane.width,
                "speed_limit": lane.speed_limit,
                "forbidden": lane.forbidden,
                "priority": lane.priority,
            }
            for lane in road_map.lanes
        ],
    }


def road_map_from_json(data: dict) -> RoadMap:
    """The inverse of :func:`road_map_to_json`."""
    lanes = tuple(
        Lane(
            key=tuple(ln["key"]),
            centerline=np.asarray(ln["centerline"], dtype=float),
            left_boundary=np.asarray(ln["left_boundary"], dtype=float),
            right_boundary=np.asarray(ln["right_boundary"], dtype=float),
            line_types=tuple(ln["line_types"]),
            width=float(ln["width"]),
            speed_limit=float(ln["speed_limit"]),
            forbidden=bool(ln["forbidden"]),
            priority=None if ln.get("priority") is None else int(ln["priority"]),
        )
        for ln in data["lanes"]
    )
    return RoadMap(data["scenario"], lanes, bool(data["allow_lane_changes"]))


def _dump(td: TensorDictBase, path: Path, scratch: Path) -> None:
    if len(td) == 0:  # a memmap storage cannot hold zero rows: keep the schema only
        path.mkdir(parents=True)
        schema = {k: [list(v.shape[1:]), str(v.dtype)] for k, v in td.items()}
        (path / "empty.json").write_text(json.dumps(schema))
        return
    with _quiet_torchrl():
        storage = LazyMemmapStorage(len(td), scratch_dir=scratch)
        storage.set(torch.arange(len(td)), td)
    path.parent.mkdir(parents=True, exist_ok=True)
    storage.dumps(path)


@contextlib.contextmanager
def _quiet_torchrl():
    """Silences torchrl's INFO lines ("Initialized LazyMemmapStorage ...", printed to stdout
    for every storage) while storages are made; warnings still show."""
    logger = logging.getLogger("torchrl")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        yield
    finally:
        logger.setLevel(level)


def _load(path: Path) -> TensorDictBase:
    if not path.is_dir():
        raise DatasetError(f"{path} is missing: the dataset is half-written or was altered")
    if (path / "empty.json").exists():
        schema = json.loads((path / "empty.json").read_text())
        return TensorDict(
            {k: torch.zeros((0, *shape), dtype=_dtype(d)) for k, (shape, d) in schema.items()},
            [0],
        )
    try:
        meta = json.loads((path / "storage_metadata.json").read_text())
        _check_memmap_sizes(path)
        with _quiet_torchrl():
            storage = LazyMemmapStorage(int(meta["len"]))  # the dumped row count
            storage.loads(path)
            return storage[torch.arange(len(storage))]
    except DatasetError:
        raise
    except (OSError, ValueError, KeyError, RuntimeError) as err:  # missing or truncated files
        raise DatasetError(f"{path} cannot be read ({type(err).__name__}: {err})") from err


def _dtype(name: str) -> torch.dtype:
    """``"torch.float32"`` (or ``"float32"``) as the torch dtype."""
    return getattr(torch, name.split(".")[-1])


def _check_memmap_sizes(path: Path) -> None:
    """Raises DatasetError for a memmap file shorter or longer than its recorded shape (torchrl
    would load a short one as zeros, silently)."""
    columns = json.loads((path / "meta.json").read_text())
    for key, spec in columns.items():
        if not isinstance(spec, dict) or "dtype" not in spec:
            continue
        itemsize = torch.empty(0, dtype=_dtype(spec["dtype"])).itemsize
        want = itemsize * int(np.prod(spec["shape"]))
        file = path / f"{key}.memmap"
        got = file.stat().st_size if file.exists() else None
        if got != want:
            raise DatasetError(
                f"{file} holds {got} bytes, its recorded shape {spec['shape']} needs {want}: "
                "the file is truncated or was altered"
            )


def write_dataset(
    out: str | Path,
    splits: dict[str, SplitData],
    meta: dict,
    road_maps: dict[str, RoadMap],
    overwrite: bool = False,
) -> Path:
    """Writes ``splits``, the scenarios' ``road_maps`` and ``meta`` to ``out`` atomically.

    Raises:
        FileExistsError: ``out`` exists and ``overwrite`` is False.
    """
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists; choose another --out or pass --overwrite")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        for name, split in splits.items():
            for part in ("scenes", "samples"):
                _dump(getattr(split, part), tmp / name / part, tmp / "scratch" / name / part)
        shutil.rmtree(tmp / "scratch", ignore_errors=True)
        maps = {name: road_map_to_json(rm) for name, rm in road_maps.items()}
        (tmp / "road_maps.json").write_text(json.dumps(maps))
        meta = {**meta, "format_version": FORMAT_VERSION, "complete": True}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
        os.chmod(tmp, 0o755)
        if out.exists():
            trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            os.rename(out, trash / "old")
            os.rename(tmp, out)
            shutil.rmtree(trash)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


@dataclass
class Dataset:
    """A loaded dataset: ``meta`` and the :class:`SplitData` of each split."""

    path: Path
    meta: dict
    splits: dict[str, SplitData]
    road_maps: dict[str, RoadMap]

    def split(self, name: str) -> SplitData:
        if name not in self.splits:
            raise KeyError(f"no split {name!r} in {self.path}; it has {sorted(self.splits)}")
        return self.splits[name]

    def scene(self, split: str, index: int) -> Scene:
        """Scene ``index`` of ``split`` as the :class:`~mp_planner.types.Scene` a predictor
        reads (used slots only, the ego first; ``route`` None: replayed scenes are not
        planned in)."""
        scenes = self.split(split).scenes
        ids = scenes["track_ids"][index].numpy()
        used = ids >= 0
        agents = scenes["agents"][index].numpy()[used].astype(float)
        name = self.meta["scenarios"][int(scenes["scenario"][index])]
        return Scene(
            scenario=name,
            step=int(scenes["step"][index]),
            dt=float(self.meta["dt"]),
            track_ids=ids[used].astype(np.int64),
            xy=agents[..., POSITION],
            heading=agents[..., Feature.HEADING],
            speed=agents[..., Feature.SPEED],
            length=agents[:, -1, Feature.LENGTH],
            width=agents[:, -1, Feature.WIDTH],
            valid=scenes["agents_valid"][index].numpy()[used].astype(bool),
            route=None,
            road_map=self.road_maps[name],
        )


def read_meta(path: str | Path) -> dict:
    """``meta.json`` of a complete dataset.

    Raises:
        FileNotFoundError: no directory at ``path``.
        DatasetError: not a dataset, an interrupted build (no complete meta.json) or one
            written by another format version.
    """
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"no dataset directory at {path}")
    meta_file = path / "meta.json"
    if not meta_file.exists():
        raise DatasetError(
            f"{path} is not a complete dataset (no meta.json): an interrupted build? "
            "rerun `python -m mp_planner.data build` with the same arguments"
        )
    try:
        meta = json.loads(meta_file.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{meta_file} is not valid JSON ({err})") from None
    if not isinstance(meta, dict) or not meta.get("complete"):
        raise DatasetError(f"{path} is not a complete dataset (meta.json not complete)")
    if meta.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path} has dataset format version {meta.get('format_version')!r}; this code reads "
            f"version {FORMAT_VERSION}: rebuild it with `python -m mp_planner.data build`"
        )
    return meta


def load_dataset(path: str | Path) -> Dataset:
    """Loads every split of the dataset at ``path`` into memory, checking each split's row
    counts and array shapes against ``meta.json``.

    Raises:
        FileNotFoundError, DatasetError: as :func:`read_meta`; DatasetError also for a split
            that is missing, truncated or does not match ``meta.json``.
    """
    path = Path(path)
    meta = read_meta(path)
    missing = [k for k in ("split_counts", "history", "horizon", "max_agents") if k not in meta]
    if missing:
        raise DatasetError(f"{path / 'meta.json'} lacks {', '.join(missing)}")
    splits = {}
    for name, counts in meta["split_counts"].items():
        split = SplitData(_load(path / name / "scenes"), _load(path / name / "samples"))
        _check_split(path / name, split, counts, meta)
        splits[name] = split
    try:
        maps = json.loads((path / "road_maps.json").read_text())
        road_maps = {k: road_map_from_json(v) for k, v in maps.items()}
    except (OSError, ValueError, KeyError) as err:
        raise DatasetError(f"{path / 'road_maps.json'} cannot be read ({err})") from err
    return Dataset(path, meta, splits, road_maps)


def _check_split(where: Path, split: SplitData, counts: dict, meta: dict) -> None:
    """Raises DatasetError where ``split`` does not hold what ``meta.json`` says."""
    h1, t = meta["history"] + 1, meta["horizon"]
    expected = {
        ("scenes", "agents"): (counts["scenes"], meta["max_agents"], h1, len(Feature)),
        ("samples", "future"): (counts["samples"], t, 2),
    }
    for (part, key), shape in expected.items():
        got = tuple(getattr(split, part)[key].shape)
        if got != shape:
            raise DatasetError(
                f"{where / part} holds {key} of shape {got}, but meta.json says {shape}"
            )
