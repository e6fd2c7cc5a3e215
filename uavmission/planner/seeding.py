"""Obstacle-aware starting points for the DE: shortest routes on the grid.

For every UAV the shortest 8-connected route from its start to the target
over the free cells of its grown-obstacle mask (Dijkstra,
:func:`scipy.sparse.csgraph.dijkstra`, one run from the target per mask) is
resampled at equal arc-length fractions into the path's free waypoints and
encoded as segments (length, turn), clipped to the bounds.  Part of the
initial population starts there instead of at random, so the search begins
from routes that go around the islands rather than through them.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from .cost import CoordinationProblem

__all__ = ["shortest_routes_m", "route_population"]

# The final approach starts this many terminal radii from the target.
_FINAL_LEG_ZONE_FACTOR = 1.2
_STEPS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def _grid_graph(free: np.ndarray, cell_m: float) -> sparse.csr_matrix:
    """8-connected graph of the free cells ``(ny, nx)``, edge weights in metres."""
    ny, nx = free.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, w = [], [], []
    for dr, dc in _STEPS:
        r0, r1 = max(0, -dr), ny - max(0, dr)
        c0, c1 = max(0, -dc), nx - max(0, dc)
        a = idx[r0:r1, c0:c1]
        b = idx[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        ok = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        rows.append(a[ok])
        cols.append(b[ok])
        w.append(np.full(int(ok.sum()), cell_m * math.hypot(dr, dc)))
    n = ny * nx
    return sparse.csr_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def shortest_routes_m(problem: CoordinationProblem) -> list[np.ndarray | None]:
    """Each UAV's shortest route ``(m, 2)`` (ENU, start first, target last)
    around its obstacles, or None where the grid connects no route."""
    t = problem.terrain
    ny, nx = t.shape
    routes: list[np.ndarray | None] = []
    cache: dict[bytes, tuple[np.ndarray, int]] = {}
    tr, tc = t.cell_index(problem.target[0], problem.target[1])
    target_node = int(tr) * nx + int(tc)
    for j in range(problem.n_uav):
        mask = problem.masks[j]
        key = mask.tobytes()
        if key not in cache:
            free = mask == 0
            free[int(tr), int(tc)] = True
            _, pred = csgraph.dijkstra(_grid_graph(free, t.cell_m), directed=False, indices=target_node,
                                       return_predecessors=True)
            cache[key] = (pred, target_node)
        pred, _ = cache[key]
        sr, sc_ = t.cell_index(problem.starts[j, 0], problem.starts[j, 1])
        node = int(sr) * nx + int(sc_)
        if node != target_node and pred[node] < 0:
            routes.append(None)
            continue
        chain = [node]
        while chain[-1] != target_node:
            chain.append(int(pred[chain[-1]]))
        r, c = np.divmod(np.array(chain[1:-1], dtype=np.int64), nx)
        centres = np.stack([t.east0_m + (c + 0.5) * t.cell_m, t.north0_m + (r + 0.5) * t.cell_m], axis=1)
        routes.append(np.vstack([problem.starts[j], centres.reshape(-1, 2), problem.target]))
    return routes


def _encode(route: np.ndarray, n_free: int, lo: np.ndarray, hi: np.ndarray, final_leg_m: float) -> np.ndarray:
    """A route resampled into ``n_free`` free waypoints as ``(n_free, 3)``
    (length, angle, speed), clipped to ``lo``/``hi`` ``(n_free, 3)``.

    The last free waypoint lies ``final_leg_m`` before the target along the
    route (where the route is long enough), the others evenly before it: a
    UAV is exempt from d_safe in the terminal zone only on its final
    approach, so that approach should begin outside the zone."""
    seg = np.hypot(*np.diff(route, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    even = s[-1] * np.arange(1, n_free + 1) / (n_free + 1)
    last = s[-1] - final_leg_m
    # A final leg longer than even spacing gives, where the rest still fits the segments' lower bound.
    fits = last >= n_free * lo[0, 0] and final_leg_m > s[-1] - even[-1]
    at = last * np.arange(1, n_free + 1) / n_free if fits else even
    pts = np.stack([np.interp(at, s, route[:, 0]), np.interp(at, s, route[:, 1])], axis=1)
    wp = np.vstack([route[:1], pts])
    out = np.empty((n_free, 3))
    heading_prev = 0.0
    p = wp[0].copy()
    for k in range(n_free):
        d = wp[k + 1] - p
        want = math.degrees(math.atan2(d[1], d[0]))
        turn = want if k == 0 else (want - heading_prev + 180.0) % 360.0 - 180.0
        if k == 0:  # the first angle is absolute: its bounds may lie across +-180
            mid = 0.5 * (lo[0, 1] + hi[0, 1])
            turn = mid + (turn - mid + 180.0) % 360.0 - 180.0
        turn = float(np.clip(turn, lo[k, 1], hi[k, 1]))
        length = float(np.clip(math.hypot(*d), lo[k, 0], hi[k, 0]))
        heading_prev = turn if k == 0 else heading_prev + turn
        p = p + length * np.array([math.cos(math.radians(heading_prev)), math.sin(math.radians(heading_prev))])
        out[k] = (length, turn, 0.5 * (lo[k, 2] + hi[k, 2]))
    return out


def route_population(problem: CoordinationProblem, rng: np.random.Generator, n: int,
                     spread: float = 0.1) -> np.ndarray:
    """``(n, n_var)`` design vectors around the shortest routes: the routes
    themselves first, then with each gene moved by up to ``spread`` of its
    range.  A UAV without a route gets random genes."""
    lo = problem.lower.reshape(problem.n_uav, problem.n_free, 3)
    hi = problem.upper.reshape(problem.n_uav, problem.n_free, 3)
    base = lo + rng.random(lo.shape) * (hi - lo)
    for j, route in enumerate(shortest_routes_m(problem)):
        if route is not None:
            base[j] = _encode(route, problem.n_free, lo[j], hi[j], _FINAL_LEG_ZONE_FACTOR * problem.terminal_radius_m)
    X = np.repeat(base.reshape(1, -1), n, axis=0)
    width = (problem.upper - problem.lower) * spread
    X[1:] += rng.uniform(-1.0, 1.0, (n - 1, X.shape[1])) * width
    return np.clip(X, problem.lower, problem.upper)
