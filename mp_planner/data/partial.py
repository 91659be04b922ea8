"""Finished episodes of an unfinished ``data build``, kept so that a rerun resumes.

While a build runs, every labelled episode is written (atomically) to a hidden directory
beside the target, ``.<name>.partial/<scenario>/<seed>.npz``, next to ``build.json``, the
arguments that determine the dataset. A rerun with the same arguments loads those episodes and
collects only the missing seeds; the dataset is the same as an uninterrupted build's, since an
episode depends on its seed alone. The directory is removed once the dataset is written. It
never looks like a dataset: :func:`mp_planner.data.storage.load_dataset` refuses it.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import fields
from pathlib import Path

import numpy as np

from mp_planner.data.samples import LabelledEpisode
from mp_planner.io import atomic_path


class PartialBuild:
    """The finished-episode cache of the build that writes ``out`` with ``arguments``.

    Raises:
        ValueError: a cache of a build with other arguments is there (naming them); pass
            ``fresh=True`` to discard it.
    """

    def __init__(self, out: str | Path, arguments: dict, fresh: bool = False) -> None:
        out = Path(out)
        self.path = out.parent / f".{out.name}.partial"
        self.arguments = json.loads(json.dumps(arguments))  # as it reads back from JSON
        self._record = record = self.path / "build.json"
        if fresh and self.path.exists():
            shutil.rmtree(self.path)
        if record.exists():
            saved = json.loads(record.read_text())
            if saved != self.arguments:
                changed = sorted(
                    k for k in {*saved, *self.arguments} if saved.get(k) != self.arguments.get(k)
                )
                was = ", ".join(f"{k}={saved.get(k)!r}" for k in changed)
                raise ValueError(
                    f"{self.path} holds the finished episodes of a build with other arguments "
                    f"({was}); rerun with those to finish it, or pass --fresh to discard it"
                )

    def _file(self, scenario: str, seed: int) -> Path:
        return self.path / scenario / f"{seed}.npz"

    def done_seeds(self, scenario: str) -> list[int]:
        """Seeds of ``scenario`` whose episodes are stored, ascending."""
        folder = self.path / scenario
        if not folder.is_dir():
            return []
        return sorted(int(p.stem) for p in folder.glob("*.npz") if p.stem.lstrip("-").isdigit())

    def save(self, scenario: str, seed: int, episode: LabelledEpisode) -> None:
        """Keeps one finished episode (the directory and ``build.json`` appear with the
        first, so a build that fails before any episode leaves nothing behind)."""
        if not self._record.exists():
            with atomic_path(self._record) as tmp:
                tmp.write_text(json.dumps(self.arguments, indent=1) + "\n")
        path = self._file(scenario, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, **{fd.name: getattr(episode, fd.name) for fd in fields(LabelledEpisode)})

    def load(self, scenario: str, seed: int) -> LabelledEpisode:
        with np.load(self._file(scenario, seed), allow_pickle=False) as data:
            return LabelledEpisode(**{fd.name: data[fd.name] for fd in fields(LabelledEpisode)})

    def discard(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)
