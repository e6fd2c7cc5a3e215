"""``uavmission start``: every vehicle onto its first coordinated leg at one instant."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging
from .upload import link_options, make_timing, parse_link_args


@click.command("start")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@link_options
@click.option("--only", multiple=True, metavar="UAV",
              help="Start only these UAVs (names or system ids; repeat or comma-separate).")
@click.option("--verify/--no-verify", default=True, show_default=True,
              help="Download each vehicle's mission first and refuse to start if it is not the planned one.")
@click.option("--lead", "lead_s", type=click.FloatRange(min=0.0, max=10.0), default=0.2, show_default=True,
              help="Seconds between the last vehicle being ready and the common start instant.")
@output_options(json_help="Print the result as JSON on stdout instead of the table.", quiet_help="Only errors.")
@handle_errors
def start_cmd(plan_dir, connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
              source_system, only, verify, lead_s, as_json, verbose, quiet):
    """Set every vehicle of PLAN_DIR to its first coordinated item
    (MISSION_SET_CURRENT) and start them all at the same instant
    (MAV_CMD_MISSION_START); report each acknowledgement and the skew.
    No vehicle is started unless all are ready.  Arming and takeoff are
    not done here."""
    from ..errors import FleetError
    from ..link.fleet import load_plan_missions, start_fleet
    from ..link.transport import LinkGroup

    setup_logging(verbose, quiet)
    endpoints, key = parse_link_args(connect, signing_key)
    timing = make_timing(timeout_s, item_timeout_s, retries, attempts)
    missions = load_plan_missions(plan_dir, only=only)
    with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
        result = start_fleet(group, missions, timing=timing, discover_timeout_s=discover_timeout_s, verify=verify,
                             lead_s=lead_s)
    if as_json:
        click.echo(json.dumps({"plan_dir": str(plan_dir), "ok": result.ok, "commanded": result.commanded,
                               "sent_skew_ms": _r(result.sent_skew_ms), "ack_skew_ms": _r(result.ack_skew_ms),
                               "go_wall_time": result.go_wall_time,
                               "vehicles": [r.as_dict() for r in result.rows]}, indent=2))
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
    lines = [f"{'uav':<12}{'sysid':>6}{'item':>6}  {'ack':<22}{'sent_ms':>9}{'ack_ms':>9}{'tries':>7}"]
    for r in result.rows:
        ack = r.result or ("not ready" if not r.ready else ("no answer" if result.commanded else "not started"))
        sent = "-" if r.sent_ms is None else f"{r.sent_ms:.2f}"
        acked = "-" if r.ack_ms is None else f"{r.ack_ms:.2f}"
        lines.append(f"{r.uav:<12}{r.sysid:>6}{r.start_seq:>6}  {ack:<22}{sent:>9}{acked:>9}{r.attempts:>7}")
    lines.append("")
    if result.commanded:
        lines.append(f"MAV_CMD_MISSION_START sent to {len(result.rows)} vehicles within "
                     f"{result.sent_skew_ms:.2f} ms; acknowledged within "
                     + (f"{result.ack_skew_ms:.2f} ms" if result.ack_skew_ms is not None else "- (no answer)"))
    else:
        lines.append("not started: not every vehicle was ready")
    return "\n".join(lines)
