"""Terminal geometry of the constructive planner: open approach sectors, the
approach slots and which UAV takes which.

Near the target the team converges.  A pair is exempt from d_safe only while
a UAV of it is inside the terminal zone (radius ``R_t``) on its final leg, so
every UAV's final leg is a straight radial from its *gate* (its last free
waypoint, ``R_g > R_t`` from the target) into the target.  Two UAVs on
radials ``Δθ`` apart, both at least ``R_t`` out, are at least the chord
``2 R_t sin(Δθ / 2)`` apart whatever their timing, so the slots need
``Δθ >= 2 asin(d_safe / (2 R_t))`` (``2π/N`` for the default radius).

The open sectors are the azimuths whose radial, from the target out past the
gate, is free for the UAV (its grown-obstacle mask).  Slot sets are N
azimuths in the open sectors with every cyclic gap at least the minimum
(uniform where a rotation of the uniform set fits, else packed); the UAVs
are assigned to slots by :func:`.assignment.min_cost_assignment` (the optimum of scipy's ``linear_sum_assignment``) on
their obstacle-free route lengths to the gates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .cost import CoordinationProblem

__all__ = ["N_AZIMUTH", "SlotSet", "min_gap_rad", "open_azimuths", "slot_sets", "sectors_text",
           "terminal_limits"]

N_AZIMUTH = 1440  # azimuth resolution of the open-sector search (0.25 degree)
_EPS = 1e-9


def min_gap_rad(d_safe_m: float, terminal_radius_m: float) -> float:
    """Smallest angle between two final approaches whose chord at the
    terminal radius is ``d_safe_m`` (π when even opposite ones are closer)."""
    if terminal_radius_m <= 0:
        return math.pi
    return 2.0 * math.asin(min(1.0, d_safe_m / (2.0 * terminal_radius_m)))


def ray_free(mask: np.ndarray, problem: CoordinationProblem, az: np.ndarray, r0: float, r1: float) -> np.ndarray:
    """Whether the radial segments ``r0..r1`` from the target at azimuths
    ``az (m,)`` are free on ``mask (ny, nx)``: ``(m,)`` bool, sampled every
    half cell like the cost's f2."""
    t, tgt = problem.terrain, problem.target
    n_s = max(2, int(math.ceil((r1 - r0) / problem.sample_spacing_m)) + 1)
    r = np.linspace(r0, r1, n_s)
    e = tgt[0] + np.cos(az)[:, None] * r[None, :]
    n = tgt[1] + np.sin(az)[:, None] * r[None, :]
    ny, nx = mask.shape
    c = np.floor((e - t.east0_m) / t.cell_m).astype(np.int64)
    rr = np.floor((n - t.north0_m) / t.cell_m).astype(np.int64)
    inside = (c >= 0) & (rr >= 0) & (c < nx) & (rr < ny)
    hit = ~inside | (mask[np.clip(rr, 0, ny - 1), np.clip(c, 0, nx - 1)] != 0)
    return ~hit.any(axis=1)


def open_azimuths(problem: CoordinationProblem, gate_radius_m: float, reach_m: float) -> np.ndarray:
    """``(n_uav, N_AZIMUTH)`` bool: azimuth ``2π i / N_AZIMUTH`` is open for
    UAV ``j`` when the radial from the target out to ``gate_radius_m +
    reach_m`` is free on its mask (the final leg and room to reach the gate)."""
    az = 2.0 * math.pi * np.arange(N_AZIMUTH) / N_AZIMUTH
    out = np.zeros((problem.n_uav, N_AZIMUTH), dtype=bool)
    done: dict[int, np.ndarray] = {}
    for j in range(problem.n_uav):
        key = next(i for i in range(j + 1) if np.array_equal(problem.route_masks[i], problem.route_masks[j]))
        if key not in done:
            done[key] = ray_free(problem.route_masks[j], problem, az, 0.0, gate_radius_m + reach_m)
        out[j] = done[key]
    return out


@dataclass(frozen=True)
class SlotSet:
    """N approach azimuths (radians CCW from east, ascending) and their smallest cyclic gap."""

    az_rad: np.ndarray  # (n,)
    min_gap_rad: float


def _open_at(free: np.ndarray, az: np.ndarray) -> bool:
    """Whether azimuths ``az`` are open: both bins beside each one are."""
    x = (az % (2 * math.pi)) * N_AZIMUTH / (2 * math.pi)
    lo = np.floor(x).astype(int) % N_AZIMUTH
    return bool(free[lo].all() and free[(lo + 1) % N_AZIMUTH].all())


def _uniform_sets(free: np.ndarray, n: int) -> list[SlotSet]:
    """Every rotation (one bin apart) of the uniform set ``φ + 2π i / n`` that is open."""
    out = []
    for i0 in range(int(math.ceil(N_AZIMUTH / n))):
        az = 2 * math.pi * i0 / N_AZIMUTH + 2 * math.pi * np.arange(n) / n
        if _open_at(free, az):
            out.append(SlotSet(np.sort(az % (2 * math.pi)), 2 * math.pi / n))
    return out


def _packed_sets(free: np.ndarray, n: int, gap: float) -> list[SlotSet]:
    """Greedy packings: from each open azimuth, each next slot at the first
    open azimuth ``gap`` further on; kept when the wrap-around gap holds too.
    The slack is then shared out so the gaps are as even as the sectors allow."""
    g_bins = int(math.ceil(gap * N_AZIMUTH / (2 * math.pi) - _EPS))
    nxt = np.full(2 * N_AZIMUTH + 1, -1)
    f2 = np.concatenate([free, free])
    for i in range(2 * N_AZIMUTH - 1, -1, -1):  # next open bin at or after i
        nxt[i] = i if f2[i] else nxt[i + 1]
    seen, out = set(), []
    for s in np.flatnonzero(free):
        idx = [int(s)]
        for _ in range(n - 1):
            k = idx[-1] + g_bins
            if k >= 2 * N_AZIMUTH or nxt[k] < 0:
                break
            idx.append(int(nxt[k]))
        if len(idx) < n or idx[0] + N_AZIMUTH - idx[-1] < g_bins:
            continue
        key = tuple(sorted(i % N_AZIMUTH for i in idx))
        if key in seen:
            continue
        seen.add(key)
        out.append(SlotSet(2 * math.pi * np.array(_spread(key, free, g_bins)) / N_AZIMUTH, gap))
    return out


def _spread(idx: tuple[int, ...], free: np.ndarray, g_bins: int) -> list[int]:
    """Move each slot of a packing towards the middle of its neighbours while
    it stays open and every gap keeps ``g_bins`` (a few sweeps)."""
    s = list(idx)
    n = len(s)
    for _ in range(4):
        for i in range(n):
            prev = s[i - 1] - (N_AZIMUTH if i == 0 else 0)
            nxt = s[(i + 1) % n] + (N_AZIMUTH if i == n - 1 else 0)
            want = (prev + nxt) // 2
            step = 1 if want > s[i] else -1
            k = s[i]
            while k != want:
                k2 = k + step
                if not free[k2 % N_AZIMUTH] or k2 - prev < g_bins or nxt - k2 < g_bins:
                    break
                k = k2
            s[i] = k % N_AZIMUTH
        s.sort()
    return sorted(s)


def slot_sets(free: np.ndarray, n: int, gap: float, limit: int = 48) -> list[SlotSet]:
    """Candidate slot sets in the open azimuths ``free (N_AZIMUTH,)``: the
    uniform rotations if any is open, else packings; at most ``limit``,
    evenly picked."""
    if n * gap > 2 * math.pi + 1e-9 or not free.any():
        return []
    sets = _uniform_sets(free, n)
    if not sets and n * gap < 2 * math.pi - 1e-6:  # slack: uneven gaps, each at least the minimum
        sets = _packed_sets(free, n, gap)
    if len(sets) > limit:
        sets = [sets[i] for i in np.linspace(0, len(sets) - 1, limit).round().astype(int)]
    return sets


def sectors_text(free: np.ndarray) -> str:
    """The open azimuths as sectors, e.g. ``"10–80°, 200–215°"`` (degrees CCW from east)."""
    if free.all():
        return "all around"
    if not free.any():
        return "none"
    d = 360.0 / N_AZIMUTH
    start = int(np.argmin(free))  # begin at a closed bin so no sector wraps
    rolled = np.roll(free, -start)
    out, i = [], 0
    while i < N_AZIMUTH:
        if rolled[i]:
            k = i
            while k + 1 < N_AZIMUTH and rolled[k + 1]:
                k += 1
            a, b = ((start + i) * d) % 360.0, ((start + k) * d) % 360.0
            out.append(f"{a:.0f}–{b:.0f}°")
            i = k + 1
        else:
            i += 1
    return ", ".join(out)


def terminal_limits(problem: CoordinationProblem, gate_factor: float, reach_m: float,
                    explicit_radius: bool) -> tuple[int, float | None]:
    """What would fit where the team does not: the largest team at this
    d_safe, and the largest d_safe for this team (None if none), each with
    its own default terminal radius (or the scenario's, ``explicit_radius``)."""
    from ..scenario import default_terminal_radius_m

    n, d = problem.n_uav, problem.d_safe_m

    def fits(n_: int, d_: float) -> bool:
        r_t = problem.approach_radius_m if explicit_radius else default_terminal_radius_m(d_, n_)
        free = open_azimuths(problem, gate_factor * r_t, reach_m).all(axis=0)
        return bool(slot_sets(free, n_, min_gap_rad(d_, r_t), limit=1))

    team = max((k for k in range(2, n) if fits(k, d)), default=1)
    lo, hi = 0.0, d
    if not fits(n, lo + 1.0):
        return team, None
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(n, mid) else (lo, mid)
    return team, lo
