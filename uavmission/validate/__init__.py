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
:class:`Thresholds`: per-waypoint time error (and, for a re-fly, the mission
file's legs are the plan's), cross-track error, the waypoints' altitudes
against the plan's (the target's layered), arrival spread, separation of
every pair outside the terminal zone, terrain clearance against the
scenario's grown obstacles at the altitude flown, speeds within the vehicle
profile's limits and coverage (the flown track reaches the target without
gaps).  The result is a :class:`ValidationReport`: one
:class:`CheckResult` per UAV and check (and per pair for the separation),
each with pass/fail, the worst value and where and when it happened.

Timelines are the flight model's columnar :class:`~uavmission.flight.Timeline` (field → ``(n_rows,)``
array, like pyulog); the columns are those of ``timeline.csv``.
The library logs and warns (:class:`ValidationWarning` subclasses); it never
prints.  See ``docs/validate.md``.

The modules, each importing only those above it (and the private
``_util``, helpers shared by ``logs``, ``uav_checks`` and ``report``; the
errors and warnings are in :mod:`uavmission.errors`):

* :mod:`~uavmission.validate.plan`: :func:`load_plan`, the plan
  (:class:`ValidationPlan`, :class:`PlannedUav`), :class:`Thresholds` and
  :class:`ReflyModel`;
* :mod:`~uavmission.validate.timeline`:
  :func:`read_timeline_csv`;
* :mod:`~uavmission.validate.refly`: :func:`mission_legs`,
  :func:`refly_plan`;
* :mod:`~uavmission.validate.logs`: :func:`read_flight_log`,
  :func:`log_timeline`;
* :mod:`~uavmission.validate.results`: the report's classes
  (:class:`ValidationReport`, :class:`UavReport`, :class:`CheckResult`,
  :class:`Where`, :class:`PairSeparation`);
* :mod:`~uavmission.validate.uav_checks`: the checks of one UAV, one
  function each;
* :mod:`~uavmission.validate.checks`: :func:`check_flight`, the fleet's
  checks, :func:`pair_separations`, :func:`planned_timeline`;
* :mod:`~uavmission.validate.report`: :func:`validate_plan_dir`,
  :func:`format_table`.

The names of ``__all__`` are importable from ``uavmission.validate`` itself.
"""

from __future__ import annotations

from .checks import check_flight, pair_separations, planned_timeline
from ..errors import (FlightLogError, LogClockWarning, LogDamagedWarning, LogMatchWarning, MissionFilesDifferWarning,
                     TimelineFileError, TrackGapWarning, ValidationInputError, ValidationWarning)
from .logs import Alignment, FlightLog, LogSystem, log_timeline, read_flight_log
from .plan import PlannedUav, ReflyModel, Thresholds, ValidationPlan, load_plan, parse_wind
from .refly import MissionLegs, mission_legs, refly_plan
from .report import format_table, validate_plan_dir
from .results import CHECKS, CheckResult, PairSeparation, UavReport, ValidationReport, Where
from .timeline import read_timeline_csv

__all__ = [
    "ValidationInputError", "TimelineFileError", "FlightLogError", "ValidationWarning", "LogDamagedWarning",
    "TrackGapWarning", "LogMatchWarning", "MissionFilesDifferWarning", "LogClockWarning",
    "Thresholds", "ReflyModel", "PlannedUav", "ValidationPlan", "load_plan", "parse_wind",
    "MissionLegs", "mission_legs", "refly_plan", "read_timeline_csv", "LogSystem", "FlightLog",
    "read_flight_log", "Alignment", "log_timeline", "Where", "CheckResult", "UavReport", "PairSeparation",
    "ValidationReport", "check_flight", "validate_plan_dir", "planned_timeline", "pair_separations",
    "format_table", "CHECKS",
]
