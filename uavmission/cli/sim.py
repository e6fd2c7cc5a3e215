"""``uavmission sim``: a simulated team on loopback, for trying upload, start and coordinate without hardware.

One loopback vehicle per UAV of the plan (:mod:`uavmission.vehicles`), of the firmware the
missions were exported for (the manifest's profile: ArduPlane, ArduCopter, PX4 fixed wing or
multicopter), with the UAV's system id and home, on ``127.0.0.1:BASE_PORT + k``.  Flying
(``--vehicles flying`` or ``jsbsim``), each starts in the air, armed and holding (ArduPilot
LOITER, PX4 Hold) over its start point at its mission's altitude, in a wind the plan does not
know (``--wind``).  ``--hold freeze`` (the default) keeps each where the plan starts it — over its
start point, heading along its first leg at its first leg's speed — until ``start`` releases it;
``--hold circle`` circles the start point as ArduPlane LOITER does (a copter hovers), and the turn
back onto the first leg at the release then costs seconds of the schedule.  The ``--connect``
options that reach the team are printed on stdout; it runs until Ctrl-C (exit 0) or
``--duration`` seconds.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import ExitStack
from pathlib import Path

import click

from .common import FiniteFloat, handle_errors, setup_logging

log = logging.getLogger("uavmission.cli.sim")

#: The manifest's vehicle profile → the loopback vehicle's kind.
KIND_OF_PROFILE = {"arduplane": "ardupilot-plane", "arducopter": "ardupilot-copter", "px4-fixedwing": "px4",
                   "px4-multicopter": "px4-copter"}
FLIGHT_OF_OPTION = {"firmware": None, "flying": "point-mass", "jsbsim": "jsbsim"}
_DESCRIBE = {None: "firmware-like, not flying", "point-mass": "flying a point mass", "jsbsim": "flying JSBSim"}
MAX_SPEEDUP = 50.0  # uavmission.vehicles.launch.MAX_SPEEDUP (checked by tests/test_sim.py)


def _require_jsbsim() -> None:
    from ..errors import InputError

    try:
        import jsbsim  # noqa: F401
    except ImportError:
        raise InputError("--vehicles jsbsim needs the JSBSim flight models: pip install 'uavmission[sim]'") from None


def _team(plan_dir: Path, flight: str | None, wind, speedup: float, base_port: int, hold: str):
    """(name, sysid, kind, port, vehicle) per UAV, not yet started."""
    from ..errors import InputError
    from ..plandir import load_plan_doc
    from ..vehicles.launch import Placement, build_vehicle, fixed_wing_kind

    doc = load_plan_doc(plan_dir)
    manifest = doc.require_missions(plan_dir)
    if base_port + len(manifest.uavs) - 1 > 65535:
        raise InputError(f"--base-port {base_port}: {len(manifest.uavs)} vehicles need ports up to "
                         f"{base_port + len(manifest.uavs) - 1}; allowed are 1024..65535")
    uavs = {u.name: u for u in doc.uavs}
    prof = manifest.profile
    team = []
    for k, m in enumerate(manifest.uavs):
        kind = KIND_OF_PROFILE.get(m.profile)
        if kind is None:
            raise InputError(f"{plan_dir / 'plan.json'}: missions.uavs[{k}].profile = {m.profile!r}: no simulated "
                             f"vehicle for it; allowed are {', '.join(KIND_OF_PROFILE)}")
        u = uavs[m.name]
        home_alt = m.home.alt_m if m.home.alt_m is not None else u.home_alt_m
        w0, w1 = u.waypoints[0], u.waypoints[1]
        heading = math.degrees(math.atan2(w1.east_m - w0.east_m, w1.north_m - w0.north_m)) % 360.0
        place = Placement((m.home.lat_deg, m.home.lon_deg, home_alt), (w0.lat_deg, w0.lon_deg), u.alt_m, heading,
                          m.leg_speeds_m_s[0] if m.leg_speeds_m_s else None)
        limits = (prof.speed_min_m_s, prof.speed_max_m_s) if flight == "point-mass" else None
        v = build_vehicle(kind, m.sysid, base_port + k, place, flight=flight, speedup=speedup,
                          wind_en=(wind.east_m_s, wind.north_m_s), speed_limits_m_s=limits, hold=hold,
                          record=False)
        if flight is not None:
            _warn_speeds(m.name, m.leg_speeds_m_s, v.dynamics.speed_limits_m_s, flight, fixed_wing_kind(kind))
        team.append((m.name, m.sysid, kind, base_port + k, v))
    return team


def _warn_speeds(name: str, speeds, limits, flight: str, fixed_wing: bool) -> None:
    lo, hi = limits
    if not speeds or (min(speeds) >= lo - 1e-6 and max(speeds) <= hi + 1e-6):
        return
    what = "the JSBSim aircraft's" if flight == "jsbsim" else "its"
    then = ("preflight and upload will refuse it" if fixed_wing else
            f"it flies them within {lo:g}..{hi:g} m/s (preflight warns), off the plan's schedule")
    log.warning("%s: its mission's leg speeds %.1f..%.1f m/s are outside %s %g..%g m/s: %s (plan with [mission] "
                "speed_min_m_s/speed_max_m_s, or export with --speed-min/--speed-max, within them)",
                name, min(speeds), max(speeds), what, lo, hi, then)


def _start_all(stack: ExitStack, team, base_port: int) -> None:
    from ..errors import InputError

    import socket

    for name, _, _, port, v in team:
        try:
            # Probed first: pymavlink leaves its socket open when its own bind fails.
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                probe.bind(("127.0.0.1", port))
            stack.enter_context(v)
        except OSError as exc:
            raise InputError(f"--base-port {base_port}: {name}'s port 127.0.0.1:{port} cannot be opened "
                             f"({exc.strerror or exc}); choose another --base-port") from None


def _print_team(team, flight: str | None, wind, speedup: float) -> None:
    air = "calm air" if wind.calm else f"a wind of {wind.text()} the plan does not know"
    pace = "real time" if speedup == 1 else f"{speedup:g}x real time"
    click.echo(f"uavmission sim: {len(team)} vehicles, {_DESCRIBE[flight]}, in {air}, {pace}")
    for name, sysid, kind, port, v in team:
        where = ""
        if flight is not None:
            d = v.dynamics
            where = (f"  holding over {d.start[0]:.6f}, {d.start[1]:.6f} at {d.start_alt_m:.0f} m, "
                     f"heading {d.start_heading_deg:03.0f}")
        click.echo(f"  {name:<12} sysid {sysid:<3} {kind:<17} udpout:127.0.0.1:{port}{where}")
    click.echo("Connect with:")
    click.echo("  " + " ".join(f"--connect udpout:127.0.0.1:{port}" for *_, port, _ in team), nl=True)
    click.echo("Ctrl-C stops the team.")


def _report_pace(team, speedup: float) -> bool:
    """Warn of a flight model that falls behind ``speedup`` (after 10 s of flight); True once said."""
    for name, *_, v in team:
        d = v.dynamics
        wall = getattr(d, "wall_flown_s", 0.0)
        if wall < 10.0:
            return False
        pace = d.sim_time_s / wall
        if pace < 0.9 * speedup:
            log.warning("%s flies at %.1fx real time, not the %gx asked: the CPU is short for this team "
                        "(fewer vehicles, or a lower --speedup)", name, pace, speedup)
    return True


@click.command("sim")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--vehicles", "vehicles", type=click.Choice(list(FLIGHT_OF_OPTION)), default="flying",
              show_default=True,
              help="firmware: the firmware-like vehicles only (mission protocol, modes; nothing flies); flying: "
                   "they fly their missions as point masses; jsbsim: as JSBSim 6-DoF aircraft (the J3Cub for "
                   "fixed wings, the F450 for multicopters; pip install 'uavmission[sim]').")
@click.option("--wind", "wind_text", metavar="SPEED@FROM",
              help="A wind the plan does not know: m/s @ degrees clockwise from true north where it blows from "
                   "(e.g. 5@270), or calm [default: calm].")
@click.option("--speedup", type=FiniteFloat(0.01, MAX_SPEEDUP), default=1.0, show_default=True,
              help=f"Fly this many times faster than real time (at most {MAX_SPEEDUP:g}); the MAVLink side keeps "
                   "real time.  coordinate and validate --log need 1.")
@click.option("--hold", type=click.Choice(["freeze", "circle"]), default="freeze", show_default=True,
              help="Until start releases them: freeze (each over its start point, heading along its first leg, "
                   "as the plan starts it) or circle (ArduPlane LOITER around the start point; a copter "
                   "hovers; the turn onto the first leg then costs time).")
@click.option("--base-port", type=click.IntRange(1024, 65535), default=14560, show_default=True,
              help="The first UAV's UDP port on 127.0.0.1; the others follow.")
@click.option("--duration", "duration_s", type=FiniteFloat(0.1, 1e7), default=None,
              help="Stop after this many seconds [default: run until Ctrl-C].")
@click.option("-v", "--verbose", count=True, help="More log output (-vv for debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors on stderr.")
@handle_errors
def sim_cmd(plan_dir, vehicles, wind_text, speedup, hold, base_port, duration_s, verbose, quiet):
    """Start a simulated team for PLAN_DIR on loopback: one vehicle per UAV, of the firmware its missions
    were exported for, at its home and start point.  Prints the --connect options for `uavmission
    upload/start/coordinate`; runs until Ctrl-C (or --duration)."""
    from ..flight import UniformWind
    from .common import _Terminated

    setup_logging(verbose, quiet)
    flight = FLIGHT_OF_OPTION[vehicles]
    if flight == "jsbsim":
        _require_jsbsim()
    if wind_text is None:
        wind = UniformWind()
    else:
        from ..validate import parse_wind

        wind = parse_wind(wind_text)
    team = _team(plan_dir, flight, wind, speedup, base_port, hold)
    try:
        with ExitStack() as stack:
            _start_all(stack, team, base_port)
            _print_team(team, flight, wind, speedup)
            _run(team, speedup, duration_s)
    except KeyboardInterrupt as exc:
        if isinstance(exc, _Terminated):
            raise  # SIGTERM: handle_errors' 143 (the vehicles are closed by then)
        log.info("stopped")  # Ctrl-C is how a user ends the sim: exit 0


def _run(team, speedup: float, duration_s: float | None) -> None:
    """Until ``duration_s`` (None: for ever), warning once if a flight model falls behind."""
    t0 = time.monotonic()
    said = not any(hasattr(v.dynamics, "sim_time_s") or hasattr(v.dynamics, "samples") for *_, v in team)
    while duration_s is None or time.monotonic() - t0 < duration_s:
        left = 0.2 if duration_s is None else duration_s - (time.monotonic() - t0)
        time.sleep(min(0.2, max(0.0, left)))
        if not said:
            said = _report_pace(team, speedup)
