"""Validate: the exported missions, or a recorded flight, against the plan.

``uavmission validate PLAN_DIR`` shows that the mission files on disk (the
ones that will be uploaded, not the planner's memory) keep the plan, and
after a flight that what was flown kept it.  Three sources of a *flown*
timeline, all brought into the plan's ENU frame with time 0 at the
coordinated start:

* **re-fly** (default): every UAV's ``.plan`` (else ``.waypoints``) file of
  the ``missions`` manifest is parsed from disk and flown by a point-mass
  model that follows its items (:func:`refly_plan`);
* **recorded timeline**: ``timeline.csv`` or any CSV in its columns
  (:func:`read_timeline_csv`);
* **flight log**: a MAVLink telemetry log (``.tlog``) or an ArduPilot
  DataFlash log (``.bin``), read with pymavlink (:func:`read_flight_log`),
  matched to the plan's UAVs by system id and aligned at the coordinated
  start (:func:`log_timeline`).

The checks (:func:`check_flight`), each against a threshold of
:class:`Thresholds`: per-waypoint time error, cross-track error, arrival
spread, separation of every pair outside the terminal zone, terrain
clearance against the scenario's grown obstacles, speeds within the vehicle
profile's limits and coverage (the flown track reaches the target without
gaps).  The result is a :class:`ValidationReport`: one
:class:`CheckResult` per UAV and check (and per pair for the separation),
each with pass/fail, the worst value and where and when it happened.

Timelines are columnar (:class:`FlightTimeline`, field → ``(n_rows,)``
array, like pyulog); the columns are those of ``timeline.csv``.
The library logs and warns (:class:`ValidationWarning` subclasses); it never
prints.  See ``docs/validate.md``.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import struct
import warnings
from dataclasses import asdict, dataclass, fields, replace
from datetime import datetime, timezone
from itertools import combinations
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pyproj

from .errors import InputError, UavMissionWarning
from .export import PlanDirError, read_plan_json
from .formats import MissionFile, MissionFileError, read_mission_file
from .frame import EnuFrame, GeoPoint
from .mission import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION, NAV_WAYPOINT,
                      PROFILES, VehicleProfile, first_difference)
from .output import TIMELINE_COLUMNS

log = logging.getLogger(__name__)

__all__ = [
    "ValidationInputError", "TimelineFileError", "FlightLogError", "ValidationWarning", "LogDamagedWarning",
    "TrackGapWarning", "LogMatchWarning", "MissionFilesDifferWarning", "LogClockWarning",
    "Thresholds", "ReflyModel", "PlannedUav", "ValidationPlan", "load_plan", "FlightTimeline",
    "MissionLegs", "mission_legs", "refly_plan", "read_timeline_csv", "LogSystem", "FlightLog",
    "read_flight_log", "Alignment", "log_timeline", "Where", "CheckResult", "UavReport", "PairSeparation",
    "ValidationReport", "check_flight", "validate_plan_dir", "planned_timeline", "pair_separations",
    "format_table", "CHECKS",
]

CHECKS = ("timing", "cross_track", "terrain", "speed", "coverage", "arrival_spread", "separation")
"""Check names, in report order (the first five per UAV, then the fleet's)."""


# ---------------------------------------------------------------- errors

class ValidationInputError(InputError, ValueError):
    """The plan directory, a mission file, a timeline or a log cannot be
    validated; the message names the file, what was wrong and what is
    allowed (exit code 2)."""


class TimelineFileError(ValidationInputError):
    """A timeline CSV is missing or not in the columns of ``timeline.csv``."""


class FlightLogError(ValidationInputError):
    """A flight log cannot be used: missing, of an unsupported format, no
    position messages, or no UAV of this plan in it."""


class ValidationWarning(UavMissionWarning):
    """Root of the warnings of ``validate``."""


class LogDamagedWarning(ValidationWarning):
    """A log is damaged or cut off; it was read as far as it goes (the
    message names the bytes and the log time where reading stopped)."""


class TrackGapWarning(ValidationWarning):
    """A UAV's recorded track has a gap longer than ``Thresholds.max_gap_s``."""


class LogMatchWarning(ValidationWarning):
    """A UAV of the plan is not in the log, or a system of the log is not
    one of the plan's UAVs (far from its path)."""


class MissionFilesDifferWarning(ValidationWarning):
    """A UAV's ``.plan`` and ``.waypoints`` files hold different missions."""


class LogClockWarning(ValidationWarning):
    """The vehicle clock and the log clock run at different rates (SITL
    speed-up): time errors on the log clock are scaled."""


# ------------------------------------------------------------ parameters

def _num(x: float) -> str:
    """A limit for people: at most two decimals, no trailing zeros."""
    return f"{x:.2f}".rstrip("0").rstrip(".")


def _check_number(owner: str, name: str, v: float | None, *, positive: bool = False, allow_none: bool = True):
    if v is None:
        if allow_none:
            return
        raise ValidationInputError(f"{owner}: {name} is required")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (positive and v == 0):
        allowed = "a number > 0" if positive else "a number >= 0"
        raise ValidationInputError(f"{owner}: {name} = {v!r}; allowed is {allowed}")


@dataclass(frozen=True)
class Thresholds:
    """Limits of the checks.  ``None`` takes the value from the plan.

    Attributes
    ----------
    max_time_error_s : per-waypoint |flown − planned| time, seconds.
    max_cross_track_m : distance of the flown track from the planned path.
    max_arrival_spread_s : latest − earliest arrival at the target; default
        the plan's own spread plus ``max_time_error_s``.
    min_separation_m : pair distance outside the terminal zone; default the
        plan's ``d_safe_m``.
    terminal_radius_m : pairs with a UAV this close to the target are
        exempt; default the plan's ``terminal_radius_m``.
    min_obstacle_distance_m : horizontal distance (cell centre to cell
        centre) from the flown track to terrain at or above the flight
        altitude − vertical clearance; must be greater.  Default the
        scenario's ``margin_m``, so the check is "outside the grown
        obstacles", the planner's definition.
    speed_tolerance_m_s : allowed excursion beyond the profile's speed limits.
    max_gap_s : longest time without a position in a recorded track.
    step_s : time step of the separation check; default the plan's ``dt_s``
        (the planner's own sampling of d_safe).
    match_radius_m : a log's system counts as the plan's UAV of that system
        id only when its track comes this close to the UAV's planned path.
    """

    max_time_error_s: float = 2.0
    max_cross_track_m: float = 50.0
    max_arrival_spread_s: float | None = None
    min_separation_m: float | None = None
    terminal_radius_m: float | None = None
    min_obstacle_distance_m: float | None = None
    speed_tolerance_m_s: float = 0.5
    max_gap_s: float = 5.0
    step_s: float | None = None
    match_radius_m: float = 1000.0

    def __post_init__(self):
        for f in fields(self):
            _check_number("thresholds", f.name, getattr(self, f.name),
                          positive=f.name in ("step_s", "max_gap_s", "match_radius_m"),
                          allow_none=f.default is None)

    def resolved(self, plan: "ValidationPlan") -> "Thresholds":
        """A copy with every ``None`` replaced by the plan's value."""
        planned = [u.t_s[-1] for u in plan.uavs]
        spread = float(max(planned) - min(planned)) if planned else 0.0
        return replace(
            self,
            max_arrival_spread_s=(spread + self.max_time_error_s if self.max_arrival_spread_s is None
                                  else self.max_arrival_spread_s),
            min_separation_m=plan.d_safe_m if self.min_separation_m is None else self.min_separation_m,
            terminal_radius_m=plan.terminal_radius_m if self.terminal_radius_m is None else self.terminal_radius_m,
            min_obstacle_distance_m=(plan.margin_m if self.min_obstacle_distance_m is None
                                     else self.min_obstacle_distance_m),
            step_s=plan.dt_s if self.step_s is None else self.step_s,
        )


@dataclass(frozen=True)
class ReflyModel:
    """The point-mass model that flies the mission files.

    Each leg is flown at the speed of the DO_CHANGE_SPEED in force (set when
    the leg begins).  ``accel_limit_m_s2``: the speed changes at most this
    fast (default: at once).  ``turn_radius_m`` (fixed-wing profiles only):
    the heading turns at most ``v / r``; the vehicle switches to the next leg
    at the waypoint's acceptance radius (item param 2) or where a turn of
    that radius joins the next leg, whichever is farther, and tracks the leg
    line with a look-ahead of one radius.  Without it the track has sharp
    corners at the waypoints.  ``dt_s``: time step of the timeline (default
    the plan's ``dt_s``); the turn model integrates at ``substep_s``.
    """

    accel_limit_m_s2: float | None = None
    turn_radius_m: float | None = None
    dt_s: float | None = None
    substep_s: float = 0.05

    def __post_init__(self):
        for name in ("accel_limit_m_s2", "turn_radius_m", "dt_s", "substep_s"):
            _check_number("re-fly model", name, getattr(self, name), positive=True)


# ------------------------------------------------------------------ plan

@dataclass(frozen=True, eq=False)
class PlannedUav:
    """One UAV of the plan, with its mission file.

    ``waypoints_m`` ``(n_wp, 2)`` and ``t_s`` ``(n_wp,)`` are the planned
    east/north and times of start, free waypoints and target (plan.json).
    """

    rank: int
    name: str
    sysid: int
    profile: VehicleProfile
    mission_path: Path | None
    start_seq: int
    alt_m: float
    home_alt_m: float
    waypoints_m: np.ndarray
    t_s: np.ndarray

    @property
    def n_leg(self) -> int:
        return int(self.t_s.size - 1)

    @property
    def arrival_s(self) -> float:
        return float(self.t_s[-1])


@dataclass(frozen=True, eq=False)
class ValidationPlan:
    """What validation needs of a plan directory (see :func:`load_plan`)."""

    plan_dir: Path
    doc: dict
    name: str
    frame: EnuFrame
    uavs: tuple[PlannedUav, ...]
    target_m: np.ndarray  # (2,)
    d_safe_m: float
    terminal_radius_m: float
    dt_s: float
    margin_m: float
    vertical_clearance_m: float
    scenario_file: Path | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.uavs)

    def scenario(self):
        """The resolved scenario rebuilt from ``plan.json``'s ``scenario.resolved``."""
        from pydantic import ValidationError

        from .scenario import LoadedScenario, Scenario, resolve

        where = f"{self.plan_dir / 'plan.json'}: scenario.resolved"
        try:
            sdoc = Scenario.model_validate(self.doc["scenario"]["resolved"])
        except (ValidationError, TypeError, KeyError) as exc:
            raise PlanDirError(f"{where}: not a valid scenario ({exc})") from None
        path = self.scenario_file
        if path is None:
            f = (self.doc.get("scenario") or {}).get("file")
            path = Path(f) if isinstance(f, str) else None
        return resolve(LoadedScenario(sdoc, path, where if path is None else f"{where} (from {path})"))

    def terrain(self):
        """The scenario's terrain, rebuilt (``planner.build_terrain``)."""
        from .errors import TerrainError
        from .planner import build_terrain

        sc = self.scenario()
        try:
            terrain = build_terrain(sc)
        except TerrainError as exc:
            raise TerrainError(f"{exc}; a relative GeoTIFF path is read against the scenario file "
                               f"(plan.json scenario.file); give it with --scenario FILE") from None
        rec = self.doc.get("terrain") or {}
        shape = rec.get("shape")
        if isinstance(shape, list) and tuple(shape) != tuple(terrain.shape):
            warnings.warn(f"{self.plan_dir / 'plan.json'}: the terrain was planned on a {shape[0]}x{shape[1]} grid, "
                          f"rebuilt it is {terrain.shape[0]}x{terrain.shape[1]}: the DEM changed?",
                          ValidationWarning, stacklevel=2)
        return terrain


def _doc_num(d: Any, key: str, where: str) -> float:
    v = d.get(key) if isinstance(d, dict) else None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PlanDirError(f"{where}: {key} = {v!r}; expected a finite number")
    return float(v)


def _profile(name: Any, manifest: dict, where: str) -> VehicleProfile:
    if name not in PROFILES:
        raise PlanDirError(f"{where}: profile = {name!r}; known profiles: {', '.join(PROFILES)}")
    prof = PROFILES[name]
    p = manifest.get("profile")
    if isinstance(p, dict) and p.get("name") == name:
        # The manifest records the limits the missions were built with (overrides included).
        changed = {k: p[k] for k in ("speed_min_m_s", "speed_max_m_s", "acceptance_radius_m", "loiter_radius_m")
                   if isinstance(p.get(k), (int, float)) and p[k] != getattr(prof, k)}
        if changed:
            prof = prof.with_overrides(**changed)
    return prof


def load_plan(plan_dir: str | Path, *, mission_format: str | None = None,
              scenario_file: str | Path | None = None) -> ValidationPlan:
    """Read ``plan_dir/plan.json`` and its ``missions`` manifest.

    ``mission_format`` ("plan" or "waypoints") picks the mission file of
    each UAV; default its ``.plan`` when the manifest lists one, else its
    ``.waypoints``.  ``scenario_file`` replaces ``scenario.file`` (where a
    relative GeoTIFF path is read from).
    """
    plan_dir = Path(plan_dir)
    doc = read_plan_json(plan_dir)
    pj = plan_dir / "plan.json"
    if mission_format not in (None, "plan", "waypoints"):
        raise ValidationInputError(f"mission format {mission_format!r}: allowed are plan, waypoints")
    man = doc.get("missions")
    if not isinstance(man, dict) or not isinstance(man.get("uavs"), list):
        raise PlanDirError(f"{pj}: no 'missions' manifest; the missions were not exported "
                           f"(run `uavmission export {plan_dir}`)")
    frame_o = (doc.get("frame") or {}).get("origin")
    frame = EnuFrame(GeoPoint(_doc_num(frame_o, "lat_deg", f"{pj}: frame.origin"),
                              _doc_num(frame_o, "lon_deg", f"{pj}: frame.origin"),
                              _doc_num(frame_o, "alt_m", f"{pj}: frame.origin")))
    by_name = {u.get("name"): u for u in doc["uavs"] if isinstance(u, dict)}
    uavs = []
    for rank, mu in enumerate(man["uavs"]):
        where = f"{pj}: missions.uavs[{rank}]"
        if not isinstance(mu, dict):
            raise PlanDirError(f"{where}: must be an object")
        name = mu.get("name")
        pu = by_name.get(name)
        if pu is None:
            raise PlanDirError(f"{where}: UAV {name!r} is not in plan.json 'uavs' "
                               f"({', '.join(map(str, by_name))})")
        sysid, start_seq = mu.get("sysid"), mu.get("start_seq")
        if not isinstance(sysid, int) or not 1 <= sysid <= 255:
            raise PlanDirError(f"{where}: sysid = {sysid!r}; allowed is an integer 1..255")
        if not isinstance(start_seq, int) or start_seq < 1:
            raise PlanDirError(f"{where}: start_seq = {start_seq!r}; expected the item number (>= 1) of the "
                               f"first leg's DO_CHANGE_SPEED")
        files = mu.get("files") if isinstance(mu.get("files"), dict) else {}
        fmt = mission_format or ("plan" if files.get("plan") else "waypoints")
        fname = files.get(fmt)
        if not isinstance(fname, str) or not fname:
            raise PlanDirError(f"{where}: files.{fmt} is not listed (listed: {', '.join(files) or 'none'}); "
                               f"export that format with `uavmission export {plan_dir}`")
        pts = pu.get("waypoints")
        if not isinstance(pts, list) or len(pts) < 2:
            raise PlanDirError(f"{pj}: uavs ({name!r}): 'waypoints' must list at least the start and the target")
        wpw = f"{pj}: uavs ({name!r}) waypoint"
        wp = np.array([[_doc_num(p, "east_m", f"{wpw} {i}"), _doc_num(p, "north_m", f"{wpw} {i}")]
                       for i, p in enumerate(pts)])
        t = np.array([_doc_num(p, "t_s", f"{wpw} {i}") for i, p in enumerate(pts)])
        if np.any(np.diff(t) <= 0):
            raise PlanDirError(f"{pj}: uavs ({name!r}): waypoint times t_s must increase along the path")
        home = mu.get("home") if isinstance(mu.get("home"), dict) else {}
        home_alt = float(home.get("alt_m", pu.get("home_alt_m", 0.0)) or 0.0)
        uavs.append(PlannedUav(rank, str(name), sysid, _profile(mu.get("profile"), man, where),
                               plan_dir / fname, start_seq, _doc_num(pu, "alt_m", f"{pj}: uavs ({name!r})"),
                               home_alt, wp, t))
    if not uavs:
        raise PlanDirError(f"{pj}: the missions manifest lists no UAV")
    target = np.array([_doc_num(doc["target"], "east_m", f"{pj}: target"),
                       _doc_num(doc["target"], "north_m", f"{pj}: target")])
    flight = (((doc.get("scenario") or {}).get("resolved") or {}).get("flight") or {})
    return ValidationPlan(
        plan_dir=plan_dir, doc=doc, name=str((doc.get("scenario") or {}).get("name") or plan_dir.name),
        frame=frame, uavs=tuple(uavs), target_m=target, d_safe_m=_doc_num(doc, "d_safe_m", str(pj)),
        terminal_radius_m=_doc_num(doc, "terminal_radius_m", str(pj)),
        dt_s=float(doc.get("dt_s") or 1.0), margin_m=float(flight.get("margin_m", 0.0) or 0.0),
        vertical_clearance_m=float(flight.get("vertical_clearance_m", 0.0) or 0.0),
        scenario_file=None if scenario_file is None else Path(scenario_file))


# -------------------------------------------------------------- timeline

_NUM_COLUMNS = ("t_s", "east_m", "north_m", "lat_deg", "lon_deg", "alt_m", "speed_m_s")


@dataclass(frozen=True, eq=False)
class FlightTimeline:
    """Positions of several UAVs over time, columnar (the columns of
    ``timeline.csv``).

    ``names`` are the plan's UAVs (index = rank); every other attribute is an
    array of shape ``(n_rows,)``: ``t_s`` seconds after the coordinated
    start, ``uav`` index into ``names``, ``east_m``/``north_m`` in the
    plan's ENU frame, ``lat_deg``/``lon_deg`` WGS 84, ``alt_m`` above sea
    level, ``speed_m_s`` horizontal speed.  Rows are sorted by time, then
    UAV.  A UAV may have no rows (not in the source).
    """

    names: tuple[str, ...]
    t_s: np.ndarray
    uav: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    speed_m_s: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)

    def of(self, j: int) -> dict[str, np.ndarray]:
        """The rows of UAV ``j``: ``{column: (n_j,) array}`` (no ``uav``)."""
        sel = self.uav == j
        return {k: getattr(self, k)[sel] for k in _NUM_COLUMNS}

    @classmethod
    def from_tracks(cls, names: Sequence[str], tracks: Sequence[dict[str, np.ndarray] | None],
                    frame: EnuFrame) -> "FlightTimeline":
        """Build from one dict per UAV (``t_s``, ``east_m``, ``north_m``,
        ``alt_m``, ``speed_m_s`` and optionally ``lat_deg``/``lon_deg``;
        None for a UAV without rows)."""
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("uav", *_NUM_COLUMNS)}
        for j, tr in enumerate(tracks):
            if tr is None or np.asarray(tr["t_s"]).size == 0:
                continue
            t = np.asarray(tr["t_s"], dtype=float)
            e, n = np.asarray(tr["east_m"], dtype=float), np.asarray(tr["north_m"], dtype=float)
            if "lat_deg" in tr:
                lat, lon = np.asarray(tr["lat_deg"], dtype=float), np.asarray(tr["lon_deg"], dtype=float)
            else:
                lat, lon = frame.horizontal_to_geodetic(e, n)
            cols["uav"].append(np.full(t.size, j, dtype=np.int64))
            for k, v in (("t_s", t), ("east_m", e), ("north_m", n), ("lat_deg", lat), ("lon_deg", lon),
                         ("alt_m", tr["alt_m"]), ("speed_m_s", tr["speed_m_s"])):
                cols[k].append(np.broadcast_to(np.asarray(v, dtype=float), t.shape))
        arr = {k: (np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k == "uav" else float))
               for k, v in cols.items()}
        order = np.lexsort((arr["uav"], arr["t_s"]))
        return cls(tuple(names), **{k: np.ascontiguousarray(v[order]) for k, v in arr.items()})

    def csv_text(self) -> str:
        """The rows in ``timeline.csv``'s format."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(TIMELINE_COLUMNS)
        for i in range(len(self)):
            w.writerow((f"{self.t_s[i]:.3f}", self.names[self.uav[i]], f"{self.east_m[i]:.3f}",
                        f"{self.north_m[i]:.3f}", f"{self.lat_deg[i]:.9f}", f"{self.lon_deg[i]:.9f}",
                        f"{self.alt_m[i]:.2f}", f"{self.speed_m_s[i]:.4f}"))
        return buf.getvalue()


def read_timeline_csv(path: str | Path, plan: ValidationPlan) -> FlightTimeline:
    """Read a timeline in ``timeline.csv``'s columns (any order; extra
    columns are ignored).  ``t_s`` is seconds after the coordinated start;
    positions are ``east_m``/``north_m`` in the plan's frame (an empty cell
    is computed from ``lat_deg``/``lon_deg``).  Rows of UAVs not in the plan
    are left out with a warning; a file without rows of any plan UAV is an
    error."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TimelineFileError(f"{path}: no such timeline file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TimelineFileError(f"{path}: cannot read: {exc}") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        raise TimelineFileError(f"{path}: empty; a timeline starts with the header {','.join(TIMELINE_COLUMNS)}")
    header = [h.strip() for h in header]
    missing = [c for c in TIMELINE_COLUMNS if c not in header]
    if missing:
        raise TimelineFileError(
            f"{path}: line 1: column(s) {', '.join(missing)} missing (the header is {','.join(header)!r}); "
            f"a timeline has the columns {','.join(TIMELINE_COLUMNS)}")
    col = {c: header.index(c) for c in TIMELINE_COLUMNS}
    index = {n: j for j, n in enumerate(plan.names)}
    rows: dict[int, list[list[float]]] = {j: [] for j in index.values()}
    unknown: dict[str, int] = {}
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise TimelineFileError(f"{path}: line {line_no}: {len(row)} values, the header has {len(header)}")
        name = row[col["uav"]].strip()
        if name not in index:
            unknown[name] = unknown.get(name, 0) + 1
            continue
        vals = []
        for c in _NUM_COLUMNS:
            s = row[col[c]].strip()
            if s == "" and c in ("east_m", "north_m", "lat_deg", "lon_deg"):
                vals.append(math.nan)
                continue
            try:
                v = float(s)
            except ValueError:
                raise TimelineFileError(f"{path}: line {line_no}: {c} = {s!r} is not a number") from None
            if not math.isfinite(v):
                raise TimelineFileError(f"{path}: line {line_no}: {c} = {s!r} is not a finite number")
            vals.append(v)
        rows[index[name]].append(vals)
    for name, count in unknown.items():
        warnings.warn(f"{path}: {count} row(s) of UAV {name!r}, which is not in the plan "
                      f"({', '.join(plan.names)}), left out", ValidationWarning, stacklevel=2)
    if not any(rows.values()):
        raise TimelineFileError(f"{path}: no rows of the plan's UAVs ({', '.join(plan.names)})")
    tracks: list[dict[str, np.ndarray] | None] = []
    for j in range(len(plan.uavs)):
        if not rows[j]:
            tracks.append(None)
            continue
        a = np.array(rows[j], dtype=float)
        tr = dict(zip(_NUM_COLUMNS, a.T))
        e_ll, n_ll = _enu_of(plan.frame, tr["lat_deg"], tr["lon_deg"])
        for k, v in (("east_m", e_ll), ("north_m", n_ll)):
            tr[k] = np.where(np.isnan(tr[k]), v, tr[k])
        if np.any(np.isnan(tr["east_m"]) | np.isnan(tr["north_m"])):
            raise TimelineFileError(f"{path}: UAV {plan.names[j]!r}: a row has neither east_m/north_m nor "
                                    f"lat_deg/lon_deg")
        off = np.hypot(tr["east_m"] - e_ll, tr["north_m"] - n_ll)
        bad = np.nonzero(off > 1.0)[0]
        if bad.size:
            i = int(bad[0])
            warnings.warn(f"{path}: UAV {plan.names[j]!r} at t_s = {tr['t_s'][i]:.3f}: east_m/north_m are "
                          f"{off[i]:.1f} m from lat_deg/lon_deg in the plan's ENU frame ({bad.size} row(s)); "
                          f"east_m/north_m are used", ValidationWarning, stacklevel=2)
        lat, lon = plan.frame.horizontal_to_geodetic(tr["east_m"], tr["north_m"])
        tr["lat_deg"], tr["lon_deg"] = lat, lon
        order = np.argsort(tr["t_s"], kind="stable")
        tracks.append({k: v[order] for k, v in tr.items()})
    return FlightTimeline.from_tracks(plan.names, tracks, plan.frame)


def _enu_of(frame: EnuFrame, lat, lon) -> tuple[np.ndarray, np.ndarray]:
    """ENU of lat/lon where both are finite (NaN elsewhere)."""
    lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
    e, n = np.full(lat.shape, np.nan), np.full(lat.shape, np.nan)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if ok.any():
        e[ok], n[ok] = frame.horizontal_to_enu(lat[ok], lon[ok])
    return e, n


# ----------------------------------------------------------------- re-fly

@dataclass(frozen=True, eq=False)
class MissionLegs:
    """The coordinated legs of one mission file, as the re-fly reads them.

    ``points_m`` ``(n_leg + 1, 2)``: ENU of the start waypoint and of the
    NAV_WAYPOINT that ends each leg; ``alt_m`` ``(n_leg + 1,)`` above sea
    level; ``accept_m`` ``(n_leg + 1,)`` acceptance radius (param 2);
    ``nav_seq`` ``(n_leg + 1,)`` their item numbers; ``speeds_m_s``
    ``(n_leg,)`` the DO_CHANGE_SPEED in force on each leg and ``speed_seq``
    ``(n_leg,)`` its item number.
    """

    uav: str
    path: Path
    points_m: np.ndarray
    alt_m: np.ndarray
    accept_m: np.ndarray
    nav_seq: np.ndarray
    speeds_m_s: np.ndarray
    speed_seq: np.ndarray

    @property
    def n_leg(self) -> int:
        return int(self.speeds_m_s.size)


_NAV_FRAMES_AMSL = (FRAME_GLOBAL, 5)  # MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT
_NAV_FRAMES_REL = (FRAME_GLOBAL_RELATIVE_ALT, 6)  # ..._RELATIVE_ALT(_INT)


def mission_legs(mf: MissionFile, uav: PlannedUav, frame: EnuFrame) -> MissionLegs:
    """Reconstruct the legs of a mission file: the start NAV_WAYPOINT is item
    ``start_seq − 1`` (the manifest's ``start_seq`` is the first leg's
    DO_CHANGE_SPEED); every NAV_WAYPOINT after it ends a leg, flown at the
    last DO_CHANGE_SPEED before it.  The first other navigation command
    (loiter, RTL, land …) ends the coordinated legs."""
    where = f"{mf.path}"
    items = mf.items
    i0 = uav.start_seq - 1
    if i0 >= len(items):
        raise MissionFileError(f"{where}: {len(items)} items, but the manifest's start_seq = {uav.start_seq} "
                               f"puts {uav.name}'s start waypoint at item {i0}")
    start = items[i0]
    if start.command != NAV_WAYPOINT:
        raise MissionFileError(f"{where}: item {i0} is {start.command_name}; the manifest's start_seq = "
                               f"{uav.start_seq} makes it {uav.name}'s start NAV_WAYPOINT")
    home_alt = mf.home[2] if mf.home is not None else uav.home_alt_m

    def amsl(it) -> float:
        if it.frame in _NAV_FRAMES_AMSL:
            return float(it.alt_m)
        if it.frame in _NAV_FRAMES_REL:
            return float(it.alt_m) + home_alt
        raise MissionFileError(f"{where}: item {it.seq} ({it.command_name}): altitude frame {it.frame} is not "
                               f"supported; allowed are {FRAME_GLOBAL} (AMSL) and {FRAME_GLOBAL_RELATIVE_ALT} "
                               f"(relative to home)")

    nav = [start]
    speeds: list[float] = []
    speed_seq: list[int] = []
    speed, sseq = None, -1
    for it in items[i0 + 1:]:
        if it.command == DO_CHANGE_SPEED:
            if it.param2 > 0:
                speed, sseq = float(it.param2), it.seq
            continue
        if it.frame == FRAME_MISSION:
            continue  # other DO_ commands do not move the vehicle
        if it.command != NAV_WAYPOINT:
            break  # loiter, RTL, land: the coordinated legs are over
        if speed is None:
            raise MissionFileError(f"{where}: item {it.seq} (NAV_WAYPOINT): no DO_CHANGE_SPEED before it after the "
                                   f"start (item {i0}); every leg of a coordinated mission sets its speed")
        nav.append(it)
        speeds.append(speed)
        speed_seq.append(sseq)
    if len(nav) < 2:
        raise MissionFileError(f"{where}: no NAV_WAYPOINT after the start waypoint (item {i0}): nothing to fly")
    lat = np.array([it.lat_deg for it in nav])
    lon = np.array([it.lon_deg for it in nav])
    e, n = frame.horizontal_to_enu(lat, lon)
    return MissionLegs(uav.name, mf.path, np.stack([e, n], axis=1), np.array([amsl(it) for it in nav]),
                       np.array([max(0.0, float(it.param2)) for it in nav]), np.array([it.seq for it in nav]),
                       np.array(speeds), np.array(speed_seq))


def _read_mission(uav: PlannedUav, plan: ValidationPlan) -> MissionFile:
    mf = read_mission_file(uav.mission_path, autopilot=uav.profile.autopilot)
    # The other rendering of the same mission, if the manifest lists it.
    man = next(m for m in plan.doc["missions"]["uavs"] if m.get("name") == uav.name)
    for fmt, fname in (man.get("files") or {}).items():
        other = plan.plan_dir / str(fname)
        if other == uav.mission_path or not other.is_file():
            continue
        try:
            of = read_mission_file(other, autopilot=uav.profile.autopilot)
        except MissionFileError as exc:
            warnings.warn(f"{exc} (validating {uav.mission_path.name})", MissionFilesDifferWarning, stacklevel=3)
            continue
        diff = first_difference(mf.items, of.items)
        if diff is not None:
            warnings.warn(f"{uav.name}: {uav.mission_path.name} and {other.name} hold different missions "
                          f"({diff}); validating {uav.mission_path.name}", MissionFilesDifferWarning, stacklevel=3)
    return mf


def _refly_straight(legs: MissionLegs, accel: float | None, t_out: np.ndarray | None, dt_s: float):
    """Exact point-mass flight along the polyline: per leg a speed ramp at
    ``accel`` (instant if None) to the leg's speed, then constant."""
    P = legs.points_m
    L = np.hypot(*np.diff(P, axis=0).T)
    v = float(legs.speeds_m_s[0])
    t0 = 0.0
    pieces = []  # per leg: (t_start, duration, v_in, v_cmd, ramp_time, sign, length)
    for k in range(legs.n_leg):
        vc = float(legs.speeds_m_s[k])
        a = math.inf if accel is None else accel
        s = 1.0 if vc > v else -1.0
        tr = 0.0 if a == math.inf else abs(vc - v) / a
        dr = 0.5 * (v + vc) * tr
        if dr <= L[k]:
            T = tr + (L[k] - dr) / vc
            v_out = vc
        else:  # the leg ends during the ramp
            disc = max(v * v + 2.0 * s * a * L[k], 0.0)
            T = (math.sqrt(disc) - v) / (s * a)
            tr = T
            v_out = v + s * a * T
        pieces.append((t0, T, v, vc, tr, s, L[k], a))
        t0 += T
        v = v_out
    arrival = t0
    if t_out is None:
        n_steps = int(math.floor(arrival / dt_s))
        t_out = np.arange(n_steps + 1) * dt_s
        # The grid, each waypoint's exact time and the arrival.
        t_out = np.unique(np.concatenate([t_out[t_out < arrival], [p[0] for p in pieces], [arrival]]))
    e = np.empty(t_out.size)
    n = np.empty(t_out.size)
    alt = np.empty(t_out.size)
    spd = np.empty(t_out.size)
    starts = np.array([p[0] for p in pieces])
    leg = np.clip(np.searchsorted(starts, t_out, side="right") - 1, 0, legs.n_leg - 1)
    for k, (ts, T, vin, vc, tr, s, Lk, a) in enumerate(pieces):
        sel = leg == k
        if not sel.any():
            continue
        tau = np.clip(t_out[sel] - ts, 0.0, T)
        acc = 0.0 if a == math.inf else s * a
        ramp = tau < tr
        dist = np.where(ramp, vin * tau + 0.5 * acc * tau * tau,
                        (vin * tr + 0.5 * acc * tr * tr) + vc * (tau - tr))
        frac = np.clip(dist / Lk, 0.0, 1.0) if Lk > 0 else np.zeros_like(tau)
        e[sel] = P[k, 0] + frac * (P[k + 1, 0] - P[k, 0])
        n[sel] = P[k, 1] + frac * (P[k + 1, 1] - P[k, 1])
        alt[sel] = legs.alt_m[k] + frac * (legs.alt_m[k + 1] - legs.alt_m[k])
        spd[sel] = np.where(ramp, vin + acc * tau, vc)
    return dict(t_s=t_out, east_m=e, north_m=n, alt_m=alt, speed_m_s=spd), arrival


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _refly_turning(legs: MissionLegs, accel: float | None, radius: float, dt_s: float, substep_s: float):
    """Point mass with a turn-rate limit ``v / radius`` tracking the legs."""
    P = legs.points_m
    d = np.diff(P, axis=0)
    L = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(L > 0, L, 1.0)[:, None]
    heading_leg = np.arctan2(u[:, 1], u[:, 0])
    switch = np.zeros(legs.n_leg)
    for k in range(legs.n_leg - 1):
        turn = abs(_wrap(heading_leg[k + 1] - heading_leg[k]))
        switch[k] = max(float(legs.accept_m[k + 1]), radius * math.tan(min(turn, math.radians(170)) / 2.0))
    h = dt_s / max(1, math.ceil(dt_s / substep_s))
    per_out = int(round(dt_s / h))
    p = P[0].astype(float).copy()
    psi = float(heading_leg[0])
    v = float(legs.speeds_m_s[0])
    k = 0
    t = 0.0
    out = {c: [] for c in ("t_s", "east_m", "north_m", "alt_m", "speed_m_s")}

    def along(k_, p_):
        return float(np.dot(p_ - P[k_], u[k_]))

    def alt_at(k_, p_):
        f = min(max(along(k_, p_) / L[k_], 0.0), 1.0) if L[k_] > 0 else 1.0
        return legs.alt_m[k_] + f * (legs.alt_m[k_ + 1] - legs.alt_m[k_])

    def record(t_, p_, v_, k_):
        out["t_s"].append(t_)
        out["east_m"].append(p_[0])
        out["north_m"].append(p_[1])
        out["alt_m"].append(alt_at(k_, p_))
        out["speed_m_s"].append(v_)

    planned_len = float(L.sum())
    max_steps = int(20.0 * planned_len / max(float(legs.speeds_m_s.min()), 0.1) / h) + 1000
    arrival = None
    step = 0
    record(t, p, v, k)
    while step < max_steps:
        vc = float(legs.speeds_m_s[k])
        if accel is None:
            v = vc
        else:
            v += max(-accel * h, min(accel * h, vc - v))
        s_along = along(k, p)
        carrot = P[k] + u[k] * min(s_along + radius, L[k] + (radius if k < legs.n_leg - 1 else 0.0))
        want = math.atan2(carrot[1] - p[1], carrot[0] - p[0])
        dpsi = _wrap(want - psi)
        lim = v * h / radius
        psi += max(-lim, min(lim, dpsi))
        p_new = p + v * h * np.array([math.cos(psi), math.sin(psi)])
        last = k == legs.n_leg - 1
        rem_new = L[k] - along(k, p_new)
        if last and rem_new <= 0.0:
            rem_old = L[k] - along(k, p)
            f = rem_old / (rem_old - rem_new) if rem_old > rem_new else 1.0
            p = p + f * (p_new - p)
            arrival = t + f * h
            break
        p = p_new
        t += h
        step += 1
        if not last and rem_new <= switch[k]:
            k += 1
        if step % per_out == 0:
            record(step * h, p, v, k)
    if arrival is None:
        warnings.warn(f"{legs.path}: {legs.uav}: the re-fly with a turn radius of {radius:g} m did not reach the "
                      f"target within {max_steps * h:.0f} s; the timeline ends there", ValidationWarning,
                      stacklevel=3)
    else:
        record(arrival, p, v, k)
    return {c: np.array(vals, dtype=float) for c, vals in out.items()}, arrival


def refly_plan(plan: ValidationPlan, model: ReflyModel = ReflyModel()) -> tuple[FlightTimeline, list[MissionLegs]]:
    """Fly every UAV's mission file (see :class:`ReflyModel`).

    Returns the timeline (rows at ``k·dt_s`` while flying, as
    ``timeline.csv``, plus one at each waypoint and at the exact arrival;
    time 0 = the start waypoint) and the legs read from the files.
    """
    dt = plan.dt_s if model.dt_s is None else model.dt_s
    tracks, all_legs = [], []
    for u in plan.uavs:
        mf = _read_mission(u, plan)
        legs = mission_legs(mf, u, plan.frame)
        all_legs.append(legs)
        if model.turn_radius_m is not None and u.profile.fixed_wing:
            tr, arrival = _refly_turning(legs, model.accel_limit_m_s2, model.turn_radius_m, dt, model.substep_s)
        else:
            if model.turn_radius_m is not None:
                log.info("%s: %s is not a fixed-wing profile; the turn radius is not used", u.name, u.profile.name)
            tr, arrival = _refly_straight(legs, model.accel_limit_m_s2, None, dt)
        log.info("%s: re-flown %s: %d legs, arrival %s s", u.name, legs.path.name, legs.n_leg,
                 "none" if arrival is None else f"{arrival:.2f}")
        tracks.append(tr)
    return FlightTimeline.from_tracks(plan.names, tracks, plan.frame), all_legs


# ------------------------------------------------------------------- logs

@dataclass(frozen=True, eq=False)
class LogSystem:
    """Positions and mission progress of one system id in a log.

    Position arrays have shape ``(n,)``: ``t_log_s`` on the log's clock
    (tlog: the ground station's receive time, Unix seconds; DataFlash: the
    vehicle's GPS time), ``t_boot_s`` on the vehicle's clock (time since
    boot), WGS 84 ``lat_deg``/``lon_deg``, ``alt_m`` above sea level,
    ``speed_m_s`` ground speed.  ``current_*`` ``(m,)``: MISSION_CURRENT
    (log clock, item number); ``reached_*`` ``(r,)``: MISSION_ITEM_REACHED.
    """

    sysid: int
    t_log_s: np.ndarray
    t_boot_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    speed_m_s: np.ndarray
    current_t_log_s: np.ndarray
    current_seq: np.ndarray
    reached_t_log_s: np.ndarray
    reached_seq: np.ndarray

    def boot_time(self, t_log_s) -> np.ndarray:
        """Vehicle clock at log times (interpolated between position messages)."""
        return np.interp(np.asarray(t_log_s, dtype=float), self.t_log_s, self.t_boot_s)


@dataclass(frozen=True, eq=False)
class FlightLog:
    """What a log holds for validation.  ``systems``: the system ids with
    positions; ``seen``: every system id with any message (count);
    ``stopped``: where reading stopped early, or None."""

    path: Path
    kind: str  # "tlog" or "dataflash"
    systems: dict[int, LogSystem]
    seen: dict[int, int]
    n_messages: int
    damaged_bytes: int = 0
    stopped: str | None = None


ULOG_MAGIC = b"ULog\x01\x12\x35"
_GEOD = pyproj.Geod(ellps="WGS84")
_DF_MAGIC = b"\xa3\x95"


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a MAVLink telemetry log (``.tlog``: 8-byte big-endian
    microsecond timestamp before each MAVLink 1 or 2 packet) or an ArduPilot
    DataFlash log (``.bin``).  Damaged parts are skipped and a cut-off end is
    dropped, each with a :class:`LogDamagedWarning` naming the bytes and the
    log time; a log without positions is a :class:`FlightLogError`."""
    path = Path(path)
    if not path.is_file():
        raise FlightLogError(f"{path}: no such log file" if not path.exists() else f"{path}: not a file")
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(ULOG_MAGIC) or path.suffix.lower() == ".ulg":
        raise FlightLogError(f"{path}: a PX4 ULog (.ulg) is not supported; validate reads MAVLink telemetry logs "
                             f"(.tlog, as QGroundControl or MAVProxy record them) and ArduPilot DataFlash logs (.bin)")
    if path.suffix.lower() in (".bin", ".px4log") or head.startswith(_DF_MAGIC):
        flog = _read_dataflash(path)
    else:
        flog = _read_tlog(path)
    if not flog.systems:
        seen = ", ".join(f"{s} ({c} messages)" for s, c in sorted(flog.seen.items())) or "none"
        what = "GLOBAL_POSITION_INT" if flog.kind == "tlog" else "POS or GPS"
        raise FlightLogError(f"{path}: no position messages ({what} with a position) in the log; "
                             f"{flog.n_messages} messages read, from system ids {seen}")
    return flog


def _utc(t: float) -> str:
    try:
        return datetime.fromtimestamp(t, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    except (OverflowError, OSError, ValueError):
        return f"{t:.3f} s"


class _SystemRows:
    def __init__(self):
        self.pos: dict[int, list[tuple[float, float, float, float, float, float]]] = {}
        self.cur: list[tuple[float, int]] = []
        self.reached: list[tuple[float, int]] = []

    def build(self, sysid: int) -> LogSystem | None:
        if not self.pos:
            return None
        # The autopilot's positions (component 1), else the component with the most.
        comp = 1 if 1 in self.pos else max(self.pos, key=lambda c: len(self.pos[c]))
        a = np.array(self.pos[comp], dtype=float)
        order = np.argsort(a[:, 0], kind="stable")
        a = a[order]
        c = np.array(self.cur, dtype=float).reshape(-1, 2)
        r = np.array(self.reached, dtype=float).reshape(-1, 2)
        return LogSystem(sysid, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], c[:, 0],
                         c[:, 1].astype(np.int64), r[:, 0], r[:, 1].astype(np.int64))


def _read_tlog(path: Path) -> FlightLog:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    data = path.read_bytes()
    size = len(data)
    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    mmap = mavlink.mavlink_map
    crc = mavlink.x25crc
    GPI, MC, MIR = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
                    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED)
    wanted = {GPI, MC, MIR}
    rows: dict[int, _SystemRows] = {}
    seen: dict[int, int] = {}
    n_msg = 0
    last_t: float | None = None
    first_t: float | None = None
    damaged: list[tuple[int, int, float | None]] = []
    stopped = None

    def frame_at(ofs: int, check_crc: bool):
        """(total length, sysid, compid, msgid, packet start, header len, payload len) or None."""
        if ofs + 8 + 8 > size:
            return None
        marker = data[ofs + 8]
        if marker == 0xFE:
            plen = data[ofs + 9]
            hdr = 6
            sysid, compid, msgid = data[ofs + 11], data[ofs + 12], data[ofs + 13]
            total = hdr + plen + 2
        elif marker == 0xFD:
            if ofs + 8 + 12 > size:
                return None
            plen = data[ofs + 9]
            flags = data[ofs + 10]
            hdr = 10
            sysid, compid = data[ofs + 13], data[ofs + 14]
            msgid = data[ofs + 15] | (data[ofs + 16] << 8) | (data[ofs + 17] << 16)
            total = hdr + plen + 2 + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if flags & 0x01 else 0)
            if flags & ~0x01:
                return None  # unknown incompatibility flags: not a packet
        else:
            return None
        if ofs + 8 + total > size:
            return "short"
        if check_crc or msgid in wanted:
            m = mmap.get(msgid)
            if m is None:
                if check_crc:
                    return None
            else:
                p0 = ofs + 8
                c = crc(data[p0 + 1:p0 + hdr + plen])
                c.accumulate(bytes((m.crc_extra,)))
                if c.crc != (data[p0 + hdr + plen] | (data[p0 + hdr + plen + 1] << 8)):
                    return None
        return total, sysid, compid, msgid, hdr, plen

    def plausible(t: float) -> bool:
        return last_t is None or abs(t - last_t) <= 86400.0

    ofs = 0
    while ofs < size:
        fr = frame_at(ofs, check_crc=False)
        t = struct.unpack_from(">Q", data, ofs)[0] * 1e-6 if ofs + 8 <= size else None
        if fr == "short" or (fr is None and ofs + 8 + 8 > size):
            stopped = (f"the log is cut off at byte {size}: the message at byte {ofs} is incomplete "
                       f"({size - ofs} of its bytes are there); read up to log time "
                       f"{_utc(last_t) if last_t is not None else 'start'}")
            break
        if fr is None or t is None or not plausible(t):
            # Damaged: find the next offset that frames a packet with a good CRC.
            start = ofs
            ofs += 1
            found = False
            while ofs + 16 <= size:
                nxt = [x for x in (data.find(b"\xfe", ofs + 8), data.find(b"\xfd", ofs + 8)) if x >= 0]
                if not nxt:
                    break
                ofs = min(nxt) - 8
                fr2 = frame_at(ofs, check_crc=True)
                if isinstance(fr2, tuple) and plausible(struct.unpack_from(">Q", data, ofs)[0] * 1e-6):
                    found = True
                    break
                ofs += 1
            end = ofs if found else size
            damaged.append((start, end, last_t))
            if not found:
                break
            continue
        total, sysid, compid, msgid, hdr, plen = fr
        n_msg += 1
        seen[sysid] = seen.get(sysid, 0) + 1
        if first_t is None:
            first_t = t
        last_t = t
        if msgid in wanted:
            try:
                msg = mav.decode(bytearray(data[ofs + 8:ofs + 8 + total]))
            except Exception as exc:  # pymavlink raises MAVError, struct.error …
                damaged.append((ofs, ofs + 8 + total, last_t))
                log.debug("%s: byte %d: %s", path, ofs, exc)
            else:
                r = rows.setdefault(sysid, _SystemRows())
                if msgid == GPI:
                    if msg.lat != 0 or msg.lon != 0:  # 0, 0: no position yet
                        r.pos.setdefault(compid, []).append(
                            (t, msg.time_boot_ms * 1e-3, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                             math.hypot(msg.vx, msg.vy) * 1e-2))
                elif msgid == MC:
                    r.cur.append((t, int(msg.seq)))
                else:
                    r.reached.append((t, int(msg.seq)))
        ofs += 8 + total
    bad = sum(b - a for a, b, _ in damaged)
    for a, b, t in damaged[:5]:
        when = "before the first message" if t is None else f"after log time {_utc(t)}" + (
            f" ({t - first_t:.1f} s into the log)" if first_t is not None else "")
        warnings.warn(f"{path}: bytes {a}..{b} ({b - a} bytes) are not MAVLink packets (damaged?), skipped, {when}",
                      LogDamagedWarning, stacklevel=3)
    if len(damaged) > 5:
        warnings.warn(f"{path}: {len(damaged) - 5} more damaged parts skipped ({bad} damaged bytes in all)",
                      LogDamagedWarning, stacklevel=3)
    if stopped is not None:
        if first_t is not None and last_t is not None:
            stopped += f" ({last_t - first_t:.1f} s into the log)"
        warnings.warn(f"{path}: {stopped}", LogDamagedWarning, stacklevel=3)
    systems = {s: ls for s, r in rows.items() if (ls := r.build(s)) is not None}
    log.info("%s: %d MAVLink messages, systems %s, positions of %s", path, n_msg, sorted(seen), sorted(systems))
    return FlightLog(path, "tlog", systems, seen, n_msg, bad, stopped)


def _read_dataflash(path: Path) -> FlightLog:
    from pymavlink import mavutil

    try:
        df = mavutil.mavlink_connection(str(path))
    except Exception as exc:  # DFReader raises plain exceptions on a bad header
        raise FlightLogError(f"{path}: not a readable DataFlash log: {exc}") from None
    sysid = 1
    pos: list[tuple] = []
    gps: list[tuple] = []
    n_msg = 0
    stopped = None
    try:
        while True:
            m = df.recv_match(type=["POS", "GPS", "PARM"])
            if m is None:
                break
            n_msg += 1
            typ = m.get_type()
            if typ == "PARM":
                if m.Name in ("SYSID_THISMAV", "MAV_SYSID"):
                    sysid = int(m.Value)
                continue
            lat, lon = float(m.Lat), float(m.Lng)
            if lat == 0 and lon == 0:
                continue
            row = (float(m._timestamp), float(m.TimeUS) * 1e-6, lat, lon, float(m.Alt))
            if typ == "POS":
                pos.append(row)
            elif getattr(m, "Status", 3) >= 3:
                gps.append(row + (float(m.Spd),))
    except Exception as exc:  # a damaged record: keep what was read
        stopped = f"reading stopped at a damaged record after {n_msg} records ({exc})"
        warnings.warn(f"{path}: {stopped}", LogDamagedWarning, stacklevel=3)
    finally:
        try:
            df.close()
        except Exception:  # pragma: no cover - DFReader without a map
            pass
    systems = {}
    rows = pos or [g[:5] for g in gps]
    if rows:
        a = np.array(rows, dtype=float)
        a = a[np.argsort(a[:, 1], kind="stable")]
        if gps:
            g = np.array(gps, dtype=float)
            g = g[np.argsort(g[:, 1], kind="stable")]
            speed = np.interp(a[:, 1], g[:, 1], g[:, 5])
        else:
            speed = np.zeros(a.shape[0])
        empty = np.zeros(0)
        systems[sysid] = LogSystem(sysid, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], speed, empty,
                                   empty.astype(np.int64), empty, empty.astype(np.int64))
    return FlightLog(path, "dataflash", systems, {sysid: n_msg}, n_msg, 0, stopped)


@dataclass(frozen=True)
class Alignment:
    """How a log's clock was mapped to time since the coordinated start.

    ``clock``: "log" (one clock for all UAVs: the coordinated start is the
    earliest start event of any UAV) or "boot" (each vehicle's own clock,
    each UAV aligned at its own start event).  ``events``: per matched UAV
    ``(name, rule, event time on its clock)``, rule "MISSION_CURRENT" or
    "start point".  ``t0_s``: the log-clock time of the coordinated start
    (None with the boot clock).
    """

    clock: str
    t0_s: float | None
    events: tuple[tuple[str, str, float], ...]

    def to_dict(self) -> dict[str, Any]:
        return {"clock": self.clock, "t0_s": self.t0_s, "t0_utc": None if self.t0_s is None else _utc(self.t0_s),
                "events": [{"uav": n, "rule": r, "t_s": t} for n, r, t in self.events]}


def _polyline_distance(e: np.ndarray, n: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance ``(m,)`` of points to a polyline ``(k, 2)`` and the index of
    the nearest segment."""
    a = poly[:-1]
    b = poly[1:]
    ab = b - a
    ll = np.maximum((ab * ab).sum(axis=1), 1e-12)
    px = e[:, None] - a[None, :, 0]
    py = n[:, None] - a[None, :, 1]
    f = np.clip((px * ab[None, :, 0] + py * ab[None, :, 1]) / ll[None, :], 0.0, 1.0)
    dx = px - f * ab[None, :, 0]
    dy = py - f * ab[None, :, 1]
    d = np.hypot(dx, dy)
    k = np.argmin(d, axis=1)
    return d[np.arange(d.shape[0]), k], k


def _start_event(u: PlannedUav, ls: LogSystem, e: np.ndarray, n: np.ndarray, radius: float):
    """(rule, log time) of the UAV's coordinated start, or None."""
    last_nav = u.start_seq + 2 * u.n_leg - 1  # the target's item number
    sel = (ls.current_seq >= u.start_seq) & (ls.current_seq <= last_nav)
    if sel.any():
        return "MISSION_CURRENT", float(ls.current_t_log_s[np.argmax(sel)])
    # Geometric: the last closest pass of the start point before the first
    # closest pass of waypoint 1.
    d1 = np.hypot(e - u.waypoints_m[1, 0], n - u.waypoints_m[1, 1])
    i1 = int(np.argmin(d1))
    d0 = np.hypot(e[:i1 + 1] - u.waypoints_m[0, 0], n[:i1 + 1] - u.waypoints_m[0, 1])
    if d0.size == 0 or d0.min() > radius:
        return None
    i0 = int(d0.size - 1 - np.argmin(d0[::-1]))
    return "start point", float(ls.t_log_s[i0])


def log_timeline(plan: ValidationPlan, flog: FlightLog, *, clock: str = "log",
                 match_radius_m: float = 1000.0, reach_radius_m: float = 100.0) -> tuple[FlightTimeline, Alignment]:
    """Match a log's systems to the plan's UAVs and align them in time.

    A system is UAV ``j`` when it has ``j``'s system id and its track comes
    within ``match_radius_m`` of ``j``'s planned path; otherwise it is left
    out with a :class:`LogMatchWarning`.  No UAV of the plan in the log is a
    :class:`FlightLogError`.

    Alignment, per UAV: the first MISSION_CURRENT whose item is a
    coordinated one (from ``start_seq``, the first leg's DO_CHANGE_SPEED, to
    the target), i.e. the moment the vehicle begins its first leg; without
    one, the last time it passes closest to its start point (within
    ``reach_radius_m``) before it first comes closest to waypoint 1.  With
    ``clock="log"`` time 0 is the earliest of these events over the UAVs
    (one coordinated start for all); with ``clock="boot"`` every UAV's own
    event on its own vehicle clock.
    """
    if clock not in ("log", "boot"):
        raise ValidationInputError(f"clock {clock!r}: allowed are log, boot")
    matched: dict[int, tuple[LogSystem, np.ndarray, np.ndarray]] = {}
    notes = []
    for j, u in enumerate(plan.uavs):
        ls = flog.systems.get(u.sysid)
        if ls is None:
            warnings.warn(f"{flog.path}: {u.name} (system id {u.sysid}) is not in the log"
                          + ("" if u.sysid not in flog.seen else " with a position"), LogMatchWarning, stacklevel=2)
            notes.append(f"{u.name} (sysid {u.sysid}) not in the log")
            continue
        # Far away (another continent): the great-circle distance, not ENU.
        o = plan.frame.origin
        _, _, dist_o = _GEOD.inv(np.full(ls.lat_deg.size, o.lon_deg), np.full(ls.lat_deg.size, o.lat_deg),
                                 ls.lon_deg, ls.lat_deg)
        reach = float(np.hypot(u.waypoints_m[:, 0], u.waypoints_m[:, 1]).max())  # the path's farthest point
        if dist_o.min() > reach + match_radius_m + 10_000.0:
            i = int(np.argmin(dist_o))
            dmin = float(dist_o[i]) - reach  # a lower bound of the distance to the path
            e = n = None
        else:
            e, n = plan.frame.horizontal_to_enu(ls.lat_deg, ls.lon_deg)
            d, _ = _polyline_distance(e, n, u.waypoints_m)
            i = int(np.argmin(d))
            dmin = float(d[i])
        if dmin > match_radius_m:
            far = f"{dmin / 1000:.0f} km" if dmin >= 10_000 else f"{dmin:.0f} m"
            msg = (f"system id {u.sysid} of the log is not {u.name} of this plan: its track comes no closer than "
                   f"{far} to {u.name}'s planned path (nearest at lat {ls.lat_deg[i]:.5f}, lon {ls.lon_deg[i]:.5f}; "
                   f"a match needs {match_radius_m:g} m)")
            warnings.warn(f"{flog.path}: {msg}; left out", LogMatchWarning, stacklevel=2)
            notes.append(msg)
            continue
        matched[j] = (ls, e, n)
    if not matched:
        plan_ids = ", ".join(f"{u.name} (sysid {u.sysid})" for u in plan.uavs)
        raise FlightLogError(f"{flog.path}: no UAV of this plan in the log; the plan's UAVs are {plan_ids}; "
                             + "; ".join(notes))
    for j, (ls, _, _) in matched.items():
        span_log = ls.t_log_s[-1] - ls.t_log_s[0]
        span_boot = ls.t_boot_s[-1] - ls.t_boot_s[0]
        if clock == "log" and span_log > 10.0 and abs(span_boot / span_log - 1.0) > 0.1:
            warnings.warn(f"{flog.path}: {plan.uavs[j].name}: the vehicle clock runs {span_boot / span_log:.2f}x the "
                          f"log clock (SITL speed-up?); times are on the log clock, use clock 'boot' "
                          f"(--clock boot) to validate on the vehicle's", LogClockWarning, stacklevel=2)
    events = {}
    for j, (ls, e, n) in matched.items():
        ev = _start_event(plan.uavs[j], ls, e, n, reach_radius_m)
        if ev is not None:
            rule, t_ev = ev
            events[j] = (rule, t_ev if clock == "log" else float(ls.boot_time(t_ev)))
    if not events:
        names = ", ".join(plan.uavs[j].name for j in matched)
        raise FlightLogError(f"{flog.path}: cannot find the coordinated start of {names}: no MISSION_CURRENT of a "
                             f"coordinated item (from the manifest's start_seq to the target) and no pass within "
                             f"{reach_radius_m:g} m of the start point before waypoint 1")
    t0 = min(t for _, t in events.values()) if clock == "log" else None
    tracks: list[dict[str, np.ndarray] | None] = [None] * len(plan.uavs)
    for j, (ls, e, n) in matched.items():
        if clock == "log":
            t = ls.t_log_s - t0
        else:
            if j not in events:
                warnings.warn(f"{flog.path}: {plan.uavs[j].name}: no start event on its own clock; left out",
                              LogMatchWarning, stacklevel=2)
                continue
            t = ls.t_boot_s - events[j][1]
        order = np.argsort(t, kind="stable")
        tracks[j] = dict(t_s=t[order], east_m=e[order], north_m=n[order], lat_deg=ls.lat_deg[order],
                         lon_deg=ls.lon_deg[order], alt_m=ls.alt_m[order], speed_m_s=ls.speed_m_s[order])
    align = Alignment(clock, t0, tuple((plan.uavs[j].name, r, t) for j, (r, t) in sorted(events.items())))
    return FlightTimeline.from_tracks(plan.names, tracks, plan.frame), align


# ----------------------------------------------------------------- checks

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

    # -- terrain
    lim = th.min_obstacle_distance_m
    if terrain_field is None:
        results.append(CheckResult("terrain", name, False, None, lim, "m", f"> {_num(lim)} m", None,
                                   f"{name}: no terrain to check against"))
    else:
        ter = terrain_field.terrain
        td, te, tn = _densify(tw, ew, nw, 0.5 * ter.cell_m, th.max_gap_s)
        dist = terrain_field.at(u.alt_m, te, tn)
        i = int(np.argmin(dist))
        legi = _leg_at(passes, td[i], u.n_leg)
        ok = bool(dist[i] > lim) if lim > 0 else bool(dist[i] > 0)
        off = not bool(ter.contains(te[i], tn[i]))
        elev = float(ter.elevation_at(te[i], tn[i])) if not off else math.nan
        solid = u.alt_m - terrain_field.clearance_m
        what = ("leaves the terrain" if off else
                f"passes {dist[i]:.0f} m from terrain at or above {solid:.0f} m "
                f"(alt {u.alt_m:.0f} m - clearance {terrain_field.clearance_m:.0f} m; ground here {elev:.0f} m)")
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
        wh = _where(plan, u.t_s[legc], pts[legc, 0], pts[legc, 1], leg=legc)
        wh = replace(wh, t_s=None)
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
        tr = flown.of(j)
        tr = tr if tr["t_s"].size else None
        rep, arrival, _ = _uav_checks(plan, j, tr, th, tfield, None if legs is None else legs[j], label)
        uav_reports.append(rep)
        arrivals.append(arrival)
        tracks.append(flown.of(j))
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
    from .cost import paths_from_waypoints
    from .simulator import simulate

    log.info("%s: missing; the planned timeline is re-simulated from plan.json", path)
    tracks = []
    for u in plan.uavs:
        pts = next(p for p in plan.doc["uavs"] if p.get("name") == u.name)["waypoints"]
        v = np.array([[float(p["speed_m_s"]) for p in pts]])
        tl = simulate(paths_from_waypoints(u.waypoints_m[None], v), plan.dt_s, (u.name,))
        tracks.append(dict(t_s=tl.t_s, east_m=tl.east_m, north_m=tl.north_m, alt_m=np.full(tl.t_s.size, u.alt_m),
                           speed_m_s=tl.speed_m_s))
    return FlightTimeline.from_tracks(plan.names, tracks, plan.frame)


# -------------------------------------------------------------- top level

def validate_plan_dir(plan_dir: str | Path, *, timeline: str | Path | None = None, log_file: str | Path | None = None,
                      thresholds: Thresholds = Thresholds(), model: ReflyModel = ReflyModel(), clock: str = "log",
                      mission_format: str | None = None, scenario_file: str | Path | None = None) -> ValidationReport:
    """Validate a plan directory: re-fly its mission files (default), or
    check a recorded ``timeline`` CSV or a flight log ``log_file`` against
    the plan.  Warnings are issued and also kept in the report."""
    if timeline is not None and log_file is not None:
        raise ValidationInputError("give a recorded timeline or a log, not both")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan = load_plan(plan_dir, mission_format=mission_format, scenario_file=scenario_file)
        legs = None
        alignment = None
        if timeline is not None:
            flown = read_timeline_csv(timeline, plan)
            source = {"kind": "timeline", "path": str(timeline), "label": f"timeline {Path(timeline).name}"}
        elif log_file is not None:
            flog = read_flight_log(log_file)
            th = thresholds.resolved(plan)
            flown, alignment = log_timeline(plan, flog, clock=clock, match_radius_m=th.match_radius_m,
                                            reach_radius_m=max(th.max_cross_track_m, 100.0))
            source = {"kind": flog.kind, "path": str(log_file), "label": f"log {Path(log_file).name}",
                      "messages": flog.n_messages, "damaged_bytes": flog.damaged_bytes, "stopped": flog.stopped}
        else:
            flown, legs = refly_plan(plan, model)
            source = {"kind": "refly", "label": "re-flown mission files",
                      "files": [str(u.mission_path) for u in plan.uavs],
                      "model": {k: v for k, v in asdict(model).items()}}
        report = check_flight(plan, flown, thresholds, legs=legs, source=source, alignment=alignment)
    texts = []
    for w in caught:
        texts.append(str(w.message))
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return replace(report, warnings=tuple(texts))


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
    lines.append("")
    lines.append(f"{'subject':<14}{'check':<16}{'result':<8}{'worst':>12}  {'limit':<26}{'where / when'}")
    for c in report.checks:
        val = "-" if c.value is None else f"{c.value:.2f} {c.unit}"
        where = "" if c.where is None else c.where.text()
        lines.append(f"{c.subject:<14}{c.check:<16}{'PASS' if c.passed else 'FAIL':<8}{val:>12}  {c.limit:<26}{where}")
    lines.append("")
    if report.passed:
        lines.append(f"all {len(report.checks)} checks pass")
    else:
        lines.append(f"{len(report.failures)} of {len(report.checks)} checks fail:")
        lines += [f"  {c.message}" for c in report.failures]
    return "\n".join(lines)
