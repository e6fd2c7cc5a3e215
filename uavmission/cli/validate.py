"""``uavmission validate``: the exported missions, or a recorded flight, against the plan."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import click

from .common import FiniteFloat, handle_errors, output_options, parse_instant, setup_logging

EXIT_CHECK_FAILED = 3


def _plain_warnings() -> None:
    """Warnings as one log line each ("LogDamagedWarning: …"), without the
    source line that the default formatting adds."""
    import logging
    import warnings

    pw = logging.getLogger("py.warnings")

    def show(message, category, filename, lineno, file=None, line=None):
        pw.warning("%s: %s", category.__name__, message)

    warnings.showwarning = show


@click.command("validate")
@click.argument("plan_dir", type=click.Path(path_type=Path))
@click.option("--timeline", "timeline", type=click.Path(path_type=Path),
              help="A recorded timeline CSV (the columns of timeline.csv) to check instead of re-flying the missions.")
@click.option("--log", "log_file", type=click.Path(path_type=Path),
              help="A flight log to check: MAVLink telemetry (.tlog), ArduPilot DataFlash (.bin) or PX4 ULog "
                   "(.ulg; a directory: its .ulg files, one per vehicle).")
@click.option("--clock", type=click.Choice(["log", "boot"]), default="log", show_default=True,
              help="Log time base: the log's (one clock for all UAVs) or each vehicle's own (SITL speed-up).")
@click.option("--started-at", "started_at", metavar="TIME",
              help="With --log: the coordinated start (Unix seconds or ISO 8601) that time 0 is [default: "
                   "PLAN_DIR/start.json's go_wall_time, written by `uavmission start`, when the log covers it; "
                   "else the vehicles' start events].")
@click.option("--format", "mission_format", type=click.Choice(["plan", "waypoints"]),
              help="Mission files to re-fly [default: .plan when the manifest lists it, else .waypoints].")
@click.option("--accel", "accel_limit_m_s2", type=FiniteFloat(min=0, min_open=True), metavar="M/S2",
              help="Re-fly: acceleration limit [default: speed changes at once].")
@click.option("--wind", "wind_text", metavar="SPEED@FROM",
              help="Re-fly the fixed wings (airspeed holders) in this wind instead of the planned one: m/s @ degrees "
                   "clockwise from true north where it blows from (METAR), e.g. 5@270 (towards +east), or calm "
                   "[default: the wind in plan.json, calm if none].")
@click.option("--turn-radius", "turn_radius_m", type=FiniteFloat(min=0, min_open=True), metavar="M",
              help="Re-fly: turn radius of fixed-wing profiles [default: sharp corners].")
@click.option("--max-time-error", "max_time_error_s", type=FiniteFloat(min=0), default=2.0, show_default=True,
              metavar="S", help="Per-waypoint time error limit.")
@click.option("--max-cross-track", "max_cross_track_m", type=FiniteFloat(min=0), default=50.0,
              show_default=True, metavar="M", help="Cross-track error limit.")
@click.option("--max-arrival-spread", "max_arrival_spread_s", type=FiniteFloat(min=0), metavar="S",
              help="Arrival spread limit [default: the scenario's arrival_tolerance_s, or the plan's own spread if "
                   "larger].")
@click.option("--min-separation", "min_separation_m", type=FiniteFloat(min=0), metavar="M",
              help="Pair separation limit outside the terminal zone [default: the plan's d_safe_m].")
@click.option("--terminal-radius", "terminal_radius_m", type=FiniteFloat(min=0), metavar="M",
              help="Terminal zone radius [default: the plan's terminal_radius_m].")
@click.option("--min-obstacle-distance", "min_obstacle_distance_m", type=FiniteFloat(min=0), metavar="M",
              help="Horizontal distance the track must keep from terrain at or above flight altitude - vertical "
                   "clearance [default: the scenario's margin_m, i.e. outside the grown obstacles].")
@click.option("--max-alt-error", "max_alt_error_m", type=FiniteFloat(min=0), default=5.0, show_default=True,
              metavar="M", help="How far a coordinated waypoint's altitude (of the mission file, or flown) may be below "
                                "the plan's alt_m, or above it (at the target: above its layered altitude).")
@click.option("--speed-tolerance", "speed_tolerance_m_s", type=FiniteFloat(min=0), default=0.5,
              show_default=True, metavar="M/S", help="Allowed excursion beyond the vehicle profile's speed limits.")
@click.option("--max-gap", "max_gap_s", type=FiniteFloat(min=0, min_open=True), default=5.0, show_default=True,
              metavar="S", help="Longest time without a position in a recorded track.")
@click.option("--step", "step_s", type=FiniteFloat(0.001, 60), metavar="S",
              help="Time step of the separation check [default: the plan's dt_s].")
@click.option("--match-radius", "match_radius_m", type=FiniteFloat(min=0, min_open=True), default=1000.0,
              show_default=True, metavar="M",
              help="A log's system is the plan's UAV only if it comes this close to the UAV's planned path.")
@click.option("--scenario", "scenario_file", type=click.Path(dir_okay=False, path_type=Path),
              help="The scenario file, to find a GeoTIFF terrain given by a relative path [default: plan.json's].")
@click.option("--write-timeline", "write_timeline", type=click.Path(dir_okay=False, path_type=Path),
              help="Also write the flown (re-flown or aligned recorded) timeline to this CSV.")
@click.option("--no-plot", is_flag=True, help="Do not write PLAN_DIR/validation.png.")
@output_options(json_help="Print the report as JSON on stdout instead of the table.", quiet_help="Only errors; no table.")
@handle_errors
def validate_cmd(plan_dir, timeline, log_file, clock, started_at, mission_format, accel_limit_m_s2, wind_text, turn_radius_m,
                 max_time_error_s, max_cross_track_m, max_arrival_spread_s, min_separation_m, terminal_radius_m,
                 min_obstacle_distance_m, max_alt_error_m, speed_tolerance_m_s, max_gap_s, step_s, match_radius_m, scenario_file,
                 write_timeline, no_plot, as_json, verbose, quiet):
    """Validate PLAN_DIR (written by `uavmission plan` / `export`).

    Without --timeline or --log, the mission files of the manifest are read
    from disk and flown by a point-mass model, then checked against the plan:
    per-waypoint time error, cross-track error, waypoint altitudes, arrival
    spread, separation of every pair outside the terminal zone, terrain
    clearance, speeds within the vehicle profile, coverage.  Writes PLAN_DIR/validation.png.

    --wind SPEED@FROM re-flies the fixed wings in another wind than planned
    (they hold the commanded airspeeds, the ground speeds follow); the table
    then shows each UAV's arrival and waypoint time errors in that wind.

    Exit codes: 0 every check passes, 3 a check fails (a waypoint off
    schedule by more than --max-time-error, an arrival spread beyond
    --max-arrival-spread, by default the scenario's arrival_tolerance_s, a
    pair closer than d_safe …), 1 runtime error, 2 bad input (also a wind the
    vehicles cannot fly in).
    """
    from ..atomic import write_files_atomically
    from ..validate import ReflyModel, Thresholds, format_table, parse_wind, validate_plan_dir
    from ..errors import ValidationInputError

    setup_logging(verbose, quiet)
    _plain_warnings()
    if timeline is not None and log_file is not None:
        raise ValidationInputError("give --timeline or --log, not both")
    thresholds = Thresholds(
        max_time_error_s=max_time_error_s, max_cross_track_m=max_cross_track_m,
        max_arrival_spread_s=max_arrival_spread_s, min_separation_m=min_separation_m,
        terminal_radius_m=terminal_radius_m, min_obstacle_distance_m=min_obstacle_distance_m,
        max_alt_error_m=max_alt_error_m, speed_tolerance_m_s=speed_tolerance_m_s, max_gap_s=max_gap_s, step_s=step_s, match_radius_m=match_radius_m)
    model = ReflyModel(accel_limit_m_s2=accel_limit_m_s2, turn_radius_m=turn_radius_m)
    wind = None if wind_text is None else parse_wind(wind_text)
    start_utc, start_source = _recorded_start(started_at, plan_dir) if log_file is not None else (None, "")
    report = validate_plan_dir(plan_dir, timeline=timeline, log_file=log_file, thresholds=thresholds, model=model,
                               clock=clock, mission_format=mission_format, scenario_file=scenario_file, wind=wind,
                               started_at_utc=start_utc, started_at_source=start_source)
    written = []
    if write_timeline is not None:
        text = report.flown.csv_text()
        written += write_files_atomically(write_timeline.parent if str(write_timeline.parent) else Path("."),
                                          {write_timeline.name: lambda p: p.write_text(text, encoding="utf-8")})
    if not no_plot:
        from ..validate.plots import write_validation_png

        written.append(write_validation_png(report))
    if as_json:
        doc = report.to_dict()
        doc["written"] = [str(p) for p in written]
        click.echo(json.dumps(doc, indent=2))
    elif not quiet:
        click.echo(format_table(report))
        if written:
            click.echo("written: " + ", ".join(str(p) for p in written))
    if not report.passed:
        sys.exit(EXIT_CHECK_FAILED)


def _recorded_start(text: str | None, plan_dir: Path) -> tuple[float | None, str]:
    """``(UTC seconds, where it came from)`` of the coordinated start: ``--started-at``, else
    ``PLAN_DIR/start.json``'s ``go_wall_time`` (None: neither)."""
    from ..errors import InputError

    if text is not None:
        return parse_instant(text, "--started-at"), "--started-at"
    record = plan_dir / "start.json"
    if not record.is_file():
        return None, ""
    try:
        value = json.loads(record.read_text(encoding="utf-8")).get("go_wall_time")
    except (OSError, ValueError, AttributeError):
        value = None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{record}: no go_wall_time (seconds since the Unix epoch); run `uavmission start` "
                         f"again, give --started-at, or remove the file")
    return float(value), f"{record.name} go_wall_time"
