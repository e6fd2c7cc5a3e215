"""The exact terrain check of a plan's legs, beside the planner's grid.

The terrain is judged on a fine grid of sub-cells (:meth:`.Terrain.fine_solid`), each
solid when the highest terrain within it reaches the UAV's floor.  The planner
searches on the coarse grid of cells (:meth:`TerrainClearance.search_mask`): a cell
is closed when its centre is within ``margin_m`` plus half a cell's diagonal and an
eighth of a cell of a solid sub-cell, so a leg whose samples (a quarter cell apart)
lie in open cells keeps ``margin_m``.  That grid is what the DE's f2 and the route
search see.  This module also checks legs exactly: the distance from their points
to the nearest solid sub-cell taken as the square it is, and to the map's edge,
against ``margin_m``.  A leg passes when every point of
it keeps ``margin_m`` (samples a quarter cell apart, refined where the
distance between two of them could dip below it).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from ..terrain import Terrain

__all__ = ["LegClearance", "TerrainClearance", "carve_points", "path_violations", "problem_clearances"]


@dataclass(frozen=True)
class LegClearance:
    """The closest point of one leg to the terrain, when it is closer than ``margin_m`` allows."""

    uav: int
    leg: int  # 0-based: waypoint ``leg`` -> ``leg + 1``
    east_m: float
    north_m: float
    distance_m: float  # to the nearest solid cell's square or the map's edge (0: inside one)
    required_m: float


class TerrainClearance:
    """Exact clearance of points from the solid sub-cells of one altitude (:meth:`.Terrain.fine_solid`).

    Parameters
    ----------
    terrain : Terrain
    alt_m, clearance_m : float
        The UAV's altitude and vertical clearance: solid is terrain >= ``alt_m - clearance_m``.
    margin_m : float
        The horizontal clearance required (the scenario's ``flight.margin_m``).
    """

    def __init__(self, terrain: Terrain, alt_m: float, clearance_m: float, margin_m: float):
        from scipy import ndimage

        self.t = terrain
        self.margin_m = float(margin_m)
        self.spacing_m = terrain.cell_m / 4.0  # of the legs' samples
        # The distance is needed exactly only below this (a sample farther keeps its interval clear).
        self.required_m = self.margin_m + self.spacing_m
        self.solid, self.f = terrain.fine_solid(alt_m, clearance_m)
        f = self.f
        # Distance from each sub-cell's centre to the nearest solid sub-cell's centre (inf: none).
        self.centre_dist = (ndimage.distance_transform_edt(~self.solid, sampling=f) if self.solid.any()
                            else np.full(self.solid.shape, np.inf))
        # Sub-cells farther than this from every solid centre are clear by the requirement wherever
        # a point lies in them (a sub-cell diagonal covers both squares' half diagonals).
        self._near = self.centre_dist <= self.required_m + math.sqrt(2.0) * f
        # At most the grid itself (a margin of many grids on a tiny map needs no more).
        w = int(min(math.ceil(self.required_m / f) + 1, max(self.solid.shape)))
        d = np.arange(-w, w + 1)
        dr, dc = np.meshgrid(d, d, indexing="ij")
        # Offsets whose square can come within the requirement of a point in the centre sub-cell.
        gap = np.maximum(np.abs(dr) - 1, 0) ** 2 + np.maximum(np.abs(dc) - 1, 0) ** 2
        keep = gap * f * f <= self.required_m ** 2
        self._offsets = np.stack([dr[keep], dc[keep]], axis=1)

    def search_mask(self, slack_m: float) -> np.ndarray:
        key = round(float(slack_m), 9)
        memo = self.__dict__.setdefault("_masks", {})
        if key not in memo:
            memo[key] = self._search_mask(slack_m)
            memo[key].setflags(write=False)
        return memo[key]

    def _search_mask(self, slack_m: float) -> np.ndarray:
        """``(ny, nx)`` bool, the planner's grid: cells whose centre is closer than ``margin_m +
        slack_m`` to a solid sub-cell's square (a lower bound from the sub-cells' centres), or
        that are :attr:`.Terrain.blocked`."""
        d = self.t.fine_div
        c = d // 2
        lower = self.centre_dist[c::d, c::d] - 0.5 * math.sqrt(2.0) * self.f
        return (lower < self.margin_m + slack_m) | self.t.blocked

    def _cell_index(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = self.t
        col = np.floor((pts[:, 0] - t.east0_m) / self.f).astype(np.int64)
        row = np.floor((pts[:, 1] - t.north0_m) / self.f).astype(np.int64)
        return row, col

    def distance_m(self, pts: np.ndarray) -> np.ndarray:
        """``pts (m, 2)`` ENU → ``(m,)`` distance to the nearest solid square or the map's edge;
        ``inf`` where that is beyond the requirement (the exact value is not needed there)."""
        t = self.t
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        w, s, e, n = t.extent_m
        edge = np.minimum(np.minimum(pts[:, 0] - w, e - pts[:, 0]), np.minimum(pts[:, 1] - s, n - pts[:, 1]))
        out = np.where(edge < self.required_m, np.maximum(edge, 0.0), np.inf)
        inside = edge > 0
        ny, nx = self.solid.shape
        r, c = self._cell_index(pts)
        r = np.clip(r, 0, ny - 1)
        c = np.clip(c, 0, nx - 1)
        idx = np.flatnonzero(inside & self._near[r, c])
        if idx.size == 0:
            return out
        px, py = pts[idx, 0], pts[idx, 1]
        best = np.full(idx.size, np.inf)
        f = self.f
        for dr, dc in self._offsets:
            rr, cc = r[idx] + dr, c[idx] + dc
            ok = (rr >= 0) & (rr < ny) & (cc >= 0) & (cc < nx)
            hit = ok & self.solid[np.clip(rr, 0, ny - 1), np.clip(cc, 0, nx - 1)]
            if not hit.any():
                continue
            x0 = t.east0_m + cc * f
            y0 = t.north0_m + rr * f
            ddx = np.maximum(np.maximum(x0 - px, px - (x0 + f)), 0.0)
            ddy = np.maximum(np.maximum(y0 - py, py - (y0 + f)), 0.0)
            best = np.where(hit, np.minimum(best, np.hypot(ddx, ddy)), best)
        out[idx] = np.minimum(out[idx], np.where(best < self.required_m, best, np.inf))
        return out

    def nearest_m(self, point: np.ndarray, reach_m: float) -> float:
        """Distance from one point to the nearest solid square or the map's edge, looked for
        within ``reach_m`` (``inf`` beyond)."""
        t = self.t
        px, py = float(point[0]), float(point[1])
        w, s, e, n = t.extent_m
        best = max(min(px - w, e - px, py - s, n - py), 0.0)
        f = self.f
        r0, c0 = (int(v[0]) for v in self._cell_index(np.array([[px, py]])))
        ny, nx = self.solid.shape
        k = int(min(math.ceil(reach_m / f) + 1, max(ny, nx)))
        ra, rb, ca, cb = max(r0 - k, 0), min(r0 + k + 1, ny), max(c0 - k, 0), min(c0 + k + 1, nx)
        rr, cc = np.nonzero(self.solid[ra:rb, ca:cb])
        if rr.size:
            x0 = t.east0_m + (cc + ca) * f
            y0 = t.north0_m + (rr + ra) * f
            ddx = np.maximum(np.maximum(x0 - px, px - (x0 + f)), 0.0)
            ddy = np.maximum(np.maximum(y0 - py, py - (y0 + f)), 0.0)
            best = min(best, float(np.hypot(ddx, ddy).min()))
        return best if best <= reach_m else math.inf

    def leg_samples(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Points of the leg ``a``–``b`` a quarter cell apart or less, both ends: ``(m, 2)``."""
        m = max(1, int(math.ceil(math.hypot(*(np.asarray(b) - np.asarray(a))) / self.spacing_m)))
        return a + (np.arange(m + 1)[:, None] / m) * (np.asarray(b) - np.asarray(a))

    def worst_on_leg(self, a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray] | None:
        """``(distance, point)`` of the leg's closest point when it comes within ``margin_m``, else None.

        Samples a quarter cell apart; between two samples ``h`` apart the distance (1-Lipschitz)
        is at least the mean of theirs less ``h / 2``, and an interval where that bound falls
        below ``margin_m`` is sampled eight times as densely, down to centimetres."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        pts = self.leg_samples(a, b)
        h = float(np.hypot(*(b - a))) / max(len(pts) - 1, 1)
        for _ in range(6):
            d = self.distance_m(pts)
            i = int(np.argmin(d))
            if d[i] < self.margin_m:
                return float(d[i]), pts[i]
            loose = np.flatnonzero(0.5 * (d[:-1] + d[1:] - h) < self.margin_m)
            if loose.size == 0 or h < 0.01:
                return None
            f = np.arange(9)[:, None, None] / 8.0  # each loose interval in eight
            pts = (pts[loose][None] + f * (pts[loose + 1] - pts[loose])[None]).reshape(-1, 2)
            h /= 8.0
        return None

    def leg_clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        return self.worst_on_leg(a, b) is None


def problem_clearances(problem) -> list[TerrainClearance]:
    """One :class:`TerrainClearance` per UAV of a :class:`.CoordinationProblem` (shared by altitude)."""
    cache = getattr(problem, "_clearances", None)
    if cache is None:
        cache = altitude_clearances(problem.terrain, problem.scenario)
        problem._clearances = cache
    return cache


#: Terrain → {(alt_m, vertical clearance, margin): TerrainClearance}: the planner builds a problem
#: several times over one terrain (a check, each count of free waypoints); the distance
#: transforms are made once.
_BY_TERRAIN: "weakref.WeakKeyDictionary[Terrain, dict]" = weakref.WeakKeyDictionary()


def altitude_clearances(terrain: Terrain, scenario) -> list[TerrainClearance]:
    """One :class:`TerrainClearance` per UAV of a resolved scenario, shared by altitude."""
    fl = scenario.doc.flight
    by_alt = _BY_TERRAIN.setdefault(terrain, {})
    out = []
    for alt in scenario.alt_m:
        key = (float(alt), float(fl.vertical_clearance_m), float(fl.margin_m))
        if key not in by_alt:
            by_alt[key] = TerrainClearance(terrain, *key)
        out.append(by_alt[key])
    return out


def carve_points(problem, masks: np.ndarray) -> None:
    """Open, in UAV ``j``'s grid ``masks[j]`` (in place), the cells within reach of its start and
    of the target that the grid's slack closes although the point itself is clear: every cell
    meeting the disc around the point whose radius is its exact clearance less ``margin_m`` (and the
    samples' slack).  Points in that disc keep ``margin_m``; the rest of such a cell is judged by the
    exact check of the legs.  A point that is not clear stays closed (``check_points`` refuses it)."""
    t = problem.terrain
    cl = problem_clearances(problem)
    c = t.cell_m
    ny, nx = t.shape
    for j in range(problem.n_uav):
        for p in (problem.starts[j], problem.target):
            if not bool(t.contains(p[0], p[1])):
                continue
            r0, c0 = (int(v) for v in t.cell_index(p[0], p[1]))
            if not masks[j, r0, c0]:
                continue
            d = cl[j].nearest_m(p, problem.growth_m + 2.0 * c)
            # Points within rho of p keep margin_m (the legs' check still judges them exactly).
            rho = (problem.growth_m + 2.0 * c if math.isinf(d) else d) - cl[j].margin_m
            if rho <= 0:
                continue
            k = int(min(math.ceil(rho / c) + 1, max(ny, nx)))
            ra, rb, ca, cb = max(r0 - k, 0), min(r0 + k + 1, ny), max(c0 - k, 0), min(c0 + k + 1, nx)
            rr, cc = np.mgrid[ra:rb, ca:cb]
            x0 = t.east0_m + cc * c
            y0 = t.north0_m + rr * c
            ddx = np.maximum(np.maximum(x0 - p[0], p[0] - (x0 + c)), 0.0)
            ddy = np.maximum(np.maximum(y0 - p[1], p[1] - (y0 + c)), 0.0)
            meets = np.hypot(ddx, ddy) < rho
            masks[j, ra:rb, ca:cb][meets] = 0


def path_violations(problem, waypoints_m: np.ndarray, only: int | None = None) -> list[LegClearance]:
    """Every leg of ``waypoints_m (n_uav, n_wp, 2)`` (or of UAV ``only``'s ``(n_wp, 2)``)
    closer to the terrain than ``margin_m`` allows, its closest sample each."""
    cl = problem_clearances(problem)
    out = []
    if only is not None:
        items = [(only, np.asarray(waypoints_m))]
    else:
        items = list(enumerate(np.asarray(waypoints_m)))
    for j, wp in items:
        for k in range(len(wp) - 1):
            w = cl[j].worst_on_leg(wp[k], wp[k + 1])
            if w is not None:
                out.append(LegClearance(j, k, float(w[1][0]), float(w[1][1]), w[0], cl[j].margin_m))
    return out
