"""The fleet's checks of a flown timeline against the plan, and the run of all.

:func:`check_flight` runs, per UAV, the checks of
:mod:`~uavmission.validate.uav_checks` (``timing``, ``cross_track``,
``altitude``, ``terrain``, ``speed``, ``coverage``), then for the fleet
``arrival_spread`` and ``separation`` of every pair outside the terminal
zone (:func:`pair_separations`: :class:`PairSeparation`, arrays ``(n,)``
on the grid ``k·step_s``), each against a threshold of
:class:`~uavmission.validate.plan.Thresholds`.  The result is a
:class:`ValidationReport` of :class:`CheckResult` (pass/fail, worst value,
:class:`Where` and when; the classes are in
:mod:`~uavmission.validate.results` and importable from here too).
:func:`planned_timeline` is the plan's own timeline, for the planned
separations.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Sequence

import numpy as np

from .logs import Alignment
from ..flight import Flight, pair_separations
from ..flight import interp_track as _interp_track
from .plan import Thresholds, ValidationPlan
from .refly import MissionLegs
from .results import CHECKS, CheckResult, PairSeparation, UavReport, ValidationReport, Where, _num, _where
from ..flight import Timeline
from .timeline import read_timeline_csv
from .uav_checks import _TerrainField, _uav_checks

log = logging.getLogger(__name__)

__all__ = [
    "CHECKS", "Where", "CheckResult", "UavReport", "PairSeparation", "ValidationReport", "pair_separations",
    "check_flight", "planned_timeline",
]


def _arrival_spread_check(plan: ValidationPlan, arrivals: Sequence[float | None], th: Thresholds) -> CheckResult:
    """First to last arrival at the target (every UAV must arrive)."""
    got = [(plan.uavs[j].name, a) for j, a in enumerate(arrivals) if a is not None]
    lim = th.max_arrival_spread_s
    if not (len(got) == len(plan.uavs) and got):
        missing = [plan.uavs[j].name for j, a in enumerate(arrivals) if a is None]
        return CheckResult("arrival_spread", "all", False, None, lim, "s", f"<= {_num(lim)} s", None,
                           f"{', '.join(missing)} did not reach the target")
    first = min(got, key=lambda x: x[1])
    last = max(got, key=lambda x: x[1])
    spread = last[1] - first[1]
    planned_spread = max(u.arrival_s for u in plan.uavs) - min(u.arrival_s for u in plan.uavs)
    lat, lon = plan.frame.horizontal_to_geodetic(plan.target_m[0], plan.target_m[1])
    return CheckResult(
        "arrival_spread", "all", spread <= lim, spread, lim, "s", f"<= {_num(lim)} s",
        Where(t_s=last[1], east_m=float(plan.target_m[0]), north_m=float(plan.target_m[1]), lat_deg=float(lat),
              lon_deg=float(lon)),
        f"arrivals {first[1]:.2f} s ({first[0]}) to {last[1]:.2f} s ({last[0]}): spread {spread:.2f} s "
        f"(planned {planned_spread:.2f} s)")


def _separation_checks(plan: ValidationPlan, seps: Sequence[PairSeparation], pl_seps: Sequence[PairSeparation],
                       tracks: Sequence[dict[str, np.ndarray]], th: Thresholds, label: str) -> list[CheckResult]:
    """Per pair: the smallest distance outside the terminal zone (``seps``,
    flown; ``pl_seps``, planned, for the message), where the pair's
    midpoint was then."""
    out = []
    lim = th.min_separation_m
    for s, ps in zip(seps, pl_seps):
        na, nb = plan.uavs[s.a].name, plan.uavs[s.b].name
        subject = f"{na}/{nb}"
        m = s.min_outside()
        pm = ps.min_outside()
        ptxt = "" if pm is None else f" (planned {pm[0]:.1f} m)"
        if m is None:
            out.append(CheckResult("separation", subject, False, None, lim, "m", f">= {_num(lim)} m", None,
                                   f"{subject}: never both flying outside the terminal zone in the {label}"))
            continue
        dmin, i = m
        ta = s.t_s[i]
        ea, nna = _interp_track(tracks[s.a], np.array([ta]), th.max_gap_s)
        eb, nnb = _interp_track(tracks[s.b], np.array([ta]), th.max_gap_s)
        mid_e, mid_n = 0.5 * (ea[0] + eb[0]), 0.5 * (nna[0] + nnb[0])
        out.append(CheckResult(
            "separation", subject, dmin >= lim, dmin, lim, "m", f">= {_num(lim)} m",
            _where(plan, ta, mid_e, mid_n),
            f"{subject}: {dmin:.1f} m apart at t = {ta:.1f} s ({na} at E{ea[0]:.0f} N{nna[0]:.0f}, {nb} at "
            f"E{eb[0]:.0f} N{nnb[0]:.0f}), outside the terminal zone (r = {th.terminal_radius_m:.0f} m){ptxt}"))
    return out


def check_flight(plan: ValidationPlan, flown: Timeline, thresholds: Thresholds = Thresholds(), *,
                 planned: Timeline | None = None, terrain=None, legs: Sequence[MissionLegs] | None = None,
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
    tfield = (_TerrainField(terrain, plan.vertical_clearance_m, th.min_obstacle_distance_m)
              if terrain is not None else None)
    if planned is None:
        planned = planned_timeline(plan)
    uav_reports, arrivals, tracks, final_approach = [], [], [], []
    for j in range(len(plan.uavs)):
        track = flown.of(j)
        rep, arrival, passes = _uav_checks(plan, j, track if track["t_s"].size else None, th, tfield,
                                           None if legs is None else legs[j], label,
                                           start_recorded=alignment is not None and alignment.recorded_start is not None)
        uav_reports.append(rep)
        arrivals.append(arrival)
        tracks.append(track)
        # Exempt in the terminal zone only on the final approach: after the
        # pass of the last free waypoint (never, if that pass was not seen).
        last_free = passes[-2] if passes and len(passes) >= 2 else None
        final_approach.append(None if last_free is None else last_free.t_s)
    seps = pair_separations(tracks, arrivals, plan.target_m, th.terminal_radius_m, th.step_s, th.max_gap_s,
                            final_approach_s=final_approach)
    pl_tracks = [planned.of(j) for j in range(len(plan.uavs))]
    pl_seps = pair_separations(pl_tracks, [u.arrival_s for u in plan.uavs], plan.target_m, th.terminal_radius_m,
                               th.step_s, math.inf, final_approach_s=[float(u.t_s[-2]) for u in plan.uavs])
    fleet = [_arrival_spread_check(plan, arrivals, th), *_separation_checks(plan, seps, pl_seps, tracks, th, label)]
    return ValidationReport(plan, source, th, tuple(uav_reports), tuple(fleet), flown, planned, tuple(seps),
                            tuple(pl_seps), terrain=terrain, alignment=alignment)


def planned_timeline(plan: ValidationPlan) -> Timeline:
    """The plan's timeline: ``timeline.csv`` of the plan directory, or, if it
    is missing, plan.json's waypoints re-simulated as the planner does."""
    path = plan.plan_dir / "timeline.csv"
    if path.is_file():
        return read_timeline_csv(path, plan)
    log.info("%s: missing; the planned timeline is re-simulated from plan.json", path)
    tracks = []
    for u in plan.uavs:
        f = Flight.ramp(u.waypoints_m, plan.doc.uav(u.name).speeds_m_s, wind=plan.planned_wind)
        tr = f.track(plan.dt_s)
        tracks.append({**tr, "alt_m": np.full(tr["t_s"].size, u.alt_m)})
    return Timeline.from_tracks(plan.names, tracks, plan.frame)
