"""``uavmission start``: every vehicle onto its first coordinated leg at one instant."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging
from .upload import finite_option, link_options, make_timing, parse_link_args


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
@output_options(json_help="Print the result as JSON on stdout instead of the table.", quiet_help="Only errors.")
@handle_errors
def start_cmd(plan_dir, connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
              source_system, only, verify, lead_s, takeoff_timeout_s, confirm_timeout_s, as_json, verbose, quiet):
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
    coordinate`).  Exit 1 names any vehicle that did not start."""
    from ..errors import FleetError
    from ..link.fleet import load_plan_missions
    from ..link.start import start_fleet
    from ..link.transport import LinkGroup

    setup_logging(verbose, quiet)
    endpoints, key = parse_link_args(connect, signing_key)
    timing = make_timing(timeout_s, item_timeout_s, retries, attempts)
    missions = load_plan_missions(plan_dir, only=only)
    with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
        result = start_fleet(group, missions, timing=timing, discover_timeout_s=discover_timeout_s, verify=verify,
                             lead_s=lead_s, takeoff_timeout_s=takeoff_timeout_s, confirm_timeout_s=confirm_timeout_s)
    record = json.dumps({"plan_dir": str(plan_dir), "ok": result.ok, "commanded": result.commanded,
                         "sent_skew_ms": _r(result.sent_skew_ms), "ack_skew_ms": _r(result.ack_skew_ms),
                         "go_wall_time": result.go_wall_time,
                         "vehicles": [r.as_dict() for r in result.rows]}, indent=2)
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
    if result.commanded:
        sent = " / ".join(dict.fromkeys(r.release for r in result.rows if r.release))
        lines.append(f"{sent} sent to {len(result.rows)} vehicles within {result.sent_skew_ms:.2f} ms; "
                     f"{sum(r.started for r in result.rows)} started; start skew (acknowledgements) "
                     + (f"{result.ack_skew_ms:.2f} ms" if result.ack_skew_ms is not None else "- (no answer)"))
    else:
        lines.append("not started: not every vehicle was ready")
    return "\n".join(lines)
