"""``--backend mavsdk``: the same upload and verification through MAVSDK's MissionRaw.

For users who run MAVSDK already.  It uses the native ``mavsdk`` (4.x,
ctypes ``cmavsdk``) binding: one ``Mavsdk`` instance configured as a ground
station with the same system/component id as the pymavlink backend, one
connection per ``--connect`` (connection strings are translated to MAVSDK
URLs: ``udpin://``, ``udpout://``, ``tcpout://``, ``tcpin://``,
``serial://DEVICE:BAUD``), vehicles found among MAVSDK's discovered systems
by system id, and per vehicle ``MissionRaw.upload_mission_with_progress_async``
followed by ``MissionRaw.download_mission_async`` and the same item-by-item
comparison as the default backend.

MAVSDK runs the mission protocol itself, with its own timeouts and retries;
``timing`` only bounds how long each operation may take in all
(``ProtocolTiming.worst_case_s`` × ``attempts``), after which the transfer is
cancelled and reported as a timeout.  On Ctrl-C every transfer under way is
cancelled (``cancel_mission_upload`` / ``cancel_mission_download``: MAVSDK
sends the vehicle MISSION_ACK(OPERATION_CANCELLED)) before the command ends.
The MAVSDK Python binding exposes no MAVLink 2 signing, so ``--signing-key``
is refused with this backend.  MAVSDK's own log lines are routed to the
``uavmission.link.mavsdk`` logger.

``mavsdk`` is an optional dependency (``pip install 'uavmission[mavsdk]'``):
it is imported here only, inside the functions that use it, so that the
rest of uavmission works without it; :func:`require_mavsdk` turns its
absence into a clear input error (exit code 2) instead of an ImportError.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Sequence

from ..errors import (
    BackendUnavailableError, InputError, LinkCancelled, LinkError, LinkTimeout, MissionTransferError, UavMissionError, VehicleNotFound,
    VerificationError,
)
from ..missions.items import MissionItem, e7_to_deg
from .fleet import DISCOVER_TIMEOUT_S, FleetProgress, FleetResult, UavMission, VehicleResult, run_all
from .verify import stored_difference
from .mission_protocol import ProtocolTiming
from .endpoints import Endpoint
from .heartbeat import GCS_COMPONENT_ID, GCS_SYSTEM_ID

log = logging.getLogger(__name__)
mavsdk_log = logging.getLogger("uavmission.link.mavsdk")

# MissionRawResult names → what they mean for the user.
RESULT_MESSAGES = {
    "ERROR": "refused the {op} with a generic error",
    "TOO_MANY_MISSION_ITEMS": "has no room for the mission: it refused {n} items for lack of space",
    "BUSY": "is busy with another mission transfer",
    "TIMEOUT": "stopped answering during the {op}",
    "INVALID_ARGUMENT": "refused an invalid mission item",
    "UNSUPPORTED": "does not support the mission protocol",
    "NO_MISSION_AVAILABLE": "has no mission",
    "TRANSFER_CANCELLED": "cancelled the {op}",
    "NO_SYSTEM": "is not connected",
    "DENIED": "does not accept missions from this ground station",
    "MISSION_TYPE_NOT_CONSISTENT": "received items of another mission type",
    "INVALID_SEQUENCE": "received the items out of sequence",
    "CURRENT_INVALID": "reported an invalid current item",
    "PROTOCOL_ERROR": "broke the mission protocol",
    "INT_MESSAGES_NOT_SUPPORTED": "does not support MISSION_ITEM_INT",
}

MAVSDK_MISSING = ("--backend mavsdk needs the optional mavsdk package (MAVSDK's Python binding, 4.1 or later), "
                  "which is not installed: install it with pip install 'uavmission[mavsdk]', or use the default "
                  "--backend pymavlink")


def require_mavsdk() -> None:
    """Raise :class:`~uavmission.errors.BackendUnavailableError` (exit code 2) naming the
    ``uavmission[mavsdk]`` extra if the ``mavsdk`` package cannot be imported."""
    try:
        import mavsdk  # noqa: F401
    except ImportError as exc:
        raise BackendUnavailableError(f"{MAVSDK_MISSING} ({exc})") from None


def _mavsdk_log_handler(level, message, file, line) -> bool:
    mavsdk_log.debug("%s: %s", level.name, message)
    return True  # not printed by MAVSDK


def _route_mavsdk_log() -> None:
    """MAVSDK prints to stderr by default; send it to Python logging instead
    (MAVSDK keeps one log callback per process; setting it again is harmless)."""
    from mavsdk import log_subscribe

    log_subscribe(_mavsdk_log_handler)


def to_mavsdk_item(it: MissionItem):
    from mavsdk.plugins.mission_raw import MissionItem as RawItem

    return RawItem(seq=it.seq, frame=it.frame, command=it.command, current=it.current, autocontinue=it.autocontinue,
                   param1=float(it.param1), param2=float(it.param2), param3=float(it.param3),
                   param4=float(it.param4), x=it.x, y=it.y, z=float(it.alt_m), mission_type=0)


def from_mavsdk_item(it) -> MissionItem:
    return MissionItem(seq=it.seq, command=it.command, frame=it.frame, param1=it.param1, param2=it.param2,
                       param3=it.param3, param4=it.param4, lat_deg=e7_to_deg(it.x), lon_deg=e7_to_deg(it.y),
                       alt_m=it.z, current=it.current, autocontinue=it.autocontinue)


def _result_error(result_name: str, sysid: int, op: str, n: int) -> LinkError:
    text = RESULT_MESSAGES.get(result_name, "answered {name}").format(op=op, n=n, name=result_name)
    msg = f"vehicle {sysid} {text} (MAVSDK MissionRawResult.{result_name})"
    if result_name == "TIMEOUT":
        return LinkTimeout(msg, sysid=sysid, awaited=f"the {op}")
    return MissionTransferError(msg, sysid=sysid, result=-1, result_name=result_name)


class MavsdkGroundStation:
    """A MAVSDK ``Mavsdk`` instance as a ground station on several connections."""

    def __init__(self, endpoints: Sequence[Endpoint], *, source_system: int = GCS_SYSTEM_ID,
                 source_component: int = GCS_COMPONENT_ID):
        self.endpoints = list(endpoints)
        self.source_system = source_system
        self.source_component = source_component
        self._mavsdk = None
        self._cancelled = threading.Event()
        self._reason = "cancelled"

    def __enter__(self) -> "MavsdkGroundStation":
        require_mavsdk()
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk

        _route_mavsdk_log()
        self._cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._cfg.system_id = self.source_system
        self._cfg.component_id = self.source_component
        self._mavsdk = Mavsdk(self._cfg)
        try:
            for ep in self.endpoints:
                res = self._mavsdk.add_any_connection(ep.mavsdk_url)
                if res != ConnectionResult.SUCCESS:
                    raise LinkError(f"{ep.text}: MAVSDK cannot open {ep.mavsdk_url}: {res.name}")
        except BaseException:
            self.close()
            raise
        return self

    def cancel(self, reason: str = "cancelled") -> None:
        """End every wait at once (the transfers under way are cancelled)."""
        self._reason = reason
        self._cancelled.set()

    def check_cancelled(self, sysid: int) -> None:
        if self._cancelled.is_set():
            raise LinkCancelled(f"vehicle {sysid}: {self._reason}", sysid=sysid)

    def close(self) -> None:
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    def __exit__(self, *exc) -> None:
        self.close()

    def system(self, sysid: int, timeout_s: float):
        """The discovered system with this id (raises VehicleNotFound)."""
        deadline = time.monotonic() + timeout_s
        while True:
            for s in self._mavsdk.get_systems():
                if s.get_system_id() == sysid and s.has_autopilot():
                    return s
            self.check_cancelled(sysid)
            if time.monotonic() > deadline:
                heard = sorted({s.get_system_id() for s in self._mavsdk.get_systems()})
                raise VehicleNotFound(
                    f"vehicle {sysid}: MAVSDK found no system {sysid} within {timeout_s:g} s on "
                    f"{', '.join(e.text for e in self.endpoints)} "
                    f"({'heard systems ' + ', '.join(map(str, heard)) if heard else 'no vehicle heard at all'})",
                    sysid=sysid, awaited="HEARTBEAT", timeout_s=timeout_s)
            time.sleep(0.05)


def _wait(gs: MavsdkGroundStation, event: threading.Event, timeout_s: float, cancel, sysid: int,
          what: str) -> None:
    """Wait for MAVSDK's callback; cancel the transfer on a timeout or a
    cancellation of the ground station (Ctrl-C)."""
    deadline = time.monotonic() + timeout_s
    while not event.wait(max(0.0, min(0.05, deadline - time.monotonic()))):
        if gs._cancelled.is_set() or time.monotonic() >= deadline:
            try:
                cancel()
            except Exception:  # cancelling a transfer that just ended
                pass
            gs.check_cancelled(sysid)
            raise LinkTimeout(f"vehicle {sysid}: the {what} through MAVSDK did not finish within "
                              f"{timeout_s:.1f} s", sysid=sysid, awaited=f"the end of the {what}",
                              timeout_s=timeout_s)


def upload_one_mavsdk(gs: MavsdkGroundStation, m: UavMission, *, timing: ProtocolTiming = ProtocolTiming(),
                      clear: bool = False, discover_timeout_s: float = DISCOVER_TIMEOUT_S,
                      progress: FleetProgress | None = None) -> VehicleResult:
    from mavsdk.plugins.mission_raw import MissionPlan, MissionRaw, MissionRawResult

    t0 = time.monotonic()
    n = len(m.items)
    budget_s = timing.worst_case_s(n) * timing.attempts
    link = ", ".join(e.text for e in gs.endpoints)
    mr = None
    try:
        system = gs.system(m.sysid, discover_timeout_s)
        mr = MissionRaw(system)
        t0 = time.monotonic()
        if clear:
            done, box = threading.Event(), {}
            mr.clear_mission_async(lambda r, _u: (box.update(r=r), done.set()))
            _wait(gs, done, timing.worst_case_s(0) * timing.attempts, lambda: None, m.sysid, "clear")
            if box["r"] != MissionRawResult.SUCCESS:
                raise _result_error(box["r"].name, m.sysid, "clear", n)

        done, box = threading.Event(), {}

        def on_upload(result, data, _ud):
            if result == MissionRawResult.NEXT:
                if progress:
                    frac = data.progress if data.progress == data.progress else 0.0  # NaN
                    progress(m.name, "upload", int(round(frac * n)), n)
                return
            box["r"] = result
            done.set()

        if progress:
            progress(m.name, "upload", 0, n)
        raw = [to_mavsdk_item(it) for it in m.items]
        if raw and not any(r.current for r in raw):
            raw[0].current = 1  # MAVSDK refuses a mission without a current item (CURRENT_INVALID); PX4 plans have none
        mr.upload_mission_with_progress_async(MissionPlan(raw), on_upload)
        _wait(gs, done, budget_s, mr.cancel_mission_upload, m.sysid, "upload")
        if box["r"] != MissionRawResult.SUCCESS:
            raise _result_error(box["r"].name, m.sysid, "upload", n)
        if progress:
            progress(m.name, "upload", n, n)
            progress(m.name, "verify", 0, n)

        done, box = threading.Event(), {}

        def on_download(result, items, _ud):
            box["r"], box["items"] = result, items
            done.set()

        mr.download_mission_async(on_download)
        _wait(gs, done, budget_s, mr.cancel_mission_download, m.sysid, "download")
        if box["r"] != MissionRawResult.SUCCESS:
            raise _result_error(box["r"].name, m.sysid, "download", n)
        got = [from_mavsdk_item(it) for it in box["items"]]
        if progress:
            progress(m.name, "verify", n, n)
        kind = system.autopilot_type().name
        skip0 = m.home_at_seq0 or kind == "ARDUPILOT"
        # The firmware's storage rules (verify.py); MAVSDK does not give the vehicle type: the profile's.
        firmware = {"ARDUPILOT": "ardupilot-plane" if m.profile == "arduplane" else "ardupilot-copter",
                    "PX4": "px4"}.get(kind, "exact")
        diff = stored_difference(m.items, got, firmware, skip_seq0=skip0)
        if diff is not None:
            raise VerificationError(f"vehicle {m.sysid} ({m.name}): the mission downloaded back differs from "
                                    f"{m.file.name}: {diff}", sysid=m.sysid)
        return VehicleResult(m.name, m.sysid, n, time.monotonic() - t0, True, link=link, note="MAVSDK")
    except UavMissionError as exc:
        log.debug("%s: %s", m.name, exc)
        return VehicleResult(m.name, m.sysid, n, time.monotonic() - t0, False, error=str(exc), link=link,
                             bad_input=isinstance(exc, InputError))
    finally:
        if mr is not None:
            try:
                mr.destroy()
            except Exception:  # pragma: no cover - the plugin is gone with its Mavsdk instance
                pass


def upload_fleet_mavsdk(endpoints: Sequence[Endpoint], missions: Sequence[UavMission], *,
                        timing: ProtocolTiming = ProtocolTiming(), clear: bool = False,
                        discover_timeout_s: float = DISCOVER_TIMEOUT_S, progress: FleetProgress | None = None,
                        source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID) -> FleetResult:
    """:func:`uavmission.link.fleet.upload_fleet` through MAVSDK."""
    require_mavsdk()
    if not missions:
        return FleetResult(())
    with MavsdkGroundStation(endpoints, source_system=source_system, source_component=source_component) as gs:
        rows = run_all(gs, [lambda m=m: upload_one_mavsdk(gs, m, timing=timing, clear=clear,
                                                          discover_timeout_s=discover_timeout_s, progress=progress)
                            for m in missions], "uavmission-mavsdk")
        return FleetResult(tuple(rows))
