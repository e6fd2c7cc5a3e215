"""Obstacle-aware starting points for the DE: routes through approach gates.

The team must arrive together, so near the target the UAVs converge; a
pair is exempt from d_safe only inside the terminal zone on a UAV's final
approach.  So each UAV's seed route ends with a straight final approach from
a *gate* outside the terminal zone (:data:`GATE_FACTORS`), the gates spread uniformly
around it (the offset that keeps every gate and final approach in open water
and the UAVs' order around the target), and reaches its gate by the
shortest 8-connected route over the free cells of its grown-obstacle mask
(Dijkstra, :func:`grid_routes`).  Routes are resampled
into the path's free waypoints (the last one at the gate) and encoded as
segments (length, turn), clipped to the bounds.  Part of the initial
population starts there instead of at random; each restart of the DE tries
another gate radius (:data:`GATE_FACTORS`).
"""

from __future__ import annotations

import math

import numpy as np

from .. import _compiled
from .cost import CoordinationProblem

__all__ = ["approach_gates_m", "shortest_routes_m", "route_population"]

# Gate radii, in terminal radii from the target, of the seed routes of successive DE runs: how
# far out the final approach begins is a trade (room to converge against room for the route)
# that no single radius wins everywhere.
GATE_FACTORS = (1.2, 1.5, 1.35)


def grid_routes(free: np.ndarray, cell_m: float, node: int) -> tuple[np.ndarray, np.ndarray]:
    """Shortest 8-connected routes from cell ``node`` (row * nx + col) over the free cells of
    ``free (ny, nx)`` whose side is ``cell_m``: their lengths (m, inf where unreachable) and each
    cell's predecessor (-9999: none), both ``(ny * nx,)``
    (:func:`._grid_kernels.grid_dijkstra`)."""
    n = free.size
    dist, pred = np.empty(n), np.empty(n, np.int64)
    _compiled.kernels().grid_dijkstra(np.ascontiguousarray(free, dtype=np.uint8), float(cell_m), int(node), dist, pred)
    return dist, pred


#: Largest side (cells) of the grid the routes are searched on: a finer terrain is searched on
#: blocks of cells (a block is blocked if any of its cells is), so seeding stays a fraction of a
#: second (and Ctrl-C is felt) however fine the terrain; the routes are then pulled tight on the
#: terrain's own grid.
ROUTE_GRID_CELLS = 512


def _coarse(mask: np.ndarray, f: int) -> np.ndarray:
    """``mask (ny, nx)`` in blocks of ``f`` x ``f`` cells: blocked if any cell is."""
    ny, nx = mask.shape
    pad = np.ones((-(-ny // f) * f, -(-nx // f) * f), dtype=bool)
    pad[:ny, :nx] = mask != 0
    return pad.reshape(pad.shape[0] // f, f, pad.shape[1] // f, f).any(axis=(1, 3))


def _chain(pred: np.ndarray, start: int, goal: int) -> list[int] | None:
    if start != goal and pred[start] < 0:
        return None
    chain = [start]
    while chain[-1] != goal:
        chain.append(int(pred[chain[-1]]))
    return chain


def _segment_free(problem: CoordinationProblem, j: int, a: np.ndarray, b: np.ndarray) -> bool:
    """No blocked sample (half a cell apart) on the straight segment ``a``–``b``."""
    t = problem.terrain
    m = max(1, int(np.ceil(np.hypot(*(b - a)) / problem.sample_spacing_m)))
    pts = a + (np.arange(m + 1)[:, None] / m) * (b - a)
    if not np.all(t.contains(pts[:, 0], pts[:, 1])):
        return False
    r, c = t.cell_index(pts[:, 0], pts[:, 1])
    return not np.any(problem.masks[j][r, c])


def approach_gates_m(problem: CoordinationProblem, factor: float = 1.2, n_offsets: int = 36) -> np.ndarray | None:
    """Gates ``(n_uav, 2)``: points ``factor`` terminal radii from the target,
    uniformly spread around it in the UAVs' own order, at the offset whose
    gates and straight final approaches are all in open water (None if none is)."""
    n, tgt = problem.n_uav, problem.target
    # At least a shortest segment out: a gate on the target would leave a final leg of no length.
    r_gate = max(factor * problem.terminal_radius_m, float(problem.scenario.doc.path.seg_length_m[0])) if problem.terminal_radius_m > 0 else 0.0
    if n < 2 or r_gate <= 0:
        return None
    bearing = np.arctan2(problem.starts[:, 1] - tgt[1], problem.starts[:, 0] - tgt[0])
    order = np.argsort(bearing)
    best = None
    for phi in np.linspace(0.0, 2 * np.pi / n, n_offsets, endpoint=False):
        theta = phi + 2 * np.pi * np.arange(n) / n
        # Rotation of the sorted UAVs onto the sorted gates that turns them least.
        for shift in range(n):
            az = np.empty(n)
            az[order] = np.roll(theta, shift)
            miss = float(np.abs((az - bearing + np.pi) % (2 * np.pi) - np.pi).sum())
            gates = tgt + r_gate * np.stack([np.cos(az), np.sin(az)], axis=1)
            if best is not None and miss >= best[0]:
                continue
            if all(_segment_free(problem, j, gates[j], tgt) for j in range(n)):
                best = (miss, gates)
    return None if best is None else best[1]


def shortest_routes_m(problem: CoordinationProblem, gate_factor: float = 1.2) -> tuple[list[np.ndarray | None], bool]:
    """Each UAV's seed route ``(m, 2)`` (ENU, start first, target last): the
    shortest route to its approach gate, then straight in; without gates,
    the shortest route to the target.  None where the grid connects none.
    Also whether the routes go through gates."""
    t = problem.terrain
    f = max(1, -(-max(t.shape) // ROUTE_GRID_CELLS))  # cells per block of the routing grid
    cell_m = t.cell_m * f
    gates = approach_gates_m(problem, gate_factor)
    goals = [problem.target] * problem.n_uav if gates is None else list(gates)
    routes: list[np.ndarray | None] = []
    cache: dict[tuple[int, int], np.ndarray] = {}
    blocked: dict[int, np.ndarray] = {}
    for j in range(problem.n_uav):
        mask_id = next(i for i in range(j + 1) if np.array_equal(problem.masks[i], problem.masks[j]))
        if mask_id not in blocked:
            blocked[mask_id] = _coarse(problem.masks[j], f)
        nx = blocked[mask_id].shape[1]
        gr, gc = (v // f for v in t.cell_index(goals[j][0], goals[j][1]))
        sr, sc_ = (v // f for v in t.cell_index(problem.starts[j, 0], problem.starts[j, 1]))
        goal = int(gr) * nx + int(gc)
        key = (mask_id, goal)
        if key not in cache:
            free = ~blocked[mask_id]
            free[int(gr), int(gc)] = True
            if f > 1:  # a start's block may hold some obstacle cells: the start itself is free
                for i in range(problem.n_uav):
                    r0, c0 = (v // f for v in t.cell_index(problem.starts[i, 0], problem.starts[i, 1]))
                    free[int(r0), int(c0)] = True
            cache[key] = grid_routes(free, cell_m, goal)[1]  # the predecessors towards the goal
        chain = _chain(cache[key], int(sr) * nx + int(sc_), goal)
        if chain is None:
            routes.append(None)
            continue
        r, c = np.divmod(np.array(chain[1:-1], dtype=np.int64), nx)
        centres = np.stack([t.east0_m + (c + 0.5) * cell_m, t.north0_m + (r + 0.5) * cell_m], axis=1)
        tail = [problem.target] if gates is None else [goals[j], problem.target]
        routes.append(np.vstack([problem.starts[j], centres.reshape(-1, 2), *tail]))
    return routes, gates is not None


def _visible_corners(problem: CoordinationProblem, j: int, route: np.ndarray) -> np.ndarray:
    """The route pulled tight: from each vertex straight to the farthest one
    still in open water (``(k, 2)``, first and last kept)."""
    out = [route[0]]
    i = 0
    while i < len(route) - 1:
        k = len(route) - 1
        while k > i + 1 and not _segment_free(problem, j, route[i], route[k]):
            k -= 1
        out.append(route[k])
        i = k
    return np.array(out)


def _split_longest(points: np.ndarray, n_interior: int) -> np.ndarray:
    """Add midpoints to the longest segments until ``n_interior`` points lie between the ends."""
    pts = list(points)
    while len(pts) - 2 < n_interior:
        seg = [float(np.hypot(*(pts[k + 1] - pts[k]))) for k in range(len(pts) - 1)]
        k = int(np.argmax(seg))
        pts.insert(k + 1, 0.5 * (pts[k] + pts[k + 1]))
    return np.array(pts)


def _resample(route: np.ndarray, n_interior: int) -> np.ndarray:
    """``n_interior`` points at equal arc length between the route's ends, with the ends."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(route, axis=0).T))])
    at = s[-1] * np.arange(1, n_interior + 1) / (n_interior + 1)
    mid = np.stack([np.interp(at, s, route[:, 0]), np.interp(at, s, route[:, 1])], axis=1)
    return np.vstack([route[:1], mid, route[-1:]])


def seed_waypoints_m(problem: CoordinationProblem, j: int, route: np.ndarray, gated: bool) -> np.ndarray:
    """Start and free waypoints ``(n_free + 1, 2)`` of UAV ``j`` along ``route``.

    With a gate (``route[-2]``) the last free waypoint is the gate; the route
    to it is pulled tight around the obstacles and its corners become the
    other free waypoints (the longest legs split where there are fewer
    corners than waypoints; resampled evenly where there are more)."""
    n_free = problem.n_free
    pre = route[:-1] if gated else route
    n_mid = n_free - 1 if gated else n_free
    tight = _visible_corners(problem, j, pre)
    if len(tight) - 2 <= n_mid:
        pts = _split_longest(tight, n_mid)
    else:
        pts = _resample(pre, n_mid)
    return pts if gated else pts[:-1]


def _encode(wp: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Start and free waypoints ``(n_free + 1, 2)`` as genes ``(n_free, 3)``
    (length, turn, mid speed), clipped to ``lo``/``hi`` ``(n_free, 3)``; a
    clipped gene moves the waypoints after it, as the decoder will."""
    n_free = wp.shape[0] - 1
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


def route_population(problem: CoordinationProblem, rng: np.random.Generator, n: int, *,
                     gate_factor: float = 1.2, spread: float = 0.1) -> np.ndarray:
    """``(n, n_var)`` design vectors around the seed routes through gates
    ``gate_factor`` terminal radii from the target: the routes themselves
    first (deterministic: the same for every seed), then with each gene moved
    by up to ``spread`` of its range.  A UAV without a route gets random genes."""
    lo = problem.lower.reshape(problem.n_uav, problem.n_free, 3)
    hi = problem.upper.reshape(problem.n_uav, problem.n_free, 3)
    base = lo + rng.random(lo.shape) * (hi - lo)
    routes, gated = shortest_routes_m(problem, gate_factor)
    wps: dict[int, np.ndarray] = {}
    for j, route in enumerate(routes):
        if route is not None:
            wps[j] = seed_waypoints_m(problem, j, route, gated)
            base[j] = _encode(wps[j], lo[j], hi[j])
    _lengthen_for_a_common_arrival(problem, base, wps, gated)
    X = np.repeat(base.reshape(1, -1), n, axis=0)
    width = (problem.upper - problem.lower) * spread
    X[1:] += rng.uniform(-1.0, 1.0, (n - 1, X.shape[1])) * width  # the first is the routes themselves
    return np.clip(X, problem.lower, problem.upper)


def _zigzag(wp: np.ndarray, h: float, gated: bool) -> np.ndarray:
    """The free waypoints before the gate moved ``h`` sideways, alternately left and right."""
    out = wp.copy()
    end = len(wp) - 1 if gated else len(wp)
    for k in range(1, end):
        d = wp[min(k + 1, len(wp) - 1)] - wp[k - 1]
        normal = np.array([-d[1], d[0]]) / max(float(np.hypot(*d)), 1e-9)
        out[k] = wp[k] + (h if k % 2 else -h) * normal
    return out


def _lengthen_for_a_common_arrival(problem: CoordinationProblem, genes: np.ndarray, wps: dict[int, np.ndarray],
                                   gated: bool) -> None:
    """A UAV whose route is too short to arrive as late as the slowest one
    can arrive early gets a zigzag just long enough (bisection on its
    width, in open water), so the seed has a common arrival time; in place
    on ``genes (n_uav, n_free, 3)``."""
    from .refine import arrival_range_s

    lo = problem.lower.reshape(genes.shape)
    hi = problem.upper.reshape(genes.shape)
    early, late = arrival_range_s(problem, genes.ravel())
    need = float(early.max())
    for j, wp in wps.items():
        if late[j] >= need or len(wp) < 3:
            continue

        def late_with(h: float) -> float | None:
            zz = _zigzag(wp, h, gated)
            if not all(_segment_free(problem, j, zz[k], zz[k + 1]) for k in range(len(zz) - 1)):
                return None
            trial = genes.copy()
            trial[j] = _encode(zz, lo[j], hi[j])
            return float(arrival_range_s(problem, trial.ravel())[1][j])

        # The narrowest of a few widths that is wide enough, then bisection below it.
        widths = float(np.hypot(*(wp[-1] - wp[0]))) * np.arange(1, 17) / 16
        ok = [h for h in widths if (late_with(h) or -1.0) >= need]
        if not ok:
            continue  # no zigzag in open water makes it: the DE has to
        b = ok[0]
        a = b - widths[0]
        for _ in range(30):
            m = 0.5 * (a + b)
            lm = late_with(m)
            if lm is not None and lm >= need:
                b = m
            else:
                a = m
        genes[j] = _encode(_zigzag(wp, b, gated), lo[j], hi[j])
