"""The checks of one UAV's flown track against its planned path.

:func:`_uav_checks` finds the track's closest passes of the waypoints
(:func:`_find_passes`), the part of it that flies the plan (start pass to
arrival) and runs the six per-UAV checks, one function each, in report
order: :func:`_timing_check` (per-waypoint time error; a mission file
whose coordinated legs are not the plan's fails it,
:func:`_legs_differ`), :func:`_cross_track_check`,
:func:`_altitude_check`, :func:`_terrain_check` (distance to the grown
obstacles at the altitude flown, :class:`_TerrainField`),
:func:`_speed_check` and :func:`_coverage_check`.  The fleet's checks are
in :mod:`~uavmission.validate.checks`.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from ._util import _polyline_distance, project_to_segments
from ..errors import TrackGapWarning
from .plan import PlannedUav, Thresholds, ValidationPlan
from .refly import MissionLegs
from .results import CheckResult, UavReport, _num, _where

_ON_POINT_M = 1.0  # a sample this close to a waypoint is on it


@dataclass
class _Pass:
    """A closest pass of a waypoint: its time, the miss distance and the
    track segment (sample ``seg`` to ``seg + 1``) it is on."""

    t_s: float
    miss_m: float
    seg: int


def _find_passes(t, e, n, points: np.ndarray, radius: float, max_gap_s: float) -> list[_Pass | None]:
    """Closest approach to each point in order: the first pass within
    ``radius`` after the previous point's (for the start point: the pass
    nearest t = 0).  The track is taken as straight between samples, except
    across a gap longer than ``max_gap_s`` (not observed: only its two
    samples count, :func:`~uavmission.validate._util.project_to_segments`
    with ``ends_only``)."""
    out: list[_Pass | None] = []
    N = t.size
    if N == 0:
        return [None] * len(points)
    if N == 1:
        for p in points:
            d = float(math.hypot(e[0] - p[0], n[0] - p[1]))
            out.append(_Pass(float(t[0]), d, 0) if d <= radius else None)
        return out
    ax, ay = e[:-1], n[:-1]
    bx, by = e[1:], n[1:]
    ok_seg = np.diff(t) <= max_gap_s
    i0 = 0
    for k, p in enumerate(points):
        # Across a gap (not ok_seg): only the samples.
        f, d = project_to_segments(p[0], p[1], ax, ay, bx, by, ends_only=~ok_seg)
        d[:i0] = np.inf
        within = d <= radius
        if not within.any():
            out.append(None)
            continue
        idx = np.flatnonzero(within)
        breaks = np.flatnonzero(np.diff(idx) > 1)
        starts = np.concatenate([[idx[0]], idx[breaks + 1]])
        ends = np.concatenate([idx[breaks], [idx[-1]]])
        if k == 0:
            # The pass nearest the coordinated start (t = 0).
            tmid = np.array([0.0 if t[a] <= 0.0 <= t[b + 1] else min(abs(t[a]), abs(t[b + 1]))
                             for a, b in zip(starts, ends)])
            r = int(np.argmin(np.abs(tmid)))
        else:
            r = 0
        a, b = starts[r], ends[r]
        j = a + int(np.argmin(d[a:b + 1]))
        # A nearest point at the end of the track or at the edge of a gap is
        # not a pass (the vehicle was still closing in) unless it is on the point.
        at_end = (f[j] >= 1.0 and (j + 1 == N - 1 or not ok_seg[j + 1] or not ok_seg[j])) or \
                 (f[j] <= 0.0 and (j == 0 or not ok_seg[j - 1] or not ok_seg[j]))
        if at_end and d[j] > _ON_POINT_M:
            out.append(None)
            i0 = j
            continue
        out.append(_Pass(float(t[j] + f[j] * (t[j + 1] - t[j])), float(d[j]), j))
        i0 = j
    return out


def _recorded_start_pass(t, e, n, start: np.ndarray, radius: float, max_gap_s: float) -> _Pass | None:
    """The start pass at the recorded start (t = 0) of a log that begins after it (a coordinator's
    own log opens a second or two after the go instant): when its first position, within
    ``max_gap_s`` of 0, is within ``radius`` of the start point.  The miss is that distance (what
    the log shows of it)."""
    i = int(np.searchsorted(t, 0.0))
    if i >= t.size or t[i] > max_gap_s or (i > 0 and t[i - 1] > -max_gap_s):
        return None  # the log shows the start (or a gap around it): the geometric pass decides
    d = float(math.hypot(e[i] - start[0], n[i] - start[1]))
    return _Pass(0.0, d, i) if d <= radius else None


_ALT_STEP_M = 5.0


class _TerrainField:
    """The distance from points to the terrain at or above ``alt − clearance``, per altitude:
    exact (:class:`~uavmission.clearance.TerrainClearance`, the sub-cells' squares and the map's
    edge, what the planner holds its legs to) wherever it is below the limit and a little more;
    beyond that, the distance of the point's cell centre to the nearest solid cell
    (:meth:`~uavmission.terrain.Terrain.clear_distance_m`), at least that much."""

    def __init__(self, terrain, clearance_m: float, limit_m: float = 0.0):
        self.terrain = terrain
        self.clearance_m = clearance_m
        self.limit_m = float(limit_m or 0.0)
        self._cache: dict[float, tuple] = {}

    def _fields(self, alt_m: float):
        if alt_m not in self._cache:
            from ..clearance import TerrainClearance

            self._cache[alt_m] = (self.terrain.clear_distance_m(alt_m, self.clearance_m),
                                  TerrainClearance(self.terrain, alt_m, self.clearance_m, self.limit_m))
        return self._cache[alt_m]

    def at(self, alt_m: float, e: np.ndarray, n: np.ndarray) -> np.ndarray:
        dist, exact = self._fields(alt_m)
        row, col = self.terrain.cell_index(e, n)
        ny, nx = self.terrain.shape
        coarse = dist[np.clip(row, 0, ny - 1), np.clip(col, 0, nx - 1)]
        d = exact.distance_m(np.column_stack([np.ravel(e), np.ravel(n)])).reshape(np.shape(e))
        v = np.where(np.isfinite(d), d, np.maximum(coarse, exact.required_m))
        return np.where(self.terrain.contains(e, n), v, 0.0)  # off the map counts as an obstacle (f2)


def _densify(t, e, n, step_m: float, max_gap_s: float):
    """Points along the track at most ``step_m`` apart (not across gaps)."""
    if t.size < 2:
        return t, e, n
    seg = np.hypot(np.diff(e), np.diff(n))
    k = np.where(np.diff(t) <= max_gap_s, np.maximum(1, np.ceil(seg / step_m)).astype(int), 1)
    ts, es, ns = [t[:1]], [e[:1]], [n[:1]]
    for i in np.flatnonzero(k > 1):
        f = np.arange(1, k[i]) / k[i]
        ts.append(t[i] + f * (t[i + 1] - t[i]))
        es.append(e[i] + f * (e[i + 1] - e[i]))
        ns.append(n[i] + f * (n[i + 1] - n[i]))
    ts.append(t[1:])
    es.append(e[1:])
    ns.append(n[1:])
    tt, ee, nn = np.concatenate(ts), np.concatenate(es), np.concatenate(ns)
    o = np.argsort(tt, kind="stable")
    return tt[o], ee[o], nn[o]


def _leg_at(passes: list[_Pass | None], t: float, n_leg: int) -> int:
    passed = sum(1 for p in passes[1:] if p is not None and p.t_s <= t)
    return int(min(passed, n_leg - 1))


def _alt_limit(plan: ValidationPlan, u: PlannedUav, th: Thresholds) -> str:
    top = max(plan.target_alt_m(u), u.alt_m)
    band = _num(u.alt_m) + (f"..{_num(top)}" if top > u.alt_m else "")
    return f"{band} m (+-{_num(th.max_alt_error_m)})"


def _altitude_check(plan: ValidationPlan, u: PlannedUav, tr: dict[str, np.ndarray], passes: list[_Pass | None],
                    legs: MissionLegs | None, th: Thresholds) -> CheckResult:
    """Every coordinated waypoint's altitude (AMSL) against the plan: not
    more than ``max_alt_error_m`` below ``alt_m``, nor above it (at the
    target: above its layered altitude ``alt_m + target_layer_m × rank``).
    Of a re-fly: the NAV_WAYPOINT items of the mission file (frame resolved
    to AMSL); otherwise the flown altitude at each waypoint's pass."""
    name, tol = u.name, th.max_alt_error_m
    lim = _alt_limit(plan, u, th)
    layered = max(plan.target_alt_m(u), u.alt_m)
    rows = []  # (waypoint, alt, east, north, t or None, what, is the target)
    if legs is not None:
        last = legs.alt_m.size - 1
        for k in range(legs.alt_m.size):
            rows.append((k, float(legs.alt_m[k]), float(legs.points_m[k, 0]), float(legs.points_m[k, 1]), None,
                         f"NAV_WAYPOINT item {legs.nav_seq[k]} of {legs.path.name}", k >= u.n_leg or k == last))
    else:
        for k, p in enumerate(passes):
            if p is None:
                continue
            tq = np.array([p.t_s])
            e, n = (float(np.interp(tq, tr["t_s"], tr[c])[0]) for c in ("east_m", "north_m"))
            a = float(np.interp(tq, tr["t_s"], tr["alt_m"])[0])
            rows.append((k, a, e, n, p.t_s, f"flown at t = {p.t_s:.1f} s", k == u.n_leg))
    if not rows:
        return CheckResult("altitude", name, False, None, tol, "m", lim, None,
                           f"{name}: no waypoint passed, no altitude to check")
    errs = []
    for k, a, e, n, t, what, target in rows:
        top = layered if target else u.alt_m
        errs.append(a - u.alt_m if a < u.alt_m else max(0.0, a - top))
    errs = np.array(errs)
    i = int(np.flatnonzero(np.abs(errs) >= np.abs(errs).max() - 1e-9)[0])
    k, a, e, n, t, what, target = rows[i]
    err = float(errs[i])
    n_wp = u.t_s.size
    wh = _where(plan, t, e, n, waypoint=k if k < n_wp else None, leg=k - 1 if k > 0 else None)
    if err < 0:
        msg = f"{name}: waypoint {k} ({what}) at {a:.1f} m AMSL, {-err:.1f} m below the planned {_num(u.alt_m)} m"
    elif err > 0:
        top = layered if target else u.alt_m
        msg = (f"{name}: waypoint {k} ({what}) at {a:.1f} m AMSL, {err:.1f} m above the planned {_num(top)} m"
               + (" (the target's layered altitude)" if target and layered > u.alt_m else ""))
    else:
        alts = [r[1] for r in rows]
        src = "in the mission file" if legs is not None else "flown"
        msg = (f"{name}: waypoint altitudes {src} {min(alts):.1f}..{max(alts):.1f} m AMSL, within the plan's "
               f"{_num(u.alt_m)} m" + (f" (target layered to {_num(layered)} m)" if layered > u.alt_m else ""))
    return CheckResult("altitude", name, bool(np.all(np.abs(errs) <= tol)), abs(err), tol, "m", lim, wh, msg)


def _no_track_report(plan: ValidationPlan, u: PlannedUav, th: Thresholds, source: str) -> UavReport:
    """Every check of a UAV without positions: failed, nothing measured."""
    name, prof = u.name, u.profile
    results: list[CheckResult] = []
    msg = f"{name}: no positions in the {source}"
    for c, unit, limit, thr in (("timing", "s", f"<= {_num(th.max_time_error_s)} s", th.max_time_error_s),
                                ("cross_track", "m", f"<= {_num(th.max_cross_track_m)} m", th.max_cross_track_m),
                                ("altitude", "m", _alt_limit(plan, u, th), th.max_alt_error_m),
                                ("terrain", "m", f"> {_num(th.min_obstacle_distance_m)} m",
                                 th.min_obstacle_distance_m),
                                ("speed", "m/s", f"{_num(prof.speed_min_m_s)}..{_num(prof.speed_max_m_s)} m/s", None),
                                ("coverage", "s", f"<= {_num(th.max_gap_s)} s", th.max_gap_s)):
        results.append(CheckResult(c, name, False, None, thr, unit, limit, None, msg))
    nan = np.full(u.t_s.size, np.nan)
    return UavReport(name, u.sysid, source, tuple(results), u.t_s.copy(), nan, nan.copy())


@dataclass(frozen=True, eq=False)
class _Flown:
    """One UAV's flown track (columns ``(n,)``), its passes of the plan's
    waypoints (within ``radius``) and ``w`` ``(n,)``, the samples of the
    part that flies the plan: start pass (else t = 0) to arrival (else the
    end of the track)."""

    tr: dict[str, np.ndarray]
    passes: list[_Pass | None]
    radius: float
    w: np.ndarray

    @property
    def arrival(self) -> float | None:
        return self.passes[-1].t_s if self.passes[-1] is not None else None

    def part(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """t, east, north ``(n_w,)`` of the part that flies the plan."""
        return self.tr["t_s"][self.w], self.tr["east_m"][self.w], self.tr["north_m"][self.w]


def _plan_part(t: np.ndarray, passes: list[_Pass | None]) -> np.ndarray:
    """The samples ``(n,)`` bool from the start pass (else t = 0) to the
    arrival (else the end); at least the one nearest the start."""
    arrival = passes[-1].t_s if passes[-1] is not None else None
    t_lo = passes[0].t_s if passes[0] is not None else max(0.0, float(t[0]))
    t_hi = arrival if arrival is not None else float(t[-1])
    w = (t >= t_lo - 1e-9) & (t <= t_hi + 1e-9)
    if not w.any():
        w = np.zeros(t.size, bool)
        w[np.argmin(np.abs(t - t_lo))] = True
    return w


def _timing_check(plan: ValidationPlan, u: PlannedUav, fl: _Flown, t_flown: np.ndarray,
                  th: Thresholds) -> CheckResult:
    """The worst time error ``(n_wp,)`` of the waypoint passes; fails when
    a waypoint is not passed.  Names the leg that took longest off plan."""
    name, n_wp, passes, radius = u.name, u.t_s.size, fl.passes, fl.radius
    err = t_flown - u.t_s
    missing = [k for k in range(n_wp) if passes[k] is None]
    lim_t = f"<= {_num(th.max_time_error_s)} s"
    if not np.isfinite(err).any():
        return CheckResult("timing", name, False, None, th.max_time_error_s, "s", lim_t, None,
                           f"{name}: no waypoint reached within {radius:g} m")
    k = int(np.nanargmax(np.abs(err)))
    kk = int(np.flatnonzero(np.abs(err) >= np.abs(err[k]) - 1e-3)[0])  # the first with the worst error
    legerr = np.diff(err)
    leg = int(np.nanargmax(np.abs(legerr))) if np.isfinite(legerr).any() else None
    worst = float(err[kk])
    if leg is None or not abs(legerr[leg]) > 1e-3:  # no leg stands out: the one ending there
        leg = kk - 1 if kk > 0 else None
    where = _where(plan, t_flown[kk], u.waypoints_m[kk, 0], u.waypoints_m[kk, 1], waypoint=kk, leg=leg)
    passed = abs(worst) <= th.max_time_error_s and not missing
    late = "late" if worst > 0 else "early"
    msg = f"{name}: waypoint {kk} reached {abs(worst):.2f} s {late} (planned {u.t_s[kk]:.1f} s)"
    if missing:
        msg = (f"{name}: waypoint(s) {', '.join(map(str, missing))} not passed within {radius:g} m (or not "
               f"observed: in a gap or after the track ends); worst of the others: waypoint {kk} "
               f"{abs(worst):.2f} s {late}")
    if leg is not None and abs(legerr[leg]) > 1e-3:
        dur = u.t_s[leg + 1] - u.t_s[leg]
        msg += (f"; leg {leg} (waypoint {leg} -> {leg + 1}) took {abs(legerr[leg]):.2f} s "
                f"{'more' if legerr[leg] > 0 else 'less'} than its planned {dur:.1f} s")
    return CheckResult("timing", name, passed, abs(worst), th.max_time_error_s, "s", lim_t, where, msg)


def _legs_differ(plan: ValidationPlan, u: PlannedUav, legs: MissionLegs, res: CheckResult) -> CheckResult:
    """The timing result ``res`` failed: the mission file has not the
    plan's number of coordinated legs, whatever the times of the waypoints
    it shares."""
    name = u.name
    if legs.n_leg > u.n_leg:
        k = u.n_leg + 1
        what = (f"{legs.n_leg - u.n_leg} more than the plan's {u.n_leg}: NAV_WAYPOINT item "
                f"{legs.nav_seq[k]} ends a leg {u.n_leg} the plan does not have")
        wh = _where(plan, None, legs.points_m[k, 0], legs.points_m[k, 1], leg=u.n_leg)
    else:
        k = legs.n_leg
        what = (f"{u.n_leg - legs.n_leg} fewer than the plan's {u.n_leg}: its last, NAV_WAYPOINT item "
                f"{legs.nav_seq[k]}, ends leg {k - 1}")
        wh = _where(plan, None, legs.points_m[k, 0], legs.points_m[k, 1], leg=k - 1)
    return replace(res, passed=False, where=wh, message=(
        f"{name}: {legs.path.name} has {legs.n_leg} coordinated legs, {what}; the file does not fly the "
        f"plan's waypoints (of those: " + res.message.removeprefix(f"{name}: ") + ")"))


def _cross_track_check(plan: ValidationPlan, u: PlannedUav, fl: _Flown, th: Thresholds) -> CheckResult:
    """The largest distance of the flown part to the planned path."""
    name = u.name
    tw, ew, nw = fl.part()
    d, _ = _polyline_distance(ew, nw, u.waypoints_m)
    i = int(np.argmax(d))
    legi = _leg_at(fl.passes, tw[i], u.n_leg)
    return CheckResult(
        "cross_track", name, bool(d[i] <= th.max_cross_track_m), float(d[i]), th.max_cross_track_m, "m",
        f"<= {_num(th.max_cross_track_m)} m", _where(plan, tw[i], ew[i], nw[i], leg=legi),
        f"{name}: {d[i]:.1f} m from the planned path at t = {tw[i]:.1f} s (leg {legi})")


def _terrain_check(plan: ValidationPlan, u: PlannedUav, fl: _Flown, terrain_field: _TerrainField | None,
                   th: Thresholds) -> CheckResult:
    """The smallest distance of the flown part (densified to half a cell)
    to the grown obstacles at the altitude flown."""
    name, passes = u.name, fl.passes
    lim = th.min_obstacle_distance_m
    if terrain_field is None:
        return CheckResult("terrain", name, False, None, lim, "m", f"> {_num(lim)} m", None,
                           f"{name}: no terrain to check against")
    tw, ew, nw = fl.part()
    ter = terrain_field.terrain
    td, te, tn = _densify(tw, ew, nw, 0.5 * ter.cell_m, th.max_gap_s)
    # The altitude flown (the mission file's, or the log's), not the
    # plan's: a file edited to fly lower must fail here.  Taken in 5 m
    # steps downwards (conservative) so few distance fields are needed.
    alt_w = fl.tr["alt_m"][fl.w] if "alt_m" in fl.tr else np.full(tw.size, np.nan)
    alt_d = np.interp(td, tw, np.where(np.isfinite(alt_w), alt_w, u.alt_m)) if tw.size else np.zeros(0)
    alt_q = np.floor(alt_d / _ALT_STEP_M) * _ALT_STEP_M
    dist = np.full(td.size, np.inf)
    for a in np.unique(alt_q):
        sel = alt_q == a
        dist[sel] = terrain_field.at(float(a), te[sel], tn[sel])
    i = int(np.argmin(dist))
    legi = _leg_at(passes, td[i], u.n_leg)
    ok = bool(dist[i] > lim) if lim > 0 else bool(dist[i] > 0)
    off = not bool(ter.contains(te[i], tn[i]))
    elev = float(ter.elevation_at(te[i], tn[i])) if not off else math.nan
    peak = float(ter.peak_at(te[i], tn[i])) if not off else math.nan
    solid = alt_q[i] - terrain_field.clearance_m
    # A cell is judged by its highest terrain: say so where that is above the ground at the point.
    ground = f"ground here {elev:.0f} m" + (f", up to {peak:.0f} m within this cell" if peak > elev + 0.5 else "")
    what = ("leaves the terrain" if off else
            f"passes {dist[i]:.0f} m from terrain at or above {solid:.0f} m "
            f"(alt {alt_d[i]:.0f} m - clearance {terrain_field.clearance_m:.0f} m; {ground})")
    return CheckResult("terrain", name, ok, float(dist[i]) if math.isfinite(dist[i]) else None, lim, "m",
                       f"> {_num(lim)} m", _where(plan, td[i], te[i], tn[i], leg=legi),
                       f"{name}: {what} at t = {td[i]:.1f} s (leg {legi})")


def _flown_airspeeds(plan: ValidationPlan, u: PlannedUav, fl: _Flown) -> np.ndarray:
    """The speeds ``(n_w,)`` the profile's limits apply to: a fixed wing's
    airspeed in ``plan.wind`` (|ground velocity − wind|, the ground velocity
    along the direction of motion, else along the planned leg), else the
    ground speed flown."""
    sp = fl.tr["speed_m_s"][fl.w]
    wind = plan.wind
    if wind is None or not u.profile.fixed_wing or sp.size == 0:
        return sp
    e, n = fl.tr["east_m"][fl.w], fl.tr["north_m"][fl.w]
    de, dn = (np.gradient(e), np.gradient(n)) if e.size > 1 else (np.zeros(1), np.zeros(1))
    norm = np.hypot(de, dn)
    raw = np.nan_to_num(np.asarray(fl.tr["leg"][fl.w] if "leg" in fl.tr else np.full(sp.size, -1), dtype=float),
                        nan=-1.0).astype(int)
    leg = np.clip(raw, 0, u.n_leg - 1)
    d = np.diff(u.waypoints_m, axis=0)
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
    # The leg's direction where the track says which leg it flies (the straight re-fly), else the motion's.
    motion = (raw < 0) & (norm > 1e-6)
    ue = np.where(motion, de / np.where(motion, norm, 1.0), d[leg, 0] / length[leg])
    un = np.where(motion, dn / np.where(motion, norm, 1.0), d[leg, 1] / length[leg])
    return np.hypot(sp * ue - wind.east_m_s, sp * un - wind.north_m_s)


def _speed_check(plan: ValidationPlan, u: PlannedUav, fl: _Flown, legs: MissionLegs | None,
                 th: Thresholds) -> CheckResult:
    """The speeds flown (a fixed wing's airspeeds in the wind), and a mission
    file's commanded leg speeds, within the vehicle profile's limits (plus
    the tolerance)."""
    name, passes = u.name, fl.passes
    tw, ew, nw = fl.part()
    prof = u.profile
    lo, hi = prof.speed_min_m_s - th.speed_tolerance_m_s, prof.speed_max_m_s + th.speed_tolerance_m_s
    lim_s = f"{_num(prof.speed_min_m_s)}..{_num(prof.speed_max_m_s)} m/s (+-{_num(th.speed_tolerance_m_s)})"
    sp = _flown_airspeeds(plan, u, fl)
    cand = [(sp, tw, ew, nw, None)]
    if legs is not None:
        # The commanded values themselves (ArduPlane ignores one outside its limits).
        cand.append((legs.speeds_m_s, None, None, None, np.arange(legs.n_leg)))
    worst = None
    for vals, tt, ee, nn_, legidx in cand:
        if vals.size == 0:
            continue
        exc = np.maximum(lo - vals, vals - hi)
        i = int(np.argmax(exc))
        if worst is None or exc[i] > worst[0]:
            worst = (float(exc[i]), float(vals[i]), None if tt is None else i, tt, ee, nn_,
                     None if legidx is None else int(legidx[i]))
    assert worst is not None
    exc, v, i, tt, ee, nn_, legc = worst
    if legc is not None:
        pts = legs.points_m
        # The leg's start point, no time: the file may have legs the plan does not.
        wh = _where(plan, None, pts[legc, 0], pts[legc, 1], leg=legc)
        txt = (f"{name}: leg {legc} commands {v:.2f} m/s (DO_CHANGE_SPEED, item {legs.speed_seq[legc]} of "
               f"{legs.path.name})")
    else:
        legi = _leg_at(passes, tt[i], u.n_leg)
        wh = _where(plan, tt[i], ee[i], nn_[i], leg=legi)
        txt = f"{name}: {v:.2f} m/s at t = {tt[i]:.1f} s (leg {legi})"
    if exc > 0:
        side = (f"below the {prof.name} minimum {prof.speed_min_param} = {_num(prof.speed_min_m_s)} m/s" if v < lo else
                f"above the {prof.name} maximum {prof.speed_max_param} = {_num(prof.speed_max_m_s)} m/s")
        txt += f", {side}"
    else:
        txt = (f"{name}: speeds {float(sp.min()):.2f}..{float(sp.max()):.2f} m/s within {prof.name} "
               f"{_num(prof.speed_min_m_s)}..{_num(prof.speed_max_m_s)} m/s") if sp.size else txt
    near = prof.speed_max_m_s if v >= 0.5 * (lo + hi) else prof.speed_min_m_s
    return CheckResult("speed", name, exc <= 0, v, near, "m/s", lim_s, wh, txt)


def _coverage_check(plan: ValidationPlan, u: PlannedUav, fl: _Flown, th: Thresholds, source: str) -> CheckResult:
    """The flown part has no gap longer than ``max_gap_s`` (each one also a
    :class:`TrackGapWarning`), starts at the start point and arrives."""
    name, passes, arrival = u.name, fl.passes, fl.arrival
    t, e, n = fl.tr["t_s"], fl.tr["east_m"], fl.tr["north_m"]
    tw, ew, nw = fl.part()
    gaps = np.diff(tw) if tw.size > 1 else np.zeros(0)
    problems = []
    gap_where = None
    value = float(gaps.max()) if gaps.size else 0.0
    if gaps.size and gaps.max() > th.max_gap_s:
        g = int(np.argmax(gaps))
        problems.append(f"no position for {gaps[g]:.1f} s from t = {tw[g]:.1f} s to {tw[g + 1]:.1f} s")
        gap_where = _where(plan, tw[g], ew[g], nw[g], leg=_leg_at(passes, tw[g], u.n_leg))
        for gi in np.flatnonzero(gaps > th.max_gap_s):
            # stacklevel: _coverage_check, _uav_checks, check_flight, its caller.
            warnings.warn(f"{name}: no position for {gaps[gi]:.1f} s (t = {tw[gi]:.1f} s to {tw[gi + 1]:.1f} s after "
                          f"the coordinated start) in the {source}", TrackGapWarning, stacklevel=4)
    if passes[0] is None:
        problems.append(f"never within {fl.radius:g} m of the start point")
    if arrival is None:
        rem = float(math.hypot(e[-1] - u.waypoints_m[-1, 0], n[-1] - u.waypoints_m[-1, 1]))
        problems.append(f"the track ends at t = {t[-1]:.1f} s, {rem:.0f} m from the target, before arriving")
        if gap_where is None:
            gap_where = _where(plan, t[-1], e[-1], n[-1], leg=_leg_at(passes, t[-1], u.n_leg))
    msg = (f"{name}: " + "; ".join(problems)) if problems else (
        f"{name}: start to target covered, longest gap {value:.1f} s")
    return CheckResult("coverage", name, not problems, value, th.max_gap_s, "s",
                       f"<= {_num(th.max_gap_s)} s", gap_where, msg)


def _uav_checks(plan: ValidationPlan, j: int, tr: dict[str, np.ndarray] | None, th: Thresholds,
                terrain_field: _TerrainField | None, legs: MissionLegs | None, source: str, *,
                start_recorded: bool = False):
    """The six checks of UAV ``j``'s flown track ``tr`` (None or empty: no
    positions, all fail) in report order: ``(UavReport, arrival time or
    None, the waypoint passes)``.  ``legs``: its mission file's, of a
    re-fly; ``source`` names the flown timeline in messages.  ``start_recorded``:
    time 0 is the recorded start (``start.json``), so a track that begins just after
    it, near the start point, passed the start point at 0 (:func:`_recorded_start_pass`)."""
    u = plan.uavs[j]
    if tr is None or tr["t_s"].size == 0:
        return _no_track_report(plan, u, th, source), None, []
    t, e, n = tr["t_s"], tr["east_m"], tr["north_m"]
    radius = max(th.max_cross_track_m, u.profile.acceptance_radius_m)
    passes = _find_passes(t, e, n, u.waypoints_m, radius, th.max_gap_s)
    if start_recorded and passes and passes[0] is None:
        passes[0] = _recorded_start_pass(t, e, n, u.waypoints_m[0], radius, th.max_gap_s)
    t_flown = np.array([np.nan if p is None else p.t_s for p in passes])
    miss = np.array([np.nan if p is None else p.miss_m for p in passes])
    fl = _Flown(tr, passes, radius, _plan_part(t, passes))
    timing = _timing_check(plan, u, fl, t_flown, th)
    if legs is not None and legs.n_leg != u.n_leg:
        timing = _legs_differ(plan, u, legs, timing)
    results = (timing, _cross_track_check(plan, u, fl, th), _altitude_check(plan, u, tr, passes, legs, th),
               _terrain_check(plan, u, fl, terrain_field, th), _speed_check(plan, u, fl, legs, th),
               _coverage_check(plan, u, fl, th, source))
    return UavReport(u.name, u.sysid, source, results, u.t_s.copy(), t_flown, miss), fl.arrival, passes
