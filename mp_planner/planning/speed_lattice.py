"""The speed lattice: the cheapest speed profiles along the route over an s–t occupancy.

Dynamic programming over (t, s, v) along the route (Apollo EM planner's s–t DP). Every
``stage_steps`` steps a state picks a target acceleration of the set; each step of the stage
moves to the member nearest the target that the jerk bound allows from the last (a ramp
through the set), v' = max(v + a·dt, 0), s' = s + (v + v')/2·dt. After a stage the candidates
merge on an (s, v) grid, standing in a cell of its own: a cell keeps its cheapest arrival's
continuous state and acceleration, ties to the earlier candidate (parent, then acceleration
order), so the search is deterministic; a state HARD / 2 costlier than the cheapest is dropped.
A step's sweep [s_k, s_{k+1}] meets region m when s_in − margin ≤ s_{k+1} and s_out + margin ≥
s_k at step k + 1 (no tunnelling), read from cumulative per-step tables on a
``check_resolution`` grid rounded towards overlap. The end state must be able to stop (ramp to
the hardest braking) short of every hard region there, which brakes as hard.

Why stages of 3 steps, measured on one shared core (60 random junction scenes, T = 30 × 0.2 s,
up to 50 regions; reference: the same DP with stages of 1 step on a 0.2 m × 0.1 m/s grid, 47
clean): stages of 1 step on 1 m × 0.5 m/s cost a median 7.7 % above the reference (p90 61 %;
13 of 43 clean scenes lost before the braking fallback), as one step's accelerations differ by
0.02 m and 0.2 m/s and merge in one cell, the cheapest (not braking) kept. Stages of 0.6 s
separate the branches: median 1.8 % (p90 12 %), 2.9 ms median a search (4.6 ms for 1-step
stages); on 0.5 m × 0.25 m/s 0.6 % (p90 2.5 %) at 4.2 ms.

The stages run compiled (numba, :func:`_stages`): the vectorized numpy loop it replaced spent
its time in a stage's elementwise arrays, ``numpy.interp`` and the tables' lookups, and at a
junction's few states in numpy's per-call overhead (docs/experiments/search_grid_speed.md).
The loop does every float operation of the numpy version in the same order — interpolation
from numpy's own slopes (:mod:`.speed_knots`), each step's terms added one by one, the
merge's cell keys and its ties to the first — so its profiles are the same to the bit (458
recorded searches of the four scenarios, commit dd2e054); targets whose ramps agree so far
share a step's state and terms.

Every ``cfg`` here is the search's :class:`~.speed_search.SearchConfig` (not imported: the
search imports this module).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit
from numba.typed import List

from mp_planner.planning.speed_knots import interp_at, knot_index

HARD = 1e9
"""Cost of one step touching a hard region (or ending unable to stop short of one)."""
RULE = 1e6
"""Cost of one broken rule (a step standing past the yield line, a metre of the commitment):
a tier below contact (the ego that stands past the line waits there rather than drive into a
car) and above every other term (below RULE / 2 on the profiles the search compares)."""


def start_acceleration(v0: float, a0: float, acc: tuple[float, ...]) -> float:
    """The acceleration the ramps start from: ``a0`` within the set's range, 0 standing (a
    stopped car holds on its brake)."""
    return 0.0 if v0 <= 0 else float(np.clip(a0, acc[0], acc[-1]))


@lru_cache(maxsize=256)
def acceleration_ramps(
    acc: tuple[float, ...], start: float, step: float, length: int
) -> np.ndarray:
    """[K, length] accelerations from ``start`` (m/s²) towards each member j: each step the
    member nearest j among those within ``step`` of the last (ties to the first; none within
    it: the first member)."""
    return _ramps(np.asarray(acc, dtype=float), float(start), float(step), int(length))


@njit(cache=True, error_model="numpy")
def _ramps(members, start, step, length):
    k = members.size
    out = np.empty((k, length))
    for j in range(k):
        cur = start
        for n in range(length):
            pick, best = 0, np.inf
            for m in range(k):
                if abs(members[m] - cur) <= step and abs(members[m] - members[j]) < best:
                    pick, best = m, abs(members[m] - members[j])
            cur = members[pick]
            out[j, n] = cur
    return out


@lru_cache(maxsize=64)
def _member_ramps(acc: tuple[float, ...], step: float, length: int) -> np.ndarray:
    return np.stack(
        [acceleration_ramps(acc, a, step, length) for a in acc]
    )  # [K from, K to, length]


def _comfort(seq: np.ndarray, start: np.ndarray, dt: float, cfg) -> np.ndarray:
    """[S, K] Σ w_a·a² + w_j·(Δa/dt)² of ramps ``seq`` [S, K, n] that start from ``start`` [S]."""
    jumps = np.diff(seq, axis=2, prepend=np.broadcast_to(start[:, None, None], (*seq.shape[:2], 1)))
    return cfg.acceleration * (seq * seq).sum(2) + cfg.jerk / dt**2 * (jumps * jumps).sum(2)


def _tables(bound: np.ndarray, weight: np.ndarray, res: float, sizes: np.ndarray, shift: int):
    """(table, start): step t's bin b at table[start[t] + b] − table[start[t] − 1] holds Σ
    weight of the regions with floor(bound / res) + shift ≤ b (NaN, or beyond: never)."""
    start = np.concatenate([[1], 1 + np.cumsum(sizes[:-1] + 1)])
    index = np.floor(bound / res) + shift
    ok = np.isfinite(index) & (index < sizes)
    flat = (start + np.clip(np.where(ok, index, 0), 0, None).astype(np.int64))[ok]
    w = np.broadcast_to(weight[:, None], bound.shape)[ok]
    table = np.cumsum(np.bincount(flat, w, start[-1] + sizes[-1] + 1))
    table[0] = 0.0
    return table, start


def stop_distance(v, a, acc: tuple[float, ...], step: float, dt: float) -> np.ndarray:
    """Metres the quickest stop from speeds ``v`` and members ``a`` takes, at most: the ramp
    to the hardest deceleration b loses v·Σ(1 − |a_k|/b)·dt and gives Δv = Σ|a_k|·dt (over
    its steps before b), then v²/(2b) (+ Δv²/(2b))."""
    ramp = _member_ramps(acc, step, len(acc))[:, 0, :]  # [K, K] from each member towards b
    b = -acc[0]
    before = ramp > acc[0]
    lag = np.where(before, 1.0 + ramp / b, 0.0).sum(1) * dt
    give = np.where(before, -ramp, 0.0).sum(1) * dt
    cls = np.searchsorted(np.asarray(acc), a)
    return v * lag[cls] + (v**2 + give[cls] ** 2) / (2 * b)


def profiles(lo, hi, weight, zones, v0, a0, vref, vmax, dt, cfg, line):
    """The cheapest profile and the one that brakes at once, each (s [T+1], v [T+1], cost).

    ``vref``, ``vmax``: :class:`~.speed_knots.SpeedKnots` (the search parses them once for
    all its calls). The braking profile is one more state, the last,
    outside the merge: each stage it takes the hardest deceleration as its target (its other
    candidates are not kept), so the merge cannot lose it and the states it merges are those
    of the search without it."""
    acc = tuple(float(a) for a in cfg.accelerations)
    steps = lo.shape[1]
    jerk_step = cfg.max_jerk * dt + 1e-9
    res = cfg.check_resolution
    time = dt * np.arange(1, steps + 1)
    sizes = ((v0 * time + 0.5 * acc[-1] * time**2) / res).astype(np.int64) + 2  # reachable
    w_lo, lo_start = _tables(lo, weight, res, sizes, 0)  # overlap: lo ≤ the top of s'’s bin
    w_hi, hi_start = _tables(hi, weight, res, sizes, 1)  # cleared: hi < the bottom of s’s bin
    zone_end = zones[1].max() if zones[1].size else -np.inf
    brake = 0.5 / -acc[0]  # s = v² · brake at the hardest deceleration
    a0 = start_acceleration(v0, a0, acc)
    # past the line, the nearest stop is the quickest one from here: no creeping further in
    hold = None if line is None else max(line, float(stop_distance(v0, a0, acc, jerk_step, dt)))
    n_first, n_last = min(cfg.stage_steps, steps), (steps - 1) % cfg.stage_steps + 1
    first = acceleration_ramps(acc, a0, jerk_step, n_first)[None]  # [1, K, n]
    stage_first = (first, _comfort(first, np.array([a0]), dt, cfg), _shared_prefix(first))
    reference, limit = tuple(vref), tuple(vmax)  # the compiled stages take plain tuples
    shared = np.array_equal(limit[0], reference[0])  # one knot search a step for both
    s, v, cost, a_now, parents, s_paths, v_paths = _stages(
        steps,
        cfg.stage_steps,
        float(v0),
        dt,
        np.asarray(acc),
        stage_first,
        _member_stage(acc, jerk_step, cfg.stage_steps, dt, cfg),
        _member_stage(acc, jerk_step, n_last, dt, cfg),
        (w_lo, lo_start, w_hi, hi_start, sizes - 1, res),
        reference,
        limit,
        shared,
        (line is not None, -np.inf if hold is None else hold, float(zone_end), cfg.stop_speed),
        (cfg.speed, cfg.overspeed, cfg.ds, cfg.dv, HARD, RULE),
    )
    if zones[0].size:
        inside = (s[:, None] > zones[0]) & (s[:, None] < zones[1])
        cost = cost + RULE * np.sum(inside * (1.0 + zones[1] - s[:, None]), axis=1)
    ahead = (weight >= HARD) & np.isfinite(lo[:, -1])  # hard at the end: can the ego stop?
    if ahead.any():
        end = lo[ahead, -1]
        run = np.diff(lo[ahead, -2:], axis=1)[:, 0] / dt if steps > 1 else np.zeros(end.size)
        room = end + np.nan_to_num(np.maximum(run, 0.0)) ** 2 * brake  # it brakes as hard
        stop = s + stop_distance(v, a_now, acc, jerk_step, dt)
        short = (s[:, None] < end) & (stop[:, None] > room)
        cost = cost + HARD * short.sum(1)
    cost = cost - cfg.progress * s
    chosen, braking = int(np.argmin(cost[:-1])), cost.size - 1
    return tuple(
        (*_backtrack(parents, s_paths, v_paths, i, float(v0)), float(cost[i]))
        for i in (chosen, braking)
    )


@njit(cache=True, error_model="numpy")
def _shared_prefix(ramps):
    """[F, K, n] int64 of ramps [F, K, n]: for target j at step q, the first target j' < j
    whose ramp agrees with j's up to step q (j's state and step terms are j''s there), else
    −1."""
    share = np.full(ramps.shape, -1, np.int64)
    for f in range(ramps.shape[0]):
        for j in range(ramps.shape[1]):
            for p in range(j):
                q = 0
                while q < ramps.shape[2] and ramps[f, p, q] == ramps[f, j, q]:
                    if share[f, j, q] < 0:
                        share[f, j, q] = p
                    q += 1
    return share


@lru_cache(maxsize=64)
def _member_stage(acc: tuple[float, ...], step: float, length: int, dt: float, cfg):
    """(ramps [K from, K to, n], their comfort [K, K], :func:`_shared_prefix`) from each
    member."""
    ramps = _member_ramps(acc, step, length)
    return ramps, _comfort(ramps, np.asarray(acc), dt, cfg), _shared_prefix(ramps)


@njit(cache=True, error_model="numpy", inline="always")
def _advance(s, v, a, dt):
    """One step at acceleration ``a``: (s', v'), v' = max(v + a·dt, 0), s' = s + (v + v')/2·dt."""
    v_to = max(v + a * dt, 0.0)
    return s + (v + v_to) * (0.5 * dt), v_to


@njit(cache=True, error_model="numpy", inline="always")
def _region_sum(table, start, last, s, res):
    """Σ weight of a :func:`_tables` table's step (block ``start``, last bin ``last``) at
    arc length ``s``."""
    return table[min(int(s / res), last) + start] - table[start - 1]


@njit(cache=True, error_model="numpy")
def _stages(steps, stage_steps, v0, dt, members, stage_first, stage_full, stage_last, tables,
            vref, vmax, shared, rules, weights):  # fmt: skip
    """The DP's stages (module docstring). ``stage_*``: (ramps [F, K, n], comfort [F, K],
    :func:`_shared_prefix`) from each start (F = 1, the start acceleration, for the first
    stage; each member for the full stages and the last). Returns (s, v, cost, a [N]) of the
    last stage's states, the braking one last, and each stage's (parents [N], s [N, n],
    v [N, n]) for the backtrack."""
    k = members.size
    speed, overspeed, ds, dv, hard, rule = weights
    w_lo, lo_start, w_hi, hi_start, last, res = tables
    on_line, hold, zone_end, stop_speed = rules
    ref_s, ref_v, ref_slopes, ref_per, _, ref_flat = vref
    lim_s, lim_v, lim_slopes, lim_per, lim_low, lim_flat = vmax
    s, v, cost = np.zeros(1), np.full(1, v0), np.zeros(1)
    cls = np.zeros(1, np.int64)
    parents, s_paths, v_paths = List(), List(), List()
    s_at, v_at, c_at = np.empty(k), np.empty(k), np.empty(k)
    t0, t1, t2, t3, t4 = np.empty(k), np.empty(k), np.empty(k), np.empty(k), np.empty(k)
    t = 0
    while t < steps:
        n = min(stage_steps, steps - t)
        states = s.size
        merged = states - (t > 0)  # the states but the braking one (the root is both)
        # each candidate's end (s, v, cost, acceleration), state-major, target-minor
        s2, v2, c2 = np.empty(states * k), np.empty(states * k), np.empty(states * k)
        a2 = np.empty(states * k)
        if t == 0:
            seq, comfort, share = stage_first
        else:
            seq, comfort, share = stage_full if n == stage_steps else stage_last
        for i in range(states):
            targets = k if i < merged else 1  # the braking state: its hardest only
            f = cls[i]
            for j in range(targets):
                s_at[j], v_at[j], c_at[j] = s[i], v[i], cost[i] + comfort[f, j]
            for q in range(n):
                for j in range(targets):
                    p = share[f, j, q]
                    if p >= 0:  # the same ramp so far as target p: its step
                        s_at[j], v_at[j] = s_at[p], v_at[p]
                        t0[j], t1[j], t2[j], t3[j], t4[j] = t0[p], t1[p], t2[p], t3[p], t4[p]
                    else:
                        s_from, v_from = s_at[j], v_at[j]
                        s_to, v_to = _advance(s_from, v_from, seq[f, j, q], dt)
                        s_at[j], v_at[j], tq = s_to, v_to, t + q
                        g = -1
                        if ref_flat:
                            error = v_to - ref_v[0]
                        else:
                            g = knot_index(s_to, ref_s, ref_per)
                            error = v_to - interp_at(s_to, g, ref_s, ref_v, ref_slopes)
                        t0[j] = speed * error * error
                        t1[j] = _region_sum(w_lo, lo_start[tq], last[tq], s_to, res)  # met
                        t2[j] = _region_sum(w_hi, hi_start[tq], last[tq], s_from, res)  # left
                        stand = on_line and v_to < stop_speed and hold < s_to < zone_end
                        t3[j] = rule if stand else 0.0
                        if lim_flat:
                            over = max(v_to - lim_v[0], 0.0)
                        elif v_to <= lim_low - 1e-9:  # below every interpolated limit
                            over = 0.0
                        else:
                            if g < 0 or not shared:  # the reference's knot search is not it
                                g = knot_index(s_to, lim_s, lim_per)
                            over = max(v_to - interp_at(s_to, g, lim_s, lim_v, lim_slopes), 0.0)
                        t4[j] = hard if over > 0 and v_to > v_from else overspeed * over * over
                    c_at[j] = c_at[j] + t0[j] + t1[j] - t2[j] + t3[j] + t4[j]
            for j in range(targets):
                m = i * k + j
                s2[m], v2[m], c2[m] = s_at[j], v_at[j], c_at[j]
                a2[m] = seq[f, j, n - 1] if v_at[j] > 0.0 else 0.0  # a stop resets a
        # merge on the (s, v) grid: a cell keeps its cheapest candidate, ties to the first
        size = merged * k
        s_low, s_high, v_high, c_low = np.inf, -np.inf, -np.inf, np.inf
        for m in range(size):
            s_low, s_high = min(s_low, s2[m]), max(s_high, s2[m])
            v_high, c_low = max(v_high, v2[m]), min(c_low, c2[m])
        nv = int(v_high / dv) + 2  # a cell of its own for standing
        best = np.full((int((s_high - s_low) / ds) + 1) * nv, np.inf)
        winner = np.full(best.size, -1)
        keys = np.empty(size, np.int64)
        for m in range(size):
            keys[m] = int((s2[m] - s_low) / ds) * nv + int(np.ceil(v2[m] / dv))
            if c2[m] < best[keys[m]]:
                best[keys[m]], winner[keys[m]] = c2[m], m
        keep = [m for m in range(size) if winner[keys[m]] == m and c2[m] < c_low + hard / 2]
        keep.append(merged * k if t > 0 else 0)  # the braking state's candidate
        count = len(keep)
        s_prev, v_prev, cls_prev = s, v, cls
        parent = np.empty(count, np.int64)
        s_path, v_path = np.empty((count, n)), np.empty((count, n))
        s, v, cost = np.empty(count), np.empty(count), np.empty(count)
        cls = np.empty(count, np.int64)
        for r in range(count):
            m = keep[r]
            i, j = m // k, m % k
            f = cls_prev[i]
            sj, vj = s_prev[i], v_prev[i]
            for q in range(n):  # the kept path, stepped again: the same floats
                sj, vj = _advance(sj, vj, seq[f, j, q], dt)
                s_path[r, q], v_path[r, q] = sj, vj
            parent[r] = i
            s[r], v[r], cost[r] = s2[m], v2[m], c2[m]
            cls[r] = np.searchsorted(members, a2[m])
        parents.append(parent)
        s_paths.append(s_path)
        v_paths.append(v_path)
        t += n
    return s, v, cost, members[cls], parents, s_paths, v_paths


@njit(cache=True, error_model="numpy")
def _backtrack(parents, s_paths, v_paths, i, v0):
    """(s [T+1], v [T+1]) of the last stage's state ``i``, from its parents."""
    steps = 0
    for path in s_paths:
        steps += path.shape[1]
    s, v = np.zeros(steps + 1), np.full(steps + 1, v0)
    end = steps + 1
    for stage in range(len(parents) - 1, -1, -1):
        n = s_paths[stage].shape[1]
        s[end - n : end] = s_paths[stage][i]
        v[end - n : end] = v_paths[stage][i]
        i = parents[stage][i]
        end -= n
    return s, v
