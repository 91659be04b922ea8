"""Prediction samples labelled from one episode's observations.

An episode is the sequence of L + 1 :class:`~envs.driving_env.DrivingEnv` observations it
produced (the reset one, then one per step). Every step t < L is a *scene*: the N_max slots of
the observation with their H + 1 history steps. Every valid agent of a scene (the ego
included — the paper treats the sensing vehicle as one more agent) is a *sample*, labelled with
the positions the simulator gave the same track id at t + 1 … t + T.

Cut-short futures are masked per step, not dropped: ``future_valid[k]`` is False where the
track is not in the observation at t + k + 1 (the episode ended, the vehicle left the
simulation, or it was not among the N_max − 1 vehicles nearest to the ego). A sample with no
valid future step is dropped. The mask travels with the sample to the loss and the metrics.
No sample crosses an episode boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EpisodeObservations:
    """Stacked observations of one episode, L + 1 steps.

    Attributes:
        track_ids: [L+1, N] int64, -1 for unused slots.
        agents: [L+1, N, H+1, 6] float32, :data:`~mp_planner.types.AGENT_FEATURES`.
        agents_valid: [L+1, N, H+1] bool.
    """

    track_ids: np.ndarray
    agents: np.ndarray
    agents_valid: np.ndarray

    def __post_init__(self) -> None:
        steps, n = self.track_ids.shape
        if self.agents.shape[:2] != (steps, n) or self.agents_valid.shape != self.agents.shape[:3]:
            raise ValueError(
                f"inconsistent episode arrays: track_ids {self.track_ids.shape}, agents "
                f"{self.agents.shape}, agents_valid {self.agents_valid.shape}"
            )
        if steps < 2:
            raise ValueError(f"an episode needs >= 2 observations, got {steps}")


@dataclass(frozen=True)
class LabelledEpisode:
    """Scenes and samples of one episode.

    Attributes:
        scene_step: [S] the step t of each scene kept (scenes with at least one sample).
        track_ids, agents, agents_valid: [S, ...] the scenes' observation arrays.
        sample_scene: [M] index into the S scenes; sample_slot: [M] the agent's slot.
        future: [M, T, 2] float32 world positions at t + 1 … t + T (zero where masked).
        future_valid: [M, T] bool.
    """

    scene_step: np.ndarray
    track_ids: np.ndarray
    agents: np.ndarray
    agents_valid: np.ndarray
    sample_scene: np.ndarray
    sample_slot: np.ndarray
    future: np.ndarray
    future_valid: np.ndarray


def label_episode(episode: EpisodeObservations, horizon: int = 30) -> LabelledEpisode:
    """Every valid agent of every scene t < L with its T = ``horizon`` future positions."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1 step, got {horizon}")
    ids, agents, valid = episode.track_ids, episode.agents, episode.agents_valid
    steps = len(ids)
    num_tracks = int(ids.max()) + 1 if (ids >= 0).any() else 0
    # where each track is at each step, from its current (last history) entry
    position = np.zeros((steps, max(num_tracks, 1), 2), dtype=np.float32)
    present = np.zeros((steps, max(num_tracks, 1)), dtype=bool)
    step_idx, slot_idx = np.nonzero((ids >= 0) & valid[:, :, -1])
    position[step_idx, ids[step_idx, slot_idx]] = agents[step_idx, slot_idx, -1, :2]
    present[step_idx, ids[step_idx, slot_idx]] = True
    # candidate samples: valid agents of scenes t < L
    scene_t, slot = np.nonzero((ids[:-1] >= 0) & valid[:-1, :, -1])
    track = ids[scene_t, slot]
    later = scene_t[:, None] + np.arange(1, horizon + 1)[None]  # [M, T]
    inside = later < steps
    later_c = np.minimum(later, steps - 1)
    future_valid = inside & present[later_c, track[:, None]]
    future = np.where(future_valid[..., None], position[later_c, track[:, None]], 0.0)
    keep = future_valid.any(axis=1)
    scene_t, slot, future, future_valid = (
        scene_t[keep],
        slot[keep],
        future[keep],
        future_valid[keep],
    )
    scene_steps, sample_scene = np.unique(scene_t, return_inverse=True)
    return LabelledEpisode(
        scene_step=scene_steps.astype(np.int64),
        track_ids=ids[scene_steps],
        agents=agents[scene_steps].astype(np.float32),
        agents_valid=valid[scene_steps].astype(bool),
        sample_scene=sample_scene.astype(np.int64),
        sample_slot=slot.astype(np.int64),
        future=future.astype(np.float32),
        future_valid=future_valid,
    )
