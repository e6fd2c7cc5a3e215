"""The whole team at once: the plan's missions, and upload + verify.

:func:`load_plan_missions` reads the ``missions`` manifest of a plan
directory's ``plan.json`` and each UAV's mission file (the ``.plan``, else
the ``.waypoints``): what is uploaded is what the files say.  A file whose
home is another UAV's (a file copied over from another UAV) is refused.

:func:`upload_fleet` uploads every UAV's mission to the vehicle with its
system id, all vehicles concurrently (a thread each; they may share one link
or use several), then downloads each mission back and compares it item by
item under the storage rules of the vehicle's firmware
(:func:`uavmission.link.verify.stored_difference`; ArduPilot's home at
sequence 0 excepted: the vehicle overwrites it).  A vehicle's failure is its
own row of the result; it does not stop or hide the others.

The coordinated start is :mod:`uavmission.link.start`.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from ..errors import (AckLost, InputError, LinkTimeout, MissionTransferError, PlanDirError, SelectionError,
                      UavMissionError, VerificationError)
from ..mavenums import MAV_MISSION_TYPE_FENCE
from ..missions.formats import read_mission_file
from ..plandir import load_plan_doc
from ..missions.items import MissionItem, command_name, wire_problem
from .mission_protocol import ProtocolTiming, clear_mission, download_mission, upload_mission
from .transport import LinkGroup, Vehicle
from .verify import fence_difference, firmware_of, stored_difference

log = logging.getLogger(__name__)

DISCOVER_TIMEOUT_S = 5.0
# How far (metres, about 1e-5 deg) a mission file's home may lie from the manifest's before it is another UAV's.
HOME_MATCH_DEG = 1e-5

# progress(uav, stage, done, total); stage is "upload", "verify" or "clear"
FleetProgress = Callable[[str, str, int, int], None]


@dataclass(frozen=True)
class UavMission:
    """One UAV of a plan directory: its mission as the files say it."""

    name: str
    sysid: int
    autopilot: str  # "ardupilot" or "px4" (the manifest's)
    profile: str
    items: tuple[MissionItem, ...]
    start_seq: int
    file: Path
    home: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m AMSL (the manifest's)
    fence: tuple[MissionItem, ...] = ()  # the .plan's geofence as MAV_MISSION_TYPE_FENCE items

    @property
    def home_at_seq0(self) -> bool:
        return self.autopilot == "ardupilot"


def load_plan_missions(plan_dir: str | Path, *, only: Sequence[str] | None = None) -> list[UavMission]:
    """The missions of ``plan_dir`` (``only``: UAV names or system ids)."""
    plan_dir = Path(plan_dir)
    where = plan_dir / "plan.json"
    man = load_plan_doc(plan_dir).require_missions(plan_dir)
    out: list[UavMission] = []
    for j, u in enumerate(man.uavs):
        fname = u.files.get("plan") or u.files.get("waypoints")
        if not fname:
            raise PlanDirError(f"{where}: missions.uavs[{j}] ({u.name}): no mission file (files.plan or "
                               f"files.waypoints); export the plan or waypoints format with "
                               f"`uavmission export {plan_dir}`")
        mf = read_mission_file(plan_dir / fname, autopilot=u.autopilot)
        if u.items != len(mf.items):
            raise PlanDirError(f"{plan_dir / fname}: {len(mf.items)} items, but the manifest says {u.items!r} for "
                               f"{u.name}; the files and plan.json disagree (re-run `uavmission export {plan_dir}`)")
        if u.start_seq >= len(mf.items):
            raise PlanDirError(f"{where}: missions.uavs[{j}] ({u.name}): start_seq = {u.start_seq!r}; allowed is an "
                               f"item 0..{len(mf.items) - 1}")
        for it in mf.items:
            problem = wire_problem(it)
            if problem is not None:
                raise PlanDirError(f"{plan_dir / fname}: item {it.seq} ({command_name(it.command)}): {problem}; "
                                   f"it cannot be sent over MAVLink")
        home = _manifest_home(u)
        _check_home(plan_dir / fname, u.name, mf, home, [(o.name, _manifest_home(o)) for o in man.uavs])
        out.append(UavMission(u.name, u.sysid, u.autopilot, u.profile, mf.items, u.start_seq, plan_dir / fname,
                              home, mf.fence))
    if only:
        wanted = [w.strip() for o in only for w in str(o).split(",") if w.strip()]
        known = {m.name: m for m in out} | {str(m.sysid): m for m in out}
        bad = [w for w in wanted if w not in known]
        if bad:
            raise SelectionError(f"--only {', '.join(bad)}: no such UAV in {where} (UAVs: "
                                 f"{', '.join(f'{m.name} (sysid {m.sysid})' for m in out)})")
        keep = {known[w].name for w in wanted}
        out = [m for m in out if m.name in keep]
    return out


def _manifest_home(u) -> tuple[float, float, float] | None:
    h = u.home
    return float(h.lat_deg), float(h.lon_deg), float(h.alt_m if h.alt_m is not None else 0.0)


def _check_home(path: Path, name: str, mf, home, homes) -> None:
    """A mission file swapped in from another UAV: its home is not this UAV's."""
    if home is None or mf.home is None:
        return
    if abs(mf.home[0] - home[0]) <= HOME_MATCH_DEG and abs(mf.home[1] - home[1]) <= HOME_MATCH_DEG:
        return
    other = next((n for n, h in homes if h is not None and n != name and abs(mf.home[0] - h[0]) <= HOME_MATCH_DEG
                  and abs(mf.home[1] - h[1]) <= HOME_MATCH_DEG), None)
    whose = f"it is {other}'s mission (copied over?)" if other else "it is not this UAV's mission"
    raise PlanDirError(f"{path}: its home {mf.home[0]:.7f}, {mf.home[1]:.7f} is not {name}'s "
                       f"{home[0]:.7f}, {home[1]:.7f} in plan.json: {whose}; re-run `uavmission export "
                       f"{path.parent}`")


# ------------------------------------------------------------------ upload

@dataclass(frozen=True)
class VehicleResult:
    """One row of the upload table."""

    uav: str
    sysid: int
    items: int
    time_s: float | None
    verified: bool
    error: str | None = None
    link: str | None = None
    resends: int = 0
    note: str | None = None
    bad_input: bool = False  # the failure was bad input (e.g. a mission item), not the link
    fence_items: int = 0  # geofence items uploaded and verified

    def as_dict(self) -> dict[str, Any]:
        return {"uav": self.uav, "sysid": self.sysid, "items": self.items,
                "time_s": None if self.time_s is None else round(self.time_s, 3), "verified": self.verified,
                "error": self.error, "link": self.link, "resends": self.resends, "note": self.note,
                "fence_items": self.fence_items}


@dataclass(frozen=True)
class FleetResult:
    rows: tuple[VehicleResult, ...]

    @property
    def ok(self) -> bool:
        return bool(self.rows) and all(r.verified for r in self.rows)

    def failures(self) -> list[VehicleResult]:
        return [r for r in self.rows if not r.verified]

    @property
    def bad_input(self) -> bool:
        """A failure was bad input (a mission the vehicle cannot be sent): exit code 2 rather than 1."""
        return any(r.bad_input for r in self.failures())


def verify_mission(vehicle: Vehicle, m: UavMission, *, timing: ProtocolTiming,
                   progress: Callable[[int, int], None] | None = None) -> tuple[list[MissionItem], str | None]:
    """Download the vehicle's mission; the items and the first difference
    with the planned one (None if they are the same)."""
    got, _ = download_mission(vehicle, timing=timing, progress=progress)
    skip0 = m.home_at_seq0 or vehicle.info.autopilot == 3
    firmware = firmware_of(vehicle.info.autopilot, vehicle.info.mav_type)
    return got, stored_difference(m.items, got, firmware, skip_seq0=skip0)


#: MAV_MISSION_RESULT MAV_MISSION_UNSUPPORTED (and MAV_MISSION_UNSUPPORTED_FRAME, 3): the type is not served.
_UNSUPPORTED = (2, 3)


def upload_fence(vehicle: Vehicle, m: UavMission, *, timing: ProtocolTiming) -> int:
    """Upload the UAV's geofence (MAV_MISSION_TYPE_FENCE) and verify it by download; the items sent.
    A failure says that it was the geofence, that the mission itself is on the vehicle and verified,
    and how to go on without the fence."""
    try:
        try:
            upload_mission(vehicle, m.fence, timing=timing, mission_type=MAV_MISSION_TYPE_FENCE)
        except AckLost as exc:
            log.warning("%s: %s; downloading the geofence to see whether it landed", m.name, exc)
        got, _ = download_mission(vehicle, timing=timing, mission_type=MAV_MISSION_TYPE_FENCE)
    except MissionTransferError as exc:
        why = ("the vehicle does not take geofence missions (MAV_MISSION_TYPE_FENCE): "
               if exc.result in _UNSUPPORTED else "")
        raise type(exc)(f"vehicle {m.sysid} ({m.name}): the mission was uploaded and verified, its geofence "
                        f"({len(m.fence)} items) was not: {why}{exc}; upload with --no-fence to go without it",
                        sysid=exc.sysid, result=exc.result, result_name=exc.result_name) from None
    except LinkTimeout as exc:
        raise LinkTimeout(f"vehicle {m.sysid} ({m.name}): the mission was uploaded and verified, its geofence "
                          f"({len(m.fence)} items, MAV_MISSION_TYPE_FENCE) was not: {exc}; a vehicle that does "
                          f"not answer a fence upload may not serve geofences: upload with --no-fence to go "
                          f"without it", sysid=exc.sysid, awaited=exc.awaited, timeout_s=exc.timeout_s) from None
    diff = fence_difference(m.fence, got)
    if diff is not None:
        raise VerificationError(f"vehicle {m.sysid} ({m.name}): the geofence downloaded back differs from "
                                f"{m.file.name}'s: {diff}", sysid=m.sysid)
    return len(m.fence)


def _check_autopilot(vehicle: Vehicle, m: UavMission) -> None:
    reported = vehicle.info.autopilot_name
    if reported in ("ardupilot", "px4") and reported != m.autopilot:
        log.warning("%s: the plan is for %s, but vehicle %d reports %s; check the vehicle profile", m.name,
                    m.autopilot, vehicle.sysid, reported)


def upload_one(group: LinkGroup, m: UavMission, *, timing: ProtocolTiming = ProtocolTiming(), clear: bool = False,
               discover_timeout_s: float = DISCOVER_TIMEOUT_S, progress: FleetProgress | None = None,
               fence: bool = True) -> VehicleResult:
    """Upload and verify one UAV's mission; failures become the row's error."""
    t0 = time.monotonic()
    vehicle = None
    try:
        vehicle = group.vehicle(m.sysid, discover_timeout_s)
        _check_autopilot(vehicle, m)
        t0 = time.monotonic()
        if clear:
            if progress:
                progress(m.name, "clear", 0, 1)
            clear_mission(vehicle, timing=timing)
        note = None
        stats = None
        for attempt in range(1, timing.attempts + 1):
            acked = True
            try:
                stats = upload_mission(vehicle, m.items, timing=timing,
                                       progress=(lambda d, n: progress(m.name, "upload", d, n)) if progress else None)
            except AckLost as exc:
                acked = False
                log.warning("%s: %s; downloading to see whether the mission landed", m.name, exc)
            _, diff = verify_mission(vehicle, m, timing=timing,
                                     progress=(lambda d, n: progress(m.name, "verify", d, n)) if progress else None)
            if diff is None:
                note = None if acked else "the final MISSION_ACK was lost; verified by download"
                break
            if acked or attempt == timing.attempts:
                what = "" if acked else " (its final MISSION_ACK never came)"
                raise VerificationError(f"vehicle {m.sysid} ({m.name}): the mission downloaded back differs from "
                                        f"{m.file.name}{what}: {diff}", sysid=m.sysid)
            log.warning("%s: the upload did not land (%s); starting it again (attempt %d of %d)", m.name, diff,
                        attempt + 1, timing.attempts)
        fenced = 0
        if fence and m.fence:
            if firmware_of(vehicle.info.autopilot, vehicle.info.mav_type) == "exact":
                log.info("%s: geofence not uploaded: vehicle %d reports %s, not ArduPilot or PX4", m.name,
                         m.sysid, vehicle.info.autopilot_name)
            else:
                fenced = upload_fence(vehicle, m, timing=timing)
        return VehicleResult(m.name, m.sysid, len(m.items), time.monotonic() - t0, True, link=vehicle.link.name,
                             resends=stats.resends if stats else 0, note=note, fence_items=fenced)
    except UavMissionError as exc:
        log.debug("%s: %s", m.name, exc)
        return VehicleResult(m.name, m.sysid, len(m.items), time.monotonic() - t0, False, error=_naming(exc, m),
                             link=vehicle.link.name if vehicle else None, bad_input=isinstance(exc, InputError))
    finally:
        if vehicle is not None:
            vehicle.close()


def _naming(exc: Exception, m: UavMission) -> str:
    """The error's message, naming the vehicle if it does not yet (a lost link)."""
    text = str(exc)
    return text if f"vehicle {m.sysid}" in text else f"vehicle {m.sysid}: {text}"


def upload_fleet(group: LinkGroup, missions: Sequence[UavMission], *, timing: ProtocolTiming = ProtocolTiming(),
                 clear: bool = False, discover_timeout_s: float = DISCOVER_TIMEOUT_S,
                 progress: FleetProgress | None = None, fence: bool = True) -> FleetResult:
    """Upload and verify every mission (and, ``fence``, its geofence to ArduPilot and PX4), all vehicles at once."""
    if not missions:
        return FleetResult(())
    rows = run_all(group, [lambda m=m: upload_one(group, m, timing=timing, clear=clear,
                                                  discover_timeout_s=discover_timeout_s, progress=progress,
                                                  fence=fence)
                           for m in missions], "uavmission-upload")
    for r in rows:
        if r.verified:
            log.info("%s: %d items uploaded to vehicle %d and verified in %.2f s", r.uav, r.items, r.sysid,
                     r.time_s or 0.0)
        else:
            log.info("%s: failed: %s", r.uav, r.error)
    return FleetResult(rows)


def run_all(group, jobs: Sequence[Callable[[], Any]], name: str) -> list:
    """Run ``jobs`` concurrently (a thread each) and return their results in order.

    If collecting them is interrupted (Ctrl-C in the main thread) or one
    job raises something other than a uavmission error (a KeyboardInterrupt
    from a progress callback, a bug), every link of ``group`` is cancelled
    — all waits end at once, the transfers under way send their vehicles a
    MISSION_ACK(OPERATION_CANCELLED) — and the exception goes on once every
    thread has ended; jobs not yet started are not started.  ``group``:
    anything with ``cancel(reason)``."""
    pool = ThreadPoolExecutor(max_workers=max(1, len(jobs)), thread_name_prefix=name)
    try:
        futures = [pool.submit(job) for job in jobs]
        results = [f.result() for f in futures]
    except BaseException as exc:
        reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"cancelled ({type(exc).__name__})"
        log.debug("%s: %s; cancelling every transfer", name, reason)
        group.cancel(reason)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return results
