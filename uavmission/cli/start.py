"""``uavmission start``: every vehicle onto its first coordinated leg at one instant."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging
from .upload import finite_option, link_options, make_timing, parse_link_args

ON_BOARD_MIN_AHEAD_S = 3.0  # upload, verify and AUTO before the instant (the test vehicles take about 1 s)
ON_BOARD_MAX_AHEAD_S = 3600.0


@click.command("start")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@link_options
@click.option("--only", multiple=True, metavar="UAV",
              help="Start only these UAVs (names or system ids; repeat or comma-separate).")
@click.option("--verify/--no-verify", default=True, show_default=True,
              help="Download each vehicle's mission first and refuse to start if it is not the planned one.")
@click.option("--lead", "lead_s", type=click.FloatRange(min=0.0, max=10.0), default=0.2, show_default=True,
              callback=finite_option,
              help="Seconds between the last vehicle being ready and the common start instant.")
@click.option("--takeoff-timeout", "takeoff_timeout_s", type=click.FloatRange(min=1.0, max=600), default=120.0,
              show_default=True, callback=finite_option,
              help="Seconds a vehicle on the ground may take to take off and hold.")
@click.option("--confirm-timeout", "confirm_timeout_s", type=click.FloatRange(min=0.5, max=60), default=5.0,
              show_default=True, callback=finite_option,
              help="Seconds after the start for each vehicle's HEARTBEAT to show AUTO/Mission.")
@click.option("--on-board-at", "on_board_at", metavar="TIME", default=None,
              help="On-board timed start (ArduCopter): rebuild and upload each mission with a NAV_DELAY until "
                   "TIME (ISO 8601 UTC, e.g. 2026-12-15T20:30:00Z, or +SECONDS from now; rounded up to a whole "
                   f"second, {ON_BOARD_MIN_AHEAD_S:g} s to {ON_BOARD_MAX_AHEAD_S:g} s ahead) after the start "
                   "waypoint, put every vehicle into AUTO on it ahead of time, and let each leave at TIME by "
                   "its own clock.")
@output_options(json_help="Print the result as JSON on stdout instead of the table.", quiet_help="Only errors.")
@handle_errors
def start_cmd(plan_dir, connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
              source_system, only, verify, lead_s, takeoff_timeout_s, confirm_timeout_s, on_board_at, as_json, verbose,
              quiet):
    """Start every vehicle of PLAN_DIR on its first coordinated leg at the
    same instant, as its firmware expects: each vehicle's mode, armed and
    landed state is read from its HEARTBEAT first; a vehicle in the air is
    set to its first coordinated item and sent MAV_CMD_MISSION_START at the
    instant; one already in AUTO/Mission is only set to that item, at the
    instant (earlier it would leave at once); one on the ground with a
    NAV_TAKEOFF takes off and holds first.  No vehicle takes off or starts
    unless all are ready.  Afterwards every vehicle's HEARTBEAT must show
    AUTO/Mission; each acknowledgement and the skew are reported, and the
    common instant is recorded in PLAN_DIR/start.json (for `uavmission
    coordinate`).  Exit 1 names any vehicle that did not start.

    With --on-board-at the missions get a NAV_DELAY to that UTC instant
    (written to PLAN_DIR and uploaded, verified), and the vehicles wait on
    board: the radio latency no longer skews the start.  ArduPlane (it skips
    NAV_DELAY while armed) and PX4 (no absolute-time delay) are refused, exit 2."""
    from ..errors import FleetError
    from ..link.fleet import load_plan_missions
    from ..link.start import start_fleet, start_fleet_on_board
    from ..link.transport import LinkGroup

    setup_logging(verbose, quiet)
    endpoints, key = parse_link_args(connect, signing_key)
    timing = make_timing(timeout_s, item_timeout_s, retries, attempts)
    go_wall = None if on_board_at is None else parse_on_board_at(on_board_at)
    if go_wall is not None:
        _refuse_firmware(plan_dir)
    missions = load_plan_missions(plan_dir, only=only)
    with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
        if go_wall is None:
            result = start_fleet(group, missions, timing=timing, discover_timeout_s=discover_timeout_s, verify=verify,
                                 lead_s=lead_s, takeoff_timeout_s=takeoff_timeout_s,
                                 confirm_timeout_s=confirm_timeout_s)
        else:
            missions = _upload_on_board(plan_dir, group, go_wall, only, timing, discover_timeout_s)
            result = start_fleet_on_board(group, missions, go_wall, timing=timing,
                                          discover_timeout_s=discover_timeout_s, verify=False,
                                          takeoff_timeout_s=takeoff_timeout_s, confirm_timeout_s=confirm_timeout_s)
    fields = {"plan_dir": str(plan_dir), "ok": result.ok, "commanded": result.commanded,
              "sent_skew_ms": _r(result.sent_skew_ms), "ack_skew_ms": _r(result.ack_skew_ms),
              "go_wall_time": result.go_wall_time}
    if go_wall is not None:
        fields.update(on_board=True, left_skew_ms=_r(result.left_skew_ms))
    record = json.dumps({**fields, "vehicles": [r.as_dict() for r in result.rows]}, indent=2)
    if result.commanded:
        # The common instant, for `uavmission coordinate` (and the log viewer's user).
        from ..atomic import write_files_atomically

        write_files_atomically(plan_dir, {"start.json": lambda p: p.write_text(record + "\n", encoding="utf-8")})
    if as_json:
        click.echo(record)
    else:
        click.echo(start_table(result))
    if not result.commanded:
        raise FleetError("no vehicle was started, not all were ready: "
                         + "; ".join(f"{r.uav}: {r.error}" for r in result.rows if not r.ready), result)
    if not result.ok:
        raise FleetError("; ".join(f"{r.uav}: {r.error}" for r in result.rows if not r.started), result)


def parse_on_board_at(text: str, *, now_s: float | None = None) -> float:
    """``--on-board-at``: ISO 8601 UTC (``Z`` or ``+00:00``) or ``+SECONDS``, as ``time.time()`` on
    the next whole second (ArduPilot stores whole UTC seconds), ``ON_BOARD_MIN_AHEAD_S`` ..
    ``ON_BOARD_MAX_AHEAD_S`` ahead; otherwise a TimingError (exit 2) naming the option."""
    import math
    import time
    from datetime import datetime, timezone

    from ..errors import TimingError

    now = time.time() if now_s is None else now_s
    allowed = (f"allowed is an ISO 8601 UTC time (e.g. 2026-12-15T20:30:00Z) or +SECONDS, "
               f"{ON_BOARD_MIN_AHEAD_S:g} to {ON_BOARD_MAX_AHEAD_S:g} s ahead")
    t = text.strip()
    try:
        if t.startswith("+"):
            at = now + float(t[1:])
        else:
            when = datetime.fromisoformat(t.replace("Z", "+00:00").replace("z", "+00:00"))
            if when.utcoffset() is None or when.utcoffset().total_seconds() != 0:
                raise ValueError("not UTC")
            at = when.astimezone(timezone.utc).timestamp()
    except (ValueError, OverflowError):
        raise TimingError(f"--on-board-at {text!r}: not a time; {allowed}") from None
    if not math.isfinite(at):
        raise TimingError(f"--on-board-at {text!r}: not a finite time; {allowed}")
    at = float(math.ceil(at - 1e-6))
    ahead = at - now
    if not ON_BOARD_MIN_AHEAD_S <= ahead <= ON_BOARD_MAX_AHEAD_S:
        where = "in the past" if ahead < 0 else ("too soon" if ahead < ON_BOARD_MIN_AHEAD_S else "too far ahead")
        raise TimingError(f"--on-board-at {text!r}: {ahead:.1f} s from now is {where}; {allowed}")
    return at


def _refuse_firmware(plan_dir) -> None:
    """Exit 2 before anything is sent when the plan's firmware has no absolute-time NAV_DELAY in flight."""
    from ..errors import FleetInputError
    from ..missions.profiles import profile
    from ..plandir import load_plan_doc

    man = load_plan_doc(plan_dir).require_missions(plan_dir)
    refusal = profile(man.profile.name).timed_start_refusal
    if refusal is not None:
        raise FleetInputError(f"--on-board-at: {refusal}; the on-board timed start is for arducopter plans "
                              f"(use the radio-released start without --on-board-at)")


def _upload_on_board(plan_dir, group, go_wall: float, only, timing, discover_timeout_s):
    """Rebuild the missions with the NAV_DELAY (files + manifest, atomically), upload and verify them."""
    from ..errors import FleetError
    from ..link.fleet import load_plan_missions, upload_fleet
    from ..missions.export import export_on_board_start

    fence = any(m.fence for m in load_plan_missions(plan_dir))
    export_on_board_start(plan_dir, go_wall, geofence=fence)
    missions = load_plan_missions(plan_dir, only=only)
    up = upload_fleet(group, missions, timing=timing, discover_timeout_s=discover_timeout_s)
    bad = [r for r in up.rows if not r.verified]
    if bad:
        raise FleetError("on-board start: the missions with the NAV_DELAY did not upload and verify: "
                         + "; ".join(f"{r.uav}: {r.error}" for r in bad), up)
    return missions


def _r(v):
    return None if v is None else round(v, 3)


def start_table(result) -> str:
    lines = [f"{'uav':<10}{'sysid':>6}{'item':>5}  {'before':<24}{'sent':<32}{'ack':<14}{'ack_ms':>8}  mode after"]
    for r in result.rows:
        ack = r.result or ("not ready" if not r.ready else ("no answer" if result.commanded else "not started"))
        acked = "-" if r.ack_ms is None else f"{r.ack_ms:.2f}"
        before = f"{r.mode_before or '-'} ({r.case or '-'})"
        lines.append(f"{r.uav:<10}{r.sysid:>6}{r.start_seq:>5}  {before:<24}{r.release or '-':<32}{ack:<14}"
                     f"{acked:>8}  {r.mode_after or '-'}")
    lines.append("")
    if result.commanded and result.sent_skew_ms is None:
        lines.append(f"on-board start at {result.go_wall_time:.0f} (UTC, time.time()): every vehicle waited on its "
                     f"NAV_DELAY; {sum(r.started for r in result.rows)} started, seen leaving within "
                     + (f"{result.left_skew_ms:.2f} ms (as received)" if result.left_skew_ms is not None else "-"))
    elif result.commanded:
        sent = " / ".join(dict.fromkeys(r.release for r in result.rows if r.release))
        lines.append(f"{sent} sent to {len(result.rows)} vehicles within {result.sent_skew_ms:.2f} ms; "
                     f"{sum(r.started for r in result.rows)} started; start skew (acknowledgements) "
                     + (f"{result.ack_skew_ms:.2f} ms" if result.ack_skew_ms is not None else "- (no answer)"))
    else:
        lines.append("not started: not every vehicle was ready")
    return "\n".join(lines)
