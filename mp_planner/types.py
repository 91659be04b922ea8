"""Typed records passed between the stages of mp_planner.

Frames and units. The *world frame* is highway-env's own: x and y in metres, with y pointing
*down* on highway-env's screen, and headings in radians measured from +x towards +y (so they
turn clockwise on screen). No axis is flipped anywhere, so simulator positions, actions and
these records agree. Plots invert the y axis to look like highway-env's screen. A lateral
offset ``d`` of a path is positive on the +y side of the path direction, which is the driver's
*right* as shown on screen.

Speeds are m/s, times are seconds. The simulator's timing and action scale reach the core
through :class:`Dynamics` (on the :class:`RoadMap` an env builds, so on every :class:`Scene`),
and the columns of its agent features through :class:`Feature`; nothing in the core restates
them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from enum import IntEnum
from functools import cached_property

import numpy as np

from mp_planner.geometry import (
    arc_length,
    distinct_vertex_mask,
    interpolate_polyline,
    polylines_cross,
    project_to_polyline,
)


def is_finite_number(value) -> bool:
    """A finite int or float (numpy's included), not a bool."""
    return (
        isinstance(value, int | float | np.integer | np.floating)
        and not isinstance(value, bool | np.bool_)
        and bool(np.isfinite(value))
    )


POSITIVE = ("a finite number > 0", lambda v: v > 0)
NON_NEGATIVE = ("a finite number >= 0", lambda v: v >= 0)
"""(what is allowed, the test) of the ranges settings records check most often."""


def check_numbers(record: object, allowed: dict[str, tuple[str, Callable]]) -> None:
    """Raises ValueError naming the first field of ``record`` in ``allowed`` that is no finite
    number passing its test (``allowed``: field -> (what is allowed, the test))."""
    for name, (what, inside) in allowed.items():
        value = getattr(record, name)
        if not (is_finite_number(value) and inside(value)):
            raise ValueError(f"{name} must be {what}, got {value!r}")


def check_integers(record: object, least: dict[str, int]) -> None:
    """Raises ValueError naming the first field of ``record`` in ``least`` that is no integer
    (bools refused) of at least its value."""
    for name, low in least.items():
        value = getattr(record, name)
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _fields_equal(a: object, b: object) -> bool:
    """Field-by-field equality of two records of one class; arrays compare element-wise."""
    if type(a) is not type(b):
        return NotImplemented
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


class ArrayRecord:
    """Mixin: records holding arrays compare field by field and hash by identity."""

    __eq__ = _fields_equal
    __hash__ = object.__hash__


LaneKey = tuple[str, str, int]
"""highway-env lane index: (from node, to node, lane id)."""


class Feature(IntEnum):
    """Column of each per-agent, per-step feature in the observation's ``agents`` and ``ego``
    arrays and in datasets: ``agents[..., Feature.SPEED]``."""

    X = 0  # metres
    Y = 1  # metres
    HEADING = 2  # radians
    SPEED = 3  # m/s
    LENGTH = 4  # metres
    WIDTH = 5  # metres


POSITION = slice(Feature.X, Feature.Y + 1)
"""The (x, y) columns: ``agents[..., POSITION]`` is [..., 2]."""

AGENT_FEATURES: tuple[str, ...] = tuple(f.name.lower() for f in Feature)
"""Per-agent, per-step features of the observation's ``agents`` array, in this order."""


@dataclass(frozen=True)
class Dynamics:
    """The simulator's timing and action scale: the contract between an env and whatever
    plans or predicts over it (the env fills it from its simulator's configuration).

    Attributes:
        dt: policy step, seconds (an action is held this long).
        substeps: simulation steps per policy step (the simulator integrates and tests for
            crashes at each).
        max_acceleration: m/s² of a normalized action of +1 (ContinuousAction's range).
        max_steering: radians of a normalized steering action of +1.
    """

    dt: float
    substeps: int
    max_acceleration: float
    max_steering: float

    def __post_init__(self) -> None:
        for name in ("dt", "max_acceleration", "max_steering"):
            if not getattr(self, name) > 0:
                raise ValueError(f"Dynamics.{name} must be > 0, got {getattr(self, name)}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"Dynamics.substeps must be an integer >= 1, got {self.substeps}")

    @property
    def substep(self) -> float:
        """Simulation step, seconds."""
        return self.dt / self.substeps

    def normalized(self, acceleration: float, steering: float) -> np.ndarray:
        """The ContinuousAction [-1, 1]² of an (m/s², rad) command, clipped."""
        action = [acceleration / self.max_acceleration, steering / self.max_steering]
        return np.clip(action, -1.0, 1.0).astype(np.float32)


ROUTE_FEATURES: tuple[str, ...] = ("x", "y", "reference_speed")
"""Per-point features of the observation's ``route`` array, in this order."""

NO_YIELD_LINE = 1.0e4
"""[m] the observation's ``yield_distance`` on routes without a yield line."""


@dataclass(frozen=True, eq=False)
class Lane(ArrayRecord):
    """Static geometry of one lane, sampled as polylines.

    Attributes:
        key: highway-env lane index.
        centerline: [P, 2] metres, in the driving direction.
        left_boundary: [P, 2] metres, the driver's left as shown on screen (lateral -width/2).
        right_boundary: [P, 2] metres, the driver's right as shown on screen (lateral +width/2).
        line_types: highway-env ``LineType`` of (left, right): 0 none, 1 striped,
            2 continuous, 3 continuous line.
        width: metres.
        speed_limit: m/s.
        forbidden: True where highway-env forbids changing into this lane.
        priority: highway-env's right of way (where two vehicles' paths conflict, the one on
            the lane of lower priority is held; equal: the one behind); None where unknown (a
            road map read from a dataset written before lanes carried it).
    """

    key: LaneKey
    centerline: np.ndarray
    left_boundary: np.ndarray
    right_boundary: np.ndarray
    line_types: tuple[int, int]
    width: float
    speed_limit: float
    forbidden: bool = False
    priority: int | None = None

    @cached_property
    def length(self) -> float:
        """Centerline length, metres."""
        return float(arc_length(self.centerline)[-1])


def lanes_conflict(a: Lane, b: Lane) -> bool:
    """Can vehicles on lanes ``a`` and ``b`` meet: their centerlines cross, or both lanes end at
    the same node (they merge)? Lanes that leave one node diverge and do not conflict."""
    if a.key == b.key or a.key[0] == b.key[0]:
        return False
    return a.key[1] == b.key[1] or polylines_cross(a.centerline, b.centerline)


@dataclass(frozen=True, eq=False)
class RoadMap(ArrayRecord):
    """The static road of one scenario: every lane, computed once and cached.

    Attributes:
        scenario: scenario name, e.g. ``"intersection"``.
        lanes: all lanes of the road network.
        allow_lane_changes: whether ego policies may change lanes in this scenario.
        dynamics: the simulator's timing and action scale (None: a road map read from a
            dataset, which has no simulator behind it).
    """

    scenario: str
    lanes: tuple[Lane, ...]
    allow_lane_changes: bool = False
    dynamics: Dynamics | None = None

    @cached_property
    def _by_key(self) -> dict[LaneKey, Lane]:
        return {lane.key: lane for lane in self.lanes}

    def lane(self, key: LaneKey) -> Lane:
        """The lane with highway-env index ``key``; KeyError names unknown keys."""
        try:
            return self._by_key[tuple(key)]
        except KeyError:
            raise KeyError(f"no lane {tuple(key)} in the {self.scenario} road map") from None

    def side_lanes(self, key: LaneKey) -> list[Lane]:
        """Lanes of the same road segment (same from and to nodes) other than ``key``."""
        return [lane for lane in self.lanes if lane.key[:2] == tuple(key[:2]) and lane.key != key]

    def next_lanes(self, key: LaneKey) -> list[Lane]:
        """Lanes that start where lane ``key`` ends (their from node is its to node)."""
        return [lane for lane in self.lanes if lane.key[0] == key[1]]

    def closest_lane(
        self, xy: np.ndarray, heading: float, candidates: list[Lane] | None = None
    ) -> Lane:
        """The lane nearest to ``xy`` among those within 90 degrees of ``heading``.

        Args:
            xy: [2] metres.
            heading: radians.
            candidates: lanes to choose from (default: all).
        """
        best, best_cost = None, np.inf
        for lane in candidates if candidates is not None else self.lanes:
            s, d, lane_heading = project_to_polyline(lane.centerline, xy)
            if np.cos(float(lane_heading) - heading) <= 0.0:
                continue
            outside = max(-float(s), float(s) - lane.length, 0.0)  # beyond either end
            cost = abs(float(d)) + outside
            if cost < best_cost:
                best, best_cost = lane, cost
        if best is None:
            raise ValueError(f"no lane of {self.scenario} runs within 90 degrees of {heading}")
        return best

    def lane_sequence(self, key: LaneKey, min_length: float) -> np.ndarray:
        """Centerline of lane ``key`` followed by successors that keep its lane id.

        Stops once ``min_length`` metres are covered or no successor exists.

        Returns:
            [P, 2] polyline, metres.
        """
        lane = self.lane(key)
        parts, total = [lane.centerline], lane.length
        while total < min_length:
            successors = self.next_lanes(lane.key)
            if not successors:
                break
            same_id = [ln for ln in successors if ln.key[2] == lane.key[2]]
            lane = (same_id or successors)[0]
            parts.append(lane.centerline[1:])
            total += lane.length
        return np.concatenate(parts)

    @cached_property
    def yield_lanes(self) -> tuple[LaneKey, ...]:
        """Lanes whose end is a yield line: a lane that leads into a conflict with a lane of
        higher priority (highway-env holds the vehicle of lower priority where two paths
        conflict). A successor of lane L conflicts with lane P where their centerlines cross
        or both end at the same node (they merge); L's own priority is compared, so a
        priority road whose left turn has a lower one carries no line. Empty where priorities
        are equal or unknown."""
        known = [ln for ln in self.lanes if ln.priority is not None]
        if len({ln.priority for ln in known}) < 2:
            return ()
        out = []
        for lane in known:
            higher = [p for p in known if p.priority > lane.priority]
            for nxt in self.next_lanes(lane.key):
                if any(lanes_conflict(nxt, p) for p in higher):
                    out.append(lane.key)
                    break
        return tuple(out)

    @cached_property
    def priority_approaches(self) -> tuple[LaneKey, ...]:
        """Lanes of the highest priority that lead into a conflict with the traffic behind a
        yield line (:attr:`yield_lanes`): the priority road's approaches, whose vehicles the
        simulator does not hold for the yielding ones. Empty without yield lines."""
        yielding = [nxt for key in self.yield_lanes for nxt in self.next_lanes(key)]
        if not yielding:
            return ()
        top = max(ln.priority for ln in self.lanes if ln.priority is not None)
        return tuple(
            lane.key
            for lane in self.lanes
            if lane.priority == top
            and any(lanes_conflict(nxt, y) for nxt in self.next_lanes(lane.key) for y in yielding)
        )

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) over all lane boundaries, metres."""
        pts = np.concatenate([np.r_[ln.left_boundary, ln.right_boundary] for ln in self.lanes])
        return (*pts.min(axis=0), *pts.max(axis=0))


@dataclass(frozen=True, eq=False)
class Route(ArrayRecord):
    """The ego's reference path: the centerlines of the lanes to its destination.

    Attributes:
        lane_keys: lanes the route runs along, in order.
        points: [R, 2] metres, R >= 2.
        reference_speed: [R] m/s, the speed to aim for at each point (lane speed limit capped
            by the scenario's target speed).
        yield_arc_length: arc length of the yield line, metres: where the route enters a
            junction or ring whose crossing traffic has the right of way; None if there is none.
    """

    lane_keys: tuple[LaneKey, ...]
    points: np.ndarray
    reference_speed: np.ndarray
    yield_arc_length: float | None = None

    @classmethod
    def along(cls, lanes: list[Lane], target_speed: float, yield_node: str | None = None) -> Route:
        """The route through ``lanes`` in order: their centerlines, each lane's speed limit
        capped by ``target_speed`` (m/s), the yield line at the end of the first lane into
        node ``yield_node`` (None: no line)."""
        points = np.concatenate([lane.centerline for lane in lanes])
        speeds = np.concatenate(
            [np.full(len(lane.centerline), min(lane.speed_limit, target_speed)) for lane in lanes]
        )
        ends = np.cumsum([lane.length for lane in lanes])
        yield_s = next(
            (float(e) for lane, e in zip(lanes, ends, strict=True) if lane.key[1] == yield_node),
            None,
        )
        keep = distinct_vertex_mask(points)
        return cls(
            lane_keys=tuple(lane.key for lane in lanes),
            points=points[keep],
            reference_speed=speeds[keep],
            yield_arc_length=yield_s,
        )

    @cached_property
    def arc_length(self) -> np.ndarray:
        """[R] cumulative arc length, metres."""
        return arc_length(self.points)

    @property
    def length(self) -> float:
        """Total length, metres."""
        return float(self.arc_length[-1])

    def speed_at(self, s: np.ndarray) -> np.ndarray:
        """The reference speed [m/s] at arc lengths ``s`` [...] (held beyond the ends)."""
        return np.interp(s, self.arc_length, self.reference_speed)

    def project(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arc length, lateral offset and path heading of points ``[..., 2]`` on the route."""
        return project_to_polyline(self.points, xy)

    def sample_ahead(self, s0: float, count: int, spacing: float) -> np.ndarray:
        """``count`` points from arc length ``s0`` on, ``spacing`` metres apart.

        Points past the end repeat the end point.

        Returns:
            [count, 3] rows of (x, y, reference_speed) — :data:`ROUTE_FEATURES`.
        """
        s = s0 + spacing * np.arange(count)
        xy, _ = interpolate_polyline(self.points, s, self.arc_length)
        speed = self.speed_at(s)
        return np.concatenate([xy, speed[:, None]], axis=1)


@dataclass(frozen=True, eq=False)
class Scene(ArrayRecord):
    """Every vehicle of one policy step with its recent history, in the world frame.

    Agent axis A: the ego first (``ego_index`` 0), then the other vehicles by track id.
    Time axis H + 1: the H past policy steps, oldest first, then the current step last.

    Attributes:
        scenario: scenario name.
        step: policy steps since reset.
        dt: policy step, seconds.
        track_ids: [A] int64, persistent within an episode and never reused in it.
        xy: [A, H+1, 2] centre positions, metres (zero where invalid).
        heading: [A, H+1] radians (zero where invalid).
        speed: [A, H+1] m/s (zero where invalid).
        length: [A] metres.
        width: [A] metres.
        valid: [A, H+1] bool, False for steps before the track appeared.
        route: the ego's reference path (None for scenes replayed from a dataset, which
            are predicted, never planned in).
        road_map: the scenario's static lanes.
        ego_index: index of the ego on axis A.
    """

    scenario: str
    step: int
    dt: float
    track_ids: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    length: np.ndarray
    width: np.ndarray
    valid: np.ndarray
    route: Route | None
    road_map: RoadMap = field(repr=False)
    ego_index: int = 0

    def agent_features(self) -> np.ndarray:
        """[A, H+1, 6] every agent's :class:`Feature` columns at every step, float64 (the
        invalid steps hold whatever the fields hold there)."""
        features = np.zeros((*self.valid.shape, len(Feature)))
        features[..., POSITION] = self.xy
        features[..., Feature.HEADING] = self.heading
        features[..., Feature.SPEED] = self.speed
        features[..., Feature.LENGTH] = self.length[:, None]
        features[..., Feature.WIDTH] = self.width[:, None]
        return features

    @property
    def dynamics(self) -> Dynamics | None:
        """The simulator's timing and action scale, from the road map (None: no simulator)."""
        return self.road_map.dynamics

    def with_agents(self, index) -> Scene:
        """The scene with only the agents ``index`` [k] (indices on axis A, kept in that
        order); the ego must be among them, once.

        Raises:
            ValueError: the ego is missing or repeated.
        """
        index = np.asarray(index, dtype=np.int64)
        at = np.flatnonzero(index == self.ego_index)
        if len(at) != 1:
            raise ValueError(
                f"the ego (agent {self.ego_index}) must be kept exactly once, got {index.tolist()}"
            )
        return replace(
            self,
            track_ids=self.track_ids[index],
            xy=self.xy[index],
            heading=self.heading[index],
            speed=self.speed[index],
            length=self.length[index],
            width=self.width[index],
            valid=self.valid[index],
            ego_index=int(at[0]),
        )

    @property
    def time(self) -> float:
        """Seconds since reset."""
        return self.step * self.dt

    @property
    def num_agents(self) -> int:
        """A, the ego included."""
        return len(self.track_ids)

    @property
    def history_length(self) -> int:
        """H, the number of past steps kept besides the current one."""
        return self.xy.shape[1] - 1

    @property
    def ego_track_id(self) -> int:
        return int(self.track_ids[self.ego_index])

    @property
    def current_xy(self) -> np.ndarray:
        """[A, 2] positions now, metres."""
        return self.xy[:, -1]

    @property
    def current_velocity(self) -> np.ndarray:
        """[A, 2] velocities now (speed along heading), m/s."""
        h, v = self.heading[:, -1], self.speed[:, -1]
        return np.stack([v * np.cos(h), v * np.sin(h)], axis=-1)

    def validate(self) -> Scene:
        """Checks shapes, finiteness (of valid steps) and invariants; returns self.

        Raises:
            ValueError: naming the step, the agent's track id and the field that breaks one.
        """
        a, t1 = self.valid.shape
        expected = {
            "track_ids": (a,),
            "xy": (a, t1, 2),
            "heading": (a, t1),
            "speed": (a, t1),
            "length": (a,),
            "width": (a,),
        }
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"Scene.{name} has shape {got}, expected {shape}")
        for name in ("xy", "heading", "speed", "length", "width"):
            values = getattr(self, name)
            bad = ~np.isfinite(values)
            if name in ("xy", "heading", "speed"):  # invalid (padding) steps are not read
                bad &= self.valid if values.ndim == 2 else self.valid[..., None]
            if bad.any():
                idx = np.argwhere(bad)[0]
                when = "" if values.ndim == 1 else f" (history index {idx[1]} of {t1})"
                raise ValueError(
                    f"{self.scenario} step {self.step}: agent {self.track_ids[idx[0]]} has a "
                    f"non-finite {name} {values[tuple(idx[:2])]}{when}"
                )
        if len(np.unique(self.track_ids)) != a:
            raise ValueError(f"Scene.track_ids are not unique: {self.track_ids}")
        if a and not self.valid[:, -1].all():
            raise ValueError("every agent of a Scene must be valid at the current step")
        if not 0 <= self.ego_index < max(a, 1):
            raise ValueError(f"ego_index {self.ego_index} outside [0, {a})")
        return self
