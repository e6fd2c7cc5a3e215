"""ArduPlane and ArduCopter as loopback test vehicles, after the upstream code.

Storage (``libraries/AP_Mission/AP_Mission.cpp``): an item becomes an
``AP_Mission::Mission_Command`` in ``AP_Mission::mavlink_int_to_mission_cmd``
and comes back through ``AP_Mission::mission_cmd_to_mavlink_int``
(:func:`to_command`, :func:`to_mavlink`): the location in int32 1e-7° and an
int32 altitude in centimetres (``packet.z * 100``, truncated) with a
relative/terrain flag; per command only what the 15-byte command keeps
(NAV_WAYPOINT: ArduPlane packs acceptance radius and pass-by, whole metres
≤ 255, into ``p1``; ArduCopter keeps param1 as the delay); commands without a
location come back with frame 0; autocontinue is not stored.  Index 0 is the
home (``AP_Mission::read_cmd_from_storage`` returns ``AP::ahrs().get_home()``).

Protocol (``libraries/GCS_MAVLINK/MissionItemProtocol.cpp``): every item is
requested with the legacy MISSION_REQUEST (``MissionItemProtocol::queued_request_send``);
an item out of sequence is answered MAV_MISSION_INVALID_SEQUENCE
(``MissionItemProtocol::handle_mission_item``); the request is resent after
1 s (``wp_recv_timeout_ms = 1000 + stream slowdown``) and the upload given
up, with MISSION_ACK(OPERATION_CANCELLED), 8 s after the last item
(``upload_timeout_ms``, ``MissionItemProtocol::update``); downloads are
denied during an upload (``handle_mission_request_int``).

Vehicle rules:

* ArduCopter AUTO (``ArduCopter/mode_auto.cpp``, ``ModeAuto::init``): refused
  when armed and landed and the mission does not start with a takeoff
  (``AP_Mission::starts_with_takeoff_cmd`` / ``is_takeoff_next``: from the
  current nav command with MIS_RESTART 0, else from item 1; "Auto: Missing
  Takeoff Cmd"); arming in AUTO is refused (``ModeAuto::allows_arming``:
  AUTO_OPTIONS bit 0 clear); user takeoff (MAV_CMD_NAV_TAKEOFF) only armed,
  landed, in GUIDED (``Mode::do_user_takeoff``).  MISSION_START
  (``ArduCopter/GCS_Mavlink.cpp``, ``GCS_MAVLINK_Copter::handle_MAV_CMD_MISSION_START``):
  param1/param2 (first/last item) other than 0 DENIED, then set_mode(AUTO),
  FAILED if that fails.
* ArduPlane MISSION_START (``ArduPlane/GCS_Mavlink.cpp``,
  ``GCS_MAVLINK_Plane::handle_command_int_packet``): ``plane.set_mode(plane.mode_auto)``
  and ACCEPTED *without checking* whether the mode change worked; here AUTO
  cannot be entered without a position estimate (``position_ok=False``: a
  model of a failing mode change, not read from ``Mode::enter``).  TAKEOFF
  mode climbs and then loiters; MAV_CMD_NAV_TAKEOFF is for quadplanes only.
  ``version < (4, 4)`` answers MAV_CMD_DO_SET_MISSION_CURRENT UNSUPPORTED.
* Both: a vehicle already in AUTO flies to the item made current at once
  (``AP_Mission::set_current_cmd``);
  entering AUTO resumes at the current item with MIS_RESTART 0 and starts from
  item 1 with MIS_RESTART 1 (``AP_Mission::start_or_resume``);
  MAV_CMD_DO_SET_MISSION_CURRENT is acknowledged
  (``GCS_MAVLINK::handle_command_do_set_mission_current``), the legacy
  MISSION_SET_CURRENT message only answered with MISSION_CURRENT.
* NAV_DELAY (``AP_Mission::mavlink_int_to_mission_cmd``): ``nav_delay.seconds = param1`` (float),
  ``hour_utc, min_utc, sec_utc = param2..4`` (uint8), returned as they are stored.  On starting it
  (ArduCopter ``ModeAuto::do_nav_delay``, ArduPlane ``ModeAuto::do_nav_delay`` in
  ``ArduPlane/commands_logic.cpp``): param1 > 0 waits that many seconds, otherwise
  ``AP::rtc().get_time_utc(hour, min, sec, 0)`` ms (``libraries/AP_RTC/AP_RTC.cpp``: until the next
  such UTC time of day, a day later if it has just passed; here the clock is ``time.time()``); it is over when
  ``millis() - start > max`` (``verify_nav_delay``).  ArduPlane's ``Plane::verify_nav_delay`` ends it
  at once while armed ("don't delay while armed").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from .. import mavenums as mav
from .base import (CMD_ARM_DISARM, CMD_DO_SET_MISSION_CURRENT, CMD_DO_SET_MODE, CMD_MISSION_START, CMD_NAV_TAKEOFF,
                   FENCE, MAV_STATE_ACTIVE, MAV_STATE_STANDBY, INVALID_SEQUENCE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MISSION, RESULT_ACCEPTED,
                   RESULT_DENIED, RESULT_FAILED, RESULT_UNSUPPORTED, CANCELLED, MissionReject, ProtocolTimes,
                   SimVehicle)

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 20, 21, 22
NAV_LOITER_TIME, NAV_DELAY, DO_JUMP, DO_CHANGE_SPEED = 19, 93, 177, 178
FENCE_COMMANDS = (5000, 5001, 5002, 5003, 5004)  # return point, polygon vertices, circles
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF,
                          NAV_DELAY})
# AP_Mission::stored_in_location: commands whose position is kept.
LOCATION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RTL, NAV_LAND, NAV_TAKEOFF})
_FRAME_RELATIVE = {0: False, 5: False, 2: False, 3: True, 6: True, 10: True, 11: True}


@dataclass(frozen=True)
class ApCommand:
    """An ``AP_Mission::Mission_Command`` as stored."""

    id: int
    p1: int = 0
    lat: int = 0
    lng: int = 0
    alt_cm: int = 0
    relative_alt: bool = False
    terrain_alt: bool = False
    loiter_ccw: bool = False
    content: tuple[float, ...] = ()  # DO_CHANGE_SPEED: speed_type, target_ms, throttle_pct


def _u16(v: float) -> int:
    """A C float → uint16_t conversion (truncation; NaN and negatives taken as 0 here)."""
    return min(65535, max(0, int(v))) if math.isfinite(v) else 0


def to_command(msg, *, plane: bool) -> ApCommand:
    """``AP_Mission::mavlink_int_to_mission_cmd`` for the commands a uavmission mission uses."""
    cid = msg.command
    x, y = (msg.x, msg.y) if msg.get_type() == "MISSION_ITEM_INT" else (round(msg.x * 1e7), round(msg.y * 1e7))
    p1, content, ccw = 0, (), False
    if cid == NAV_WAYPOINT:
        if plane:  # acceptance radius low byte, pass-by high byte, each MIN(0xFF, uint16)
            p1 = (min(0xFF, _u16(msg.param3)) << 8) | (min(0xFF, _u16(msg.param2)) & 0xFF)
        else:
            p1 = _u16(msg.param1)  # delay at the waypoint, seconds
    elif cid == NAV_LOITER_UNLIM:
        p1, ccw = _u16(abs(msg.param3)), msg.param3 < 0
    elif cid in (NAV_TAKEOFF, NAV_LOITER_TIME):
        p1 = _u16(msg.param1)  # takeoff: minimum pitch (plane); loiter time: seconds
    elif cid == DO_CHANGE_SPEED:
        content = (float(int(msg.param1) & 0xFF), float(msg.param2), float(msg.param3))
    elif cid == DO_JUMP:
        content = (float(_u16(msg.param1)), float(int(msg.param2)))
    elif cid == NAV_DELAY:  # nav_delay: float seconds, uint8 hour/min/sec UTC
        content = (_f32(msg.param1), float(_u8(msg.param2)), float(_u8(msg.param3)), float(_u8(msg.param4)))
    elif cid in (NAV_RTL, NAV_LAND):
        pass
    else:
        raise MissionReject(3, f"command {cid} is not supported")  # MAV_MISSION_UNSUPPORTED
    if cid not in LOCATION_COMMANDS:
        return ApCommand(cid, p1=p1, content=content)
    if msg.frame not in _FRAME_RELATIVE:
        raise MissionReject(2, f"frame {msg.frame}")  # MAV_MISSION_UNSUPPORTED_FRAME
    if not (-900000000 <= x <= 900000000):
        raise MissionReject(10)  # MAV_MISSION_INVALID_PARAM5_X (check_lat)
    if not (-1800000000 <= y <= 1800000000):
        raise MissionReject(11)  # MAV_MISSION_INVALID_PARAM6_Y (check_lng)
    if not math.isfinite(msg.z) or abs(msg.z) >= 83000.0:
        raise MissionReject(12)  # MAV_MISSION_INVALID_PARAM7 (LOCATION_ALT_MAX_M)
    alt_cm = int(_f32(_f32(msg.z) * _f32(100.0)))  # float packet.z * 100.0f into an int32: truncated
    return ApCommand(cid, p1=p1, lat=x, lng=y, alt_cm=alt_cm, relative_alt=_FRAME_RELATIVE[msg.frame],
                     terrain_alt=msg.frame in (10, 11), loiter_ccw=ccw, content=content)


def _u8(v: float) -> int:
    """A C float → uint8_t conversion (truncation; NaN and out of range taken as 0 here)."""
    return int(v) & 0xFF if math.isfinite(v) and -1 < v < 256 else 0


def get_time_utc_ms(hour: int, minute: int, sec: int, ms: int, now_s: float) -> int:
    """``AP_RTC::get_time_utc``: ms from ``now_s`` (UTC seconds) to the next time of day
    ``hour:minute:sec.ms``; the first field other than -1 is the largest one matched (hour 255 etc.
    are taken as given, as the uint8 params arrive)."""
    day_ms = int(now_s * 1000) % 86_400_000
    ch, rem = divmod(day_ms, 3_600_000)
    cm, rem = divmod(rem, 60_000)
    cs, cms = divmod(rem, 1000)
    largest = 4 if hour != -1 else 3 if minute != -1 else 2 if sec != -1 else 1 if ms != -1 else 0
    if largest == 0:
        return 0
    total = ms - cms
    if largest == 1 and total < 0:
        return total + 1000
    if largest >= 2:
        total += (sec - cs) * 1000
    if largest == 2 and total < 0:
        return total + 60_000
    if largest >= 3:
        total += (minute - cm) * 60_000
    if largest == 3 and total < 0:
        return total + 3_600_000
    if largest >= 4:
        total += (hour - ch) * 3_600_000
    if largest == 4 and total < 0:
        return total + 86_400_000
    return total


def _f32(v: float) -> float:
    import numpy as np

    return float(np.float32(v))


def to_mavlink(cmd: ApCommand, *, plane: bool) -> dict:
    """``AP_Mission::mission_cmd_to_mavlink_int``: the MISSION_ITEM_INT fields."""
    f = dict(frame=0, command=cmd.id, param1=0.0, param2=0.0, param3=0.0, param4=0.0, x=0, y=0, z=0.0,
             autocontinue=1)  # packet.frame = MAV_FRAME_GLOBAL unless the command has a location
    if cmd.id == NAV_WAYPOINT:
        if plane:
            f.update(param2=float(cmd.p1 & 0xFF), param3=float(cmd.p1 >> 8))
        else:
            f.update(param1=float(cmd.p1))
    elif cmd.id == NAV_LOITER_UNLIM:
        f.update(param3=-float(cmd.p1) if cmd.loiter_ccw else float(cmd.p1))
    elif cmd.id in (NAV_TAKEOFF, NAV_LOITER_TIME):
        f.update(param1=float(cmd.p1))
    elif cmd.id in (DO_CHANGE_SPEED, DO_JUMP, NAV_DELAY):
        f.update({f"param{k + 1}": v for k, v in enumerate(cmd.content)})
    if cmd.id in LOCATION_COMMANDS:
        frame = 10 if cmd.terrain_alt else (3 if cmd.relative_alt else 0)
        f.update(x=cmd.lat, y=cmd.lng, z=_f32(cmd.alt_cm * _f32(0.01)), frame=frame)
    return f


class _ArduPilot(SimVehicle):
    """What ArduPlane and ArduCopter share."""

    autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    times = ProtocolTimes(re_request_s=1.0, upload_timeout_s=8.0)
    plane = False
    MODES: dict[str, int] = {}
    hold_after_takeoff = "GUIDED"

    def __init__(self, *args, position_ok: bool = True, version: tuple[int, int] = (4, 5), **kw):
        super().__init__(*args, **kw)
        self.position_ok = position_ok
        self.version = version  # MAV_CMD_DO_SET_MISSION_CURRENT is handled from 4.4 on
        self.nav_index: int | None = None  # AP_Mission::_nav_cmd.index (None: AP_MISSION_CMD_INDEX_NONE)
        self.current_seq = 1 if self.missions[MISSION] else 0

    def system_status(self) -> int:
        """ArduPilot's ``vehicle_system_status``: ArduCopter (``ArduCopter/GCS_Mavlink.cpp``,
        ``GCS_MAVLINK_Copter::vehicle_system_status``) says MAV_STATE_STANDBY while
        ``ap.land_complete``, ArduPlane (``ArduPlane/GCS_Mavlink.cpp``) MAV_STATE_ACTIVE only while
        ``plane.is_flying()``: on the ground, armed or not, STANDBY."""
        return MAV_STATE_STANDBY if self.landed else MAV_STATE_ACTIVE

    def heartbeat_modes(self) -> tuple[int, int]:
        return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.MODES[self.mode]

    def is_auto(self) -> bool:
        return self.mode == "AUTO"

    def request_message(self, seq, mission_type, partner):
        return self.conn.mav.mission_request_encode(partner[0], partner[1], seq, mission_type)

    def store_item(self, msg, mission_type):
        if mission_type == FENCE:
            if msg.command not in FENCE_COMMANDS:
                raise MissionReject(3)
            # AC_PolyFence_loader keeps the vertex count (uint8) or radius and the 1e-7° position.
            return ApCommand(msg.command, p1=_u16(msg.param1), lat=msg.x, lng=msg.y)
        if msg.seq == 0:
            return ApCommand(NAV_WAYPOINT)  # item 0 is the home: read_cmd_from_storage returns get_home()
        return to_command(msg, plane=self.plane)

    def item_fields(self, seq, mission_type):
        if mission_type == FENCE:
            c = self.missions[FENCE][seq]
            return dict(frame=0, command=c.id, param1=float(c.p1), param2=0.0, param3=0.0, param4=0.0, x=c.lat,
                        y=c.lng, z=0.0)
        if seq == 0:
            lat, lon, alt = self.home
            return to_mavlink(ApCommand(NAV_WAYPOINT, lat=round(lat * 1e7), lng=round(lon * 1e7),
                                        alt_cm=int(alt * 100)), plane=self.plane)
        return to_mavlink(self.missions[MISSION][seq], plane=self.plane)

    def on_item_out_of_sequence(self, msg, t) -> None:
        self._ack(INVALID_SEQUENCE, t.mission_type, t.partner)

    def on_upload_timeout(self, t) -> None:
        self._ack(CANCELLED, t.mission_type, t.partner)

    def commit(self, mission_type, items) -> None:
        super().commit(mission_type, items)
        if mission_type == MISSION:
            self.nav_index = None

    # ------------------------------------------------------------ mission execution

    def next_nav(self, index: int) -> int | None:
        """``AP_Mission::get_next_nav_cmd``: the first nav command at or after ``index``."""
        items = self.missions[MISSION]
        for i in range(max(1, index), len(items)):
            if items[i].id in NAV_COMMANDS:
                return i
        return None

    def starts_with_takeoff(self) -> bool:
        """``AP_Mission::starts_with_takeoff_cmd`` (``is_takeoff_next``)."""
        index = 1 if self.params.get("MIS_RESTART", 0) or self.nav_index is None else self.nav_index
        items = self.missions[MISSION]
        for _ in range(16):
            i = self.next_nav(index)
            if i is None:
                return False
            if items[i].id == NAV_TAKEOFF:
                return True
            if items[i].id != NAV_DELAY:
                return False
            index = i + 1
        return False

    def set_current(self, seq: int) -> bool:
        """``AP_Mission::set_current_cmd``: refuses index 0 and items past the end."""
        if not 0 < seq < len(self.missions[MISSION]):
            return False
        self.nav_index = self.next_nav(seq)
        self.change_current(seq)
        return True

    def enter_auto(self) -> bool:
        raise NotImplementedError

    def nav_delay_ms(self, fields: dict) -> int:
        """``ModeAuto::do_nav_delay``: relative seconds, or until the UTC time of day."""
        if fields["param1"] > 0:
            return int(fields["param1"] * 1000)
        return get_time_utc_ms(int(fields["param2"]), int(fields["param3"]), int(fields["param4"]), 0, time.time())

    def resume_or_start(self) -> None:
        """``AP_Mission::start_or_resume`` on entering AUTO: ``start()`` (item 1) with MIS_RESTART 1
        or no command loaded yet, else ``resume()`` at the current item."""
        if self.params.get("MIS_RESTART", 0) or self.nav_index is None:
            self.current_seq = 1
            self.nav_index = self.next_nav(1)
            self.note("current", seq=1)

    def set_mode(self, name: str) -> bool:
        if name not in self.MODES:
            return False
        entering_auto = name == "AUTO" and self.mode != "AUTO"  # set_mode to the same mode changes nothing
        if entering_auto:
            if not self.enter_auto():
                return False
            self.resume_or_start()
        self.set_mode_name(name)
        it = self.missions[MISSION]
        if (entering_auto and self.armed and self.landed and 0 < self.current_seq < len(it)
                and it[self.current_seq].id == NAV_TAKEOFF):
            self.begin_takeoff()
        return True

    def takeoff_complete(self) -> None:
        super().takeoff_complete()
        it = self.missions[MISSION]
        if self.is_auto() and 0 < self.current_seq < len(it) and it[self.current_seq].id == NAV_TAKEOFF:
            self.change_current(self.current_seq + 1)  # the takeoff is done: on to the next item

    # ------------------------------------------------------------ commands

    def handle_command(self, command: int, p: list[float]) -> int:
        if command == CMD_DO_SET_MODE:
            if not int(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return RESULT_DENIED
            names = [n for n, v in self.MODES.items() if v == int(p[1])]
            return RESULT_ACCEPTED if names and self.set_mode(names[0]) else RESULT_FAILED
        if command == CMD_ARM_DISARM:
            if p[0] == 1.0:
                if not self.allows_arming():
                    self.statustext("Arm: Mode not armable")
                    return RESULT_FAILED
                self.set_armed(True)
            elif self.landed:
                self.set_armed(False)
            else:
                return RESULT_FAILED
            return RESULT_ACCEPTED
        if command == CMD_DO_SET_MISSION_CURRENT:
            if self.version < (4, 4):
                return RESULT_UNSUPPORTED
            return RESULT_ACCEPTED if self.set_current(int(p[0])) else RESULT_FAILED
        if command == CMD_MISSION_START:
            return self.mission_start(p)
        if command == CMD_NAV_TAKEOFF:
            return self.user_takeoff(p)
        return RESULT_UNSUPPORTED

    def allows_arming(self) -> bool:
        return True

    def mission_start(self, p: list[float]) -> int:
        raise NotImplementedError

    def user_takeoff(self, p: list[float]) -> int:
        return RESULT_UNSUPPORTED


class ArduCopter(_ArduPilot):
    """ArduCopter (HEARTBEAT: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_QUADROTOR)."""

    kind = "ardupilot-copter"
    mav_type = mav.MAV_TYPE_QUADROTOR
    # ArduCopter/mode.h, enum class Mode::Number
    MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
             "BRAKE": 17}
    default_params = {"WPNAV_SPEED": 1000.0, "WPNAV_RADIUS": 200.0, "MIS_RESTART": 0.0, "AUTO_OPTIONS": 0.0,
                      "RTL_ALT": 1500.0}

    def initial_mode(self) -> str:
        return "STABILIZE"

    def enter_auto(self) -> bool:
        """``ModeAuto::init``."""
        if len(self.missions[MISSION]) <= 1:
            return False
        if self.armed and self.landed and not self.starts_with_takeoff():
            self.statustext("Auto: Missing Takeoff Cmd")
            return False
        return True

    def allows_arming(self) -> bool:
        """``ModeAuto::allows_arming``: AUTO only with AUTO_OPTIONS bit 0 (Allow_Arming)."""
        return self.mode != "AUTO" or bool(int(self.params.get("AUTO_OPTIONS", 0)) & 1)

    def mission_start(self, p: list[float]) -> int:
        """``GCS_MAVLINK_Copter::handle_MAV_CMD_MISSION_START``: first/last item not supported
        (DENIED), then set_mode(AUTO), FAILED if that fails."""
        if p[0] != 0.0 or p[1] != 0.0:
            return RESULT_DENIED
        return RESULT_ACCEPTED if self.set_mode("AUTO") else RESULT_FAILED

    def user_takeoff(self, p: list[float]) -> int:
        """``Mode::do_user_takeoff``: armed, landed, in a mode with user takeoff (GUIDED)."""
        if not (self.armed and self.landed and self.mode == "GUIDED"):
            return RESULT_FAILED
        self.begin_takeoff()
        return RESULT_ACCEPTED


class ArduPlane(_ArduPilot):
    """ArduPlane (HEARTBEAT: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_FIXED_WING)."""

    kind = "ardupilot-plane"
    mav_type = mav.MAV_TYPE_FIXED_WING
    plane = True
    # ArduPlane/mode.h, enum Mode::Number
    MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "FBWB": 6, "CRUISE": 7, "AUTO": 10, "RTL": 11,
             "LOITER": 12, "TAKEOFF": 13, "GUIDED": 15}
    default_params = {"AIRSPEED_MIN": 9.0, "AIRSPEED_MAX": 22.0, "ARSPD_TYPE": 1.0, "ARSPD_USE": 1.0,
                      "WP_RADIUS": 90.0, "MIS_RESTART": 0.0, "TKOFF_ALT": 50.0, "RTL_ALTITUDE": 100.0}

    def initial_mode(self) -> str:
        return "MANUAL"

    def enter_auto(self) -> bool:
        if not self.position_ok:
            self.statustext("Mode change to AUTO failed: requires position")
            return False
        return True

    def set_mode(self, name: str) -> bool:
        ok = super().set_mode(name)
        if ok and name == "TAKEOFF" and self.armed and self.landed:
            self.begin_takeoff()  # ModeTakeoff: climb to TKOFF_ALT, then loiter there
        return ok

    def nav_delay_over(self, now_ms: int, start_ms: int, max_ms: int) -> bool:
        """``Plane::verify_nav_delay``: over at once while armed ("we need a nav controller running")."""
        return self.armed or super().nav_delay_over(now_ms, start_ms, max_ms)

    def mission_start(self, p: list[float]) -> int:
        """``GCS_MAVLINK_Plane::handle_command_int_packet``, MAV_CMD_MISSION_START:
        ``plane.set_mode(plane.mode_auto, ...)`` and ACCEPTED, the result of the mode change unchecked."""
        self.set_mode("AUTO")
        return RESULT_ACCEPTED
