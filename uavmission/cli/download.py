"""``uavmission download``: one vehicle's mission into a ``.plan`` or ``.waypoints`` file."""

from __future__ import annotations

import copy
import json
import logging
import os
import sys
import tempfile
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging
from .upload import link_options, make_timing, parse_link_args

log = logging.getLogger("uavmission.cli.download")

def profile_for(info, name: str | None):
    """The vehicle profile to write the file with: ``--profile``, else the heartbeat's autopilot and type."""
    from ..errors import SelectionError
    from ..mavenums import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4, MAV_TYPE_FIXED_WING
    from ..missions.profiles import PROFILES, profile

    if name is not None:
        return profile(name)
    fixed = info.mav_type == MAV_TYPE_FIXED_WING
    if info.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return profile("arduplane" if fixed else "arducopter")
    if info.autopilot == MAV_AUTOPILOT_PX4:
        return profile("px4-fixedwing" if fixed else "px4-multicopter")
    raise SelectionError(f"vehicle {info.sysid} reports {info.autopilot_name} (MAV_AUTOPILOT {info.autopilot}), "
                         f"neither ArduPilot nor PX4; say how to write its mission with --profile "
                         f"({', '.join(PROFILES)})")


def home_position(vehicle, timing):
    """HOME_POSITION (lat, lon, alt AMSL) asked for with MAV_CMD_REQUEST_MESSAGE, or None."""
    from ..errors import LinkTimeout
    from ..link.transport import Match

    vehicle.drain()
    vehicle.send(vehicle.mav.command_long_encode(vehicle.sysid, vehicle.compid, 512, 0, 242, 0, 0, 0, 0, 0, 0))
    try:
        m = vehicle.recv(Match(("HOME_POSITION",), what="HOME_POSITION"), timing.timeout_s)
    except LinkTimeout:
        return None
    return m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1e3


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` at once: a temporary file beside it, flushed
    and fsynced, given the mode a new file gets (0o666 less the umask, not
    mkstemp's 0o600), then renamed over ``path``.  On any failure (Ctrl-C
    included) the temporary file is removed and ``path`` is untouched."""
    from ..errors import OutputError

    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise OutputError(f"{path}: cannot write: {exc}") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _naming_vehicle(exc: Exception, sysid: int) -> Exception:
    """The same error, its message naming the vehicle if it does not yet (a lost link)."""
    text = str(exc)
    if f"vehicle {sysid}" in text:
        return exc
    new = copy.copy(exc)
    new.args = (f"vehicle {sysid}: {text}",)
    return new


@click.command("download")
@link_options
@click.option("--sysid", type=click.IntRange(1, 255), required=True, help="System id of the vehicle.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="The mission file to write: NAME.plan (QGroundControl) or NAME.waypoints (QGC WPL 110).")
@click.option("--profile", "profile_name", metavar="NAME",
              help="Vehicle profile of the file (arduplane, arducopter, px4-fixedwing, px4-multicopter) "
                   "[default: from the vehicle's HEARTBEAT].")
@output_options(json_help="Print a JSON summary on stdout.", quiet_help="No progress bar, only errors.")
@handle_errors
def download_cmd(connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
                 source_system, sysid, output, profile_name, as_json, verbose, quiet):
    """Download the mission of vehicle SYSID and write it to a .plan or
    .waypoints file (ArduPilot's item 0 becomes the home position)."""
    from tqdm import tqdm

    from ..errors import UavMissionError
    from ..missions.formats import plan_text, waypoints_text
    from ..errors import MissionFileError
    from ..link.mission_protocol import download_mission
    from ..link.transport import LinkGroup
    from ..missions.items import Mission
    from ..missions.profiles import profile

    setup_logging(verbose, quiet)
    if output.suffix not in (".plan", ".waypoints"):
        raise MissionFileError(f"{output}: unknown mission file type {output.suffix!r}; allowed are .plan, "
                               f".waypoints")
    endpoints, key = parse_link_args(connect, signing_key)
    timing = make_timing(timeout_s, item_timeout_s, retries, attempts)
    if profile_name is not None:
        profile(profile_name)  # an unknown name is bad input, before connecting
    with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
        vehicle = None
        try:
            vehicle = group.vehicle(sysid, discover_timeout_s)
            prof = profile_for(vehicle.info, profile_name)
            bar = tqdm(total=1, desc=f"vehicle {sysid}", unit="item", file=sys.stderr, leave=False,
                       disable=True if quiet else None, dynamic_ncols=True)

            def progress(done, total):
                bar.total = max(total, 1)
                bar.n = done
                bar.refresh()

            try:
                items, stats = download_mission(vehicle, timing=timing, progress=progress)
            finally:
                bar.close()
            if prof.home_at_seq0:
                home = (items[0].lat_deg, items[0].lon_deg, items[0].alt_m) if items else None
            else:
                home = home_position(vehicle, timing)
        except UavMissionError as exc:
            raise _naming_vehicle(exc, sysid) from None
        finally:
            if vehicle is not None:
                vehicle.close()
    if home is None:
        first = next((it for it in items if it.frame != 2), None)
        home = (first.lat_deg, first.lon_deg, 0.0) if first else (0.0, 0.0, 0.0)
        log.warning("vehicle %d sent no home position; %s.plan's home is %s", sysid, output.stem,
                    "its first waypoint at altitude 0" if first else "0, 0, 0 (the vehicle holds no mission)")
    m = Mission(uav=f"vehicle{sysid}", sysid=sysid, profile=prof, alt_frame="rel", home_lat_deg=home[0],
                home_lon_deg=home[1], home_alt_m=home[2], items=tuple(items), start_seq=0, arrival_s=0.0)
    text = plan_text(m) if output.suffix == ".plan" else waypoints_text(m)
    write_text_atomically(output, text)
    summary = {"sysid": sysid, "items": len(items), "output": str(output), "profile": prof.name,
               "time_s": round(stats.time_s, 3)}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    elif not quiet:
        click.echo(f"vehicle {sysid}: {len(items)} items written to {output} ({prof.name}, {stats.time_s:.2f} s)")
