"""Routes of the constructive planner: obstacle-free routes to the gates,
pulled tight, and fitted to the path's segment limits.

A route is searched on the UAV's grown-obstacle mask with the disc inside
its gate radius closed too (the final legs live there), on a grid of at most
:data:`~uavmission.planner.seeding.ROUTE_GRID_CELLS` a side (Dijkstra,
8-connected); it is then pulled tight on the terrain's own grid.  The fit
turns the route into exactly ``K`` free segments (the last ending at the
gate) whose lengths, turns and first heading are within the scenario's
limits: the tight route's corners are the first guess, and where it breaks
a limit (a sharp corner, a leg too long or too short, a route too short for
the common arrival) a least-squares fit moves the waypoints, kept in open
water by a signed distance field.  A fit is accepted only when the exact
checks pass (every limit, and the legs free on the mask as the cost's f2
samples them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import _compiled
from .chains import GeodesicField, as_u8, search_chain
from .clearance import problem_clearances
from .cost import CoordinationProblem
from .seeding import ROUTE_GRID_CELLS, _chain, _coarse, _resample, _split_longest, grid_routes

__all__ = ["RoutePlanner", "Fit"]


@dataclass(frozen=True)
class Fit:
    """A fitted path: ``points_m (K + 1, 2)`` (start, free waypoints, the last at the gate)."""

    points_m: np.ndarray
    length_m: float


def segment_free(mask: np.ndarray, problem: CoordinationProblem, a: np.ndarray, b: np.ndarray) -> bool:
    """No blocked sample on ``a``–``b``, off the map is blocked.  Samples are a
    quarter cell apart, twice as dense as the cost's f2: a leg that passes here
    passes f2 however its samples fall, and grazes no cell corner f2 would miss."""
    t = problem.terrain
    m = max(1, int(math.ceil(math.hypot(*(b - a)) / (0.5 * problem.sample_spacing_m))))
    out = np.empty(1, dtype=np.uint8)
    _compiled.kernels().segments_free(as_u8(mask), t.east0_m, t.north0_m, t.cell_m,
                                      np.asarray(a, dtype=np.float64).reshape(1, 2),
                                      np.asarray(b, dtype=np.float64).reshape(1, 2), np.arange(m + 1) / m, out)
    return bool(out[0])


def _angle_wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


class RoutePlanner:
    """Routes and fits for one problem and one gate radius."""

    def __init__(self, problem: CoordinationProblem, gate_radius_m: float):
        self.p = problem
        t = problem.terrain
        self.gate_radius_m = gate_radius_m
        e, n = t.cell_centres()
        self.f = max(1, -(-max(t.shape) // ROUTE_GRID_CELLS))
        # The disc stays a block and a half inside the gates, so a gate's block is open on the routing grid.
        r_disc = 0.97 * gate_radius_m - 1.5 * math.sqrt(2.0) * t.cell_m * self.f
        self.disc = np.hypot(e - problem.target[0], n - problem.target[1]) < r_disc
        self._routing: dict[int, np.ndarray] = {}  # mask id -> mask | disc
        self._sdf: dict[int, np.ndarray] = {}
        self._graph: dict[int, object] = {}
        self._dijkstra: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, int]] = {}
        self._fields: dict[tuple, GeodesicField] = {}
        self.mask_id = [next(i for i in range(j + 1) if np.array_equal(problem.route_masks[i], problem.route_masks[j]))
                        for j in range(problem.n_uav)]
        lo, hi = problem.scenario.doc.path.seg_length_m
        self.seg_lo, self.seg_hi = float(lo), float(hi)
        a_lo, a_hi = problem.scenario.doc.path.seg_angle_deg
        self.turn_lo, self.turn_hi = math.radians(a_lo), math.radians(a_hi)

    # ------------------------------------------------------------------ masks
    def routing_mask(self, j: int) -> np.ndarray:
        k = self.mask_id[j]
        if k not in self._routing:
            self._routing[k] = (self.p.route_masks[j] != 0) | self.disc
        return self._routing[k]

    def sdf(self, j: int) -> np.ndarray:
        """Signed distance (m) to the routing mask's boundary: > 0 in open water."""
        from .. import _scipy  # noqa: F401  (before scipy: see there)
        from scipy import ndimage  # only for the least-squares fit

        k = self.mask_id[j]
        if k not in self._sdf:
            m = self.routing_mask(j)
            c = self.p.terrain.cell_m
            pos = ndimage.distance_transform_edt(~m, sampling=c) if m.any() else np.full(m.shape, 1e9)
            neg = ndimage.distance_transform_edt(m, sampling=c) if (~m).any() else np.full(m.shape, 1e9)
            self._sdf[k] = np.where(m, -neg, pos) - 0.5 * c
        return self._sdf[k]

    # ------------------------------------------------------------------ search
    def _search(self, j: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Dijkstra from UAV ``j``'s start on its coarse routing grid: (dist, pred, grid width)."""
        k = self.mask_id[j]
        t, f = self.p.terrain, self.f
        sr, sc = (int(v) // f for v in t.cell_index(*self.p.starts[j]))
        key = (k, sr * 10_000_000 + sc)
        if key not in self._dijkstra:
            free = ~_coarse(self.routing_mask(j), f)
            free[sr, sc] = True
            nx = free.shape[1]
            dist, pred = grid_routes(free, t.cell_m * f, sr * nx + sc)
            self._dijkstra[key] = (dist, pred, nx)
        return self._dijkstra[key]

    def _node(self, point: np.ndarray, nx: int) -> int:
        r, c = (int(v) // self.f for v in self.p.terrain.cell_index(*point))
        return r * nx + c

    def distance_m(self, j: int, gate: np.ndarray) -> float:
        """Length of UAV ``j``'s obstacle-free route to ``gate`` (inf: none);
        the straight line where it is free."""
        if segment_free(self.routing_mask(j), self.p, self.p.starts[j], gate):
            return float(math.hypot(*(gate - self.p.starts[j])))
        dist, _, nx = self._search(j)
        return float(dist[self._node(gate, nx)])

    def reachable_fraction(self, j: int) -> float:
        """Share of the map's open water UAV ``j`` can reach from its start (for the diagnosis)."""
        dist, _, _ = self._search(j)
        free = ~_coarse(self.routing_mask(j), self.f)
        return float(np.isfinite(dist).sum() / max(1, free.sum()))

    def route(self, j: int, gate: np.ndarray) -> np.ndarray | None:
        """The tight route ``(m, 2)`` from UAV ``j``'s start to ``gate`` (None: none)."""
        start = self.p.starts[j]
        mask = self.routing_mask(j)
        if segment_free(mask, self.p, start, gate):
            return np.array([start, gate])
        dist, pred, nx = self._search(j)
        chain = _chain(pred, self._node(gate, nx), self._node(start, nx))
        if chain is None:
            return None
        t, f = self.p.terrain, self.f
        r, c = np.divmod(np.array(chain[1:-1], dtype=np.int64), nx)
        centres = np.stack([t.east0_m + (c + 0.5) * t.cell_m * f, t.north0_m + (r + 0.5) * t.cell_m * f], axis=1)
        pts = np.vstack([gate, centres.reshape(-1, 2), start])[::-1]
        return self._pull_tight(j, pts)

    def _pull_tight(self, j: int, route: np.ndarray) -> np.ndarray:
        """From each vertex straight to the farthest one in open water (mask and disc)."""
        mask = self.routing_mask(j)
        out = [route[0]]
        i = 0
        while i < len(route) - 1:
            k = len(route) - 1
            while k > i + 1 and not segment_free(mask, self.p, route[i], route[k]):
                k -= 1
            out.append(route[k])
            i = k
        return np.array(out)

    # ------------------------------------------------------------------ limits
    def violations(self, j: int, pts: np.ndarray) -> list[str]:
        """Which limits the path ``pts (K + 1, 2)`` breaks (empty: none), legs checked on the mask itself."""
        out = []
        d = np.diff(pts, axis=0)
        length = np.hypot(d[:, 0], d[:, 1])
        if np.any(length < self.seg_lo - 1e-6) or np.any(length > self.seg_hi + 1e-6):
            out.append("length")
        h = np.arctan2(d[:, 1], d[:, 0])
        turns = _angle_wrap(np.diff(h))
        if np.any(turns < self.turn_lo - 1e-9) or np.any(turns > self.turn_hi + 1e-9):
            out.append("turn")
        if self._first_heading_excess(j, float(h[0])) > 1e-9:
            out.append("first heading")
        mask = self.p.masks[j]
        exact = problem_clearances(self.p)[j]
        if not all(segment_free(mask, self.p, pts[k], pts[k + 1]) and exact.leg_clear(pts[k], pts[k + 1])
                   for k in range(len(pts) - 1)):
            out.append("obstacle")
        if not (segment_free(mask, self.p, pts[-1], self.p.target) and exact.leg_clear(pts[-1], self.p.target)):
            out.append("final leg")
        return out

    def _first_heading_excess(self, j: int, heading: float, pad: float = 0.0) -> float:
        lo, hi = np.radians(self.p.scenario.first_angle_deg[j]) + np.array([pad, -pad])
        mid = 0.5 * (lo + hi)
        x = mid + _angle_wrap(heading - mid)
        return float(max(0.0, lo - x, x - hi))

    def _first_heading_excess_many(self, j: int, heading: np.ndarray, pad: float = 0.0) -> np.ndarray:
        """:meth:`_first_heading_excess` of each of ``heading``, shape ``(m,)``."""
        lo, hi = np.radians(self.p.scenario.first_angle_deg[j]) + np.array([pad, -pad])
        mid = 0.5 * (lo + hi)
        x = mid + _angle_wrap(heading - mid)
        return np.maximum(np.maximum(0.0, lo - x), x - hi)

    # ------------------------------------------------------------------ fit
    def fit(self, j: int, route: np.ndarray, k_free: int, length_goal_m: float | None = None,
            thorough: bool = True) -> Fit | None:
        """``k_free`` segments along ``route`` within every limit (None: no fit found);
        ``length_goal_m``: the path should be about that long (a stretch for the timing).
        The route's own corners first, then the beam search of :mod:`.chains`, then
        (``thorough``) a least-squares fit."""
        guesses = self._guesses(route, k_free, length_goal_m)
        for guess in guesses:
            if not self.violations(j, guess) and self._length_ok(guess, length_goal_m):
                return self._fit(guess)
        pts = self._beam(j, route[-1], k_free, length_goal_m)
        if pts is not None and not self.violations(j, pts) and self._length_ok(pts, length_goal_m):
            return self._fit(pts)
        if not thorough:
            return None
        for guess in guesses[:2]:
            pts = self._least_squares(j, guess, length_goal_m)
            if pts is not None and not self.violations(j, pts) and self._length_ok(pts, length_goal_m):
                return self._fit(pts)
        return None

    @staticmethod
    def _fit(pts: np.ndarray) -> Fit:
        return Fit(pts, float(np.hypot(*np.diff(pts, axis=0).T).sum()))

    def field(self, j: int, gate: np.ndarray) -> GeodesicField:
        key = (self.mask_id[j], round(float(gate[0]), 6), round(float(gate[1]), 6))
        if key not in self._fields:
            self._fields[key] = GeodesicField(self.routing_mask(j), self.p.terrain, self.f, gate)
        return self._fields[key]

    def _beam(self, j: int, gate: np.ndarray, k: int, goal: float | None) -> np.ndarray | None:
        first = tuple(np.radians(self.p.scenario.first_angle_deg[j]))
        return search_chain(self.field(j, gate), self.routing_mask(j), self.p.starts[j], gate, k,
                            (self.seg_lo, self.seg_hi), (self.turn_lo, self.turn_hi), first,
                            0.5 * self.p.sample_spacing_m, goal_m=goal)

    @staticmethod
    def _length_ok(pts: np.ndarray, goal: float | None) -> bool:
        return goal is None or float(np.hypot(*np.diff(pts, axis=0).T).sum()) >= goal - 1e-6

    def _guesses(self, route: np.ndarray, k: int, goal: float | None) -> list[np.ndarray]:
        out = []
        if len(route) - 1 <= k:
            out.append(_split_longest(route, k - 1))
        out.append(_resample(route, k - 1))
        if goal is not None:
            base = list(out)
            out = [_bulge(g, goal, sign) for g in base for sign in (1.0, -1.0)] + base
        return out

    def _least_squares(self, j: int, guess: np.ndarray, goal: float | None) -> np.ndarray | None:
        start, gate = guess[0], guess[-1]
        k = len(guess) - 1
        if k < 2:
            return None
        from .. import _scipy  # noqa: F401  (before scipy: see there)
        from scipy import optimize

        res = _Residuals(self, j, start, gate, k, goal)
        x0 = guess[1:-1].ravel()
        # The Jacobian's points in one batch where scipy takes them (1.16+): the same fit, sooner.
        batched = {"workers": res.columns} if _lsq_takes_workers(optimize.least_squares) else {}
        try:
            sol = optimize.least_squares(res, x0, method="trf", x_scale=self.seg_lo, max_nfev=60 * x0.size,
                                         xtol=1e-10, ftol=1e-10, **batched)
        except (ValueError, FloatingPointError):
            return None
        return np.vstack([start, sol.x.reshape(-1, 2), gate])


def _lsq_takes_workers(least_squares) -> bool:
    import inspect

    return "workers" in inspect.signature(least_squares).parameters


def _bulge(pts: np.ndarray, goal: float, sign: float) -> np.ndarray:
    """``pts`` bent into one arc to one side (``sign``) until about ``goal`` long."""
    a, b = pts[0], pts[-1]
    d = b - a
    D = float(np.hypot(*d))
    if D <= 0:
        return pts
    u = d / D
    nrm = sign * np.array([-u[1], u[0]])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    frac = s / s[-1]
    lo, hi = 0.0, 2.0 * D
    out = pts
    for _ in range(40):
        h = 0.5 * (lo + hi)
        out = pts + (h * np.sin(np.pi * frac))[:, None] * nrm[None, :]
        L = float(np.hypot(*np.diff(out, axis=0).T).sum())
        lo, hi = (h, hi) if L < goal else (lo, h)
    return out


class _Residuals:
    """Residuals of a fit: limit violations (weighted) and the length term."""

    def __init__(self, rp: RoutePlanner, j: int, start: np.ndarray, gate: np.ndarray, k: int, goal: float | None):
        self.rp, self.j, self.start, self.gate, self.k, self.goal = rp, j, start, gate, k, goal
        t = rp.p.terrain
        self.sdf = rp.sdf(j)
        self.cell = t.cell_m
        self.e0, self.n0 = t.east0_m, t.north0_m
        self.n_s = max(4, int(math.ceil(rp.seg_hi / (2.0 * t.cell_m))))  # samples per segment
        self.u = (np.arange(1, self.n_s) / self.n_s)[None, :, None]
        self.L0 = float(math.hypot(*(gate - start)))

    def _clearance(self, p: np.ndarray) -> np.ndarray:
        from .. import _scipy  # noqa: F401  (before scipy: see there)
        from scipy import ndimage

        x = (p[..., 0] - self.e0) / self.cell - 0.5
        y = (p[..., 1] - self.n0) / self.cell - 0.5
        return ndimage.map_coordinates(self.sdf, [y.ravel(), x.ravel()], order=1, mode="constant",
                                       cval=-1e4).reshape(x.shape)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The residuals at one point ``x``, shape ``(2 (k - 1),)``."""
        return self.batch(x[None, :])[0]

    def batch(self, x: np.ndarray) -> np.ndarray:
        """The residuals at ``m`` points ``x``, shape ``(m, 2 (k - 1))``: ``(m, n_res)``.

        Every operation is elementwise or along a row, so each row is the same, bit for bit,
        as a point's own evaluation: the finite-difference Jacobian of :meth:`columns` takes
        all its points at once and the fit is the one of point-by-point evaluation."""
        rp = self.rp
        m = x.shape[0]
        pts = np.concatenate([np.broadcast_to(self.start, (m, 1, 2)), x.reshape(m, -1, 2),
                              np.broadcast_to(self.gate, (m, 1, 2))], axis=1)
        d = np.diff(pts, axis=1)
        length = np.hypot(d[..., 0], d[..., 1])
        # Aim a little inside every limit: a fit that ends on a bound would break it by rounding.
        lo, hi = rp.seg_lo * 1.002, rp.seg_hi * 0.998
        r_len = (np.maximum(lo - length, 0) + np.maximum(length - hi, 0)) / rp.seg_lo * 20.0
        h = np.arctan2(d[..., 1], d[..., 0])
        turns = _angle_wrap(np.diff(h, axis=1))
        pad = 0.002 * (rp.turn_hi - rp.turn_lo)
        r_turn = (np.maximum(rp.turn_lo + pad - turns, 0) + np.maximum(turns - rp.turn_hi + pad, 0)) * 20.0
        r_first = rp._first_heading_excess_many(self.j, h[:, 0], pad)[:, None] * 20.0
        samples = pts[:, :-1, None, :] + self.u[None] * d[:, :, None, :]
        need = 1.2 * self.cell
        r_obs = np.maximum(need - self._clearance(samples), 0.0).reshape(m, -1) / self.cell * 5.0
        total = length.sum(axis=1)
        if self.goal is None:
            r_goal = (0.05 * total / self.L0)[:, None]
        else:
            r_goal = (5.0 * np.maximum(self.goal - total, 0.0) / self.goal + 0.02 * total / self.goal)[:, None]
        return np.concatenate([r_len, r_turn, r_first, r_obs, r_goal], axis=1)

    def columns(self, fun, points) -> list[np.ndarray]:
        """``least_squares``'s ``workers``: the finite-difference points of one Jacobian in
        one :meth:`batch` (``fun`` is this object's own wrapper: the same residuals)."""
        pts = list(points)
        return list(self.batch(np.stack(pts))) if pts else []
