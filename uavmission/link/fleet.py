"""The whole team at once: upload and verify, and the coordinated start.

:func:`load_plan_missions` reads the ``missions`` manifest of a plan
directory's ``plan.json`` and each UAV's mission file (the ``.plan``, else
the ``.waypoints``): what is uploaded is what the files say.

:func:`upload_fleet` uploads every UAV's mission to the vehicle with its
system id, all vehicles concurrently (a thread each; they may share one link
or use several), then downloads each mission back and compares it item by
item with :func:`uavmission.mission.first_difference` (ArduPilot's home at
sequence 0 excepted: the vehicle overwrites it).  A vehicle's failure is its
own row of the result; it does not stop or hide the others.

:func:`start_fleet` starts the coordinated legs together.  First, for every
vehicle (concurrently): the mission on board is downloaded and compared with
the plan (unless ``verify=False``) and the current item is set to the UAV's
first coordinated item (``start_seq`` in the manifest: the first leg's
DO_CHANGE_SPEED).  Only when every vehicle is ready is any of them started:
at one instant, one thread per vehicle sends MAV_CMD_MISSION_START, and each
vehicle's COMMAND_ACK is reported with the skew between the sends and
between the acknowledgements.

Commands, by autopilot:

* **Setting the current item** — the MISSION_SET_CURRENT message (seq =
  ``start_seq``), confirmed by the MISSION_CURRENT the vehicle broadcasts
  (ArduPilot and PX4 both still accept it; it is what MAVSDK's autopilot
  side implements).  If no MISSION_CURRENT confirms it, the command
  MAV_CMD_DO_SET_MISSION_CURRENT (224, param1 = ``start_seq``), which
  supersedes the message (ArduPilot 4.4+, PX4 1.14+), is sent and its
  COMMAND_ACK awaited.
* **Starting** — MAV_CMD_MISSION_START (300) in COMMAND_LONG.
  ArduPilot: param1 = param2 = 0 (ArduPilot denies any other first/last
  item); it switches to AUTO and resumes the mission at the current item set
  above (with ``MIS_RESTART`` = 0, its default).  The vehicle must be armed
  (and a copter airborne, or its mission begin with a takeoff) beforehand.
  PX4: param1 = ``start_seq`` (first item), param2 = the last item; PX4
  switches to Mission mode at that item and arms the vehicle if it can.
  Vehicles reporting another autopilot (e.g. MAVSDK's generic autopilot) are
  sent what the manifest's ``autopilot`` asks for.

``start`` does not arm or take off; it is meant for vehicles waiting in the
air (loitering) or armed on the ground with a takeoff in their mission.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from ..errors import (
    AckLost, CommandRejected, InputError, LinkTimeout, PlanDirError, SelectionError, UavMissionError,
    VerificationError,
)
from ..mavenums import (MAV_CMD_DO_SET_MISSION_CURRENT, MAV_CMD_MISSION_START, MAV_RESULT_ACCEPTED,
                        MAV_RESULT_IN_PROGRESS, enum_name)
from ..missions.formats import read_mission_file
from ..plandir import load_plan_doc
from ..missions.items import MissionItem, first_difference
from .mission_protocol import ProtocolTiming, clear_mission, download_mission, upload_mission
from .transport import LinkGroup, Match, Vehicle

log = logging.getLogger(__name__)

DISCOVER_TIMEOUT_S = 5.0
# How long a command may stay MAV_RESULT_IN_PROGRESS before it counts as unanswered.
COMMAND_IN_PROGRESS_LIMIT_S = 30.0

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
        out.append(UavMission(u.name, u.sysid, u.autopilot, u.profile, mf.items, u.start_seq, plan_dir / fname))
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

    def as_dict(self) -> dict[str, Any]:
        return {"uav": self.uav, "sysid": self.sysid, "items": self.items,
                "time_s": None if self.time_s is None else round(self.time_s, 3), "verified": self.verified,
                "error": self.error, "link": self.link, "resends": self.resends, "note": self.note}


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
    return got, first_difference(m.items, got, skip_seq0=skip0)


def _check_autopilot(vehicle: Vehicle, m: UavMission) -> None:
    reported = vehicle.info.autopilot_name
    if reported in ("ardupilot", "px4") and reported != m.autopilot:
        log.warning("%s: the plan is for %s, but vehicle %d reports %s; check the vehicle profile", m.name,
                    m.autopilot, vehicle.sysid, reported)


def upload_one(group: LinkGroup, m: UavMission, *, timing: ProtocolTiming = ProtocolTiming(), clear: bool = False,
               discover_timeout_s: float = DISCOVER_TIMEOUT_S, progress: FleetProgress | None = None) -> VehicleResult:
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
        return VehicleResult(m.name, m.sysid, len(m.items), time.monotonic() - t0, True, link=vehicle.link.name,
                             resends=stats.resends if stats else 0, note=note)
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
                 progress: FleetProgress | None = None) -> FleetResult:
    """Upload and verify every mission, all vehicles at once."""
    if not missions:
        return FleetResult(())
    rows = run_all(group, [lambda m=m: upload_one(group, m, timing=timing, clear=clear,
                                                  discover_timeout_s=discover_timeout_s, progress=progress)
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


# ------------------------------------------------------------------ commands

@dataclass(frozen=True)
class CommandOutcome:
    result: int
    sent_at: float  # monotonic, first send
    acked_at: float  # monotonic, arrival of the final COMMAND_ACK
    attempts: int

    @property
    def result_name(self) -> str:
        return enum_name("MAV_RESULT", self.result, strip_prefix=True)


def command_long(vehicle: Vehicle, command: int, params: Sequence[float], *, timing: ProtocolTiming,
                 what: str, at: float | None = None) -> CommandOutcome:
    """Send a COMMAND_LONG (at the monotonic instant ``at``, if given) and
    wait for its final COMMAND_ACK, resending with an incremented
    ``confirmation`` on each timeout (the command protocol)."""
    p = list(params) + [0.0] * (7 - len(params))
    if at is not None:
        vehicle.sleep_until(at)  # woken by a cancellation
    sent_at = None
    for attempt in range(timing.retries + 1):
        msg = vehicle.mav.command_long_encode(vehicle.sysid, vehicle.compid, command, attempt, *p)
        t = time.monotonic()
        vehicle.send(msg)
        sent_at = t if sent_at is None else sent_at
        match = Match(("COMMAND_ACK",), where=lambda a: a.command == command, what=f"COMMAND_ACK for {what}")
        in_progress_until = None
        while True:
            try:
                t_ack, ack = vehicle.recv_timed(match, timing.timeout_s)
            except LinkTimeout:
                break  # resend
            if ack.result != MAV_RESULT_IN_PROGRESS:
                return CommandOutcome(ack.result, sent_at, t_ack, attempt + 1)
            if in_progress_until is None:
                in_progress_until = t_ack + COMMAND_IN_PROGRESS_LIMIT_S
            elif t_ack > in_progress_until:
                raise LinkTimeout(f"vehicle {vehicle.sysid}: {what} was still IN_PROGRESS after "
                                  f"{COMMAND_IN_PROGRESS_LIMIT_S:g} s on {vehicle.link.name}",
                                  sysid=vehicle.sysid, awaited=f"the final COMMAND_ACK for {what}",
                                  timeout_s=COMMAND_IN_PROGRESS_LIMIT_S)
    raise LinkTimeout(f"vehicle {vehicle.sysid}: no COMMAND_ACK for {what} within {timing.timeout_s:g} s, "
                      f"{timing.retries + 1} times on {vehicle.link.name}{vehicle.link.signing_hint()}",
                      sysid=vehicle.sysid, awaited=f"COMMAND_ACK for {what}",
                      timeout_s=(timing.retries + 1) * timing.timeout_s)


def set_current_item(vehicle: Vehicle, seq: int, *, timing: ProtocolTiming) -> str:
    """Make ``seq`` the current mission item; returns how it was confirmed."""
    vehicle.drain()
    msg = vehicle.mav.mission_set_current_encode(vehicle.sysid, vehicle.compid, seq)
    match = Match(("MISSION_CURRENT",), where=lambda c: c.seq == seq, what=f"MISSION_CURRENT with seq {seq}")
    for _ in range(timing.retries + 1):
        vehicle.send(msg)
        try:
            vehicle.recv(match, timing.timeout_s)
            return "MISSION_CURRENT"
        except LinkTimeout:
            continue
    out = command_long(vehicle, MAV_CMD_DO_SET_MISSION_CURRENT, [float(seq)], timing=timing,
                       what=f"MAV_CMD_DO_SET_MISSION_CURRENT({seq})")
    if out.result != MAV_RESULT_ACCEPTED:
        raise CommandRejected(f"vehicle {vehicle.sysid} did not make item {seq} current: no MISSION_CURRENT "
                              f"confirmed MISSION_SET_CURRENT, and MAV_CMD_DO_SET_MISSION_CURRENT was answered "
                              f"{out.result_name}", sysid=vehicle.sysid, result=out.result,
                              result_name=out.result_name)
    return "COMMAND_ACK"


# ------------------------------------------------------------------ start

@dataclass(frozen=True)
class StartRow:
    uav: str
    sysid: int
    start_seq: int
    ready: bool
    result: str | None = None  # MAV_RESULT name of MISSION_START's COMMAND_ACK
    sent_ms: float | None = None  # after the common instant
    ack_ms: float | None = None  # after the common instant
    attempts: int = 0
    error: str | None = None
    link: str | None = None

    @property
    def started(self) -> bool:
        return self.result == "ACCEPTED"

    def as_dict(self) -> dict[str, Any]:
        r = lambda v: None if v is None else round(v, 3)  # noqa: E731
        return {"uav": self.uav, "sysid": self.sysid, "start_seq": self.start_seq, "ready": self.ready,
                "result": self.result, "sent_ms": r(self.sent_ms), "ack_ms": r(self.ack_ms),
                "attempts": self.attempts, "error": self.error, "link": self.link}


@dataclass(frozen=True)
class StartResult:
    rows: tuple[StartRow, ...]
    commanded: bool  # False: not every vehicle was ready, none was started
    sent_skew_ms: float | None = None
    ack_skew_ms: float | None = None
    go_wall_time: float | None = None  # time.time() of the common instant

    @property
    def ok(self) -> bool:
        return self.commanded and all(r.started for r in self.rows)


def mission_start_params(m: UavMission) -> list[float]:
    """MAV_CMD_MISSION_START's param1, param2 for the UAV's autopilot."""
    if m.autopilot == "px4":
        return [float(m.start_seq), float(len(m.items) - 1)]
    return [0.0, 0.0]


def start_fleet(group: LinkGroup, missions: Sequence[UavMission], *, timing: ProtocolTiming = ProtocolTiming(),
                discover_timeout_s: float = DISCOVER_TIMEOUT_S, verify: bool = True,
                lead_s: float = 0.2) -> StartResult:
    """Put every vehicle on its first coordinated item and start them all at
    one instant (see the module docstring for the commands)."""
    vehicles: dict[str, Vehicle] = {}
    errors: dict[str, str] = {}
    lock = threading.Lock()

    def prepare(m: UavMission) -> None:
        try:
            v = group.vehicle(m.sysid, discover_timeout_s)
            with lock:
                vehicles[m.name] = v
            _check_autopilot(v, m)
            if verify:
                _, diff = verify_mission(v, m, timing=timing)
                if diff is not None:
                    raise VerificationError(f"vehicle {m.sysid} ({m.name}) holds another mission than "
                                            f"{m.file.name}: {diff}; upload it first", sysid=m.sysid)
            how = set_current_item(v, m.start_seq, timing=timing)
            log.info("%s: item %d is current (confirmed by %s)", m.name, m.start_seq, how)
        except UavMissionError as exc:
            with lock:
                errors[m.name] = _naming(exc, m)

    try:
        run_all(group, [lambda m=m: prepare(m) for m in missions], "uavmission-start")
        if errors:
            failed = ", ".join(errors)
            rows = tuple(StartRow(m.name, m.sysid, m.start_seq, m.name not in errors,
                                  error=errors.get(m.name, f"not started: {failed} not ready"),
                                  link=vehicles[m.name].link.name if m.name in vehicles else None)
                         for m in missions)
            return StartResult(rows, commanded=False)

        go = time.monotonic() + lead_s
        go_wall = time.time() + lead_s
        outcomes: dict[str, CommandOutcome | str] = {}

        def fire(m: UavMission) -> None:
            v = vehicles[m.name]
            v.drain()
            try:
                outcomes[m.name] = command_long(v, MAV_CMD_MISSION_START, mission_start_params(m), timing=timing,
                                                what="MAV_CMD_MISSION_START", at=go)
            except UavMissionError as exc:
                outcomes[m.name] = _naming(exc, m)

        run_all(group, [lambda m=m: fire(m) for m in missions], "uavmission-go")
    finally:
        for v in vehicles.values():
            v.close()

    rows = []
    for m in missions:
        o = outcomes[m.name]
        link = vehicles[m.name].link.name
        if isinstance(o, str):
            rows.append(StartRow(m.name, m.sysid, m.start_seq, True, error=o, link=link))
            continue
        err = None if o.result == MAV_RESULT_ACCEPTED else (
            f"vehicle {m.sysid} answered MAV_CMD_MISSION_START with MAV_RESULT_{o.result_name}")
        rows.append(StartRow(m.name, m.sysid, m.start_seq, True, result=o.result_name,
                             sent_ms=(o.sent_at - go) * 1e3, ack_ms=(o.acked_at - go) * 1e3,
                             attempts=o.attempts, error=err, link=link))
    sent = [r.sent_ms for r in rows if r.sent_ms is not None]
    acked = [r.ack_ms for r in rows if r.ack_ms is not None]
    return StartResult(tuple(rows), commanded=True,
                       sent_skew_ms=(max(sent) - min(sent)) if sent else None,
                       ack_skew_ms=(max(acked) - min(acked)) if acked else None, go_wall_time=go_wall)
