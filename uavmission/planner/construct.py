"""The constructive planner: a plan feasible by construction, or the cause why none is.

Steps (each in its own module):

1. **Terminal geometry** (:mod:`.terminal`): the open approach sectors at
   the gate radius, the N approach slots and the UAVs' assignment to them
   (:func:`.assignment.min_cost_assignment`, the optimum of scipy's ``linear_sum_assignment``, on route lengths).
2. **Routes** (:mod:`.routes`): each UAV's shortest obstacle-free route to
   its gate, pulled tight and fitted to the segment limits with the
   scenario's K free waypoints (or the number it needs).
3. **Timing** (:mod:`.timing`): the common arrival inside every UAV's window
   ``[earliest, latest]``; a UAV whose route is too short to arrive that late
   gets a longer path within its limits (an arc to one side), never a speed
   below its minimum.
4. **Separation** (:mod:`.separation`): every pair checked in continuous time
   under the plan's law and the missions' law; a conflict is resolved by
   re-shaping a UAV's speeds (it still arrives on time) or shifting its
   arrival within the tolerance; else the next slot set or gate radius.

Infeasibility is reported as :class:`Cause` objects: the kind (terminal
geometry, arrival windows, enclosed start, free waypoints, separation), who,
and what would make the scenario solvable.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from .assignment import min_cost_assignment
from .cost import CoordinationProblem, paths_from_waypoints
from ..scenario import ACCEPTANCE_RADIUS_M
from .turn_fit import TurnShortPlans
from .routes import RoutePlanner
from .separation import Tracks, min_separation_m, pair_conflicts
from .terminal import SlotSet, min_gap_rad, open_azimuths, ray_free, sectors_text, slot_sets, terminal_limits
from .timing import common_arrival_s, speeds_for, windows_s

log = logging.getLogger(__name__)

__all__ = ["Cause", "Construction", "construct", "needed_free_waypoints", "proven_window_cause", "GATE_FACTORS"]

#: Gate radii tried, in terminal radii: room to converge against room for the routes.
GATE_FACTORS = (1.25, 1.6, 1.1, 2.0)
MAX_FREE_WAYPOINTS = 12  # the most the diagnosis and "auto" look for


@dataclass(frozen=True)
class Cause:
    """Why no plan was constructed: ``kind`` is one of ``"terminal geometry"``,
    ``"arrival windows"``, ``"enclosed start"``, ``"free waypoints"``, ``"separation"``."""

    kind: str
    message: str
    uavs: tuple[int, ...] = ()


@dataclass(frozen=True, eq=False)
class _FitCause(Cause):
    """A fit failure, with what the count of waypoints it needs is found from."""

    rp: RoutePlanner | None = None
    routes: tuple = ()


@dataclass(frozen=True, eq=False)
class Construction:
    """The outcome: ``x (n_var,)`` a coordinated design vector, or None and the causes."""

    x: np.ndarray | None
    causes: list[Cause] = field(default_factory=list)
    gate_radius_m: float | None = None
    approach_deg: np.ndarray | None = None  # (n_uav,) slot azimuths, CCW from east
    min_separation_route_m: float | None = None
    min_separation_final_m: float | None = None
    arrival_s: float | None = None
    #: The pairs apart by d_safe but not by the planned margin too (a plan kept only when no
    #: assignment gives every pair the margin), as the causes' sentences; empty: the full margin.
    short_of_margin: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return self.x is not None


def _names(problem: CoordinationProblem) -> list[str]:
    return [u.name for u in problem.scenario.doc.uav]


def _gate_radius(problem: CoordinationProblem, factor: float, turn_early: bool = False) -> float:
    # At least two cells beyond the terminal radius: the gate must be out of the zone on any grid.
    # ``turn_early``: and two acceptance radii of the mission's vehicle, which turns onto its final
    # leg that far before the gate (then it is on its radial before the zone).
    r_t = problem.approach_radius_m
    acc = ACCEPTANCE_RADIUS_M.get(problem.scenario.doc.mission.profile, 0.0) if turn_early else 0.0
    return max(factor * r_t, r_t + 2.0 * problem.terrain.cell_m, 2.0 * problem.terrain.cell_m, r_t + 2.0 * acc)


def _cost_matrices(problem: CoordinationProblem, rp: RoutePlanner, sets: list[SlotSet], free: np.ndarray):
    """Route length ``(n_uav, n)`` from each UAV to each slot's gate, per slot set (inf: no route)."""
    n, tgt, R = problem.n_uav, problem.target, rp.gate_radius_m
    cache: dict[tuple[int, float], float] = {}
    out = []
    for s in sets:
        C = np.empty((n, len(s.az_rad)))
        for j in range(n):
            for i, az in enumerate(s.az_rad):
                key = (j, round(float(az), 9))
                if key not in cache:
                    b = int(round(az * free.shape[1] / (2 * math.pi))) % free.shape[1]
                    gate = tgt + R * np.array([math.cos(az), math.sin(az)])
                    cache[key] = (rp.distance_m(j, gate) + R) if free[j, b] else math.inf
                C[j, i] = cache[key]
        out.append(C)
    return out


def _ground_speeds(problem: CoordinationProblem, C_az: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rough slowest and fastest ground speeds ``(n_uav, n)`` from each start towards each gate."""
    if problem.wind is None:
        return (np.repeat(problem.vmin[:, None], C_az.shape[1], 1), np.repeat(problem.vmax[:, None], C_az.shape[1], 1))
    # The wind along each start's line to the target (the same for every slot: a ranking, not a timing).
    d = np.broadcast_to((problem.target - problem.starts)[:, None, :], C_az.shape + (2,))
    u = d / np.maximum(np.hypot(d[..., 0], d[..., 1]), 1e-9)[..., None]
    along = u[..., 0] * problem.wind_e_m_s + u[..., 1] * problem.wind_n_m_s
    return problem.vmin[:, None] + along, problem.vmax[:, None] + along


#: A gate this close (rad) to one a UAV's route could not be fitted to is not given to it again.
BAN_RAD = math.radians(4.0)
#: Builds tried per gate radius.
BUILDS_PER_RADIUS = 4
#: Builds (slot assignments) one construction tries at most, over all its gate radii.
MAX_BUILDS = 12
#: Builds tried after the first plan whose final leg is too short for the turn onto it.
TURN_RETRIES = 6


def _assign(problem: CoordinationProblem, rp: RoutePlanner, sets: list[SlotSet], free: np.ndarray,
            mats: list[np.ndarray] | None = None, banned: tuple = ()):
    """Slot sets and assignments ranked: ``[(total, slot set, assignment)]``.  Two rankings are
    merged: by total route length (LSA), and by route length plus the shortfall of the routes
    too short to arrive with the team (LSA on the timing-aware cost), so a UAV near the target
    takes a slot farther round instead of a stretch it may not be able to fly."""
    mats = _cost_matrices(problem, rp, sets, free) if mats is None else mats
    plain, timed = [], []
    for s, C in zip(sets, mats):
        for j, az in banned:  # a UAV whose route could not be fitted to a gate there: not again
            near = np.abs((s.az_rad - az + math.pi) % (2 * math.pi) - math.pi) < BAN_RAD
            C = np.where(np.arange(C.shape[0])[:, None] == j, np.where(near[None], np.inf, C), C)
        big = np.where(np.isfinite(C), C, 1e12)
        rows, cols = min_cost_assignment(big)
        plain.append((float(big[rows, cols].sum()), s, cols))
        g_slow, g_fast = _ground_speeds(problem, np.repeat(s.az_rad[None], problem.n_uav, 0))
        t_need = float(np.max(np.where(np.isfinite(C[rows, cols]), C[rows, cols] / g_fast[rows, cols], 0.0)))
        short = np.maximum(t_need * g_slow - C, 0.0)
        big2 = np.where(np.isfinite(C), C + 3.0 * short, 1e12)
        rows2, cols2 = min_cost_assignment(big2)
        timed.append((float(big2[rows2, cols2].sum()), float(big[rows2, cols2].sum()), s, cols2))
    plain.sort(key=lambda r: r[0])
    timed.sort(key=lambda r: r[0])
    out, seen = [], set()
    for a, b in zip(plain, timed):
        for total, s, cols in (a, (b[1], b[2], b[3])):
            key = (tuple(np.round(s.az_rad, 6)), tuple(cols))
            if key not in seen:
                seen.add(key)
                out.append((total, s, cols))
    return out


def _encode(problem: CoordinationProblem, wp: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Waypoints ``(n_uav, K + 2, 2)`` and free speeds ``(n_uav, K)`` as a design vector."""
    n, k = problem.n_uav, problem.n_free
    out = np.empty((n, k, 3))
    d = np.diff(wp[:, :-1], axis=1)  # the K free segments
    h = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    lo = problem.lower.reshape(n, k, 3)
    hi = problem.upper.reshape(n, k, 3)
    out[:, :, 0] = np.hypot(d[..., 0], d[..., 1])
    turn = np.empty((n, k))
    turn[:, 1:] = (np.diff(h, axis=1) + 180.0) % 360.0 - 180.0
    mid = 0.5 * (lo[:, 0, 1] + hi[:, 0, 1])
    turn[:, 0] = mid + (h[:, 0] - mid + 180.0) % 360.0 - 180.0
    out[:, :, 1] = turn
    out[:, :, 2] = speeds
    return np.clip(out, lo, hi).ravel()


def needed_free_waypoints(problem: CoordinationProblem, rp: RoutePlanner, routes: list[np.ndarray],
                          start_k: int = 1) -> list[int | None]:
    """The fewest free waypoints each UAV's route fits in (None: more than :data:`MAX_FREE_WAYPOINTS`)."""
    out = []
    for j, route in enumerate(routes):
        k_min = max(start_k, int(math.ceil(float(np.hypot(*np.diff(route, axis=0).T).sum()) / rp.seg_hi)))
        out.append(next((k for k in range(k_min, MAX_FREE_WAYPOINTS + 1) if rp.fit(j, route, k, thorough=False) is not None), None))
    return out


def proven_window_cause(problem: CoordinationProblem) -> Cause | None:
    """A cause when no path at all can give a common arrival: one UAV's
    straight distance at its top ground speed arrives after another's longest
    possible path (K segments at their longest, then the farthest the map
    allows for the last leg) at its lowest ground speed."""
    if problem.n_uav < 2:
        return None
    wind = 0.0 if problem.wind is None else float(np.hypot(problem.wind_e_m_s, problem.wind_n_m_s))
    w, s_, e, n_ = problem.terrain.extent_m
    corners = np.array([[w, s_], [w, n_], [e, s_], [e, n_]])
    reach = float(np.hypot(*(corners - problem.target).T).max())
    d = np.hypot(*(problem.starts - problem.target).T)
    fast = np.maximum(np.maximum(problem.vmax, problem.v0), problem.vf) + wind
    slow = np.maximum(np.minimum(np.minimum(problem.vmin, problem.v0), problem.vf) - wind, 0.1)
    # The last leg is no longer than the farthest the map reaches from the target, nor than the
    # way back past the start (the K segments reach at most K * hi from it).
    seg_hi = problem.scenario.doc.path.seg_length_m[1]
    lmax = np.minimum(problem.n_free * seg_hi + reach, d + 2.0 * problem.n_free * seg_hi)
    early, late = d / fast, lmax / slow
    i, j = int(np.argmax(early)), int(np.argmin(late))
    if early[i] <= late[j]:
        return None
    names = _names(problem)
    return Cause("arrival windows", (
        f"arrival windows: {names[i]} cannot arrive before {early[i]:.0f} s ({d[i]:.0f} m in a straight line at "
        f"up to {fast[i]:g} m/s over the ground) and {names[j]} not after {late[j]:.0f} s (its longest possible "
        f"path, {lmax[j]:.0f} m: {problem.n_free} segments of up to {problem.scenario.doc.path.seg_length_m[1]:g} m "
        f"and the last leg, at down to {slow[j]:g} m/s): no common arrival exists; widen the speed ranges, move "
        f"the starts, or allow more or longer segments"), (i, j))


def _slots_at(problem: CoordinationProblem, R: float, gap: float) -> tuple[np.ndarray, list[SlotSet]]:
    """The open azimuths at gate radius ``R`` (shape (N, n_az)) and the slot sets
    they hold; a lone UAV gets up to 24 open single slots."""
    free = open_azimuths(problem, R, 2.0 * problem.terrain.cell_m)
    if problem.n_uav > 1:
        return free, slot_sets(free.all(axis=0), problem.n_uav, gap)
    return free, [SlotSet(np.array([2 * math.pi * i / free.shape[1]]), 2 * math.pi)
                  for i in np.flatnonzero(free[0])[:: max(1, free.shape[1] // 24)]]


def construct(problem: CoordinationProblem, margin_m: float, max_builds: int | None = None) -> Construction:
    """Build a coordinated plan for ``problem`` with planned clearance
    ``margin_m`` above d_safe (see :mod:`.separation`), or say why not.
    ``max_builds`` (default :data:`MAX_BUILDS`): the slot assignments tried at
    most, over every gate radius; a count, not a time, so the same scenario
    gives the same plan on every machine."""
    n = problem.n_uav
    proven = proven_window_cause(problem)
    if proven is not None:
        return Construction(None, [proven])
    gap = min_gap_rad(problem.d_safe_m, problem.approach_radius_m) if n > 1 else 0.0
    causes: list[Cause] = []
    reduced: Construction | None = None  # the best plan apart by d_safe but short of the margin
    budget, builds = (MAX_BUILDS if max_builds is None else max_builds), 0
    # The gates clear of the vehicle's early turn first; without that room, as close as the grid allows.
    pairs = [(f, _gate_radius(problem, f, True)) for f in GATE_FACTORS] + [(f, _gate_radius(problem, f))
                                                                         for f in GATE_FACTORS]
    # A fixed wing's plan whose final leg cannot hold the turn onto it (turn_fit) is kept aside,
    # and the gates moved out for it.
    short = TurnShortPlans(problem)
    i = 0
    while i < len(pairs):
        (factor, R), i = pairs[i], i + 1
        if builds >= budget:
            break
        if any(r == R for _, r in pairs[:i - 1]):
            continue
        rp = RoutePlanner(problem, R)
        free, sets = _slots_at(problem, R, gap)
        if not sets:
            if not any(c.kind == "terminal geometry" for c in causes):  # the limits are asked once
                causes.append(_terminal_cause(problem, free.all(axis=0), R, factor, rp))
            continue
        mats = _cost_matrices(problem, rp, sets, free)
        banned: list[tuple[int, float]] = []
        tried: set = set()
        again = short.again_at(free)
        for _ in range(BUILDS_PER_RADIUS):
            if builds >= budget:
                causes.append(Cause("separation", f"no plan was constructed in {budget} slot assignments "
                                                  f"(the constructive planner's limit)"))
                break
            # Re-ranked after each failed build, without the gates a route could not be fitted to.
            if again:
                az = again.pop()
            else:
                fresh = [(total, s, cols) for total, s, cols in _assign(problem, rp, sets, free, mats, tuple(banned))
                         if tuple(np.round(np.degrees(s.az_rad[cols]))) not in tried]
                if not fresh:
                    break
                total, s, cols = fresh[0]
                if total >= 1e12:  # no route to any gate left: enclosed, unless the bans closed them (causes say)
                    if not banned:
                        causes.append(_enclosed_cause(problem, rp))
                    break
                az = s.az_rad[cols]
            tried.add(tuple(np.round(np.degrees(az))))
            result = _build(problem, rp, az, margin_m)
            builds += 1
            if isinstance(result, Construction):
                if not result.short_of_margin and short.offer(result, az):
                    if short.first:  # a flyable plan in hand: a few more tries for one on time
                        budget = min(budget, builds + TURN_RETRIES)
                    pairs[i:i] = [(factor, r) for r in short.wider_gates(R, [r for _, r in pairs])]
                    break
                if not result.short_of_margin:
                    return result
                if reduced is None or result.min_separation_route_m > reduced.min_separation_route_m:
                    reduced = result
                continue
            causes.extend(result)
            banned.extend((j, float(az[j])) for c in result if isinstance(c, _FitCause) for j in c.uavs)
    if short.best is not None:
        return short.best  # the missions warn which UAV is off the planned time (missions.build)
    if reduced is not None:
        log.warning("%s: the constructed plan keeps d_safe but not all of separation_margin_m = %g m: %s",
                    problem.scenario.name, margin_m, "; ".join(reduced.short_of_margin[:3]))
        return reduced
    return Construction(None, _dedupe([_with_needed_k(problem, c) for c in causes]))


def _with_needed_k(problem: CoordinationProblem, c: Cause) -> Cause:
    """A fit failure completed with the number of free waypoints its routes need."""
    if not isinstance(c, _FitCause) or c.rp is None:
        return c
    need = needed_free_waypoints(problem, c.rp, list(c.routes), start_k=problem.n_free + 1)
    names = _names(problem)
    worst = None if any(k is None for k in need) else max(need)
    who = ", ".join(f"{names[j]} needs {'more than ' + str(MAX_FREE_WAYPOINTS) if k is None else k}"
                    for j, k in zip(c.uavs, need))
    fix = f"set path.free_waypoints = {worst} or \"auto\"" if worst else "allow longer segments or sharper turns"
    return Cause(c.kind, f"{c.message} ({who}); {fix}", c.uavs)


def _dedupe(causes: list[Cause]) -> list[Cause]:
    seen, out = set(), []
    order = ["enclosed start", "terminal geometry", "arrival windows", "free waypoints", "separation"]
    for c in sorted(causes, key=lambda c: order.index(c.kind) if c.kind in order else 99):
        key = (c.kind, c.uavs)
        if key not in seen:
            seen.add(key)
            out.append(c)
    return out


def _terminal_cause(problem: CoordinationProblem, free: np.ndarray, R: float, factor: float,
                    rp: RoutePlanner) -> Cause:
    n = problem.n_uav
    explicit = problem.scenario.doc.coordination.terminal_radius_m is not None
    team, d_max = terminal_limits(problem, factor, 2.0 * problem.terrain.cell_m, explicit)
    need = math.degrees(min_gap_rad(problem.d_safe_m, problem.approach_radius_m))
    fix = [f"at most {team} UAV{' fits' if team == 1 else 's fit'} at d_safe = {problem.d_safe_m:g} m"]
    if d_max is not None and d_max >= 1.0:
        fix.append(f"{n} UAVs fit with d_safe <= {math.floor(d_max):.0f} m")
    msg = (f"terminal geometry: the open water around the target holds no {n} final approaches "
           f"{need:.1f}° apart (the chord d_safe = {problem.d_safe_m:g} m at the terminal radius "
           f"{problem.approach_radius_m:.0f} m); open approach sectors out to {R:.0f} m: {sectors_text(free)} "
           f"(degrees counter-clockwise from east); " + " or ".join(fix))
    return Cause("terminal geometry", msg)


def _enclosed_cause(problem: CoordinationProblem, rp: RoutePlanner) -> Cause:
    names = _names(problem)
    bad = []
    for j in range(problem.n_uav):
        reach = [rp.distance_m(j, problem.target + rp.gate_radius_m * np.array([math.cos(a), math.sin(a)]))
                 for a in np.linspace(0, 2 * math.pi, 16, endpoint=False)]
        if not np.isfinite(reach).any():
            bad.append(j)
    if not bad:
        return Cause("separation", "no assignment of the UAVs to the approach slots has a route for every UAV")
    share = ", ".join(f"{names[j]} ({100 * rp.reachable_fraction(j):.1f} % of the open water)" for j in bad)
    return Cause("enclosed start", f"enclosed start: no obstacle-free route leads from the start of {share} "
                 f"to the water around the target; move the start, or lower the obstacles (flight alt_m, "
                 f"vertical_clearance_m, margin_m)", tuple(bad))


def _fit_one(problem: CoordinationProblem, rp: RoutePlanner, j: int, az: float):
    """UAV ``j``'s route and fit to the slot at azimuth ``az``: the gate at the
    gate radius, else farther out on the same radial while it is open (the turn
    onto the final leg is free, so a gate out on the radial often saves the
    route a corner).  ``(fit, route)``; fit None when none fits."""
    # Another slot assignment at this gate radius gives a UAV the same slot again: its route and fit
    # are the same (deterministic), so they are kept on the route planner.
    memo = rp.__dict__.setdefault("_fit_one_memo", {})
    key = (j, az)
    if key not in memo:
        memo[key] = _fit_one_new(problem, rp, j, az)
    return memo[key]


def _fit_one_new(problem: CoordinationProblem, rp: RoutePlanner, j: int, az: float):
    u = np.array([math.cos(az), math.sin(az)])
    R0 = rp.gate_radius_m
    far = float(np.hypot(*(problem.starts[j] - problem.target)))
    radii = [R0] + [R0 + f * (far - R0) for f in (0.25, 0.45, 0.65)] if far > R0 + rp.seg_lo else [R0]
    first = None
    mask = problem.route_masks[j]
    for R in radii:
        gate = problem.target + R * u
        if R > R0 and not ray_free(mask, problem, np.array([az]), 0.0, R + 0.5 * rp.seg_lo)[0]:
            break
        route = rp.route(j, gate)
        if route is None:
            continue
        first = route if first is None else first
        f = rp.fit(j, route, problem.n_free)
        if f is not None:
            return f, route
    return None, first


def _fit_all(problem: CoordinationProblem, rp: RoutePlanner, az: np.ndarray):
    """Routes and fits for every UAV: ``(fits, routes, causes)``."""
    names = _names(problem)
    fits, routes, causes = [], [], []
    for j in range(problem.n_uav):
        f, route = _fit_one(problem, rp, j, float(az[j]))
        if route is None:
            return None, None, [_enclosed_cause(problem, rp)]
        routes.append(route)
        fits.append(f)
    bad = [j for j, f in enumerate(fits) if f is None]
    if bad:
        # How many waypoints they would need is asked once, at the end (construct()).
        who = ", ".join(names[j] for j in bad)
        msg = (f"free waypoints: {problem.n_free} free waypoint(s) cannot hold the obstacle-free route of "
               f"{who} within seg_length_m = {list(problem.scenario.doc.path.seg_length_m)} and seg_angle_deg = "
               f"{list(problem.scenario.doc.path.seg_angle_deg)}")
        causes.append(_FitCause("free waypoints", msg, tuple(bad), rp, tuple(routes[j] for j in bad)))
        return None, routes, causes
    return fits, routes, causes


def _waypoints(problem: CoordinationProblem, fits) -> np.ndarray:
    wp = np.empty((problem.n_uav, problem.n_free + 2, 2))
    for j, f in enumerate(fits):
        wp[j, :-1] = f.points_m
        wp[j, -1] = problem.target
    return wp


def _stretch(problem: CoordinationProblem, rp: RoutePlanner, fits, routes):
    """Fits whose windows meet: the UAVs too short to arrive as late as the
    latest earliest arrival get longer paths.  ``(fits, windows, causes)``."""
    names = _names(problem)
    for _ in range(3):
        wp = _waypoints(problem, fits)
        early, late = windows_s(problem, wp)
        need = float(early.max())
        short = [j for j in range(problem.n_uav) if late[j] < need]
        if not short:
            return fits, (early, late), []
        for j in short:
            goal = fits[j].length_m * (need / late[j]) * 1.03 + 2.0 * rp.seg_lo * 0.01
            f = rp.fit(j, fits[j].points_m, problem.n_free, length_goal_m=goal)
            if f is None:
                f = rp.fit(j, routes[j], problem.n_free, length_goal_m=goal)
            if f is None:
                f = _stretch_out(problem, rp, j, fits[j], goal, need / late[j])
            if f is None:
                far = int(np.argmax(early))
                L = [float(np.hypot(*np.diff(_waypoints(problem, fits)[i], axis=0).T).sum()) for i in (far, j)]
                u, w = problem.scenario.doc.uav[far], problem.scenario.doc.uav[j]
                msg = (f"arrival windows: {names[far]} cannot arrive before {early[far]:.0f} s (its shortest "
                       f"obstacle-free route, {L[0]:.0f} m, at up to {u.speed_max_m_s:g} m/s) and {names[j]} not "
                       f"after {late[j]:.0f} s ({L[1]:.0f} m at down to {w.speed_min_m_s:g} m/s; no path within "
                       f"{problem.n_free} free segments of {rp.seg_lo:g}..{rp.seg_hi:g} m is the {goal:.0f} m it "
                       f"would need); windows [{early[far]:.0f}, {late[far]:.0f}] s and [{early[j]:.0f}, "
                       f"{late[j]:.0f}] s do not meet: widen the speed ranges, move the starts, or allow more "
                       f"or longer segments")
                return None, None, [Cause("arrival windows", msg, (far, j))]
            fits[j] = f
    return None, None, [Cause("arrival windows", "arrival windows: the routes could not be stretched to a "
                                                  "common arrival time")]


def _stretch_out(problem: CoordinationProblem, rp: RoutePlanner, j: int, fit, goal_m: float, ratio: float):
    """A longer path for UAV ``j`` by its gate farther out on the same radial (the final leg is
    not a free segment: its length is free, and a gate beyond the target from the start adds
    twice what it moves), for a whole path ``ratio`` times as long as now; None if none fits."""
    gate = fit.points_m[-1]
    R0 = float(np.hypot(*(gate - problem.target)))
    if R0 <= 0:
        return None
    u = (gate - problem.target) / R0
    total = (fit.length_m + R0) * ratio * 1.03
    step = max(rp.seg_lo, 0.25 * (total - fit.length_m - R0))
    az = np.array([math.atan2(u[1], u[0])])
    for k in range(1, 9):
        R = R0 + k * step
        if not ray_free(problem.route_masks[j], problem, az, 0.0, R + 0.5 * rp.seg_lo)[0]:
            return None
        route = rp.route(j, problem.target + R * u)
        if route is None:
            continue
        f = rp.fit(j, route, problem.n_free, length_goal_m=max(total - R, 0.0), thorough=False)
        if f is not None and f.length_m + R >= total - 1e-6:
            return f
    return None


def _schedule(problem: CoordinationProblem, wp: np.ndarray, T: np.ndarray, beta: np.ndarray):
    v = speeds_for(problem, wp, T, beta)
    full = np.concatenate([problem.v0[:, None], v, problem.vf[:, None]], axis=1)
    return v, paths_from_waypoints(wp, full, problem.wind)


def _score(conflicts, wishes=()) -> float:
    """Conflicts weigh a thousand times a wish (the margin on the final legs)."""
    return 1000.0 * float(sum(c.deficit_m for c in conflicts)) + float(sum(c.deficit_m for c in wishes))


def _resolve(problem: CoordinationProblem, wp: np.ndarray, T0: float, margin_m: float):
    """Speeds with every pair apart: tilts and small arrival shifts, greedily,
    worst conflict first; once none is left, the same moves widen the final
    legs' separation towards the margin too (staggered crossings of the terminal
    radius) while they keep every pair apart.  ``(speeds, paths, conflicts left, tracks)``."""
    n = problem.n_uav
    beta, T = np.zeros(n), np.full(n, T0)
    shift = 0.25 * min(problem.arrival_tolerance_s, 0.001 * T0)
    v, paths = _schedule(problem, wp, T, beta)
    tracks = Tracks(problem, paths, step_s=min(0.25, problem.dt_s))

    def state(tr):
        conf = pair_conflicts(tr, margin_m)
        wish = pair_conflicts(tr, margin_m, final_margin=True)
        return conf, wish

    conf, wish = state(tracks)
    for _ in range(4 * n):
        target = conf[0] if conf else (wish[0] if wish else None)
        if target is None:
            break
        best = None
        for u in (target.a, target.b):
            # Arrival shifts only against a conflict: a wish is met by speed shapes alone.
            moves = ((0.5, 0), (-0.5, 0), (1.0, 0), (-1.0, 0)) + (((0, 1), (0, -1)) if conf else ())
            for db, dt in moves:
                b2, T2 = beta.copy(), T.copy()
                b2[u] = float(np.clip(beta[u] + db, -1.0, 1.0))
                T2[u] = T0 + dt * shift
                if b2[u] == beta[u] and T2[u] == T[u]:
                    continue
                _, p2 = _schedule(problem, wp, T2, b2)
                tr2 = tracks.replace(u, p2)
                rest = [c for c in conf if u not in (c.a, c.b)]
                rest_w = [c for c in wish if u not in (c.a, c.b)]
                s = _score(rest + pair_conflicts(tr2, margin_m, only=u),
                           rest_w + pair_conflicts(tr2, margin_m, only=u, final_margin=True))
                if best is None or s < best[0]:
                    best = (s, b2, T2, tr2)
        if best is None or best[0] >= _score(conf, wish) - 1e-9:
            break
        _, beta, T, tracks = best
        conf, wish = state(tracks)
    v, paths = _schedule(problem, wp, T, beta)
    return v, paths, conf, tracks


def _build(problem: CoordinationProblem, rp: RoutePlanner, az: np.ndarray, margin_m: float):
    """One slot assignment ``az (n_uav,)`` to a Construction, or a list of causes."""
    fits, routes, causes = _fit_all(problem, rp, az)
    if fits is None:
        return causes
    fits, win, causes = _stretch(problem, rp, fits, routes)
    if fits is None:
        return causes
    wp = _waypoints(problem, fits)
    T0 = common_arrival_s(problem, wp, *win)
    v, paths, conf, tracks = _resolve(problem, wp, T0, margin_m)
    names = _names(problem)

    def sentence(c) -> str:
        return (f"{names[c.a]} and {names[c.b]} come within {c.distance_m:.0f} m (required {c.required_m:.0f} m: "
                f"d_safe plus separation_margin_m) at t = {c.t_s:.0f} s near E{c.where_m[0]:.0f} "
                f"N{c.where_m[1]:.0f} m on their routes")

    short: tuple[str, ...] = ()
    if conf:
        hard = pair_conflicts(tracks, 0.0)
        if hard:
            c = conf[0]
            return [Cause("separation", f"separation: {sentence(c)} ({len(conf)} pair(s))", (c.a, c.b))]
        # Every pair keeps d_safe; some not the margin beyond it: kept if nothing better is built.
        short = tuple(sentence(c) for c in conf)
    x = _encode(problem, wp, v)
    terms = problem.terms(x[None])[0]
    if terms[1] != 0 or terms[3] != 0:
        log.info("constructed plan rejected by the cost: f2 = %g, f4 = %g", terms[1], terms[3])
        return [Cause("separation", f"the constructed plan fails the cost's own check (f2 = {terms[1]:g}, "
                                    f"f4 = {terms[3]:g})")]
    route_sep, final_sep = min_separation_m(tracks)
    return Construction(x, [], rp.gate_radius_m, np.degrees(az) % 360.0, route_sep, final_sep,
                        float(paths.arrival_s.max()), short)
