"""``uavmission export``: regenerate the missions of a plan directory."""

from __future__ import annotations

import json
from pathlib import Path

import click

from ..scenario import MAX_SPEED_M_S
from .common import FiniteFloat, handle_errors, output_options, setup_logging

PROFILE_NAMES = ("arduplane", "arducopter", "px4-fixedwing", "px4-multicopter")


@click.command("export")
@click.argument("plan_dir", type=click.Path(path_type=Path))
@click.option("--vehicle", type=click.Choice(PROFILE_NAMES),
              help="Vehicle profile [default: the scenario's [mission] profile].")
@click.option("--formats", help="Comma-separated: plan,waypoints,geojson [default: the scenario's].")
@click.option("--alt-frame", type=click.Choice(["rel", "amsl"]),
              help="Altitudes relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT) or above mean sea level "
                   "(MAV_FRAME_GLOBAL).")
@click.option("--end-action", type=click.Choice(["loiter", "rtl", "none"]), help="What each UAV does at the target.")
@click.option("--takeoff/--no-takeoff", default=None, help="Start each mission with a NAV_TAKEOFF.")
@click.option("--run-out/--no-run-out", default=None,
              help="A waypoint beyond the target on the final approach line, so the vehicle flies over the "
                   "target at the planned time instead of turning away at its acceptance radius [default: on].")
@click.option("--turn-timing/--no-turn-timing", default=None,
              help="Fixed wings: each leg's airspeed allows for the turns the aircraft flies at the waypoints "
                   "(ArduPlane's L1 at its bank limit), so it passes them at the planned times [default: on].")
@click.option("--roll-limit", "roll_limit_deg", type=FiniteFloat(5, 80),
              help="ArduPlane: the bank limit (LIM_ROLL_CD, in degrees) the turns are flown at [default: 45].")
@click.option("--l1-period", "l1_period_s", type=FiniteFloat(1, 100),
              help="ArduPlane: NAVL1_PERIOD (s) of the turns [default: 17].")
@click.option("--target-layer", "target_layer_m", type=FiniteFloat(0, 500),
              help="Altitude step (m) between UAVs at the target.")
@click.option("--speed-min", "speed_min_m_s", type=FiniteFloat(0, MAX_SPEED_M_S, min_open=True),
              help="The vehicle's minimum speed (m/s) if not the firmware default.")
@click.option("--speed-max", "speed_max_m_s", type=FiniteFloat(0, MAX_SPEED_M_S, min_open=True),
              help="The vehicle's maximum speed (m/s) if not the firmware default.")
@click.option("--acceptance-radius", "acceptance_radius_m", type=FiniteFloat(0, 10_000, min_open=True),
              help="Waypoint acceptance radius (m).")
@click.option("--loiter-radius", "loiter_radius_m", type=FiniteFloat(0, 100_000), help="Loiter radius (m).")
@click.option("-o", "--output", type=click.Path(file_okay=False, path_type=Path),
              help="Output directory [default: PLAN_DIR].")
@output_options(json_help="Print the manifest as JSON.", quiet_help="Only errors.", verbose_help="More log output.")
@handle_errors
def export_cmd(plan_dir, vehicle, formats, alt_frame, end_action, takeoff, run_out, turn_timing, roll_limit_deg,
               l1_period_s, target_layer_m, speed_min_m_s,
               speed_max_m_s, acceptance_radius_m, loiter_radius_m, output, as_json, verbose, quiet):
    """Write the per-UAV missions of PLAN_DIR (made by `uavmission plan`):
    <uav>.plan, <uav>.waypoints, mission.geojson, and the manifest in
    plan.json, without re-optimising."""
    from ..missions.export import export_plan_dir

    setup_logging(verbose, quiet)
    fmts = None if formats is None else [f for f in formats.split(",") if f.strip()]
    missions, written = export_plan_dir(
        plan_dir, output, formats=fmts, vehicle=vehicle, alt_frame=alt_frame, end_action=end_action,
        takeoff=takeoff, run_out=run_out, turn_timing=turn_timing, roll_limit_deg=roll_limit_deg,
        l1_period_s=l1_period_s, target_layer_m=target_layer_m, speed_min_m_s=speed_min_m_s, speed_max_m_s=speed_max_m_s,
        acceptance_radius_m=acceptance_radius_m, loiter_radius_m=loiter_radius_m)
    out_dir = plan_dir if output is None else output
    if as_json:
        doc = json.loads((out_dir / "plan.json").read_text(encoding="utf-8"))
        click.echo(json.dumps(doc["missions"], indent=2))
        return
    if quiet:
        return
    p = missions[0].profile
    click.echo(f"{p.name} ({p.autopilot}), speeds {p.speed_min_m_s:g}..{p.speed_max_m_s:g} m/s, "
               f"alt frame {missions[0].alt_frame}")
    click.echo(f"{'uav':<12}{'sysid':>6}{'items':>7}{'start_seq':>11}{'arrival_s':>11}  legs (m/s)")
    for m in missions:
        legs = " ".join(f"{v:.2f}" for v in m.leg_speeds_m_s)
        click.echo(f"{m.uav:<12}{m.sysid:>6}{len(m.items):>7}{m.start_seq:>11}{m.arrival_s:>11.2f}  {legs}")
    click.echo(f"written to {out_dir}/: " + ", ".join(p.name for p in written))
