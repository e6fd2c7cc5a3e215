"""What every loopback test vehicle shares: the socket, the loop, the mission store and the hooks.

A :class:`SimVehicle` is one autopilot on ``udpin:127.0.0.1:PORT`` (never
another address), written with pymavlink only: it shares no code with
``uavmission.link`` (the import contract forbids it), so a bug of the
ground station cannot hide in the vehicle.  The firmware-specific parts
(:mod:`.ardupilot`, :mod:`.px4`) are hooks:

* the mission protocol's vehicle side — ``request_message`` (which request
  the firmware sends), ``times`` (its re-request and give-up timing),
  ``store_item`` / ``item_fields`` (its storage conversions),
  ``on_item_out_of_sequence`` / ``on_item_without_transfer``;
* the vehicle's state — ``heartbeat_modes`` (base and custom mode),
  ``handle_command`` (arming, mode changes, mission start, set current),
  ``set_current``.

**Flight physics plugs in as** :class:`Dynamics`: every tick the loop calls
``dynamics.step(vehicle, now_s, dt_s)``.  The default, :class:`TakeoffOnly`,
flies nothing; it only completes a takeoff after ``takeoff_s``.  A later
point-mass model moves the vehicle along the mission in wind, streams
GLOBAL_POSITION_INT, and calls :meth:`SimVehicle.reached` (MISSION_ITEM_REACHED
and the next item) — the vehicle's protocols need not change for it.

What a test needs to know is recorded with a monotonic time in ``events``
(``(t_s, what, details)``: "mode", "armed", "current", "leave" — the vehicle
begins executing an item in AUTO —, "takeoff", "airborne", "command",
"statustext", "nav_delay" — a NAV_DELAY began, with its wait —; "leave" also carries
``wall``, the vehicle's own ``time.time()``).

**NAV_DELAY** (:meth:`SimVehicle.mission_tick`): in AUTO, armed and in the air, a current
NAV_DELAY starts when it becomes current (the firmware's :meth:`nav_delay_ms`: by default PX4's
``MissionBlock::get_time_inside``, max(param1, 0) s) and is over when more whole milliseconds than
that have passed (``millis() - start > max``); then MISSION_ITEM_REACHED and the next item.  The
loop wakes for that instant, not only every 10 ms.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

from .. import mavenums as mav

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
MISSION, FENCE, RALLY = mav.MAV_MISSION_TYPE_MISSION, mav.MAV_MISSION_TYPE_FENCE, mav.MAV_MISSION_TYPE_RALLY
ACCEPTED, ERROR, DENIED, INVALID_SEQUENCE, CANCELLED = 0, 1, 14, 13, 15
RESULT_ACCEPTED, RESULT_TEMPORARILY_REJECTED, RESULT_DENIED, RESULT_UNSUPPORTED, RESULT_FAILED = 0, 1, 2, 3, 4
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED = 1, 128
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4
LANDED_ON_GROUND, LANDED_IN_AIR = 1, 2
CMD_NAV_TAKEOFF, CMD_DO_SET_MODE, CMD_DO_SET_MISSION_CURRENT = 22, 176, 224
CMD_MISSION_START, CMD_ARM_DISARM, CMD_REQUEST_MESSAGE = 300, 400, 512
CMD_NAV_DELAY = 93
_DELAYED = ("COMMAND_LONG", "COMMAND_INT", "MISSION_SET_CURRENT")  # what radio_latency_s holds back
MSG_HOME_POSITION = 242


def loopback_connection(sysid: int, port: int):
    """A vehicle's end of a link: pymavlink ``udpin:127.0.0.1:PORT`` speaking
    MAVLink 2 (ardupilotmega, a superset of common) as ``sysid``, component 1."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega

    conn = mavutil.mavlink_connection(f"udpin:{LOOPBACK}:{port}", source_system=sysid, source_component=1)
    conn.mav = ardupilotmega.MAVLink(conn, srcSystem=sysid, srcComponent=1)
    conn.mav.robust_parsing = True
    conn.first_byte = False
    return conn


class MissionReject(Exception):
    """An item the firmware refuses; ``result`` is the MAV_MISSION_RESULT it answers."""

    def __init__(self, result: int, text: str = ""):
        super().__init__(text or f"MAV_MISSION_RESULT {result}")
        self.result = result


@dataclass(frozen=True)
class ProtocolTimes:
    """The vehicle side's mission-protocol timing."""

    re_request_s: float  # resend the request for the item awaited after this long
    upload_timeout_s: float  # give the upload up after this long without an item


class Dynamics(Protocol):
    """Flight physics: moves the vehicle; called every tick of the vehicle's loop."""

    def step(self, vehicle: "SimVehicle", now_s: float, dt_s: float) -> None: ...


@dataclass
class TakeoffOnly:
    """No flight: a takeoff completes ``takeoff_s`` after it began."""

    takeoff_s: float = 0.2

    def step(self, vehicle: "SimVehicle", now_s: float, dt_s: float) -> None:
        since = vehicle.taking_off_since
        if since is not None and now_s - since >= self.takeoff_s:
            vehicle.takeoff_complete()


@dataclass
class _Transfer:
    """An upload under way, vehicle side."""

    mission_type: int
    count: int
    partner: tuple[int, int]
    items: list = field(default_factory=list)
    next_seq: int = 0
    last_recv_s: float = field(default_factory=time.monotonic)
    last_request_s: float = field(default_factory=time.monotonic)


class SimVehicle:
    """One loopback autopilot (subclassed per firmware)."""

    kind = "generic"
    autopilot = mav.MAV_AUTOPILOT_GENERIC
    mav_type = mav.MAV_TYPE_QUADROTOR
    times = ProtocolTimes(re_request_s=0.5, upload_timeout_s=5.0)
    default_params: dict[str, float] = {}

    def __init__(self, sysid: int, port: int, *, params: dict[str, float] | None = None,
                 home: tuple[float, float, float] = (37.2, 25.6, 0.0), armed: bool = False, landed: bool = True,
                 mode: str | None = None, dynamics: Dynamics | None = None, heartbeat_period_s: float = 0.25,
                 radio_latency_s: float = 0.0, extended_sys_state: bool = True):
        self.sysid, self.port = int(sysid), int(port)
        # False: a vehicle that never streams EXTENDED_SYS_STATE (its HEARTBEAT's system_status tells).
        self.extended_sys_state = bool(extended_sys_state)
        self.params = {**self.default_params, **(params or {})}
        self.home = home
        self.armed, self.landed = armed, landed
        self.mode = mode or self.initial_mode()
        self.dynamics: Dynamics = dynamics or TakeoffOnly()
        self.heartbeat_period_s = heartbeat_period_s
        # Commands (COMMAND_LONG/INT, MISSION_SET_CURRENT) are handled this much after they arrive.
        self.radio_latency_s = float(radio_latency_s)
        self._late: list[tuple[float, Any]] = []
        self.current_seq = 0
        self.missions: dict[int, list] = {MISSION: [], FENCE: [], RALLY: []}
        self.events: list[tuple[float, str, dict]] = []
        self.requests_sent: list[str] = []  # MISSION_REQUEST / MISSION_REQUEST_INT, in order
        self.uploads = 0  # mission uploads accepted (not fence or rally)
        self.taking_off_since: float | None = None
        self._delay: tuple[int, int, int] | None = None  # NAV_DELAY under way: (seq, start_ms, max_ms)
        self.lock = threading.RLock()
        self._transfer: _Transfer | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.conn: Any = None

    # ---------------------------------------------------------------- lifetime

    def __enter__(self) -> "SimVehicle":
        self.conn = loopback_connection(self.sysid, self.port)
        self._thread = threading.Thread(target=self._run, name=f"sim-{self.kind}-{self.sysid}", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3)
        self.conn.close()

    # ---------------------------------------------------------------- hooks (per firmware)

    def initial_mode(self) -> str:
        raise NotImplementedError

    def system_status(self) -> int:
        """HEARTBEAT.system_status: ACTIVE while armed, else STANDBY (firmwares refine it)."""
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    def heartbeat_modes(self) -> tuple[int, int]:
        """(base_mode, custom_mode) of the HEARTBEAT."""
        raise NotImplementedError

    def is_auto(self) -> bool:
        raise NotImplementedError

    def request_message(self, seq: int, mission_type: int, partner: tuple[int, int]):
        raise NotImplementedError

    def store_item(self, msg, mission_type: int):
        """The firmware's stored form of an uploaded item (raise :class:`MissionReject`)."""
        raise NotImplementedError

    def item_fields(self, seq: int, mission_type: int) -> dict:
        """MISSION_ITEM_INT fields of stored item ``seq`` (frame, command, param1..4, x, y, z, ...)."""
        raise NotImplementedError

    def item_count(self, mission_type: int) -> int:
        return len(self.missions[mission_type])

    def handle_command(self, command: int, p: list[float]) -> int:
        return RESULT_UNSUPPORTED

    def set_current(self, seq: int) -> bool:
        raise NotImplementedError

    def on_item_out_of_sequence(self, msg, t: _Transfer) -> None:
        pass

    def on_item_without_transfer(self, msg, partner) -> None:
        self._ack(ERROR, msg.mission_type, partner)

    def on_request_int(self) -> None:
        """A MISSION_REQUEST_INT arrived (PX4 switches to its int mode)."""

    def on_upload_timeout(self, t: _Transfer) -> None:
        pass

    def commit(self, mission_type: int, items: list) -> None:
        self.missions[mission_type] = items

    def nav_delay_ms(self, fields: dict) -> int:
        """How long a NAV_DELAY item waits, in ms, decided when it starts (PX4 by default)."""
        return int(max(float(fields["param1"]), 0.0) * 1000)

    def nav_delay_over(self, now_ms: int, start_ms: int, max_ms: int) -> bool:
        return now_ms - start_ms > max_ms

    # ---------------------------------------------------------------- NAV_DELAY

    def mission_tick(self, now: float) -> float | None:
        """Run a current NAV_DELAY (see the module docstring); the monotonic time to wake at, or None."""
        seq = self.current_seq
        flying = self.is_auto() and self.armed and not self.landed
        if not flying or not 0 < seq < self.item_count(MISSION):
            self._delay = None
            return None
        f = self.item_fields(seq, MISSION)
        if f["command"] != CMD_NAV_DELAY:
            self._delay = None
            return None
        now_ms = int(now * 1000)
        if self._delay is None or self._delay[0] != seq:
            self._delay = (seq, now_ms, self.nav_delay_ms(f))
            self.note("nav_delay", seq=seq, wait_ms=self._delay[2], wall=time.time())
        _, start_ms, max_ms = self._delay
        if self.nav_delay_over(now_ms, start_ms, max_ms):
            self._delay = None
            self.reached(seq)
            self.change_current(seq + 1)
            return None
        return (start_ms + max_ms + 1) / 1000.0

    # ---------------------------------------------------------------- state changes

    def note(self, what: str, **details) -> None:
        with self.lock:
            self.events.append((time.monotonic(), what, details))

    def statustext(self, text: str, severity: int = 2) -> None:
        self.note("statustext", text=text)
        self.send(self.conn.mav.statustext_encode(severity, text.encode()[:50]))

    def set_mode_name(self, name: str) -> None:
        if name != self.mode:
            self.mode = name
            self.note("mode", mode=name)
            if self.is_auto() and self.armed and not self.landed:
                self.note("leave", seq=self.current_seq, wall=time.time())

    def set_armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.armed = armed
            self.note("armed", armed=armed)

    def change_current(self, seq: int) -> None:
        self.current_seq = seq
        self.note("current", seq=seq)
        if self.is_auto() and self.armed and not self.landed:
            self.note("leave", seq=seq, wall=time.time())  # in AUTO the vehicle flies to it at once
        self._send_mission_current()

    def begin_takeoff(self) -> None:
        self.taking_off_since = time.monotonic()
        self.note("takeoff")

    def takeoff_complete(self) -> None:
        self.taking_off_since = None
        self.landed = False
        self.note("airborne")

    def reached(self, seq: int) -> None:
        """The physics reached item ``seq`` (for a later flight model)."""
        self.send(self.conn.mav.mission_item_reached_encode(seq))

    def events_of(self, what: str) -> list[tuple[float, dict]]:
        with self.lock:
            return [(t, d) for t, w, d in self.events if w == what]

    # ---------------------------------------------------------------- the loop

    def send(self, msg) -> None:
        if self.conn.clients:  # udpin: only once a ground station has written to us
            self.conn.mav.send(msg)

    def _run(self) -> None:
        next_hb, last = 0.0, time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            with self.lock:
                if now >= next_hb:
                    self._send_periodic()
                    next_hb = now + self.heartbeat_period_s
                self._transfer_tick(now)
                wake = self.mission_tick(now)
                self.dynamics.step(self, now, now - last)
            last = now
            msg = self._receive(now)
            if msg is None:
                wait = 0.01 if wake is None else min(0.01, max(0.0, wake - time.monotonic()))
                self.conn.select(wait)
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            with self.lock:
                try:
                    self._handle(msg)
                except Exception:  # a vehicle bug must show in the test log, not end the loop silently
                    log.exception("%s %d: error handling %s", self.kind, self.sysid, msg.get_type())

    def _receive(self, now: float):
        """The next message to handle: with ``radio_latency_s``, a command received that long ago."""
        if self._late and self._late[0][0] <= now:
            return self._late.pop(0)[1]
        msg = self.conn.recv_msg()
        if self.radio_latency_s <= 0 or msg is None or msg.get_type() not in _DELAYED:
            return msg
        self._late.append((now + self.radio_latency_s, msg))
        return None

    def _send_periodic(self) -> None:
        base, custom = self.heartbeat_modes()
        if self.armed:
            base |= MAV_MODE_FLAG_SAFETY_ARMED
        self.send(self.conn.mav.heartbeat_encode(self.mav_type, self.autopilot, base, custom, self.system_status()))
        if self.extended_sys_state:
            self.send(self.conn.mav.extended_sys_state_encode(0, LANDED_ON_GROUND if self.landed else LANDED_IN_AIR))
        self._send_mission_current()

    def _send_mission_current(self) -> None:
        self.send(self.conn.mav.mission_current_encode(self.current_seq, self.item_count(MISSION)))

    def _handle(self, msg) -> None:
        t = msg.get_type()
        if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
            return
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = getattr(self, "_on_" + t.lower(), None)
        if handler is not None:
            handler(msg, partner)

    def _ack(self, result: int, mission_type: int, partner) -> None:
        self.send(self.conn.mav.mission_ack_encode(partner[0], partner[1], result, mission_type))

    # ---------------------------------------------------------------- mission protocol, upload

    def _request(self, t: _Transfer) -> None:
        m = self.request_message(t.next_seq, t.mission_type, t.partner)
        self.requests_sent.append(m.get_type())
        t.last_request_s = time.monotonic()
        self.send(m)

    def _on_mission_count(self, msg, partner) -> None:
        mt = msg.mission_type
        self._transfer = None
        if msg.count == 0:
            self.commit(mt, [])
            self._ack(ACCEPTED, mt, partner)
            return
        self._transfer = _Transfer(mt, msg.count, partner)
        self._request(self._transfer)

    def _on_mission_item_int(self, msg, partner) -> None:
        t = self._transfer
        if t is None or t.mission_type != msg.mission_type:
            self.on_item_without_transfer(msg, partner)
            return
        if msg.seq != t.next_seq:
            self.on_item_out_of_sequence(msg, t)
            return
        try:
            t.items.append(self.store_item(msg, t.mission_type))
        except MissionReject as exc:
            self._transfer = None
            self._ack(exc.result, t.mission_type, partner)
            return
        t.next_seq += 1
        t.last_recv_s = time.monotonic()
        if t.next_seq < t.count:
            self._request(t)
            return
        self._transfer = None
        self.commit(t.mission_type, t.items)
        if t.mission_type == MISSION:
            self.uploads += 1
        self._ack(ACCEPTED, t.mission_type, partner)

    _on_mission_item = _on_mission_item_int

    def _transfer_tick(self, now: float) -> None:
        t = self._transfer
        if t is None:
            return
        if now - t.last_recv_s > self.times.upload_timeout_s:
            self._transfer = None
            self.on_upload_timeout(t)
            return
        if now - t.last_request_s > self.times.re_request_s:
            self._request(t)

    def _on_mission_ack(self, msg, partner) -> None:
        if msg.type == CANCELLED and self._transfer is not None:
            self._transfer = None

    # ---------------------------------------------------------------- mission protocol, download and the rest

    def _on_mission_request_list(self, msg, partner) -> None:
        if self._transfer is not None:
            self._ack(DENIED, msg.mission_type, partner)
            return
        self.send(self.conn.mav.mission_count_encode(partner[0], partner[1], self.item_count(msg.mission_type),
                                                     msg.mission_type))

    def _send_item(self, msg, partner, *, as_int: bool) -> None:
        if not 0 <= msg.seq < self.item_count(msg.mission_type):
            self._ack(INVALID_SEQUENCE, msg.mission_type, partner)
            return
        f = self.item_fields(msg.seq, msg.mission_type)
        args = (partner[0], partner[1], msg.seq, f["frame"], f["command"], int(msg.seq == self.current_seq),
                f.get("autocontinue", 1), f["param1"], f["param2"], f["param3"], f["param4"])
        if as_int:
            self.send(self.conn.mav.mission_item_int_encode(*args, f["x"], f["y"], f["z"], msg.mission_type))
        else:
            self.send(self.conn.mav.mission_item_encode(*args, f["x"] / 1e7, f["y"] / 1e7, f["z"], msg.mission_type))

    def _on_mission_request_int(self, msg, partner) -> None:
        self.on_request_int()
        self._send_item(msg, partner, as_int=True)

    def _on_mission_request(self, msg, partner) -> None:
        self._send_item(msg, partner, as_int=False)

    def _on_mission_clear_all(self, msg, partner) -> None:
        self._transfer = None
        self.commit(msg.mission_type, [])
        self._ack(ACCEPTED, msg.mission_type, partner)

    def _on_mission_set_current(self, msg, partner) -> None:
        # A message, not a command: no acknowledgement, only MISSION_CURRENT.
        self.set_current(msg.seq)

    # ---------------------------------------------------------------- commands and parameters

    def _on_command_long(self, msg, partner) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(msg.command, p, partner)

    def _on_command_int(self, msg, partner) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z]
        self._command(msg.command, p, partner)

    def _command(self, command: int, p: list[float], partner) -> None:
        if command == CMD_REQUEST_MESSAGE and int(p[0]) == MSG_HOME_POSITION:
            result = RESULT_ACCEPTED
        else:
            result = self.handle_command(command, p)
        self.note("command", command=command, params=p, result=result)
        self.send(self.conn.mav.command_ack_encode(command, result, 0, 0, partner[0], partner[1]))
        if command == CMD_REQUEST_MESSAGE and result == RESULT_ACCEPTED:
            lat, lon, alt = self.home
            self.send(self.conn.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                         int(alt * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0))

    def _on_param_request_read(self, msg, partner) -> None:
        name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else msg.param_id.decode()
        names = sorted(self.params)
        if name not in self.params:
            return  # unknown names go unanswered (ArduPilot and PX4 alike)
        self.send(self.conn.mav.param_value_encode(name.encode(), float(self.params[name]), 9, len(names),
                                                   names.index(name)))
