"""Exact clearance of points from the terrain, on its fine grid of sub-cells.

The terrain is judged on sub-cells (:meth:`.Terrain.fine_solid`), each solid when
the highest terrain within it reaches the floor ``alt_m - vertical_clearance_m``.
:class:`TerrainClearance` gives the distance from any point to the nearest solid
sub-cell taken as the square it is, and to the map's edge: what the planner's
exact leg checks and ``validate``'s terrain check hold against ``margin_m``.
"""

from __future__ import annotations

import math

import numpy as np

from .terrain import Terrain

__all__ = ["TerrainClearance", "square_distance_m"]

#: Most sub-cells a side the exact distance looks across; beyond, a lower bound from the centres.
MAX_WINDOW = 40


def square_distance_m(px, py, x0, y0, side_m: float):
    """Distance from points ``(px, py)`` to the squares ``[x0, x0 + side] x [y0, y0 + side]``
    (broadcast; 0 inside one)."""
    dx = np.maximum(np.maximum(x0 - px, px - (x0 + side_m)), 0.0)
    dy = np.maximum(np.maximum(y0 - py, py - (y0 + side_m)), 0.0)
    return np.hypot(dx, dy)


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
        from . import _scipy  # noqa: F401  (before scipy: see there)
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
        w = int(math.ceil(self.required_m / f)) + 1
        if w > MAX_WINDOW:  # a margin of many sub-cells: the sub-cells' centres' distance, less a diagonal
            self._offsets = None
            return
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
        if self._offsets is None:  # a lower bound: the point is within half a diagonal of its centre
            lower = np.maximum(self.centre_dist[r[idx], c[idx]] - math.sqrt(2.0) * self.f, 0.0)
            out[idx] = np.minimum(out[idx], np.where(lower < self.required_m, lower, np.inf))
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
            best = np.where(hit, np.minimum(best, square_distance_m(px, py, x0, y0, f)), best)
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
            best = min(best, float(square_distance_m(px, py, x0, y0, f).min()))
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
