"""The checks of a flown timeline against the plan, and their results.

:func:`check_flight` runs, per UAV, ``timing`` (per-waypoint time error;
the waypoint times ``(n_wp,)`` are kept in the :class:`UavReport`; a
mission file whose coordinated legs are not the plan's fails it),
``cross_track``, ``altitude`` (every coordinated waypoint's altitude, of
the mission file or flown, against the plan's ``alt_m`` and the target's
layering), ``terrain`` (distance to the scenario's grown obstacles),
``speed`` (within the vehicle profile's limits) and ``coverage`` (start to
target without gaps), then for the fleet ``arrival_spread`` and
``separation`` of every pair outside the terminal zone
(:func:`pair_separations`: :class:`PairSeparation`, arrays ``(n,)`` on the
grid ``k·step_s``), each against a threshold of
:class:`~uavmission.validate.plan.Thresholds`.  The result is a
:class:`ValidationReport` of :class:`CheckResult` (pass/fail, worst value,
:class:`Where` and when).  :func:`planned_timeline` is the plan's own
timeline, for the planned separations.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import asdict, dataclass, replace
from itertools import combinations
from typing import Any, Sequence

import numpy as np

from ._util import _polyline_distance
from ..errors import TrackGapWarning
from .logs import Alignment
from .plan import PlannedUav, Thresholds, ValidationPlan, _doc_num
from .refly import MissionLegs
from .timeline import FlightTimeline, read_timeline_csv

log = logging.getLogger(__name__)

__all__ = [
    "CHECKS", "Where", "CheckResult", "UavReport", "PairSeparation", "ValidationReport", "pair_separations",
    "check_flight", "planned_timeline",
]


CHECKS = ("timing", "cross_track", "altitude", "terrain", "speed", "coverage", "arrival_spread", "separation")
"""Check names, in report order (the first six per UAV, then the fleet's)."""


def _num(x: float) -> str:
    """A limit for people: at most two decimals, no trailing zeros."""
    return f"{x:.2f}".rstrip("0").rstrip(".")


def _jnum(v, nd: int) -> float | None:
    """A number for JSON: rounded, None for None, NaN and infinities."""
    if v is None:
        return None
    v = float(v)
    return round(v, nd) if math.isfinite(v) else None


@dataclass(frozen=True)
class Where:
    """Where and when a check's worst value happened (None: not applicable).
    ``waypoint`` indexes the plan's waypoints (0 = start); ``leg`` k runs
    from waypoint k to k + 1."""

    t_s: float | None = None
    east_m: float | None = None
    north_m: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    waypoint: int | None = None
    leg: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: (_jnum(v, 9) if isinstance(v, float) else v) for k, v in asdict(self).items()}

    def text(self) -> str:
        parts = []
        if self.t_s is not None:
            parts.append(f"t={self.t_s:.1f}s")
        if self.waypoint is not None:
            parts.append(f"wp {self.waypoint}")
        if self.leg is not None:
            parts.append(f"leg {self.leg}")
        if self.east_m is not None and self.north_m is not None:
            parts.append(f"E{self.east_m:.0f} N{self.north_m:.0f}")
        return " ".join(parts)


@dataclass(frozen=True)
class CheckResult:
    """One check of one subject (a UAV, a pair "a/b", or "all").

    ``value`` is the worst value found (None when nothing could be measured,
    which fails); ``threshold`` the limit it is held to (``limit`` says how,
    e.g. "<= 2 s"); ``message`` one line for people.
    """

    check: str
    subject: str
    passed: bool
    value: float | None
    threshold: float | None
    unit: str
    limit: str
    where: Where | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"check": self.check, "subject": self.subject, "passed": self.passed,
                "value": _jnum(self.value, 6), "threshold": _jnum(self.threshold, 6),
                "unit": self.unit, "limit": self.limit,
                "where": None if self.where is None else self.where.to_dict(), "message": self.message}


@dataclass(frozen=True, eq=False)
class UavReport:
    """The checks of one UAV and its waypoint times: ``t_planned_s``,
    ``t_flown_s`` (NaN: not reached) and ``miss_m`` (closest approach, NaN:
    not reached), each ``(n_wp,)``."""

    name: str
    sysid: int
    source: str
    checks: tuple[CheckResult, ...]
    t_planned_s: np.ndarray
    t_flown_s: np.ndarray
    miss_m: np.ndarray

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def check(self, name: str) -> CheckResult:
        return next(c for c in self.checks if c.check == name)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "sysid": self.sysid, "source": self.source, "passed": self.passed,
                "waypoints": [{"waypoint": k, "t_planned_s": _jnum(self.t_planned_s[k], 3),
                               "t_flown_s": _jnum(self.t_flown_s[k], 3), "miss_m": _jnum(self.miss_m[k], 2)}
                              for k in range(self.t_planned_s.size)],
                "checks": [c.to_dict() for c in self.checks]}


@dataclass(frozen=True, eq=False)
class PairSeparation:
    """Distance of a pair on the separation grid: ``t_s``, ``distance_m``,
    ``exempt`` (either UAV inside the terminal zone), each ``(n,)``."""

    a: int
    b: int
    t_s: np.ndarray
    distance_m: np.ndarray
    exempt: np.ndarray

    def min_outside(self) -> tuple[float, int] | None:
        ok = ~self.exempt & np.isfinite(self.distance_m)
        if not ok.any():
            return None
        i = int(np.argmin(np.where(ok, self.distance_m, np.inf)))
        return float(self.distance_m[i]), i


@dataclass(frozen=True, eq=False)
class ValidationReport:
    """Everything ``validate`` found.  ``passed``: every check passed."""

    plan: ValidationPlan
    source: dict[str, Any]
    thresholds: Thresholds
    uavs: tuple[UavReport, ...]
    fleet: tuple[CheckResult, ...]
    flown: FlightTimeline
    planned: FlightTimeline
    separations: tuple[PairSeparation, ...]
    planned_separations: tuple[PairSeparation, ...]
    warnings: tuple[str, ...] = ()
    terrain: Any = None
    alignment: Alignment | None = None

    @property
    def checks(self) -> list[CheckResult]:
        return [c for u in self.uavs for c in u.checks] + list(self.fleet)

    @property
    def failures(self) -> list[CheckResult]:
        return [c for c in self.checks if not c.passed]

    @property
    def passed(self) -> bool:
        return not self.failures

    def uav(self, name: str) -> UavReport:
        return next(u for u in self.uavs if u.name == name)

    def to_dict(self) -> dict[str, Any]:
        th = {k: v for k, v in asdict(self.thresholds).items()}
        return {
            "schema": "uavmission.validation/1",
            "plan_dir": str(self.plan.plan_dir),
            "scenario": self.plan.name,
            "passed": self.passed,
            "source": self.source,
            "alignment": None if self.alignment is None else self.alignment.to_dict(),
            "thresholds": th,
            "failed": [f"{c.subject}: {c.check}" for c in self.failures],
            "uavs": [u.to_dict() for u in self.uavs],
            "fleet": [c.to_dict() for c in self.fleet],
            "warnings": list(self.warnings),
        }


_ON_POINT_M = 1.0  # a sample this close to a waypoint is on it


@dataclass
class _Pass:
    t_s: float
    miss_m: float
    seg: int


def _find_passes(t, e, n, points: np.ndarray, radius: float, max_gap_s: float) -> list[_Pass | None]:
    """Closest approach to each point in order: the first pass within
    ``radius`` after the previous point's (for the start point: the pass
    nearest t = 0).  The track is taken as straight between samples, except
    across a gap longer than ``max_gap_s`` (not observed)."""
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
    dx, dy = bx - ax, by - ay
    ll = np.maximum(dx * dx + dy * dy, 1e-12)
    ok_seg = np.diff(t) <= max_gap_s
    i0 = 0
    for k, p in enumerate(points):
        f = np.clip(((p[0] - ax) * dx + (p[1] - ay) * dy) / ll, 0.0, 1.0)
        f = np.where(ok_seg, f, np.where(f < 0.5, 0.0, 1.0))  # across a gap: only the samples
        d = np.hypot(ax + f * dx - p[0], ay + f * dy - p[1])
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


def _where(plan: ValidationPlan, t, e, nn, **kw) -> Where:
    lat, lon = plan.frame.horizontal_to_geodetic(e, nn)
    return Where(t_s=None if t is None else float(t), east_m=float(e), north_m=float(nn), lat_deg=float(lat),
                 lon_deg=float(lon), **kw)


def _interp_track(tr: dict[str, np.ndarray], tq: np.ndarray, max_gap_s: float):
    """East/north at times ``tq``; NaN outside the track or inside a gap."""
    t = tr["t_s"]
    e = np.full(tq.shape, np.nan)
    n = np.full(tq.shape, np.nan)
    if t.size == 0:
        return e, n
    inside = (tq >= t[0]) & (tq <= t[-1])
    if t.size > 1:
        i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
        inside &= (t[i + 1] - t[i] <= max_gap_s) | (tq == t[i])
    e[inside] = np.interp(tq[inside], t, tr["east_m"])
    n[inside] = np.interp(tq[inside], t, tr["north_m"])
    return e, n


def pair_separations(tracks: Sequence[dict[str, np.ndarray]], arrivals: Sequence[float | None], target_m,
                     terminal_radius_m: float, step_s: float, max_gap_s: float) -> list[PairSeparation]:
    """Distance of every pair on the grid ``t = k·step_s`` from 0 while both
    fly (before the earlier arrival, or the end of its track)."""
    out = []
    ends = []
    for tr, arr in zip(tracks, arrivals):
        ends.append(arr if arr is not None else (float(tr["t_s"][-1]) if tr["t_s"].size else 0.0))
    for a, b in combinations(range(len(tracks)), 2):
        t_end = min(ends[a], ends[b])
        if t_end <= 0:
            out.append(PairSeparation(a, b, np.zeros(0), np.zeros(0), np.zeros(0, bool)))
            continue
        tq = np.arange(int(math.ceil(t_end / step_s))) * step_s
        tq = tq[tq < t_end]
        ea, na = _interp_track(tracks[a], tq, max_gap_s)
        eb, nb = _interp_track(tracks[b], tq, max_gap_s)
        d = np.hypot(ea - eb, na - nb)
        ra = np.hypot(ea - target_m[0], na - target_m[1])
        rb = np.hypot(eb - target_m[0], nb - target_m[1])
        out.append(PairSeparation(a, b, tq, d, (ra < terminal_radius_m) | (rb < terminal_radius_m)))
    return out


_ALT_STEP_M = 5.0


class _TerrainField:
    """Distance from every cell centre to the nearest solid cell (terrain at
    or above ``alt − clearance``), cached per altitude."""

    def __init__(self, terrain, clearance_m: float):
        self.terrain = terrain
        self.clearance_m = clearance_m
        self._cache: dict[float, np.ndarray] = {}

    def distance(self, alt_m: float) -> np.ndarray:
        from scipy import ndimage

        if alt_m not in self._cache:
            solid = self.terrain.elevation_m >= (alt_m - self.clearance_m)
            if solid.any():
                dist = ndimage.distance_transform_edt(~solid, sampling=self.terrain.cell_m)
            else:
                dist = np.full(solid.shape, np.inf)
            self._cache[alt_m] = dist
        return self._cache[alt_m]

    def at(self, alt_m: float, e: np.ndarray, n: np.ndarray) -> np.ndarray:
        dist = self.distance(alt_m)
        row, col = self.terrain.cell_index(e, n)
        ny, nx = self.terrain.shape
        v = dist[np.clip(row, 0, ny - 1), np.clip(col, 0, nx - 1)]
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


def _uav_checks(plan: ValidationPlan, j: int, tr: dict[str, np.ndarray] | None, th: Thresholds,
                terrain_field: _TerrainField | None, legs: MissionLegs | None, source: str):
    u = plan.uavs[j]
    name = u.name
    n_wp = u.t_s.size
    results: list[CheckResult] = []
    empty = tr is None or tr["t_s"].size == 0
    if empty:
        msg = f"{name}: no positions in the {source}"
        for c, unit, limit, thr in (("timing", "s", f"<= {_num(th.max_time_error_s)} s", th.max_time_error_s),
                                    ("cross_track", "m", f"<= {_num(th.max_cross_track_m)} m", th.max_cross_track_m),
                                    ("altitude", "m", _alt_limit(plan, u, th), th.max_alt_error_m),
                                    ("terrain", "m", f"> {_num(th.min_obstacle_distance_m)} m",
                                     th.min_obstacle_distance_m),
                                    ("speed", "m/s", f"{_num(u.profile.speed_min_m_s)}..{_num(u.profile.speed_max_m_s)} m/s",
                                     None),
                                    ("coverage", "s", f"<= {_num(th.max_gap_s)} s", th.max_gap_s)):
            results.append(CheckResult(c, name, False, None, thr, unit, limit, None, msg))
        nan = np.full(n_wp, np.nan)
        return UavReport(name, u.sysid, source, tuple(results), u.t_s.copy(), nan, nan.copy()), None, []
    t, e, n = tr["t_s"], tr["east_m"], tr["north_m"]
    radius = max(th.max_cross_track_m, u.profile.acceptance_radius_m)
    passes = _find_passes(t, e, n, u.waypoints_m, radius, th.max_gap_s)
    t_flown = np.array([np.nan if p is None else p.t_s for p in passes])
    miss = np.array([np.nan if p is None else p.miss_m for p in passes])
    arrival = passes[-1].t_s if passes[-1] is not None else None

    # -- timing
    err = t_flown - u.t_s
    missing = [k for k in range(n_wp) if passes[k] is None]
    lim_t = f"<= {_num(th.max_time_error_s)} s"
    if np.isfinite(err).any():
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
        results.append(CheckResult("timing", name, passed, abs(worst), th.max_time_error_s, "s", lim_t, where, msg))
    else:
        results.append(CheckResult("timing", name, False, None, th.max_time_error_s, "s", lim_t, None,
                                   f"{name}: no waypoint reached within {radius:g} m"))
    if legs is not None and legs.n_leg != u.n_leg:
        # The file is not the plan's mission: it fails, whatever the times of the waypoints it shares.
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
        res = results[-1]
        results[-1] = replace(res, passed=False, where=wh, message=(
            f"{name}: {legs.path.name} has {legs.n_leg} coordinated legs, {what}; the file does not fly the "
            f"plan's waypoints (of those: " + res.message.removeprefix(f"{name}: ") + ")"))

    # The part of the track that flies the plan: start pass (else t = 0) to arrival (else the end).
    t_lo = passes[0].t_s if passes[0] is not None else max(0.0, float(t[0]))
    t_hi = arrival if arrival is not None else float(t[-1])
    w = (t >= t_lo - 1e-9) & (t <= t_hi + 1e-9)
    if not w.any():
        w = np.zeros(t.size, bool)
        w[np.argmin(np.abs(t - t_lo))] = True
    tw, ew, nw = t[w], e[w], n[w]

    # -- cross-track
    d, _ = _polyline_distance(ew, nw, u.waypoints_m)
    i = int(np.argmax(d))
    legi = _leg_at(passes, tw[i], u.n_leg)
    results.append(CheckResult(
        "cross_track", name, bool(d[i] <= th.max_cross_track_m), float(d[i]), th.max_cross_track_m, "m",
        f"<= {_num(th.max_cross_track_m)} m", _where(plan, tw[i], ew[i], nw[i], leg=legi),
        f"{name}: {d[i]:.1f} m from the planned path at t = {tw[i]:.1f} s (leg {legi})"))

    # -- altitude
    results.append(_altitude_check(plan, u, tr, passes, legs, th))

    # -- terrain
    lim = th.min_obstacle_distance_m
    if terrain_field is None:
        results.append(CheckResult("terrain", name, False, None, lim, "m", f"> {_num(lim)} m", None,
                                   f"{name}: no terrain to check against"))
    else:
        ter = terrain_field.terrain
        td, te, tn = _densify(tw, ew, nw, 0.5 * ter.cell_m, th.max_gap_s)
        # The altitude flown (the mission file's, or the log's), not the
        # plan's: a file edited to fly lower must fail here.  Taken in 5 m
        # steps downwards (conservative) so few distance fields are needed.
        alt_w = tr["alt_m"][w] if "alt_m" in tr else np.full(tw.size, np.nan)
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
        solid = alt_q[i] - terrain_field.clearance_m
        what = ("leaves the terrain" if off else
                f"passes {dist[i]:.0f} m from terrain at or above {solid:.0f} m "
                f"(alt {alt_d[i]:.0f} m - clearance {terrain_field.clearance_m:.0f} m; ground here {elev:.0f} m)")
        results.append(CheckResult("terrain", name, ok, float(dist[i]) if math.isfinite(dist[i]) else None, lim, "m",
                                   f"> {_num(lim)} m", _where(plan, td[i], te[i], tn[i], leg=legi),
                                   f"{name}: {what} at t = {td[i]:.1f} s (leg {legi})"))

    # -- speed
    prof = u.profile
    lo, hi = prof.speed_min_m_s - th.speed_tolerance_m_s, prof.speed_max_m_s + th.speed_tolerance_m_s
    lim_s = f"{_num(prof.speed_min_m_s)}..{_num(prof.speed_max_m_s)} m/s (+-{_num(th.speed_tolerance_m_s)})"
    sp = tr["speed_m_s"][w]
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
    results.append(CheckResult("speed", name, exc <= 0, v, near, "m/s", lim_s, wh, txt))

    # -- coverage
    gaps = np.diff(tw) if tw.size > 1 else np.zeros(0)
    problems = []
    gap_where = None
    value = float(gaps.max()) if gaps.size else 0.0
    if gaps.size and gaps.max() > th.max_gap_s:
        g = int(np.argmax(gaps))
        problems.append(f"no position for {gaps[g]:.1f} s from t = {tw[g]:.1f} s to {tw[g + 1]:.1f} s")
        gap_where = _where(plan, tw[g], ew[g], nw[g], leg=_leg_at(passes, tw[g], u.n_leg))
        for gi in np.flatnonzero(gaps > th.max_gap_s):
            warnings.warn(f"{name}: no position for {gaps[gi]:.1f} s (t = {tw[gi]:.1f} s to {tw[gi + 1]:.1f} s after "
                          f"the coordinated start) in the {source}", TrackGapWarning, stacklevel=3)
    if passes[0] is None:
        problems.append(f"never within {radius:g} m of the start point")
    if arrival is None:
        rem = float(math.hypot(e[-1] - u.waypoints_m[-1, 0], n[-1] - u.waypoints_m[-1, 1]))
        problems.append(f"the track ends at t = {t[-1]:.1f} s, {rem:.0f} m from the target, before arriving")
        if gap_where is None:
            gap_where = _where(plan, t[-1], e[-1], n[-1], leg=_leg_at(passes, t[-1], u.n_leg))
    msg = (f"{name}: " + "; ".join(problems)) if problems else (
        f"{name}: start to target covered, longest gap {value:.1f} s")
    results.append(CheckResult("coverage", name, not problems, value, th.max_gap_s, "s",
                               f"<= {_num(th.max_gap_s)} s", gap_where, msg))
    return UavReport(name, u.sysid, source, tuple(results), u.t_s.copy(), t_flown, miss), arrival, passes


def check_flight(plan: ValidationPlan, flown: FlightTimeline, thresholds: Thresholds = Thresholds(), *,
                 planned: FlightTimeline | None = None, terrain=None, legs: Sequence[MissionLegs] | None = None,
                 source: dict[str, Any] | None = None, alignment: Alignment | None = None) -> ValidationReport:
    """Run every check of a flown timeline against the plan.

    ``planned`` is the plan's timeline (for the planned separations; default
    ``timeline.csv`` of the plan directory, else re-simulated from
    plan.json); ``terrain`` the scenario's terrain (default rebuilt);
    ``legs`` the mission files' legs of a re-fly (their commanded speeds are
    checked too).
    """
    th = thresholds.resolved(plan)
    source = dict(source or {"kind": "timeline"})
    label = source.get("label", "flown timeline")
    if terrain is None:
        terrain = plan.terrain()
    tfield = _TerrainField(terrain, plan.vertical_clearance_m) if terrain is not None else None
    if planned is None:
        planned = planned_timeline(plan)
    uav_reports, arrivals, tracks = [], [], []
    for j in range(len(plan.uavs)):
        track = flown.of(j)
        rep, arrival, _ = _uav_checks(plan, j, track if track["t_s"].size else None, th, tfield,
                                      None if legs is None else legs[j], label)
        uav_reports.append(rep)
        arrivals.append(arrival)
        tracks.append(track)
    fleet: list[CheckResult] = []
    # -- arrival spread
    got = [(plan.uavs[j].name, a) for j, a in enumerate(arrivals) if a is not None]
    lim = th.max_arrival_spread_s
    if len(got) == len(plan.uavs) and got:
        first = min(got, key=lambda x: x[1])
        last = max(got, key=lambda x: x[1])
        spread = last[1] - first[1]
        planned_spread = max(u.arrival_s for u in plan.uavs) - min(u.arrival_s for u in plan.uavs)
        lat, lon = plan.frame.horizontal_to_geodetic(plan.target_m[0], plan.target_m[1])
        fleet.append(CheckResult(
            "arrival_spread", "all", spread <= lim, spread, lim, "s", f"<= {_num(lim)} s",
            Where(t_s=last[1], east_m=float(plan.target_m[0]), north_m=float(plan.target_m[1]), lat_deg=float(lat),
                  lon_deg=float(lon)),
            f"arrivals {first[1]:.2f} s ({first[0]}) to {last[1]:.2f} s ({last[0]}): spread {spread:.2f} s "
            f"(planned {planned_spread:.2f} s)"))
    else:
        missing = [plan.uavs[j].name for j, a in enumerate(arrivals) if a is None]
        fleet.append(CheckResult("arrival_spread", "all", False, None, lim, "s", f"<= {_num(lim)} s", None,
                                 f"{', '.join(missing)} did not reach the target"))
    # -- separation
    seps = pair_separations(tracks, arrivals, plan.target_m, th.terminal_radius_m, th.step_s, th.max_gap_s)
    pl_tracks = [planned.of(j) for j in range(len(plan.uavs))]
    pl_seps = pair_separations(pl_tracks, [u.arrival_s for u in plan.uavs], plan.target_m, th.terminal_radius_m,
                               th.step_s, math.inf)
    lim = th.min_separation_m
    for s, ps in zip(seps, pl_seps):
        na, nb = plan.uavs[s.a].name, plan.uavs[s.b].name
        subject = f"{na}/{nb}"
        m = s.min_outside()
        pm = ps.min_outside()
        ptxt = "" if pm is None else f" (planned {pm[0]:.1f} m)"
        if m is None:
            fleet.append(CheckResult("separation", subject, False, None, lim, "m", f">= {_num(lim)} m", None,
                                     f"{subject}: never both flying outside the terminal zone in the {label}"))
            continue
        dmin, i = m
        ta = s.t_s[i]
        ea, nna = _interp_track(tracks[s.a], np.array([ta]), th.max_gap_s)
        eb, nnb = _interp_track(tracks[s.b], np.array([ta]), th.max_gap_s)
        mid_e, mid_n = 0.5 * (ea[0] + eb[0]), 0.5 * (nna[0] + nnb[0])
        fleet.append(CheckResult(
            "separation", subject, dmin >= lim, dmin, lim, "m", f">= {_num(lim)} m",
            _where(plan, ta, mid_e, mid_n),
            f"{subject}: {dmin:.1f} m apart at t = {ta:.1f} s ({na} at E{ea[0]:.0f} N{nna[0]:.0f}, {nb} at "
            f"E{eb[0]:.0f} N{nnb[0]:.0f}), outside the terminal zone (r = {th.terminal_radius_m:.0f} m){ptxt}"))
    return ValidationReport(plan, source, th, tuple(uav_reports), tuple(fleet), flown, planned, tuple(seps),
                            tuple(pl_seps), terrain=terrain, alignment=alignment)


def planned_timeline(plan: ValidationPlan) -> FlightTimeline:
    """The plan's timeline: ``timeline.csv`` of the plan directory, or, if it
    is missing, plan.json's waypoints re-simulated as the planner does."""
    path = plan.plan_dir / "timeline.csv"
    if path.is_file():
        return read_timeline_csv(path, plan)
    from ..planner.cost import paths_from_waypoints
    from ..planner.simulator import simulate

    log.info("%s: missing; the planned timeline is re-simulated from plan.json", path)
    tracks = []
    for u in plan.uavs:
        pts = next(p for p in plan.doc["uavs"] if isinstance(p, dict) and p.get("name") == u.name)["waypoints"]
        where = f"{plan.plan_dir / 'plan.json'}: uavs ({u.name!r}) waypoint"
        v = np.array([[_doc_num(p, "speed_m_s", f"{where} {i}") for i, p in enumerate(pts)]])
        tl = simulate(paths_from_waypoints(u.waypoints_m[None], v), plan.dt_s, (u.name,))
        tracks.append(dict(t_s=tl.t_s, east_m=tl.east_m, north_m=tl.north_m, alt_m=np.full(tl.t_s.size, u.alt_m),
                           speed_m_s=tl.speed_m_s))
    return FlightTimeline.from_tracks(plan.names, tracks, plan.frame)
