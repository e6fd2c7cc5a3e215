"""Separation in continuous time, for the constructive planner.

Each UAV's flight (the ramp law of the plan, and each leg at its mean speed
as the missions fly it) is sampled every ``step_s``; between two samples a
pair's distance changes by at most ``(g_a + g_b) step_s / 2`` (``g``: the
UAVs' top ground speeds), so a sampled distance less that bound is a lower
bound of the distance over the whole interval: a pair that passes here keeps
its requirement at every instant, not only at the cost's time steps.

Requirements: while both UAVs of a pair are on their radial final legs (past
their gates), ``d_safe`` (the terminal geometry guarantees it, so the samples
are only checked as they are); otherwise ``d_safe + separation_margin_m``.
A pair is exempt while one of it is inside the terminal zone on its final
leg, and a UAV leaves the check when it arrives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cost import CoordinationProblem, Paths

__all__ = ["Conflict", "Tracks", "pair_conflicts"]


@dataclass(frozen=True)
class Conflict:
    """The worst moment of one pair that breaks its requirement."""

    a: int
    b: int
    distance_m: float  # lower bound of the distance there
    required_m: float
    t_s: float
    where_m: tuple[float, float]
    law: str  # "ramp" (the plan) or "missions" (each leg at its mean speed)

    @property
    def deficit_m(self) -> float:
        return self.required_m - self.distance_m


class Tracks:
    """Sampled positions of every UAV under both speed laws."""

    def __init__(self, problem: CoordinationProblem, paths: Paths, step_s: float = 0.25):
        self.p, self.step_s = problem, step_s
        t_end = float(paths.arrival_s.max())
        self.t = np.arange(0.0, t_end + step_s, step_s)
        wind = 0.0 if problem.wind is None else float(np.hypot(problem.wind_e_m_s, problem.wind_n_m_s))
        self.g_max = np.maximum(problem.vmax, np.maximum(problem.v0, problem.vf)) + wind
        self.laws = {}
        flights = paths.flights()
        for law, fl in (("ramp", flights), ("missions", [f.mean_speeds() for f in flights])):
            self.laws[law] = [self._sample(f) for f in fl]

    def _sample(self, f) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        s = f.sample(self.t, arriving=True)
        pos = np.stack([s["east_m"], s["north_m"]], axis=1)
        flying = self.t < f.arrival_s
        final = self.t >= f.t_s[-2]
        zone = np.hypot(pos[:, 0] - self.p.target[0], pos[:, 1] - self.p.target[1]) < self.p.terminal_radius_m
        return pos, flying, final, final & zone

    def replace(self, j: int, paths: Paths) -> "Tracks":
        """A copy with UAV ``j``'s tracks taken from ``paths`` (its times must fit the same grid)."""
        out = object.__new__(Tracks)
        out.p, out.step_s, out.t, out.g_max = self.p, self.step_s, self.t, self.g_max
        f = paths.flights()[j]
        out.laws = {}
        for law, ff in (("ramp", f), ("missions", f.mean_speeds())):
            tr = list(self.laws[law])
            tr[j] = self._sample(ff)
            out.laws[law] = tr
        return out


def pair_conflicts(tracks: Tracks, margin_m: float, only: int | None = None, final_margin: bool = False) -> list[Conflict]:
    """Every pair (or every pair with UAV ``only``) that breaks its requirement,
    worst first; ``final_margin``: ask the margin of two UAVs on their final
    legs too (a wish: the slots guarantee only d_safe there, and only staggered
    crossings of the terminal radius give more)."""
    p = tracks.p
    n = p.n_uav
    out = []
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n) if only is None or only in (a, b)]
    for law, tr in tracks.laws.items():
        for a, b in pairs:
            c = _pair(tracks, tr, a, b, p.d_safe_m, margin_m, law, final_margin)
            if c is not None:
                out.append(c)
    best: dict[tuple[int, int], Conflict] = {}
    for c in out:
        if (c.a, c.b) not in best or c.deficit_m > best[(c.a, c.b)].deficit_m:
            best[(c.a, c.b)] = c
    return sorted(best.values(), key=lambda c: -c.deficit_m)


def _pair(tracks: Tracks, tr, a: int, b: int, d_safe: float, margin: float, law: str,
          final_margin: bool = False) -> Conflict | None:
    pa, fa, ca, xa = tr[a]
    pb, fb, cb, xb = tr[b]
    live = fa & fb & ~xa & ~xb
    if not live.any():
        return None
    d = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1])
    both_final = ca & cb
    slack = 0.5 * (tracks.g_max[a] + tracks.g_max[b]) * tracks.step_s
    bound = np.where(both_final, d, d - slack)
    # Two starts closer than d_safe + margin cannot be given the margin: theirs is what they
    # start with above d_safe (a team launched that close converges, it does not part).
    margin = min(margin, max(float(d[0]) - d_safe - 2.0 * slack, 0.0))
    need = np.where(both_final, d_safe + margin if final_margin else d_safe - 1e-6, d_safe + margin)
    deficit = np.where(live, need - bound, -np.inf)
    i = int(np.argmax(deficit))
    if deficit[i] <= 0:
        return None
    mid = 0.5 * (pa[i] + pb[i])
    return Conflict(a, b, float(bound[i]), float(need[i]), float(tracks.t[i]), (float(mid[0]), float(mid[1])), law)


def min_separation_m(tracks: Tracks) -> tuple[float, float]:
    """Smallest sampled distance of a pair (both laws): ``(on routes, both on final legs)``."""
    route, final = np.inf, np.inf
    n = tracks.p.n_uav
    for tr in tracks.laws.values():
        for a in range(n):
            for b in range(a + 1, n):
                pa, fa, ca, xa = tr[a]
                pb, fb, cb, xb = tr[b]
                live = fa & fb & ~xa & ~xb
                if not live.any():
                    continue
                d = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1])
                ff = live & ca & cb
                rr = live & ~(ca & cb)
                if rr.any():
                    route = min(route, float(d[rr].min()))
                if ff.any():
                    final = min(final, float(d[ff].min()))
    return route, final


def pair_lower_bound_m(tracks: Tracks, a: int, b: int, law: str = "ramp") -> float:
    """A lower bound of the distance of UAVs ``a`` and ``b`` over every instant both fly
    outside the exemption (inf: never): the smallest sample less the step's slack."""
    pa, fa, ca, xa = tracks.laws[law][a]
    pb, fb, cb, xb = tracks.laws[law][b]
    live = fa & fb & ~xa & ~xb
    if not live.any():
        return float("inf")
    d = np.hypot(pa[:, 0] - pb[:, 0], pa[:, 1] - pb[:, 1])[live]
    return float(d.min() - 0.5 * (tracks.g_max[a] + tracks.g_max[b]) * tracks.step_s)
