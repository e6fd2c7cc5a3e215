"""Top level: validate a plan directory, and the report as a text table.

:func:`validate_plan_dir` loads the plan, takes the flown timeline from the
chosen source (re-fly, recorded timeline or flight log), runs the checks
and keeps the warnings' texts in the report; :func:`format_table` is the
table ``uavmission validate`` prints.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from ._util import _utc
from ..flight import UniformWind
from .checks import check_flight
from ..errors import ValidationInputError
from .logs import log_timeline, read_flight_log
from .plan import ReflyModel, Thresholds, load_plan
from .refly import refly_plan
from .results import ValidationReport
from .timeline import read_timeline_csv

__all__ = ["validate_plan_dir", "format_table"]


def validate_plan_dir(plan_dir: str | Path, *, timeline: str | Path | None = None, log_file: str | Path | None = None,
                      thresholds: Thresholds = Thresholds(), model: ReflyModel = ReflyModel(), clock: str = "log",
                      mission_format: str | None = None, scenario_file: str | Path | None = None,
                      wind: UniformWind | None = None, started_at_utc: float | None = None,
                      started_at_source: str = "--started-at") -> ValidationReport:
    """Validate a plan directory: re-fly its mission files (default), or
    check a recorded ``timeline`` CSV or a flight log ``log_file`` against
    the plan.  ``started_at_utc``: the coordinated start a log is aligned on
    (:func:`~.logs.log_timeline`).  ``wind``: the wind the fixed wings re-fly in (default, None:
    the plan's; ``UniformWind()``: calm air); with a recorded track it is the
    wind the airspeeds are estimated in.  Warnings are issued and also kept
    in the report."""
    if timeline is not None and log_file is not None:
        raise ValidationInputError("give a recorded timeline or a log, not both")
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            plan = load_plan(plan_dir, mission_format=mission_format, scenario_file=scenario_file, wind=wind)
            legs = None
            alignment = None
            if timeline is not None:
                flown = read_timeline_csv(timeline, plan)
                source = {"kind": "timeline", "path": str(timeline), "label": f"timeline {Path(timeline).name}"}
            elif log_file is not None:
                flog = read_flight_log(log_file)
                th = thresholds.resolved(plan)
                flown, alignment = log_timeline(plan, flog, clock=clock, match_radius_m=th.match_radius_m,
                                                reach_radius_m=max(th.max_cross_track_m, 100.0),
                                                start_utc_s=started_at_utc, start_source=started_at_source)
                source = {"kind": flog.kind, "path": str(log_file), "label": f"log {Path(log_file).name}",
                          "messages": flog.n_messages, "damaged_bytes": flog.damaged_bytes, "stopped": flog.stopped}
            else:
                flown, legs = refly_plan(plan, model)
                source = {"kind": "refly", "label": "re-flown mission files",
                          "files": [str(u.mission_path) for u in plan.uavs],
                          "model": {k: v for k, v in asdict(model).items()}}
            source["wind"] = {"planned": _wind_dict(plan.planned_wind), "flown": _wind_dict(plan.wind)}
            report = check_flight(plan, flown, thresholds, legs=legs, source=source, alignment=alignment)
    finally:
        # Also when an error follows: a warning (where a cut-off log stopped …) explains it.
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    texts = [str(w.message) for w in caught]
    return replace(report, warnings=tuple(texts))


def _wind_dict(w: UniformWind | None) -> dict:
    if w is None:
        return {"speed_m_s": 0.0, "from_deg": 0.0, "east_m_s": 0.0, "north_m_s": 0.0, "text": "calm"}
    return {"speed_m_s": round(w.speed_m_s, 6), "from_deg": round(w.from_deg, 6), "east_m_s": round(w.east_m_s, 6),
            "north_m_s": round(w.north_m_s, 6), "text": w.text()}


def _schedule_lines(report: ValidationReport) -> list[str]:
    """Per UAV: the arrival error and every waypoint's time error (flown − planned)."""
    lines = []
    reached = {} if report.alignment is None else dict(report.alignment.reached)
    for u in report.uavs:
        err = u.t_flown_s - u.t_planned_s
        arr = "not reached" if not np.isfinite(err[-1]) else f"{err[-1]:+.2f} s"
        wps = " ".join("-" if not np.isfinite(e) else f"{e:+.2f}" for e in err)
        # The arrival is over the target (closest approach); the vehicle says "reached" earlier.
        said = ""
        if u.name in reached and np.isfinite(u.t_flown_s[-1]):
            said = f" (reported reached {u.t_flown_s[-1] - reached[u.name]:.2f} s before)"
        lines.append(f"  {u.name:<12} arrival {arr:<12} waypoint time errors [s]: {wps}{said}")
    return lines


def format_table(report: ValidationReport) -> str:
    """The report as a text table: one row per UAV and check, then the fleet."""
    lines = []
    src = report.source
    what = src.get("label", src.get("kind"))
    lines.append(f"validate {report.plan.plan_dir}  ({report.plan.name}; {what})")
    if report.alignment is not None:
        a = report.alignment
        ev = ", ".join(f"{n} {r}" for n, r, _ in a.events)
        lines.append(f"aligned on the {a.clock} clock"
                     + (f" at {_utc(a.t0_s)}" if a.t0_s is not None else "") + f" ({ev})")
    wind = src.get("wind")
    if wind is not None:
        lines.append(f"wind: planned {wind['planned']['text']}, flown {wind['flown']['text']}")
        lines += _schedule_lines(report)
    lines.append("")
    rows = [(c.subject, c.check, "PASS" if c.passed else "FAIL", "-" if c.value is None else f"{c.value:.2f} {c.unit}",
             c.limit, "" if c.where is None else c.where.text()) for c in report.checks]
    head = ("subject", "check", "result", "worst", "limit", "where / when")
    # Columns as wide as their longest entry (long UAV names and pairs stay aligned), two spaces apart.
    w = [max([len(head[i])] + [len(r[i]) for r in rows]) for i in range(5)]

    def row(r) -> str:
        return (f"{r[0]:<{w[0]}}  {r[1]:<{w[1]}}  {r[2]:<{w[2]}}  {r[3]:>{w[3]}}  {r[4]:<{w[4]}}  {r[5]}").rstrip()

    lines.append(row(head))
    lines += [row(r) for r in rows]
    lines.append("")
    if report.passed:
        lines.append(f"all {len(report.checks)} checks pass")
    else:
        lines.append(f"{len(report.failures)} of {len(report.checks)} checks fail:")
        lines += [f"  {c.message}" for c in report.failures]
    return "\n".join(lines)
