"""Time-stepped flight simulation of a plan and the timeline it records.

All UAVs launch together at ``t = 0`` and fly their waypoints with the speed
varying linearly in time along each leg; each stops at the target.  The
timeline is columnar (field → ndarray, like pyulog), one row per UAV per time
step ``t = k * dt`` while it flies, plus one row at its exact arrival time.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from .cost import Paths


@dataclass(frozen=True, eq=False)
class Timeline:
    """Recorded or simulated positions; every array has shape ``(n_rows,)``.

    ``uav`` is the index into ``names``; ``leg`` is the leg being flown
    (``n_leg`` at the arrival row).  Rows are sorted by time, then UAV.
    """

    names: tuple[str, ...]
    t_s: np.ndarray
    uav: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    speed_m_s: np.ndarray
    leg: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)

    def of(self, j: int) -> dict[str, np.ndarray]:
        """The rows of UAV ``j`` as a dict of arrays."""
        sel = self.uav == j
        return {k: getattr(self, k)[sel] for k in ("t_s", "east_m", "north_m", "speed_m_s", "leg")}


def simulate(paths: Paths, dt_s: float, names: tuple[str, ...], *, mission_speeds: bool = False) -> Timeline:
    """Fly ``paths`` with time step ``dt_s``; see the module docstring.

    ``mission_speeds``: fly each leg at one constant speed, its mean (leg
    length / leg duration), as a vehicle does that holds the mission's
    DO_CHANGE_SPEED values; it reaches every waypoint at the same time, but
    lies up to ``|v_b - v_a| T / 8`` along the leg from the planned ramp.
    """
    wp, v, t_wp = paths.waypoints_m, paths.speeds_m_s, paths.t_s
    n_uav, n_wp = v.shape
    n_leg = n_wp - 1
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("t_s", "uav", "east_m", "north_m", "speed_m_s", "leg")}
    for j in range(n_uav):
        arrival = t_wp[j, -1]
        n_steps = int(np.floor(arrival / dt_s))
        t = np.arange(n_steps + 1) * dt_s
        t = t[t < arrival]
        leg = np.clip(np.searchsorted(t_wp[j], t, side="right") - 1, 0, n_leg - 1)
        tau = t - t_wp[j, leg]
        dur = paths.leg_duration_s[j, leg]
        va, vb = v[j, leg], v[j, leg + 1]
        if mission_speeds:
            va = vb = np.where(dur > 0, paths.leg_length_m[j, leg] / np.where(dur > 0, dur, 1.0), va)
        acc = np.where(dur > 0, (vb - va) / np.where(dur > 0, dur, 1.0), 0.0)
        s = va * tau + 0.5 * acc * tau * tau
        length = paths.leg_length_m[j, leg]
        frac = np.where(length > 0, s / np.where(length > 0, length, 1.0), 0.0)
        e = wp[j, leg, 0] + frac * (wp[j, leg + 1, 0] - wp[j, leg, 0])
        n = wp[j, leg, 1] + frac * (wp[j, leg + 1, 1] - wp[j, leg, 1])
        cols["t_s"] += [t, [arrival]]
        cols["uav"] += [np.full(t.size + 1, j)]
        cols["east_m"] += [e, [wp[j, -1, 0]]]
        cols["north_m"] += [n, [wp[j, -1, 1]]]
        cols["speed_m_s"] += [va + acc * tau, [v[j, -1]]]
        cols["leg"] += [leg, [n_leg]]
    arrs = {k: np.concatenate([np.asarray(a) for a in c]) for k, c in cols.items()}
    order = np.lexsort((arrs["uav"], arrs["t_s"]))
    return Timeline(
        names=tuple(names),
        t_s=arrs["t_s"][order].astype(float),
        uav=arrs["uav"][order].astype(np.int64),
        east_m=arrs["east_m"][order].astype(float),
        north_m=arrs["north_m"][order].astype(float),
        speed_m_s=arrs["speed_m_s"][order].astype(float),
        leg=arrs["leg"][order].astype(np.int64),
    )


@dataclass(frozen=True, eq=False)
class PairSeparation:
    """Distance of one pair of UAVs at the times both fly, shape ``(n,)`` each."""

    a: int
    b: int
    t_s: np.ndarray
    distance_m: np.ndarray
    exempt: np.ndarray  # at least one of the two inside the terminal zone


def pair_separations(tl: Timeline, target_m: np.ndarray, terminal_radius_m: float) -> list[PairSeparation]:
    """Separation of every pair at the time steps where both are flying.

    Arrival rows are left out: a UAV that has arrived leaves the check.
    """
    flying = tl.leg < tl.leg.max() if len(tl) else np.zeros(0, bool)
    out = []
    per = {}
    for j in range(len(tl.names)):
        sel = (tl.uav == j) & flying
        per[j] = (tl.t_s[sel], tl.east_m[sel], tl.north_m[sel])
    for a, b in combinations(range(len(tl.names)), 2):
        ta, ea, na = per[a]
        tb, eb, nb = per[b]
        t, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        d = np.hypot(ea[ia] - eb[ib], na[ia] - nb[ib])
        ra = np.hypot(ea[ia] - target_m[0], na[ia] - target_m[1])
        rb = np.hypot(eb[ib] - target_m[0], nb[ib] - target_m[1])
        out.append(PairSeparation(a, b, t, d, (ra < terminal_radius_m) | (rb < terminal_radius_m)))
    return out


def min_separation_m(tl: Timeline, target_m: np.ndarray, terminal_radius_m: float) -> float:
    """Smallest distance between two flying UAVs outside the terminal zone
    (``inf`` for a single UAV)."""
    best = np.inf
    for p in pair_separations(tl, target_m, terminal_radius_m):
        d = p.distance_m[~p.exempt]
        if d.size:
            best = min(best, float(d.min()))
    return best
