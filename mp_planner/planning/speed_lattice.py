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

Every ``cfg`` here is the search's :class:`~.speed_search.SearchConfig` (not imported: the
search imports this module).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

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
    member nearest j among those within ``step`` of the last."""
    members = np.asarray(acc)
    out = np.empty((members.size, length))
    cur = np.full(members.size, float(start))
    for n in range(length):
        far = np.abs(members[None, :] - cur[:, None]) > step  # [K targets, K members]
        cur = members[np.argmin(np.where(far, np.inf, np.abs(members - members[:, None])), 1)]
        out[:, n] = cur
    return out


@lru_cache(maxsize=64)
def _member_ramps(acc: tuple[float, ...], step: float, length: int) -> np.ndarray:
    return np.stack(
        [acceleration_ramps(acc, a, step, length) for a in acc]
    )  # [K from, K to, length]


@lru_cache(maxsize=64)
def _member_comfort(acc: tuple[float, ...], step: float, length: int, dt: float, cfg):
    """(ramps [K from, K to, length], their comfort cost [K, K]) from each member."""
    ramps = _member_ramps(acc, step, length)
    return ramps, _comfort(ramps, np.asarray(acc), dt, cfg)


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


def _lookup(table: np.ndarray, start: np.ndarray, s: np.ndarray, res: float, last: np.ndarray):
    """Σ weight of a :func:`_tables` table at arc lengths ``s`` [..., n] of the steps whose
    blocks begin at ``start`` [n] (``last`` [n]: each block's last bin)."""
    return table[np.minimum((s / res).astype(np.int64), last) + start] - table[start - 1]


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

    The braking profile is one more state, the last, outside the merge: each stage it takes
    the hardest deceleration as its target (its other candidates are not kept), so the merge
    cannot lose it and the states it merges are those of the search without it."""
    acc = tuple(float(a) for a in cfg.accelerations)
    members, steps = np.asarray(acc), lo.shape[1]
    k = len(acc)
    jerk_step = cfg.max_jerk * dt + 1e-9
    res = cfg.check_resolution
    time = dt * np.arange(1, steps + 1)
    sizes = ((v0 * time + 0.5 * acc[-1] * time**2) / res).astype(np.int64) + 2  # reachable
    w_lo, lo_start = _tables(lo, weight, res, sizes, 0)  # overlap: lo ≤ the top of s'’s bin
    w_hi, hi_start = _tables(hi, weight, res, sizes, 1)  # cleared: hi < the bottom of s’s bin
    zone_end = zones[1].max() if zones[1].size else -np.inf
    rest = acc.index(0.0)
    brake = 0.5 / -acc[0]  # s = v² · brake at the hardest deceleration
    a0 = start_acceleration(v0, a0, acc)
    # past the line, the nearest stop is the quickest one from here: no creeping further in
    hold = None if line is None else max(line, float(stop_distance(v0, a0, acc, jerk_step, dt)))
    big = np.iinfo(np.int64).max
    best, first = np.full(1 << 12, np.inf), np.full(1 << 12, big)
    s, v, cost = np.zeros(1), np.array([v0]), np.zeros(1)
    a_now = np.array([a0])  # the acceleration each state ends on
    history, t = [], 0
    while t < steps:
        n = min(cfg.stage_steps, steps - t)
        if t == 0:
            seq = acceleration_ramps(acc, a0, jerk_step, n)[None]  # [1, K, n]
            c = cost[:, None] + _comfort(seq, a_now, dt, cfg)
        else:
            ramps, comfort = _member_comfort(acc, jerk_step, n, dt, cfg)
            cls = np.searchsorted(members, a_now)
            seq, c = ramps[cls], cost[:, None] + comfort[cls]
        # the stage's states [N, K, n] first, then its costs in one pass a term; each term is
        # added step by step in the order of a step-by-step loop (the same floats)
        shape = (*c.shape, n)
        s_from, v_from = np.empty(shape), np.empty(shape)
        s_path, v_path = np.empty(shape), np.empty(shape)
        sj, vj = s[:, None], v[:, None]  # [N, 1], broadcast to [N, K] by the first step
        for j in range(n):
            s_from[..., j], v_from[..., j] = sj, vj
            vj = np.maximum(vj + seq[:, :, j] * dt, 0.0)
            sj = s_from[..., j] + (v_from[..., j] + vj) * (0.5 * dt)
            s_path[..., j], v_path[..., j] = sj, vj
        dv = v_path - (vref if isinstance(vref, float) else vref(s_path))
        terms = [cfg.speed * dv * dv]
        at_lo, at_hi, last = lo_start[t : t + n], hi_start[t : t + n], sizes[t : t + n] - 1
        terms.append(_lookup(w_lo, at_lo, s_path, res, last))  # regions met by s'
        terms.append(_lookup(w_hi, at_hi, s_from, res, last))  # regions cleared behind s
        if line is not None:  # stop at the line (or, past it, at once) or clear the zones
            stand = (v_path < cfg.stop_speed) & (s_path > hold) & (s_path < zone_end)
            terms.append(RULE * stand)
        if vmax is not None:
            over = np.maximum(v_path - (vmax if isinstance(vmax, float) else vmax(s_path)), 0.0)
            terms.append(
                np.where((over > 0) & (v_path > v_from), HARD, cfg.overspeed * over * over)
            )
        for j in range(n):
            c += terms[0][..., j]
            c += terms[1][..., j]
            c -= terms[2][..., j]
            for term in terms[3:]:
                c += term[..., j]
        merged = c.shape[0] - (t > 0)  # the states but the braking one (the root is both)
        braking = merged * k if t > 0 else 0  # its candidate that brakes hardest
        ends = np.where(v_path[..., -1] > 0.0, seq[:, :, -1], acc[rest])  # a stop resets a
        s2, v2, c = s_path[:merged, :, -1], v_path[:merged, :, -1], c.ravel()
        s_low = s2.min()
        nv = int(v2.max() / cfg.dv) + 2  # a cell of its own for standing
        speed_cell = np.ceil(v2 / cfg.dv).astype(np.int64)
        key = (((s2 - s_low) / cfg.ds).astype(np.int64) * nv + speed_cell).ravel()
        need = (int((s2.max() - s_low) / cfg.ds) + 1) * nv
        if need > best.size:
            best, first = np.full(need, np.inf), np.full(need, big)
        c_merged = c[: key.size]
        np.minimum.at(best, key, c_merged)
        win = np.flatnonzero((c_merged == best[key]) & (c_merged < c_merged.min() + HARD / 2))
        kw = key[win]
        np.minimum.at(first, kw, win)
        keep = np.append(win[first[kw] == win], braking)
        best[key], first[kw] = np.inf, big
        cost, a_now = c[keep], ends.ravel()[keep]
        s_path, v_path = s_path.reshape(-1, n)[keep], v_path.reshape(-1, n)[keep]
        s, v = s_path[:, -1], v_path[:, -1]
        history.append((keep // k, s_path, v_path))
        t += n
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
    return tuple(_backtrack(history, i, v0, cost[i]) for i in (np.argmin(cost[:-1]), -1))


def _backtrack(history: list, i: int, v0: float, total: float):
    """(s [T+1], v [T+1], cost) of the last stage's state ``i``, from its parents."""
    out_s, out_v, i = [], [], int(i)
    for parent, s_path, v_path in reversed(history):
        out_s.append(s_path[i])
        out_v.append(v_path[i])
        i = parent[i]
    s, v = np.concatenate([[0.0], *out_s[::-1]]), np.concatenate([[v0], *out_v[::-1]])
    return s, v, float(total)
