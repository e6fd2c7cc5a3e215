"""``uavmission upload``: every UAV's mission to its vehicle, verified by download.

Also the options and helpers ``download`` and ``start`` share with it
(``--connect``, ``--signing-key``, timeouts).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging


def finite_option(ctx, param, value):
    """A numeric option must be a finite number (click's ranges let NaN through: every comparison
    with NaN is false), so `--discover-timeout nan` is refused, not waited on for ever."""
    import math

    if value is not None and isinstance(value, float) and not math.isfinite(value):
        raise click.BadParameter(f"{value!r} is not a finite number", ctx=ctx, param=param)
    return value


def link_options(func):
    """``--connect``, ``--signing-key`` and the protocol timing options."""
    opts = [
        click.option("--connect", "connect", multiple=True, required=True, metavar="CONN",
                     help="Where the vehicles are: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                          "tcpin:HOST:PORT or a serial device /dev/ttyUSB0:57600.  Repeat for several links."),
        click.option("--signing-key", envvar="UAVMISSION_SIGNING_KEY", metavar="KEY",
                     help="MAVLink 2 signing: a one-word ASCII passphrase (hashed as MAVProxy's `signing "
                          "setup` does) or 64 hex digits [env UAVMISSION_SIGNING_KEY]."),
        click.option("--timeout", "timeout_s", type=click.FloatRange(min=0.01, max=600), default=1.5,
                     show_default=True, callback=finite_option,
                     help="Seconds to wait for a reply to MISSION_COUNT, MISSION_REQUEST_LIST or a command "
                          "before resending."),
        click.option("--item-timeout", "item_timeout_s", type=click.FloatRange(min=0.01, max=600), default=0.25,
                     show_default=True, callback=finite_option,
                     help="Seconds to wait for a mission item before asking again."),
        click.option("--retries", type=click.IntRange(0, 100), default=5, show_default=True,
                     help="Resends without an answer before a transfer gives up."),
        click.option("--attempts", type=click.IntRange(1, 20), default=3, show_default=True,
                     help="Whole transfers tried before a vehicle counts as failed."),
        click.option("--discover-timeout", "discover_timeout_s", type=click.FloatRange(min=0.1, max=600),
                     default=5.0, show_default=True, callback=finite_option,
                     help="Seconds to wait for a vehicle's first HEARTBEAT."),
        click.option("--source-system", type=click.IntRange(1, 255), default=255, show_default=True,
                     help="This ground station's MAVLink system id."),
    ]
    for opt in reversed(opts):
        func = opt(func)
    return func


def parse_link_args(connect, signing_key):
    """Endpoints and signing key, checked before anything is opened (bad input: exit 2)."""
    from ..link.signing import parse_signing_key
    from ..link.endpoints import parse_connection

    endpoints = [parse_connection(c) for c in connect]
    key = parse_signing_key(signing_key) if signing_key is not None else None
    return endpoints, key


def make_timing(timeout_s, item_timeout_s, retries, attempts):
    from ..link.mission_protocol import ProtocolTiming

    return ProtocolTiming(timeout_s=timeout_s, item_timeout_s=item_timeout_s, retries=retries, attempts=attempts)


class ProgressBars:
    """One tqdm bar per vehicle on stderr, fed from the upload threads."""

    def __init__(self, names, *, disable: bool):
        from tqdm import tqdm

        # disable=None: no bars when stderr is not a terminal (logs, CI).
        self._bars = {n: tqdm(total=1, desc=f"{n} connect", unit="item", file=sys.stderr, position=i, leave=False,
                              disable=True if disable else None, dynamic_ncols=True) for i, n in enumerate(names)}
        self._stage = {}

    def __call__(self, uav: str, stage: str, done: int, total: int) -> None:
        bar = self._bars.get(uav)
        if bar is None:
            return
        if self._stage.get(uav) != stage:
            self._stage[uav] = stage
            bar.reset(total=max(total, 1))
            bar.set_description(f"{uav} {stage}", refresh=False)
        bar.n = min(done, max(total, 1))
        bar.refresh()

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()


def report_preflight(result) -> None:
    """Log the preflight's warnings; raise :class:`PreflightError` (exit 2) naming every refusal."""
    import logging

    from ..errors import PreflightError

    for f in result.warnings:
        logging.getLogger("uavmission.cli.preflight").warning("preflight: %s", f.text)
    if result.refusals:
        raise PreflightError("preflight refused the mission: " + "; ".join(f.text for f in result.refusals))


def signing_summary(links) -> dict | None:
    stats = [(link.name, link.signing_stats()) for link in links]
    if not any(s for _, s in stats):
        return None
    return {name: {"accepted_signed": s.accepted_signed, "rejected_unsigned": s.rejected_unsigned,
                   "rejected_bad_signature": s.rejected_bad_signature, "rejected_replay": s.rejected_replay}
            for name, s in stats if s}


@click.command("upload")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@link_options
@click.option("--only", multiple=True, metavar="UAV",
              help="Upload only these UAVs (names or system ids; repeat or comma-separate).")
@click.option("--backend", type=click.Choice(["pymavlink", "mavsdk"]), default="pymavlink", show_default=True,
              help="The MAVLink implementation to upload with (mavsdk needs the optional extra: "
                   "pip install 'uavmission[mavsdk]').")
@click.option("--clear", is_flag=True, help="Clear each vehicle's mission (MISSION_CLEAR_ALL) before the upload.")
@click.option("--fence/--no-fence", default=True, show_default=True,
              help="Upload each .plan's geofence (MAV_MISSION_TYPE_FENCE) too, and verify it (ArduPilot and PX4).")
@click.option("--preflight/--no-preflight", default=True, show_default=True,
              help="Check the vehicles' speed limits and radii first, as `uavmission preflight` does (pymavlink "
                   "backend); a refusal stops the upload before anything is sent.")
@output_options(json_help="Print the result as JSON on stdout instead of the table.", quiet_help="No progress bars, only errors.")
@handle_errors
def upload_cmd(plan_dir, connect, signing_key, timeout_s, item_timeout_s, retries, attempts, discover_timeout_s,
               source_system, only, backend, clear, fence, preflight, as_json, verbose, quiet):
    """Upload the missions of PLAN_DIR (made by `uavmission plan` or
    `uavmission export`) to the vehicles with the UAVs' system ids, all at
    once, and verify each by downloading it back.  Exit code 0 only if every
    vehicle holds exactly its planned mission."""
    from ..errors import FleetError, FleetInputError, SigningKeyError
    from ..link.fleet import load_plan_missions, upload_fleet
    from ..link.transport import LinkGroup

    setup_logging(verbose, quiet)
    endpoints, key = parse_link_args(connect, signing_key)
    timing = make_timing(timeout_s, item_timeout_s, retries, attempts)
    missions = load_plan_missions(plan_dir, only=only)
    if backend == "mavsdk" and key is not None:
        raise SigningKeyError("--signing-key is not available with --backend mavsdk (its Python binding has no "
                              "MAVLink 2 signing); use the default --backend pymavlink")
    if backend == "mavsdk":
        from ..link.mavsdk_backend import require_mavsdk

        require_mavsdk()  # an optional extra: a clear error (exit 2), not an ImportError
    bars = ProgressBars([m.name for m in missions], disable=quiet)
    signing = None
    try:
        if backend == "mavsdk":
            from ..link.mavsdk_backend import upload_fleet_mavsdk

            result = upload_fleet_mavsdk(endpoints, missions, timing=timing, clear=clear,
                                         discover_timeout_s=discover_timeout_s, progress=bars,
                                         source_system=source_system)
        else:
            with LinkGroup.open(endpoints, signing=key, source_system=source_system) as group:
                if preflight:
                    from ..link.preflight import preflight_fleet

                    report_preflight(preflight_fleet(group, missions, timing=timing,
                                                     discover_timeout_s=discover_timeout_s))
                result = upload_fleet(group, missions, timing=timing, clear=clear,
                                      discover_timeout_s=discover_timeout_s, progress=bars, fence=fence)
                signing = signing_summary(group.links)
    finally:
        bars.close()
    if as_json:
        click.echo(json.dumps({"plan_dir": str(plan_dir), "backend": backend, "ok": result.ok,
                               "vehicles": [r.as_dict() for r in result.rows], "signing": signing}, indent=2))
    else:
        click.echo(upload_table(result))
    if not result.ok:
        text = "; ".join(f"{r.uav}: {r.error}" for r in result.failures())
        raise (FleetInputError if result.bad_input else FleetError)(text, result)


def upload_table(result) -> str:
    lines = [f"{'uav':<12}{'sysid':>6}{'items':>7}{'time_s':>9}  {'verified':<9}link"]
    for r in result.rows:
        t = "-" if r.time_s is None else f"{r.time_s:.2f}"
        lines.append(f"{r.uav:<12}{r.sysid:>6}{r.items:>7}{t:>9}  {'yes' if r.verified else 'NO':<9}{r.link or '-'}")
    notes = [f"{r.uav}: {r.note}" for r in result.rows if r.verified and r.note and r.note != "MAVSDK"]
    ok = sum(r.verified for r in result.rows)
    lines += ["", f"{ok} of {len(result.rows)} vehicles hold their planned mission"] + notes
    return "\n".join(lines)

