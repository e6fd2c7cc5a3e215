"""The coordinated start: every vehicle onto its first coordinated leg at one instant.

1. **Read** (every vehicle at once): the vehicle's HEARTBEAT — mode, armed —
   and EXTENDED_SYS_STATE — landed — before anything is sent to it; then the
   mission on board is downloaded and verified (unless ``verify=False``).
   Each vehicle is one of:

   * **in the air, not in AUTO** (loitering, GUIDED, Hold): its current item
     is set to ``start_seq`` now — it does not leave, it is not in AUTO —
     and at the instant it is sent MAV_CMD_MISSION_START;
   * **already in AUTO / Mission** (e.g. loitering on a NAV_LOITER item):
     setting the current item would send it off at once (ArduPilot
     ``AP_Mission::set_current_cmd``, PX4 ``Mission::set_current_mission_index``),
     so nothing is set early: at the instant it is sent
     MAV_CMD_DO_SET_MISSION_CURRENT(start_seq), which is its start;
   * **on the ground** with a NAV_TAKEOFF before ``start_seq``: it takes off
     first and holds (ArduCopter: GUIDED, arm, MAV_CMD_NAV_TAKEOFF; ArduPlane:
     arm, TAKEOFF mode, which loiters at TKOFF_ALT; PX4: arm,
     MAV_CMD_NAV_TAKEOFF, which ends in Hold), then is treated as in the air.
     Setting its current item past the takeoff on the ground would make
     ArduCopter refuse AUTO ("Missing Takeoff Cmd"), so that happens only once
     it flies.  On the ground without a takeoff item it is refused.

   No vehicle takes off, and none is started, unless every vehicle is ready.
   An ArduPilot vehicle with MIS_RESTART = 1 restarts its mission from item 1
   on entering AUTO (``AP_Mission::start_or_resume``): it is sent
   MAV_CMD_DO_SET_MISSION_CURRENT(start_seq) right after its MISSION_START.
2. **Release**: at one instant, one thread per vehicle sends its command
   (MISSION_START: ArduPilot param1 = param2 = 0, which it requires; PX4
   param1 = ``start_seq``, param2 = the last item).
3. **Confirm**: from the HEARTBEATs that follow, every ArduPilot/PX4 vehicle
   must be in AUTO / AUTO.MISSION (ArduPlane acknowledges MISSION_START
   without checking that its mode change worked); one that is not is named
   and the start fails.  Each vehicle's start skew is its acknowledgement's
   time after the common instant.

Vehicles whose autopilot is neither ArduPilot nor PX4 (MAVSDK's generic
autopilot) have no known modes: they are set to ``start_seq`` and sent
MISSION_START as the manifest's autopilot asks; their mode is not confirmed.

**On-board timed start** (:func:`start_fleet_on_board`, ``start --on-board-at``): the missions
carry a MAV_CMD_NAV_DELAY to a UTC instant after the start waypoint; the vehicles are read and
taken off as above, then put into AUTO on that delay ahead of the instant, and each leaves at the
instant by its own clock (ArduCopter ``ModeAuto::do_nav_delay`` / ``verify_nav_delay``).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

from ..errors import FleetError, UavMissionError, VerificationError
from ..mavenums import MAV_CMD_DO_SET_MISSION_CURRENT, MAV_CMD_MISSION_START, MAV_RESULT_ACCEPTED
from ..missions.items import NAV_DELAY, NAV_TAKEOFF
from .commands import (CommandOutcome, arm, command_long, read_params, read_state, set_current_item, set_mode,
                       takeoff, wait_state)
from .fleet import DISCOVER_TIMEOUT_S, UavMission, _check_autopilot, _naming, run_all, verify_mission
from .mission_protocol import ProtocolTiming
from .modes import VehicleState
from .transport import LinkGroup, Match, Vehicle

log = logging.getLogger(__name__)

TAKEOFF_TIMEOUT_S = 120.0
CONFIRM_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class StartRow:
    uav: str
    sysid: int
    start_seq: int
    ready: bool
    result: str | None = None  # MAV_RESULT name of the releasing command's COMMAND_ACK
    sent_ms: float | None = None  # after the common instant
    ack_ms: float | None = None  # after the common instant: the start skew
    attempts: int = 0
    error: str | None = None
    link: str | None = None
    case: str | None = None  # "air", "auto", "ground" (took off and held), "unknown" (generic autopilot)
    mode_before: str | None = None
    mode_after: str | None = None  # from the HEARTBEAT after the start (None: not confirmed)
    release: str | None = None  # the command sent at the instant
    left_ms: float | None = None  # on-board start: its MISSION_CURRENT past the NAV_DELAY, after the instant

    @property
    def started(self) -> bool:
        return self.result == "ACCEPTED" and self.error is None

    def as_dict(self) -> dict[str, Any]:
        r = lambda v: None if v is None else round(v, 3)  # noqa: E731
        return {"uav": self.uav, "sysid": self.sysid, "start_seq": self.start_seq, "ready": self.ready,
                "case": self.case, "mode_before": self.mode_before, "release": self.release,
                "result": self.result, "sent_ms": r(self.sent_ms), "ack_ms": r(self.ack_ms),
                "mode_after": self.mode_after, "attempts": self.attempts, "error": self.error, "link": self.link,
                **({} if self.left_ms is None else {"left_ms": r(self.left_ms)})}


@dataclass(frozen=True)
class StartResult:
    rows: tuple[StartRow, ...]
    commanded: bool  # False: not every vehicle was ready, none was started
    sent_skew_ms: float | None = None
    ack_skew_ms: float | None = None
    go_wall_time: float | None = None  # time.time() of the common instant
    left_skew_ms: float | None = None  # on-board start: spread of the vehicles' MISSION_CURRENT past the delay

    @property
    def ok(self) -> bool:
        return self.commanded and all(r.started for r in self.rows)


def mission_start_params(m: UavMission) -> list[float]:
    """MAV_CMD_MISSION_START's param1, param2 for the UAV's autopilot."""
    if m.autopilot == "px4":
        return [float(m.start_seq), float(len(m.items) - 1)]
    return [0.0, 0.0]


@dataclass
class _Prepared:
    """One vehicle between reading and release."""

    m: UavMission
    v: Vehicle
    state: VehicleState
    case: str = "air"
    outcome: CommandOutcome | None = None
    error: str | None = None
    mode_after: str | None = None
    restart: bool = False  # ArduPilot MIS_RESTART = 1: entering AUTO restarts the mission from item 1
    notes: list[str] = field(default_factory=list)

    @property
    def release(self) -> str:
        if self.case == "auto":
            return "MAV_CMD_DO_SET_MISSION_CURRENT"
        return "MAV_CMD_MISSION_START + DO_SET_MISSION_CURRENT" if self.restart else "MAV_CMD_MISSION_START"


def _takeoff_item(m: UavMission):
    return next((it for it in m.items[:m.start_seq] if it.command == NAV_TAKEOFF), None)


def _classify(p: _Prepared) -> None:
    st, m = p.state, p.m
    if not st.known:
        p.case = "unknown"
    elif st.in_auto and st.armed and not st.on_ground:
        p.case = "auto"
    elif st.on_ground:
        if _takeoff_item(m) is None:
            raise FleetError(f"vehicle {m.sysid} ({m.name}) is on the ground ({st.describe()}) and its "
                                  f"mission has no NAV_TAKEOFF before item {m.start_seq}: export it with "
                                  f"--takeoff, or take it off and hold it before `start`")
        p.case = "ground"
    else:
        p.case = "air"


def _read(group: LinkGroup, m: UavMission, timing: ProtocolTiming, discover_timeout_s: float,
          verify: bool, hold_seq: int | None = None) -> _Prepared:
    v = group.vehicle(m.sysid, discover_timeout_s)
    try:
        state = read_state(v, timeout_s=max(discover_timeout_s, 2.5))  # before any command (a REQUEST_MESSAGE at most)
        p = _Prepared(m, v, state)
        log.info("%s: vehicle %d is %s", m.name, m.sysid, state.describe())
        _check_autopilot(v, m)
        if verify:
            _, diff = verify_mission(v, m, timing=timing)
            if diff is not None:
                raise VerificationError(f"vehicle {m.sysid} ({m.name}) holds another mission than "
                                        f"{m.file.name}: {diff}; upload it first", sysid=m.sysid)
        _classify(p)
        if p.case in ("air", "ground") and state.firmware.startswith("ardupilot"):
            # AP_Mission::start_or_resume: with MIS_RESTART = 1 entering AUTO starts from item 1, not the current.
            p.restart = read_params(v, ["MIS_RESTART"], timing=timing, tries=2).get("MIS_RESTART", 0.0) == 1.0
        seq = m.start_seq if hold_seq is None else hold_seq
        if p.case in ("air", "unknown"):
            how = set_current_item(v, seq, timing=timing)
            log.info("%s: item %d is current (confirmed by %s)", m.name, seq, how)
        return p
    except BaseException:
        v.close()
        raise


def _takeoff_alt_rel_m(m: UavMission) -> float:
    it = _takeoff_item(m)
    if it.frame in (3, 6):
        return float(it.alt_m)
    return float(it.alt_m) - (m.home[2] if m.home else 0.0)


def _take_off_and_hold(p: _Prepared, timing: ProtocolTiming, timeout_s: float, hold_seq: int | None = None) -> None:
    """Ground → in the air, holding outside AUTO; then the current item is set."""
    v, m, fw = p.v, p.m, p.state.firmware
    alt_rel = _takeoff_alt_rel_m(m)
    if fw == "ardupilot-copter":
        set_mode(v, fw, "GUIDED", timing=timing)
        if not p.state.armed:
            arm(v, timing=timing)
        takeoff(v, alt_rel, timing=timing)  # ArduCopter: altitude above home
    elif fw == "ardupilot-plane":
        if not p.state.armed:
            arm(v, timing=timing)
        set_mode(v, fw, "TAKEOFF", timing=timing)  # climbs to TKOFF_ALT and loiters there
    else:  # px4: MAV_CMD_NAV_TAKEOFF's param7 is AMSL
        if not p.state.armed:
            arm(v, timing=timing)
        home = m.home[2] if m.home else 0.0
        takeoff(v, alt_rel + home if m.home else math.nan, timing=timing)
    st = wait_state(v, fw, lambda s: not s.on_ground and not s.in_auto, timeout_s=timeout_s,
                    what="airborne and holding after the takeoff")
    p.notes.append(f"took off, holding in {st.mode}")
    log.info("%s: took off, holding in %s", m.name, st.mode)
    set_current_item(v, m.start_seq if hold_seq is None else hold_seq, timing=timing)


def _release(p: _Prepared, go: float | None, timing: ProtocolTiming, seq: int | None = None) -> None:
    """Into AUTO on item ``seq`` (default ``start_seq``) at the monotonic instant ``go`` (None: now)."""
    v, m = p.v, p.m
    seq = m.start_seq if seq is None else seq
    v.drain()
    try:
        if p.case == "auto":
            p.outcome = command_long(v, MAV_CMD_DO_SET_MISSION_CURRENT, [float(seq)], timing=timing,
                                     what=f"MAV_CMD_DO_SET_MISSION_CURRENT({seq})", at=go)
        else:
            p.outcome = command_long(v, MAV_CMD_MISSION_START, mission_start_params(m), timing=timing,
                                     what="MAV_CMD_MISSION_START", at=go)
            if p.restart and p.outcome.result == MAV_RESULT_ACCEPTED:
                # It restarted from item 1: put it on its first coordinated item at once.
                again = command_long(v, MAV_CMD_DO_SET_MISSION_CURRENT, [float(seq)], timing=timing,
                                     what=f"MAV_CMD_DO_SET_MISSION_CURRENT({seq}) after MIS_RESTART = 1")
                if again.result != MAV_RESULT_ACCEPTED:
                    p.error = (f"vehicle {m.sysid} restarted its mission (MIS_RESTART = 1) and answered "
                               f"MAV_CMD_DO_SET_MISSION_CURRENT({seq}) with MAV_RESULT_{again.result_name}")
                    return
        if p.outcome.result != MAV_RESULT_ACCEPTED:
            p.error = f"vehicle {m.sysid} answered {p.release} with MAV_RESULT_{p.outcome.result_name}"
    except UavMissionError as exc:
        p.error = _naming(exc, m)


def _confirm(p: _Prepared, timeout_s: float) -> None:
    """From the HEARTBEATs after the release: is the vehicle flying its mission (AUTO / AUTO.MISSION)?"""
    if p.error is not None or p.case == "unknown":
        return
    try:
        st = wait_state(p.v, p.state.firmware, lambda s: s.in_auto, timeout_s=timeout_s,
                        what="in AUTO/Mission after the start")
        p.mode_after = st.mode
    except UavMissionError as exc:
        ack = p.outcome.result_name if p.outcome else "-"
        p.error = f"{_naming(exc, p.m)} ({p.release} was answered {ack})"


def _not_ready_rows(missions, prepared: dict, errors: dict) -> tuple[StartRow, ...]:
    failed = ", ".join(errors)
    rows = []
    for m in missions:
        p = prepared.get(m.name)
        rows.append(StartRow(m.name, m.sysid, m.start_seq, m.name not in errors,
                             error=errors.get(m.name, f"not started: {failed} not ready"),
                             link=p.v.link.name if p else None, case=p.case if p else None,
                             mode_before=p.state.mode if p else None))
    return tuple(rows)


def _rows(missions, prepared: dict, go: float) -> tuple[StartRow, ...]:
    rows = []
    for m in missions:
        p, o = prepared[m.name], prepared[m.name].outcome
        rows.append(StartRow(m.name, m.sysid, m.start_seq, True, result=o.result_name if o else None,
                             sent_ms=(o.sent_at - go) * 1e3 if o else None,
                             ack_ms=(o.acked_at - go) * 1e3 if o else None, attempts=o.attempts if o else 0,
                             error=p.error, link=p.v.link.name, case=p.case, mode_before=p.state.mode,
                             mode_after=p.mode_after, release=p.release))
    return tuple(rows)


def _each(group, prepared: dict, names, fn, errors: dict, label: str, lock) -> None:
    def job(name):
        try:
            fn(prepared[name])
        except UavMissionError as exc:
            with lock:
                errors[name] = _naming(exc, prepared[name].m)

    run_all(group, [lambda n=n: job(n) for n in names], label)


# long: the start's four phases in order, each a few lines, read best in one place
def start_fleet(group: LinkGroup, missions: Sequence[UavMission], *, timing: ProtocolTiming = ProtocolTiming(),
                discover_timeout_s: float = DISCOVER_TIMEOUT_S, verify: bool = True, lead_s: float = 0.2,
                takeoff_timeout_s: float = TAKEOFF_TIMEOUT_S,
                confirm_timeout_s: float = CONFIRM_TIMEOUT_S) -> StartResult:
    """Read, take off where needed, release at one instant and confirm (see the module docstring)."""
    prepared: dict[str, _Prepared] = {}
    errors: dict[str, str] = {}
    lock = threading.Lock()

    def read(m: UavMission) -> None:
        try:
            p = _read(group, m, timing, discover_timeout_s, verify)
            with lock:
                prepared[m.name] = p
        except UavMissionError as exc:
            with lock:
                errors[m.name] = _naming(exc, m)

    try:
        run_all(group, [lambda m=m: read(m) for m in missions], "uavmission-start")
        if errors:
            return StartResult(_not_ready_rows(missions, prepared, errors), commanded=False)
        ground = [n for n, p in prepared.items() if p.case == "ground"]
        _each(group, prepared, ground, lambda p: _take_off_and_hold(p, timing, takeoff_timeout_s), errors,
              "uavmission-takeoff", lock)
        if errors:
            return StartResult(_not_ready_rows(missions, prepared, errors), commanded=False)
        go = time.monotonic() + lead_s
        go_wall = time.time() + lead_s
        names = [m.name for m in missions]
        run_all(group, [lambda n=n: _release(prepared[n], go, timing) for n in names], "uavmission-go")
        run_all(group, [lambda n=n: _confirm(prepared[n], confirm_timeout_s) for n in names], "uavmission-confirm")
    finally:
        for p in prepared.values():
            p.v.close()
    rows = _rows(missions, prepared, go)
    sent = [r.sent_ms for r in rows if r.sent_ms is not None]
    acked = [r.ack_ms for r in rows if r.ack_ms is not None]
    return StartResult(rows, commanded=True, sent_skew_ms=(max(sent) - min(sent)) if sent else None,
                       ack_skew_ms=(max(acked) - min(acked)) if acked else None, go_wall_time=go_wall)



# ------------------------------------------------------------------ on-board timed start

ON_BOARD_FIRMWARE = ("ardupilot-copter",)  # missions.profiles.VehicleProfile.timed_start_refusal: why not the others
ON_BOARD_MARGIN_S = 1.0  # every vehicle must wait on its NAV_DELAY at least this long before the instant


def _delay_seq(m: UavMission) -> int:
    """The NAV_DELAY's item number (``start_seq - 1``, missions.items), or a FleetError."""
    i = m.start_seq - 1
    if not (0 < i < len(m.items) and m.items[i].command == NAV_DELAY):
        raise FleetError(f"{m.name}: {m.file.name} has no NAV_DELAY at item {i} (before its first coordinated "
                         f"item {m.start_seq}); `uavmission start --on-board-at` builds and uploads it")
    return i


def _left(p: _Prepared, go_mono: float, timeout_s: float) -> float | None:
    """When the vehicle reported a current item past its NAV_DELAY (ms after the instant)."""
    seq = _delay_seq(p.m) + 1
    match = Match(("MISSION_CURRENT",), where=lambda msg: msg.seq >= seq, what=f"MISSION_CURRENT >= {seq}")
    t, _ = p.v.recv_timed(match, max(0.0, go_mono - time.monotonic()) + timeout_s)
    return (t - go_mono) * 1e3


# long: the on-board start's phases in order (read, take off, into AUTO on the delay, confirm, see them leave)
def start_fleet_on_board(group: LinkGroup, missions: Sequence[UavMission], go_wall_time_s: float, *,
                         timing: ProtocolTiming = ProtocolTiming(), discover_timeout_s: float = DISCOVER_TIMEOUT_S,
                         verify: bool = True, takeoff_timeout_s: float = TAKEOFF_TIMEOUT_S,
                         confirm_timeout_s: float = CONFIRM_TIMEOUT_S) -> StartResult:
    """The on-board timed start: each mission holds a MAV_CMD_NAV_DELAY until the UTC instant
    ``go_wall_time_s`` right after its start waypoint (``missions.build``).  Every vehicle is read
    and, where needed, taken off and held as for :func:`start_fleet`; then — ahead of the instant —
    each is put into AUTO on its NAV_DELAY (held outside AUTO: current item, then MISSION_START; in
    AUTO: MAV_CMD_DO_SET_MISSION_CURRENT).  ArduCopter waits there (``ModeAuto::verify_nav_delay``)
    and leaves at the instant by its own clock, so the radio latency no longer enters the start.
    The start is refused unless every vehicle is on its delay ``ON_BOARD_MARGIN_S`` before the
    instant: one arriving later would wait for the next day (``AP_RTC::get_time_utc``).  The rows
    carry, per vehicle, when its MISSION_CURRENT showed it past the delay (``left_ms``)."""
    prepared: dict[str, _Prepared] = {}
    errors: dict[str, str] = {}
    lock = threading.Lock()
    seqs = {m.name: _delay_seq(m) for m in missions}
    go_mono = time.monotonic() + (go_wall_time_s - time.time())

    def read(m: UavMission) -> None:
        try:
            p = _read(group, m, timing, discover_timeout_s, verify, hold_seq=seqs[m.name])
            with lock:
                prepared[m.name] = p
            if p.state.firmware not in ON_BOARD_FIRMWARE:
                raise FleetError(f"vehicle {m.sysid} ({m.name}) is {p.state.firmware}: the on-board timed start "
                                 f"needs {', '.join(ON_BOARD_FIRMWARE)} (NAV_DELAY to a UTC time while flying)")
        except UavMissionError as exc:
            with lock:
                errors[m.name] = _naming(exc, m)

    left: dict[str, float] = {}
    try:
        run_all(group, [lambda m=m: read(m) for m in missions], "uavmission-start")
        if not errors:
            ground = [n for n, p in prepared.items() if p.case == "ground"]
            _each(group, prepared, ground, lambda p: _take_off_and_hold(p, timing, takeoff_timeout_s, seqs[p.m.name]),
                  errors, "uavmission-takeoff", lock)
        late = time.time() + ON_BOARD_MARGIN_S + 2 * timing.item_timeout_s - go_wall_time_s
        if not errors and late > 0:
            errors.update({n: f"ready {late:.1f} s too late for the on-board start at {go_wall_time_s:.0f} "
                              f"(time.time()); choose a later --on-board-at" for n in prepared})
        if errors:
            return StartResult(_not_ready_rows(missions, prepared, errors), commanded=False)
        names = [m.name for m in missions]
        run_all(group, [lambda n=n: _release(prepared[n], None, timing, seqs[n]) for n in names], "uavmission-arm")
        run_all(group, [lambda n=n: _confirm(prepared[n], confirm_timeout_s) for n in names], "uavmission-confirm")

        def see(n: str) -> None:
            p = prepared[n]
            if p.error is None:
                try:
                    left[n] = _left(p, go_mono, confirm_timeout_s)
                except UavMissionError as exc:
                    p.error = f"{_naming(exc, p.m)} (it did not leave its NAV_DELAY)"

        run_all(group, [lambda n=n: see(n) for n in names], "uavmission-leave")
    finally:
        for p in prepared.values():
            p.v.close()
    rows = tuple(replace(r, left_ms=left.get(r.uav)) for r in _rows(missions, prepared, go_mono))
    seen = [r.left_ms for r in rows if r.left_ms is not None]
    return StartResult(rows, commanded=True, go_wall_time=float(go_wall_time_s),
                       left_skew_ms=(max(seen) - min(seen)) if seen else None)
