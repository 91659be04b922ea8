"""Small file helpers: atomic writes, so that no reader ever sees a half-written file."""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path beside ``path``; on success it is renamed over ``path``
    (mode 0644), on any error removed. Parent directories are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def finite_or_null(data: object) -> object:
    """``data`` with every NaN or infinite float replaced by None: standard JSON has no NaN
    (Python writes a bare ``NaN`` that strict parsers reject); ``null`` reads back as None,
    which ``np.array(..., dtype=float)`` turns into NaN again."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {key: finite_or_null(value) for key, value in data.items()}
    if isinstance(data, list | tuple):
        return [finite_or_null(value) for value in data]
    return data


def write_json_atomic(path: str | Path, data: object) -> Path:
    """Writes ``data`` as standard JSON (non-finite numbers as ``null``) to a temporary file
    beside ``path``, then renames it over."""
    text = json.dumps(finite_or_null(data), indent=2, sort_keys=True, allow_nan=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text + "\n")
    return Path(path)


REPOSITORY = Path(__file__).resolve().parent.parent
"""The checkout (or the installed site) this package runs from."""


def recorded_path(path: str | Path) -> str:
    """How a committed record names ``path`` without naming the machine: relative to the
    working directory or to the repository where it lies inside one (POSIX separators), else
    its name and the first 16 hex digits of the sha256 of its content (a file's bytes, a
    dataset directory's ``meta.json``), e.g. ``v1 (sha256 3f2a...)``."""
    import hashlib

    resolved = Path(path).resolve()
    for base in (Path.cwd().resolve(), REPOSITORY):
        if base != Path(base.anchor) and resolved.is_relative_to(base):
            return resolved.relative_to(base).as_posix()
    content = resolved / "meta.json" if resolved.is_dir() else resolved
    if not content.is_file():
        return resolved.name
    digest = hashlib.sha256(content.read_bytes()).hexdigest()[:16]
    return f"{resolved.name} (sha256 {digest})"
