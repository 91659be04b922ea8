"""Closed-loop driving: ``python -m mp_planner.rollout``.

One episode (:mod:`.episode`), many on a pool or Ray (:mod:`.runner`), the store that keeps
them (:mod:`.store`), what they amount to (:mod:`.summary`), one of them step by step
(:mod:`.trace`) and the command line (:mod:`.cli`).
"""

from mp_planner.rollout.cli import build_parser, checkpoint_policy, main
from mp_planner.rollout.episode import (
    OUTCOMES,
    TTC_THRESHOLD,
    EpisodeFailure,
    EpisodeResult,
    run_episode,
)
from mp_planner.rollout.runner import (
    RolloutError,
    RolloutInterrupted,
    rollout,
    serial_episodes,
)
from mp_planner.rollout.store import EpisodeKey, ResultStore
from mp_planner.rollout.summary import format_table, groups_of, provenance, summarize

__all__ = [
    "OUTCOMES",
    "TTC_THRESHOLD",
    "EpisodeFailure",
    "EpisodeKey",
    "EpisodeResult",
    "ResultStore",
    "RolloutError",
    "RolloutInterrupted",
    "build_parser",
    "checkpoint_policy",
    "format_table",
    "groups_of",
    "main",
    "provenance",
    "rollout",
    "run_episode",
    "serial_episodes",
    "summarize",
]
