"""The committed files name no machine and no work log: no absolute path of a checkout, a
home, a scratch directory or an interpreter's site-packages in any text file, notebook output
or checkpoint's metadata (records name paths relative to the repository, or a name and a
content hash: :func:`mp_planner.io.recorded_path`), and no time named by an ordinal of the
team's work log (a commit and a date say when)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parent.parent
MACHINE_PATH = re.compile(
    r"(?<![\w.~-])/(?:work|root|home|tmp|Users|mnt|scratch|opt)/|site-packages|[A-Za-z]:\\Users"
)
"""An absolute path under a directory that belongs to one machine, or an installed package's."""
_ORDINAL = (
    r"(?:(?:twenty|thirty|forty)-)?(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth"
    r"|tenth|eleventh|twelfth|thirteenth|fourteenth|fifteenth|sixteenth|seventeenth|eighteenth"
    r"|nineteenth|twentieth|thirtieth|fortieth)"
)
_SITTING = "ses" + "sion"  # the work log's word for a sitting, built so this file does not use it
WORK_LOG_DATE = re.compile(
    rf"\b{_ORDINAL}[\s-]+{_SITTING}s?\b|\b\d+(?:st|nd|rd|th)[\s-]+{_SITTING}s?\b"
    rf"|\((?:twenty|thirty|forty)-[a-z]+\)|\b(?:this|last|next|previous|earlier|later)\s+{_SITTING}\b",
    re.IGNORECASE,
)
"""A time named by the work log: an ordinal or "last" before the word for a sitting of work,
or a parenthesized ordinal, "(twenty-fifth)"."""
SKIP = {".git", ".venv", "__pycache__", ".pytest_cache", ".ruff_cache", ".hypothesis"}


def _committed() -> list[Path]:
    """The tracked files (``git ls-files``), or every file outside the skipped directories
    where the tree is not a git checkout."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout.decode()
        files = [ROOT / name for name in listed.split("\0") if name]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in ROOT.rglob("*") if p.is_file() and not SKIP & set(p.parts)]
    return [p for p in files if p.is_file() and p != Path(__file__).resolve()]


def _strings(value: object):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _strings(key)
            yield from _strings(item)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _strings(item)


def _machine_paths(path: Path) -> list[str]:
    if path.suffix == ".pt":
        payload = torch.load(path, map_location="cpu", weights_only=True)
        texts = list(_strings({k: v for k, v in payload.items() if k != "state_dict"}))
    else:
        data = path.read_bytes()
        if b"\0" in data[:8192]:  # images and other binaries
            return []
        texts = data.decode("utf-8", errors="replace").splitlines()
    return [t.strip()[:160] for t in texts if MACHINE_PATH.search(t)]


def test_the_pattern_finds_machine_paths_and_spares_the_rest():
    found = [
        '"data": "/work/exp/data/v1"',
        "/home/me/.venv/lib/python3.11/site-packages/tqdm/auto.py:21: TqdmWarning",
        "C:\\Users\\me\\runs\\a.pt",
        "/tmp/pytest-of-root/x",
    ]
    spared = ["data/v1", "mp_planner/checkpoints/multipath.pt", "/proc/cpuinfo", "a/work/b"]
    assert all(MACHINE_PATH.search(t) for t in found)
    assert not any(MACHINE_PATH.search(t) for t in spared)


@pytest.mark.parametrize("suffixes", [(".json",), (".ipynb",), (".pt",), None], ids=str)
def test_no_committed_file_names_a_machine(suffixes):
    files = [p for p in _committed() if suffixes is None or p.suffix in suffixes]
    if suffixes is None:
        files = [p for p in files if p.suffix not in (".json", ".ipynb", ".pt")]
    assert files, f"no committed {suffixes} file found under {ROOT}"
    hits = {str(p.relative_to(ROOT)): found for p in files if (found := _machine_paths(p))}
    assert not hits, f"machine paths in committed files: {hits}"


def test_the_work_log_pattern_finds_ordinals_and_spares_the_rest():
    w = _SITTING
    found = [f"the twenty-fifth {w}'s run", "(twenty-eighth)", f"the 3rd {w}", f"last {w}"]
    spared = ["the first step", f"scope='{w}'", f"start_new_{w}=True", "a second branch"]
    assert all(WORK_LOG_DATE.search(t) for t in found)
    assert not any(WORK_LOG_DATE.search(t) for t in spared)


def test_no_committed_file_dates_anything_by_the_work_log():
    hits = {}
    for path in _committed():
        data = path.read_bytes()
        if path.suffix == ".pt" or b"\0" in data[:8192]:
            continue
        lines = data.decode("utf-8", errors="replace").splitlines()
        found = [
            f"{i}: {t.strip()[:120]}" for i, t in enumerate(lines, 1) if WORK_LOG_DATE.search(t)
        ]
        if found:
            hits[str(path.relative_to(ROOT))] = found
    assert not hits, f"work-log ordinals in committed files (name a commit and a date): {hits}"
