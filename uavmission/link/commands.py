"""Commands and state of one vehicle: COMMAND_LONG with its COMMAND_ACK, the current item,
mode, arming, takeoff, what the HEARTBEAT says, and parameters.

* :func:`command_long` — the command protocol: resend with an incremented
  ``confirmation`` until the final COMMAND_ACK (IN_PROGRESS waited on).
* :func:`set_current_item` — prefers the acknowledged
  MAV_CMD_DO_SET_MISSION_CURRENT (ArduPilot 4.4+, PX4 1.14+) on ArduPilot and
  PX4 and falls back to the legacy MISSION_SET_CURRENT message, confirmed by
  MISSION_CURRENT, if the command is unsupported or unanswered; a generic
  autopilot (MAVSDK's MissionRawServer) is sent the message first.
* :func:`read_state` — the vehicle's HEARTBEAT (mode, armed) and
  EXTENDED_SYS_STATE (landed), read before anything is sent to it.
* :func:`read_params` — PARAM_REQUEST_READ by name, answered by PARAM_VALUE.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Sequence

from ..errors import CommandRejected, LinkTimeout
from ..mavenums import MAV_CMD_DO_SET_MISSION_CURRENT, MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS, enum_name
from .mission_protocol import ProtocolTiming
from .modes import VehicleState, set_mode_params
from .transport import Match, Vehicle
from .verify import firmware_of

log = logging.getLogger(__name__)

# How long a command may stay MAV_RESULT_IN_PROGRESS before it counts as unanswered.
COMMAND_IN_PROGRESS_LIMIT_S = 30.0
MAV_RESULT_UNSUPPORTED = 3
MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF = 176, 400, 22
MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR = 1, 2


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
                 what: str, at: float | None = None, retries: int | None = None) -> CommandOutcome:
    """Send a COMMAND_LONG (at the monotonic instant ``at``, if given) and
    wait for its final COMMAND_ACK, resending with an incremented
    ``confirmation`` on each timeout (the command protocol)."""
    p = list(params) + [0.0] * (7 - len(params))
    if at is not None:
        vehicle.sleep_until(at)  # woken by a cancellation
    sent_at = None
    tries = timing.retries if retries is None else retries
    for attempt in range(tries + 1):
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
                      f"{tries + 1} times on {vehicle.link.name}{vehicle.link.signing_hint()}",
                      sysid=vehicle.sysid, awaited=f"COMMAND_ACK for {what}",
                      timeout_s=(tries + 1) * timing.timeout_s)


def require_accepted(vehicle: Vehicle, out: CommandOutcome, what: str, why: str = "") -> CommandOutcome:
    if out.result != MAV_RESULT_ACCEPTED:
        raise CommandRejected(f"vehicle {vehicle.sysid} answered {what} with MAV_RESULT_{out.result_name}{why}",
                              sysid=vehicle.sysid, result=out.result, result_name=out.result_name)
    return out


def _legacy_set_current(vehicle: Vehicle, seq: int, timing: ProtocolTiming) -> bool:
    msg = vehicle.mav.mission_set_current_encode(vehicle.sysid, vehicle.compid, seq)
    match = Match(("MISSION_CURRENT",), where=lambda c: c.seq == seq, what=f"MISSION_CURRENT with seq {seq}")
    for _ in range(timing.retries + 1):
        vehicle.send(msg)
        try:
            vehicle.recv(match, timing.timeout_s)
            return True
        except LinkTimeout:
            continue
    return False


def set_current_item(vehicle: Vehicle, seq: int, *, timing: ProtocolTiming, at: float | None = None) -> str:
    """Make ``seq`` the current mission item (at the monotonic instant ``at``);
    returns how it was confirmed ("COMMAND_ACK" or "MISSION_CURRENT")."""
    known = firmware_of(vehicle.info.autopilot, vehicle.info.mav_type) != "exact"
    what = f"MAV_CMD_DO_SET_MISSION_CURRENT({seq})"
    vehicle.drain()
    if not known:  # MAVSDK's autopilot side implements the message
        if at is not None:
            vehicle.sleep_until(at)
        if _legacy_set_current(vehicle, seq, timing):
            return "MISSION_CURRENT"
    try:
        out = command_long(vehicle, MAV_CMD_DO_SET_MISSION_CURRENT, [float(seq)], timing=timing, what=what,
                           at=at if known else None, retries=min(timing.retries, 2) if known else None)
    except LinkTimeout:
        out = None
    if out is not None and out.result == MAV_RESULT_ACCEPTED:
        return "COMMAND_ACK"
    if known and (out is None or out.result == MAV_RESULT_UNSUPPORTED):  # an older firmware: the message
        log.info("vehicle %d: %s %s; sending MISSION_SET_CURRENT", vehicle.sysid, what,
                 "unanswered" if out is None else "unsupported")
        if _legacy_set_current(vehicle, seq, timing):
            return "MISSION_CURRENT"
    answer = "no answer" if out is None else f"MAV_RESULT_{out.result_name}"
    raise CommandRejected(f"vehicle {vehicle.sysid} did not make item {seq} current ({what}: {answer}; no "
                          f"MISSION_CURRENT confirmed MISSION_SET_CURRENT)", sysid=vehicle.sysid,
                          result=out.result if out else 4, result_name=out.result_name if out else "")


def set_mode(vehicle: Vehicle, firmware: str, name: str, *, timing: ProtocolTiming) -> CommandOutcome:
    out = command_long(vehicle, MAV_CMD_DO_SET_MODE, set_mode_params(firmware, name), timing=timing,
                       what=f"MAV_CMD_DO_SET_MODE({name})")
    return require_accepted(vehicle, out, f"MAV_CMD_DO_SET_MODE({name})")


def arm(vehicle: Vehicle, *, timing: ProtocolTiming) -> CommandOutcome:
    out = command_long(vehicle, MAV_CMD_COMPONENT_ARM_DISARM, [1.0], timing=timing,
                       what="MAV_CMD_COMPONENT_ARM_DISARM(arm)")
    return require_accepted(vehicle, out, "MAV_CMD_COMPONENT_ARM_DISARM(arm)", " (check its pre-arm checks)")


def takeoff(vehicle: Vehicle, alt_m: float, *, timing: ProtocolTiming) -> CommandOutcome:
    out = command_long(vehicle, MAV_CMD_NAV_TAKEOFF, [0, 0, 0, math.nan, math.nan, math.nan, alt_m], timing=timing,
                       what=f"MAV_CMD_NAV_TAKEOFF({alt_m:g} m)")
    return require_accepted(vehicle, out, "MAV_CMD_NAV_TAKEOFF")


MAV_CMD_REQUEST_MESSAGE = 512
MSG_ID_EXTENDED_SYS_STATE = 245


def _heartbeat_match(vehicle: Vehicle) -> Match:
    return Match(("HEARTBEAT",), where=lambda m: m.get_srcComponent() == vehicle.compid,
                 what="HEARTBEAT (mode and armed state)")


def read_state(vehicle: Vehicle, *, timeout_s: float, landed_wait_s: float = 1.5) -> VehicleState:
    """The vehicle's mode and armed state from its next HEARTBEAT, and whether
    it is landed from EXTENDED_SYS_STATE: streamed, or else asked for once with
    MAV_CMD_REQUEST_MESSAGE (None if none comes within ``landed_wait_s`` each
    time; :attr:`VehicleState.on_ground` then falls back on the HEARTBEAT)."""
    t, hb = vehicle.recv_timed(_heartbeat_match(vehicle), timeout_s)
    landed = None
    ess_match = Match(("EXTENDED_SYS_STATE",), what="EXTENDED_SYS_STATE")
    for ask in (False, True):
        if ask:  # not streamed: ask for it (MAV_CMD_REQUEST_MESSAGE, param1 = its message id 245)
            vehicle.send(vehicle.mav.command_long_encode(vehicle.sysid, vehicle.compid, MAV_CMD_REQUEST_MESSAGE, 0,
                                                         MSG_ID_EXTENDED_SYS_STATE, 0, 0, 0, 0, 0, 0))
        try:
            ess = vehicle.recv(ess_match, landed_wait_s)
        except LinkTimeout:
            continue
        if ess.landed_state in (MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR):
            landed = ess.landed_state == MAV_LANDED_STATE_ON_GROUND
        break
    return VehicleState(vehicle.sysid, firmware_of(hb.autopilot, hb.type), hb.base_mode, hb.custom_mode,
                        hb.system_status, landed, t)


def wait_state(vehicle: Vehicle, firmware: str, ok, *, timeout_s: float, what: str) -> VehicleState:
    """The first HEARTBEAT (with the EXTENDED_SYS_STATE before it) for which
    ``ok(state)`` holds; raises :class:`LinkTimeout` naming ``what``."""
    deadline = time.monotonic() + timeout_s
    landed = None
    last = None
    match = Match(("HEARTBEAT", "EXTENDED_SYS_STATE"), where=lambda m: m.get_srcComponent() == vehicle.compid)
    while True:
        left = deadline - time.monotonic()
        try:
            t, m = vehicle.recv_timed(match, max(0.0, left))
        except LinkTimeout:
            said = f"; its HEARTBEAT says {last.describe()}" if last else ""
            raise LinkTimeout(f"vehicle {vehicle.sysid}: not {what} within {timeout_s:g} s{said}",
                              sysid=vehicle.sysid, awaited=what, timeout_s=timeout_s) from None
        if m.get_type() == "EXTENDED_SYS_STATE":
            landed = m.landed_state == MAV_LANDED_STATE_ON_GROUND if m.landed_state in (1, 2) else None
            continue
        last = VehicleState(vehicle.sysid, firmware, m.base_mode, m.custom_mode, m.system_status, landed, t)
        if ok(last):
            return last


def read_params(vehicle: Vehicle, names: Sequence[str], *, timing: ProtocolTiming,
                tries: int = 3, alternatives: Sequence[Sequence[str]] = ()) -> dict[str, float]:
    """PARAM_REQUEST_READ of each name (all at once, the missing ones asked
    again ``tries`` times): the values the vehicle answered with PARAM_VALUE
    (an unknown name is simply absent).  ``alternatives``: groups of names of
    one parameter across firmware versions (``("AIRSPEED_MIN", "ARSPD_FBW_MIN")``):
    once one of a group has answered, the others are not waited for or asked
    again (a firmware does not answer a name it does not have)."""
    got: dict[str, float] = {}
    want = list(dict.fromkeys(names))
    others = {n: [m for m in g if m != n] for g in alternatives for n in g}

    def pending(n: str) -> bool:
        return n not in got and not any(m in got for m in others.get(n, ()))

    match = Match(("PARAM_VALUE",), what="PARAM_VALUE")
    for k in range(max(1, tries)):
        missing = [n for n in want if pending(n)]
        if not missing or (k and not got):  # nothing answered at all: the vehicle serves no parameters
            break
        for n in missing:
            vehicle.send(vehicle.mav.param_request_read_encode(vehicle.sysid, vehicle.compid, n.encode(), -1))
        deadline = time.monotonic() + timing.timeout_s
        while any(pending(n) for n in missing):
            try:
                pv = vehicle.recv(match, max(0.0, deadline - time.monotonic()))
            except LinkTimeout:
                break
            pid = pv.param_id if isinstance(pv.param_id, str) else pv.param_id.decode(errors="replace")
            got[pid.rstrip("\x00")] = float(pv.param_value)
    return {n: got[n] for n in want if n in got}
