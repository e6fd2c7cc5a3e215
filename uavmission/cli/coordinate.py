"""``uavmission coordinate``: keep the flying team on its common arrival time."""

from __future__ import annotations

import json
import math
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import click

from .common import FiniteFloat, handle_errors, output_options, setup_logging
from .common import parse_instant
from .upload import link_options, parse_link_args

EXIT_SPREAD = 3


def _parse_started_at(text: str | None, plan_dir: Path) -> float | None:
    from ..errors import InputError

    if text is None:
        record = plan_dir / "start.json"  # written by `uavmission start`
        if not record.is_file():
            return None
        try:
            value = json.loads(record.read_text(encoding="utf-8")).get("go_wall_time")
        except (OSError, ValueError, AttributeError):
            value = None
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise InputError(f"{record}: no go_wall_time (seconds since the Unix epoch); run `uavmission start` "
                             "again, or give --started-at")
        if abs(value - time.time()) > 86400:
            when = datetime.fromtimestamp(value, timezone.utc).strftime("%Y-%m-%d %H:%M:%S")
            raise InputError(f"{record}: the start it records ({when} UTC) is not within a day of now: a record "
                             "of an earlier flight? Run `uavmission start` for this one, or give --started-at")
        return float(value)
    value = parse_instant(text, "--started-at")
    if abs(value - time.time()) > 86400:
        raise InputError(f"--started-at {text!r}: not within a day of now")
    return value


@click.command("coordinate")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@link_options
@click.option("--started-at", metavar="TIME",
              help="When the team started (Unix seconds or ISO 8601) [default: PLAN_DIR/start.json, else "
                   "inferred from the UAVs' progress].")
@click.option("--period", "period_s", type=FiniteFloat(0.2, 60), default=1.0, show_default=True,
              help="At most one speed command per UAV per this many seconds (a new leg: at once).")
@click.option("--lost-after", "lost_after_s", type=FiniteFloat(0.5, 600), default=5.0, show_default=True,
              help="Seconds without telemetry after which a vehicle is lost.")
@click.option("--tlog", "tlog_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Log of what was seen and sent [default: PLAN_DIR/coordinate.tlog].")
@output_options(json_help='Print {"arrivals_s": ..., "spread_s": ..., "speed_commands": ...} on stdout.',
                quiet_help="No live table, only errors.")
@handle_errors
def coordinate_cmd(plan_dir, connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
                   source_system, started_at, period_s, lost_after_s, tlog_path, as_json, verbose, quiet):
    """Keep the vehicles of PLAN_DIR on their common arrival time while they
    fly (run after `uavmission start`): reads each vehicle's position and
    mission progress, estimates where it stands against its schedule and the
    wind it meets, and sends MAV_CMD_DO_CHANGE_SPEED (acknowledged, within
    the vehicle's limits, rate-limited) so that all arrive together.  Stops
    when all have arrived, or on Ctrl-C.  Exit 0 when the arrival spread is
    within the scenario's arrival_tolerance_s, 3 when it is not, 1 when a
    vehicle was lost."""
    from ..coordinate.live import CoordinatorSettings, coordinate
    from ..coordinate.schedule import schedules_of
    from ..coordinate.tlog import TlogWriter
    from ..errors import FleetError
    from ..frame import EnuFrame, GeoPoint
    from ..link.transport import LinkGroup
    from ..plandir import load_plan_doc

    setup_logging(verbose, quiet)
    endpoints, key = parse_link_args(connect, signing_key)
    doc = load_plan_doc(plan_dir)
    schedules = schedules_of(doc, plan_dir)
    o = doc.frame.origin
    frame = EnuFrame(GeoPoint(o.lat_deg, o.lon_deg, o.alt_m))
    settings = CoordinatorSettings(period_s=period_s, lost_after_s=lost_after_s, discover_timeout_s=discover_timeout_s,
                                   command_timeout_s=timeout_s, command_retries=retries)
    tolerance_s = float(doc.scenario.resolved.coordination.arrival_tolerance_s)
    started = _parse_started_at(started_at, plan_dir)
    tlog = TlogWriter(tlog_path or plan_dir / "coordinate.tlog")
    table = None if quiet else _LiveTable(sys.stderr)  # on stderr: --json's stdout stays JSON alone
    try:
        with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
            result = coordinate(group, schedules, frame, planned_wind=doc.planned_wind, settings=settings,
                                started_at_utc=started, tlog=tlog, on_tick=None if table is None else table.show)
    finally:
        tlog.close()
    if table is not None:
        table.show_final(result, tolerance_s)
    if as_json:
        click.echo(json.dumps(result.as_dict(), indent=2))
    if result.lost:
        raise FleetError(f"lost during the flight: {', '.join(result.lost)}; the others were coordinated "
                         f"(spread {result.spread_s} s)", result)
    if result.spread_s is None or result.spread_s > tolerance_s or any(v is None for v in result.arrivals_s.values()):
        click.echo(f"uavmission: error: arrival spread {result.spread_s} s is beyond the tolerance {tolerance_s:g} s "
                   f"(arrivals {result.arrivals_s})", err=True)
        sys.exit(EXIT_SPREAD)


class _LiveTable:
    """Per UAV: leg, ETA error, commanded speed; redrawn in place on a terminal, every 5 s otherwise."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self.last = -math.inf
        self.lines = 0

    def show(self, states, t_now) -> None:
        now = time.monotonic()
        if now - self.last < (1.0 if self.tty else 5.0):
            return
        self.last = now
        nw = max([3] + [len(s.schedule.name) for s in states]) + 1  # long names keep the columns
        rows = [f"t = {'-' if t_now is None else f'{t_now:.0f} s'}",
                f"{'uav':<{nw}}{'leg':>5}{'eta_err_s':>11}{'cmd_m_s':>9}{'wind':>20}  state"]
        for s in states:
            c = s.last_command
            leg = "-" if s.leg is None else str(min(s.leg, s.schedule.n_leg - 1) + 1)
            eta = "-" if c is None else f"{c.eta_error_s:+.1f}"
            cmd = "-" if s.last_sent_m_s is None else f"{s.last_sent_m_s:.2f}"
            w = s.wind.wind()
            wind = "-" if w is None else w.text()
            state = "lost" if s.lost else "arrived" if s.arrived_s is not None else "target reached" \
                if s.reached_s is not None else ("at limit" if c is not None and c.saturated else "flying")
            rows.append(f"{s.schedule.name:<{nw}}{leg:>5}{eta:>11}{cmd:>9}{wind:>20}  {state}")
        if self.tty and self.lines:
            self.stream.write(f"\x1b[{self.lines}F\x1b[J")
        self.stream.write("\n".join(rows) + "\n")
        self.stream.flush()
        self.lines = len(rows)

    def show_final(self, result, tolerance_s: float) -> None:
        nw = max([10] + [len(n) + 1 for n in result.arrivals_s])
        for name, t in result.arrivals_s.items():
            r = result.reached_s.get(name)
            self.stream.write(f"{name:<{nw}} over the target {'-' if t is None else f'{t:.2f} s'} "
                              f"(reported reached {'-' if r is None else f'{r:.2f} s'})\n")
        self.stream.write(f"arrival spread over the target {result.spread_s} s (tolerance {tolerance_s:g} s), "
                          f"{result.speed_commands} speed commands\n")
