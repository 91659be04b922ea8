"""Persistent track ids and state histories for highway-env vehicles.

highway-env vehicles carry no id, and intersection spawns and removes vehicles every step.
The table writes each vehicle's track id onto the vehicle itself, as (the table's token, id):
a deep copy or a pickle of the environment copies the vehicles with their ids and the table
with its token (one shared object in either), so a copied environment keeps tracking the same
vehicles under the same ids (keys by ``id(vehicle)`` changed with every copy: the ego's track
id jumped and its history turned invalid). The token keeps another table's ids apart.
"""

from __future__ import annotations

from collections import deque

import numpy as np

STATE_SIZE = 4  # x [m], y [m], heading [rad], speed [m/s]
TRACK_ATTRIBUTE = "_mp_planner_track"  # on each vehicle: (the table's token, track id)


class TrackTable:
    """Assigns track ids and keeps the last ``history + 1`` states of each track.

    Args:
        history: H, past policy steps kept besides the current one.
    """

    def __init__(self, history: int) -> None:
        if history < 0:
            raise ValueError(f"history must be >= 0 steps, got {history}")
        self.history = history
        self.reset()

    def reset(self) -> None:
        """Forgets every track (a new episode); ids restart at 0."""
        self._next_id = 0
        self._token = object()  # a new episode: vehicles tagged in the last one are strangers
        self._states: dict[int, deque[tuple[int, np.ndarray]]] = {}
        self._step = -1

    def update(self, vehicles: list, step: int) -> None:
        """Records the current state of ``vehicles`` at policy step ``step``.

        Tracks absent from ``vehicles`` are dropped; they never come back under the same id.
        """
        if step <= self._step:
            raise ValueError(f"steps must increase: got {step} after {self._step}")
        self._step = step
        present: dict[int, deque] = {}
        for vehicle in vehicles:
            tid = self.track_id(vehicle)
            states = self._states.get(tid) or deque(maxlen=self.history + 1)
            state = np.array(
                [vehicle.position[0], vehicle.position[1], vehicle.heading, vehicle.speed],
                dtype=float,
            )
            states.append((step, state))
            present[tid] = states
        self._states = present

    def track_id(self, vehicle: object) -> int:
        """The vehicle's track id, assigning the next free one on first sight."""
        token, tid = getattr(vehicle, TRACK_ATTRIBUTE, (None, None))
        if token is not self._token:
            tid = self._next_id
            self._next_id += 1
            setattr(vehicle, TRACK_ATTRIBUTE, (self._token, tid))
        return tid

    def histories(self, track_ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """States of ``track_ids`` over the last H + 1 steps, oldest first.

        Returns:
            states: [A, H+1, 4] (x, y, heading, speed), zero where invalid.
            valid: [A, H+1] bool.
        """
        t1 = self.history + 1
        states = np.zeros((len(track_ids), t1, STATE_SIZE))
        valid = np.zeros((len(track_ids), t1), dtype=bool)
        for i, tid in enumerate(track_ids):
            for step, state in self._states[tid]:
                j = t1 - 1 - (self._step - step)
                if j >= 0:
                    states[i, j] = state
                    valid[i, j] = True
        return states, valid
