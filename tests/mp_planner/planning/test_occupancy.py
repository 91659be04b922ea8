from __future__ import annotations

import numpy as np
import pytest

import envs
from mp_planner.geometry import interpolate_polyline, wrap_angle
from mp_planner.planning.chance import normal_quantile
from mp_planner.planning.footprint import separating_rows
from mp_planner.planning.occupancy import _overlap, route_occupancy
from mp_planner.planning.route_grid import route_grid
from mp_planner.prediction import Prediction
from mp_planner.types import RoadMap, Route, Scene

DT = 0.2
STRAIGHT = Route((), np.array([[-100.0, 0.0], [300.0, 0.0]]), np.array([15.0, 15.0]))  # s0 = 100


def _scene(route, ego_xy, ego_heading, agents_xy, headings, sizes, speed=10.0) -> Scene:
    """The ego (5 × 2 m, track 0) and agents (tracks 1..) standing where given now."""
    xy = np.concatenate([np.reshape(ego_xy, (1, 2)), np.reshape(agents_xy, (-1, 2))])
    a = len(xy)
    heading = np.concatenate([[ego_heading], headings])
    size = np.concatenate([[[5.0, 2.0]], np.broadcast_to(sizes, (a - 1, 2))])
    return Scene(
        scenario="test",
        step=0,
        dt=DT,
        track_ids=np.arange(a),
        xy=np.repeat(xy[:, None], 2, axis=1),
        heading=np.repeat(heading[:, None], 2, axis=1),
        speed=np.full((a, 2), speed),
        length=size[:, 0],
        width=size[:, 1],
        valid=np.ones((a, 2), dtype=bool),
        route=route,
        road_map=RoadMap("test", ()),
    )


def _prediction(means: np.ndarray, sigma: float = 0.0) -> Prediction:
    """One mode per agent: ``means`` [A, T, 2], Σ = σ² I."""
    a, t = means.shape[:2]
    cov = np.broadcast_to(sigma**2 * np.eye(2), (a, 1, t, 2, 2)).copy()
    return Prediction(np.arange(1, a + 1), np.ones((a, 1)), means[:, None], cov, dt=DT)


def _crossing(y0=12.3, horizon=30, x=30.0, speed=6.0) -> np.ndarray:
    """[1, T, 2] a car crossing the straight route at ``x`` from y0 towards −y."""
    t = DT * np.arange(1, horizon + 1)
    return np.stack([np.full(horizon, x), y0 - speed * t], axis=-1)[None]


def _occupancy(scene, prediction, **options):
    options = {"epsilon_mode": 0.05, "steps": 30} | options
    return route_occupancy(scene, prediction, scene.route, 100.0, **options)


@pytest.mark.parametrize("sigma", [0.0, 0.5])
def test_a_perpendicular_crossing_occupies_its_width_while_it_is_in_the_lane(sigma):
    size = np.array([4.4, 1.8])  # the crossing car's length and width
    scene = _scene(STRAIGHT, [0, 0], 0.0, [30, 12.3], [-np.pi / 2], size)
    occ = _occupancy(scene, _prediction(_crossing(), sigma))
    z = float(normal_quantile(0.95))
    y = _crossing()[0, :, 1]
    inside = np.abs(y) <= size[0] / 2 + 1.0 + z * sigma  # L_a/2 + W_e/2, widened by zσ
    assert occ.num_regions == 1 and occ.steps == 30
    np.testing.assert_array_equal(np.isfinite(occ.s_in[0]), inside)
    expected = [7, 8, 9, 10, 11] if sigma == 0 else [6, 7, 8, 9, 10, 11, 12]
    assert np.flatnonzero(inside).tolist() == expected
    half = size[1] / 2 + 2.5 + z * sigma  # W_a/2 + L_e/2, widened by zσ
    np.testing.assert_allclose(occ.s_in[0, inside], 30.0 - half, atol=1e-9)
    np.testing.assert_allclose(occ.s_out[0, inside], 30.0 + half, atol=1e-9)
    assert occ.crossing[0] and occ.zone_in[0] == pytest.approx(30 - half)
    assert occ.zone_out[0] == pytest.approx(30 + half)
    assert (occ.agent[0], occ.track[0], occ.mode[0], occ.prob[0]) == (0, 1, 0, 1.0)
    assert occ.dt == DT
    # a mode given risk 1 (dropped by the allocation) keeps the mean's box alone
    dropped = _occupancy(scene, _prediction(_crossing(), sigma), epsilon_mode=np.ones((1, 1)))
    np.testing.assert_allclose(dropped.s_in[0, 7:12], 30.0 - 0.9 - 2.5, atol=1e-9)
    assert np.isfinite(dropped.s_in[0]).sum() == 5


def test_a_leader_occupies_the_lane_behind_and_ahead_of_it_at_every_step():
    t = DT * np.arange(1, 31)
    lead = np.stack([20.0 + 8.0 * t, np.zeros(30)], axis=-1)[None]
    scene = _scene(STRAIGHT, [0, 0], 0.0, [20, 0], [0.0], [4.0, 2.0], speed=5.0)
    occ = _occupancy(scene, _prediction(lead))
    reach = 5.0 * 6.0 + 0.5 * 2.3 * 6.0**2  # the most the ego travels in the 30 steps
    assert occ.num_regions == 1 and np.isfinite(occ.s_in).all()
    np.testing.assert_allclose(occ.s_in[0], lead[0, :, 0] - (4.0 + 5.0) / 2, atol=1e-9)
    np.testing.assert_allclose(occ.s_out[0], np.minimum(lead[0, :, 0] + 4.5, reach), atol=1e-9)
    np.testing.assert_allclose(np.diff(occ.s_in[0]), 8.0 * DT)  # at the leader's speed
    assert not occ.crossing[0] and np.isnan(occ.zone_in[0]) and np.isnan(occ.zone_out[0])


def test_a_car_standing_beside_the_route_and_a_follower_are_not_in_the_record():
    beside = np.broadcast_to([30.0, 4.5], (1, 30, 2))  # 4.5 m off: the boxes never meet
    occ = _occupancy(_scene(STRAIGHT, [0, 0], 0.0, [30, 4.5], [0.0], [5, 2]), _prediction(beside))
    assert occ.num_regions == 0 and occ.s_in.shape == (0, 30)
    t = DT * np.arange(1, 31)
    follower = np.stack([-10.0 + 12.0 * t, np.zeros(30)], axis=-1)[None]  # catching up
    scene = _scene(STRAIGHT, [0, 0], 0.0, [-10, 0], [0.0], [5, 2])
    assert _occupancy(scene, _prediction(follower)).num_regions == 0
    kept = _occupancy(scene, _prediction(follower), follower_distance=1e9)
    assert kept.num_regions == 1  # it would overlap: it is dropped as a follower
    assert np.nanmin(kept.s_in) == pytest.approx(-2.5 - 5.0)  # clipped to −L_e/2 − L_a


def test_a_car_coming_the_other_way_occupies_nothing_whatever_its_spread():
    t = DT * np.arange(1, 31)
    oncoming = np.stack([60.0 - 8.0 * t, np.full(30, 4.0)], axis=-1)[None]  # the next lane
    scene = _scene(STRAIGHT, [0, 0], 0.0, [60, 4], [np.pi], [5, 2])
    # Σ across the lane (σ = 2 m) widens its box into the corridor; it still occupies nothing
    assert _occupancy(scene, _prediction(oncoming, sigma=2.0)).num_regions == 0
    same_way = np.stack([20.0 + 8.0 * t, np.full(30, 4.0)], axis=-1)[None]  # the route's way
    scene = _scene(STRAIGHT, [0, 0], 0.0, [20, 4], [0.0], [5, 2])
    assert _occupancy(scene, _prediction(same_way, sigma=2.0)).num_regions == 1


def test_sigma_is_held_past_sigma_steps():
    scene = _scene(STRAIGHT, [0, 0], 0.0, [30, 12.3], [-np.pi / 2], [4.4, 1.8])
    a, steps = 1, 30
    grow = (0.2 * np.arange(1, steps + 1)) ** 2  # σ = 0.2 m · step
    cov = (grow[:, None, None] * np.eye(2))[None, None]
    prediction = Prediction(np.arange(1, a + 1), np.ones((a, 1)), _crossing()[:, None], cov, DT)
    free = _occupancy(scene, prediction)
    held = _occupancy(scene, prediction, sigma_steps=5)
    width = lambda occ: np.nan_to_num(occ.s_out[0] - occ.s_in[0])  # noqa: E731
    assert np.all(width(held) <= width(free) + 1e-9) and width(held).sum() < width(free).sum()
    at_five = Prediction(
        np.arange(1, a + 1), np.ones((a, 1)), _crossing()[:, None],
        np.broadcast_to(cov[:, :, 4:5], cov.shape).copy(), DT,
    )  # fmt: skip
    np.testing.assert_allclose(held.s_in[0, 5:], _occupancy(scene, at_five).s_in[0, 5:])


@pytest.mark.parametrize("sigma_v", [0.0, 0.5])
def test_a_mode_that_ends_before_the_crossing_is_continued_at_its_last_velocity(sigma_v):
    scene = _scene(STRAIGHT, [0, 0], 0.0, [30, 20.3], [-np.pi / 2], [4.4, 1.8])
    short = _crossing(y0=20.3, horizon=10)  # ends at y = 8.3, still 5 m short of the lane
    occ = _occupancy(scene, _prediction(short), continuation_sigma=sigma_v)
    assert occ.num_regions == 1
    y = _crossing(y0=20.3, horizon=30)[0, :, 1]  # where the continuation puts it
    tau = DT * np.maximum(np.arange(30) - 9, 0)  # time past the last predicted step
    spread = float(normal_quantile(0.95)) * sigma_v * tau
    inside = np.abs(y) <= 2.2 + 1.0 + spread
    np.testing.assert_array_equal(np.isfinite(occ.s_in[0]), inside)
    if sigma_v == 0:
        assert np.flatnonzero(inside).tolist() == [14, 15, 16, 17, 18]  # |20.3 − 1.2 (t+1)| ≤ 3.2
    np.testing.assert_allclose(occ.s_in[0, inside], 30.0 - 0.9 - 2.5 - spread[inside])
    np.testing.assert_allclose(occ.s_out[0, inside], 30.0 + 0.9 + 2.5 + spread[inside])


def _exact(route, s_lo, s_hi, xy, heading, half) -> tuple[float, float] | None:
    """[min, max] of the ego-centre arc lengths, sampled every 5 cm and at each vertex of the
    route from both sides (the heading jumps there), at which the ego's box at the route's pose
    overlaps the box (separating axes); None where it never does."""
    vertices = route.arc_length[(route.arc_length > s_lo) & (route.arc_length < s_hi)]
    s = np.sort(np.concatenate([np.arange(s_lo, s_hi, 0.05), vertices, vertices - 1e-9]))
    pose, pose_heading = interpolate_polyline(route.points, s)
    _, _, gap = separating_rows(
        pose, pose_heading, (2.5, 1.0), xy[None], np.array([heading]), np.array([half])
    )
    hit = s[gap < 0.0]
    return (hit.min(), hit.max()) if len(hit) else None


def test_the_intervals_on_the_intersections_left_turn_match_an_oriented_box_test():
    env = envs.make("intersection")
    _, info = env.reset(seed=0)
    env.close()
    route = info["scene"].route  # enters the junction at s = 100, turns left (radius 12 m)
    s0, steps = 90.0, 40
    t = DT * np.arange(1, steps + 1)
    lines = []  # cars through the junction along its lanes, both ways, and leaders
    for lane in (-2.0, 2.0):
        for sign in (1.0, -1.0):
            go = sign * (-30.0 + 8.0 * t)
            across = np.full(steps, lane)
            lines += [np.stack([go, across], -1), np.stack([across, go], -1)]
    for gap in (8.0, 14.0):
        lines.append(interpolate_polyline(route.points, s0 + gap + 5.0 * t)[0])
    rng = np.random.default_rng(0)  # and boxes at any pose near the turn, standing
    s_rand = rng.uniform(95.0, 128.0, 60)
    xy_rand, h_rand = interpolate_polyline(route.points, s_rand)
    off = rng.uniform(-4.5, 4.5, 60)[:, None] * np.stack([-np.sin(h_rand), np.cos(h_rand)], -1)
    standing = np.repeat((xy_rand + off)[:, None], steps, axis=1)
    means = np.concatenate([np.array(lines), standing])
    heading_now = np.concatenate([np.zeros(len(lines)), rng.uniform(-np.pi, np.pi, 60)])
    ego_xy, ego_heading = interpolate_polyline(route.points, s0)
    scene = _scene(route, ego_xy, ego_heading, means[:, 0], heading_now, [5, 2], speed=5.0)
    occ = route_occupancy(
        scene, _prediction(means), route, s0, epsilon_mode=0.05, steps=steps, agent_radius=1e3
    )
    reach = 5.0 * 8.0 + 0.5 * 2.3 * 8.0**2
    step = np.diff(means, axis=1, prepend=means[:, :1])
    step[:, 0] = step[:, 1]
    moving = np.hypot(step[..., 0], step[..., 1]) > DT
    heading = np.where(moving, np.arctan2(step[..., 1], step[..., 0]), heading_now[:, None])
    region = {int(a): m for m, a in enumerate(occ.agent)}
    checked = against = 0
    for a in range(len(means)):
        if a == 7:  # the car behind the ego in its lane (x = 2, going −y): a follower
            assert a not in region
            continue
        for k in range(steps if a < len(lines) else 1):  # a standing box: one step will do
            exact = _exact(route, s0 - 7.5, s0 + reach, means[a, k], heading[a, k], (2.5, 1.0))
            m = region.get(a)
            got = (np.nan, np.nan) if m is None else (occ.s_in[m, k], occ.s_out[m, k])
            route_heading = route.project(means[a, k][None])[2][0]
            if abs(wrap_angle(heading[a, k] - route_heading)) >= np.pi * 5 / 6:
                assert np.isnan(got[0])  # against the route: no region
                against += 1
                continue
            if exact is None:
                assert np.isnan(got[0]) or got[1] - got[0] < 0.1  # at most a grazing touch
                continue
            assert np.abs(np.subtract(got, np.subtract(exact, s0))).max() <= 0.1, (a, k)
            checked += 1
    assert checked > 150 and against > 20  # the cars coming the other way: 40 steps each
    # the car joining the exit lane (y = −2, going −x) and the two on the route lead; the rest
    # cross the turn or come against the route
    leads = [2, 8, 9]
    assert not occ.crossing[[region[a] for a in leads]].any()
    assert occ.crossing[[region[a] for a in (0, 1, 3, 4, 5, 6)]].all()


def _overlap_on_pairs(grid, p, c, s, half, ego, lo, hi):
    """The hulls written on [Q] arrays of (box, segment) pairs, as before they were compiled."""
    cum = grid.start + grid.cum
    first = np.clip(np.searchsorted(cum, lo, side="right") - 1, 0, len(cum) - 2)
    last = np.clip(np.searchsorted(cum, hi, side="left") - 1, 0, len(cum) - 2)
    count = np.where(lo <= hi, last - first + 1, 0)
    box = np.repeat(np.arange(len(lo)), count)
    j = first[box] + np.arange(len(box)) - np.repeat(np.cumsum(count) - count, count)
    seg = np.diff(grid.points, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    ux, uy = (seg / length[:, None])[j].T
    ca, sa, (la, wa), (le, we) = c[box], s[box], half[box].T, ego[box].T
    rx, ry = grid.points[j, 0] - p[box, 0], grid.points[j, 1] - p[box, 1]
    cos, sin = np.abs(ca * ux + sa * uy), np.abs(sa * ux - ca * uy)
    r = ux * rx + uy * ry
    reach = le + la * cos + wa * sin
    start, end = np.maximum(-reach - r, 0.0), np.minimum(reach - r, length[j])
    ok = np.abs(uy * rx - ux * ry) <= we + la * sin + wa * cos
    for along, off, rad in (
        (ca * ux + sa * uy, ca * rx + sa * ry, la + le * cos + we * sin),
        (ca * uy - sa * ux, ca * ry - sa * rx, wa + le * sin + we * cos),
    ):
        slope = np.abs(along) > 1e-9
        with np.errstate(divide="ignore", invalid="ignore"):
            mid, width = -off / along, rad / np.abs(along)
            start = np.where(slope, np.maximum(start, mid - width), start)
            end = np.where(slope, np.minimum(end, mid + width), end)
        ok &= slope | (np.abs(off) <= rad)
    ok &= start <= end
    q_lo, q_hi = np.full(len(lo), np.inf), np.full(len(lo), -np.inf)
    np.minimum.at(q_lo, box[ok], (cum[j] + start)[ok])
    np.maximum.at(q_hi, box[ok], (cum[j] + end)[ok])
    return q_lo, q_hi


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_hulls_give_the_same_floats_as_their_array_form(seed):
    """Closed-loop episodes are committed to the last bit, so the compiled overlap hulls must
    equal their vectorized form exactly: boxes at any pose around the intersection's left
    turn, some axis-aligned (an axis parallel to a segment), some off the grid."""
    route = _left_turn()
    rng = np.random.default_rng(seed)
    grid = route_grid(route, 60.0, 140.0)
    xy = interpolate_polyline(route.points, rng.uniform(50.0, 150.0, 300))[0]
    xy = xy + rng.normal(0.0, 8.0, xy.shape)
    xy[20:30] += rng.choice([-1.0, 1.0], (10, 2)) * 200.0  # off the grid
    psi = rng.uniform(-np.pi, np.pi, len(xy))
    psi[:10] = np.round(psi[:10] / (np.pi / 2)) * (np.pi / 2)  # axis-aligned: slopes of 0
    half = np.column_stack([rng.uniform(1.0, 3.0, len(xy)), rng.uniform(0.5, 1.2, len(xy))])
    ego = np.column_stack([rng.uniform(2.5, 4.0, len(xy)), rng.uniform(1.0, 2.5, len(xy))])
    centre = grid.arc(xy)
    lo, hi = centre - rng.uniform(0.0, 15.0, len(xy)), centre + rng.uniform(-2.0, 15.0, len(xy))
    args = (grid, xy, np.cos(psi), np.sin(psi), half, ego, lo, hi)
    got, want = _overlap(*args), _overlap_on_pairs(*args)
    assert np.isfinite(got[0]).sum() > 50  # many boxes meet the corridor
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def _left_turn() -> Route:
    env = envs.make("intersection")
    _, info = env.reset(seed=0)
    env.close()
    return info["scene"].route
