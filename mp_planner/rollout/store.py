"""The results store: every finished episode as one JSON file, keyed by what produced it.

``python -m mp_planner.rollout --results DIR`` writes each episode the moment it finishes
(atomically: a reader never sees half a record), and a rerun of the same command runs only
the episodes the store does not hold yet — so an interrupted run (Ctrl-C, a killed machine)
loses at most the episodes under way. An episode is identified by its :class:`EpisodeKey`:
the policy spec, the SHA-256 of the checkpoint it loads, the scenario, the seed, the env
config overrides, the duration and the code version (:func:`~.summary.code_version`); any
change to one of them is another episode. Layout::

    DIR/episodes/<digest>.json   {"key": {...}, "result": {...}, "provenance": {...}}

The report (:mod:`mp_planner.report`) reads every record back with :meth:`ResultStore.records`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from mp_planner.io import write_json_atomic
from mp_planner.rollout.episode import EpisodeResult
from mp_planner.rollout.summary import code_version, provenance

Task = tuple[str, str, int]  # (scenario, policy spec, seed)


@dataclass(frozen=True)
class EpisodeKey:
    """Everything that decides what one seeded episode does.

    Attributes:
        policy: the policy spec as given (``NAME`` or ``NAME@CHECKPOINT``).
        checkpoint_sha256: of the network file the policy loads (None: it loads none).
        scenario, seed: the episode.
        env_config: highway-env config overrides ({}: the preset's).
        duration: episode length in seconds (None: the scenario's own).
        code: :func:`~.summary.code_version` of the code that drives it.
    """

    policy: str
    checkpoint_sha256: str | None
    scenario: str
    seed: int
    env_config: dict = field(default_factory=dict)
    duration: float | None = None
    code: str = ""

    @property
    def digest(self) -> str:
        """SHA-256 of the key's canonical JSON: the record's file name."""
        text = json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (read in 1 MiB pieces)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def checkpoint_sha256(spec: str) -> str | None:
    """SHA-256 of the checkpoint that policy ``spec`` loads; None for a policy without one.

    Raises:
        FileNotFoundError: the policy takes a network and its file is missing.
    """
    from policies import POLICIES, parse_policy_spec

    parsed = parse_policy_spec(spec)
    path = POLICIES[parsed.name].checkpoint_file(parsed.checkpoint)
    if path is None:
        return None
    if not Path(path).is_file():
        raise FileNotFoundError(f"policy {spec!r} loads {path}, which does not exist")
    return file_sha256(Path(path))


class ResultStore:
    """Finished episodes under ``root`` (created on the first write).

    Args:
        root: the store's directory.
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        if self.root.exists() and not self.root.is_dir():
            raise NotADirectoryError(f"results store {self.root} is a file, not a directory")
        self._provenance: dict | None = None

    def _path(self, key: EpisodeKey) -> Path:
        return self.root / "episodes" / f"{key.digest}.json"

    def keys(self, tasks: Iterable[Task], env_kwargs: dict | None = None) -> dict[Task, EpisodeKey]:
        """The key of every task (scenario, policy spec, seed) under ``env_kwargs``
        (``config`` and ``duration``, as :func:`~.runner.rollout` takes them); each
        policy's checkpoint is hashed once."""
        env_kwargs = env_kwargs or {}
        unknown = set(env_kwargs) - {"config", "duration"}
        if unknown:
            raise ValueError(f"env_kwargs {sorted(unknown)} are not part of an episode's key")
        code = code_version()
        hashes: dict[str, str | None] = {}
        keys = {}
        for scenario, spec, seed in tasks:
            if spec not in hashes:
                hashes[spec] = checkpoint_sha256(spec)
            duration = env_kwargs.get("duration")
            keys[(scenario, spec, seed)] = EpisodeKey(
                spec,
                hashes[spec],
                scenario,
                int(seed),
                dict(env_kwargs.get("config") or {}),
                None if duration is None else float(duration),
                code,
            )
        return keys

    def get(self, key: EpisodeKey) -> EpisodeResult | None:
        """The stored episode of ``key``, or None.

        Raises:
            ValueError: its file is not a record of this key (edited or corrupted by hand:
                the store never writes half a file).
        """
        path = self._path(key)
        if not path.is_file():
            return None
        try:
            record = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"results store: {path} is not valid JSON ({err})") from None
        if record.get("key") != json.loads(json.dumps(asdict(key))):
            raise ValueError(f"results store: {path} holds another episode than its name says")
        return EpisodeResult(**record["result"])

    def put(self, key: EpisodeKey, result: EpisodeResult) -> Path:
        """Writes ``result`` under ``key`` atomically; returns its path."""
        if (result.scenario, result.policy, result.seed) != (key.scenario, key.policy, key.seed):
            raise ValueError(
                f"episode {result.scenario} {result.policy} seed {result.seed} does not match "
                f"its key ({key.scenario} {key.policy} seed {key.seed})"
            )
        if self._provenance is None:
            self._provenance = provenance()
        record = {"key": asdict(key), "result": asdict(result), "provenance": self._provenance}
        return write_json_atomic(self._path(key), record)

    def records(self) -> Iterator[dict]:
        """Every stored record (``key``, ``result``, ``provenance``), in file-name order."""
        folder = self.root / "episodes"
        if not folder.is_dir():
            return
        for path in sorted(folder.glob("*.json")):
            yield json.loads(path.read_text())

    def __len__(self) -> int:
        folder = self.root / "episodes"
        return len(list(folder.glob("*.json"))) if folder.is_dir() else 0
