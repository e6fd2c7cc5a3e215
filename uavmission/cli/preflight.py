"""``uavmission preflight``: read the vehicle parameters that decide whether the mission flies as planned."""

from __future__ import annotations

import json
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging
from .upload import link_options, make_timing, parse_link_args, report_preflight

def preflight_table(result) -> str:
    lines = [f"{'uav':<12}{'sysid':>6}  {'vehicle':<18}{'result':<9}parameters"]
    for r in result.rows:
        verdict = "error" if r.error else ("REFUSED" if r.refused else ("warn" if r.findings else "ok"))
        params = ", ".join(f"{k}={v:g}" for k, v in r.params.items()) or ("-" if r.kind in (None, "exact")
                                                                          else "none answered")
        lines.append(f"{r.uav:<12}{r.sysid:>6}  {r.kind or '-':<18}{verdict:<9}{params}")
        lines += [f"    {'refuse' if f.refuse else 'warn'}: {f.text}" for f in r.findings]
        if r.error:
            lines.append(f"    error: {r.error}")
    return "\n".join(lines)


@click.command("preflight")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@link_options
@click.option("--only", multiple=True, metavar="UAV",
              help="Check only these UAVs (names or system ids; repeat or comma-separate).")
@output_options(json_help="Print the result as JSON on stdout instead of the table.", quiet_help="Only errors.")
@handle_errors
def preflight_cmd(plan_dir, connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
                  source_system, only, as_json, verbose, quiet):
    """Read each vehicle's speed limits and waypoint radius (PARAM_REQUEST_READ:
    ArduPlane AIRSPEED_MIN/MAX, ARSPD_TYPE/ARSPD_USE, WP_RADIUS; ArduCopter
    WPNAV_SPEED; PX4 FW_AIRSPD_MIN/MAX, MPC_XY_VEL_MAX, NAV_ACC_RAD) and check
    PLAN_DIR's missions against them.  Exit 2 if a leg's speed is one the
    vehicle would ignore or clamp (naming the vehicle, parameter, value and
    leg), 1 if a vehicle could not be read; warnings go to stderr.
    `uavmission upload` runs the same checks first."""
    from ..errors import FleetError
    from ..link.fleet import load_plan_missions
    from ..link.preflight import preflight_fleet
    from ..link.transport import LinkGroup

    setup_logging(verbose, quiet)
    endpoints, key = parse_link_args(connect, signing_key)
    timing = make_timing(timeout_s, item_timeout_s, retries, attempts)
    missions = load_plan_missions(plan_dir, only=only)
    with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
        result = preflight_fleet(group, missions, timing=timing, discover_timeout_s=discover_timeout_s)
    if as_json:
        click.echo(json.dumps({"plan_dir": str(plan_dir), "ok": not result.refusals,
                               "vehicles": [r.as_dict() for r in result.rows]}, indent=2))
    else:
        click.echo(preflight_table(result))
    report_preflight(result)
    failed = [r for r in result.rows if r.error]
    if failed:
        raise FleetError("; ".join(f"{r.uav}: {r.error}" for r in failed), result)
