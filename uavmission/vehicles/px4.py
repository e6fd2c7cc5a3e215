"""PX4 as a loopback test vehicle, after the upstream code.

Storage (``src/modules/mavlink/mavlink_mission.cpp``): an item becomes a
``mission_item_s`` in ``MavlinkMissionManager::parse_mavlink_mission_item``
and comes back through ``MavlinkMissionManager::format_mavlink_mission_item``
(:func:`to_mission_item`, :func:`to_mavlink`): position items keep lat/lon
as doubles, the altitude as a float and whether it is relative; NAV_WAYPOINT
keeps time_inside (param1), acceptance_radius (param2) and the yaw (param4,
in radians wrapped to 0..2π) — param3 is dropped —, NAV_TAKEOFF only the yaw
(param1 dropped), NAV_LOITER_UNLIM the radius and yaw; items in
MAV_FRAME_MISSION (DO_CHANGE_SPEED, RTL) keep all seven params.  On a
download in int mode the frame is GLOBAL_INT (5) or GLOBAL_RELATIVE_ALT_INT
(6), whatever was uploaded (0 or 3).

Protocol: the manager starts in float mode and requests with MISSION_REQUEST
(``send_mission_request``: ``_int_mode`` false); a MISSION_ITEM_INT switches
it to int mode (``handle_mission_item_int``), a MISSION_ITEM back
(``handle_mission_item``), as does a MISSION_REQUEST_INT / MISSION_REQUEST on a
download.  An item out of sequence is ignored; a duplicate of the last item
after the upload is answered ACCEPTED again (``handle_mission_item_both``).
The request is resent every 250 ms (``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT``)
and the transfer dropped silently after 5 s (``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT``,
``MavlinkMissionManager::send``).

Vehicle rules (``src/modules/commander/Commander.cpp``, ``handle_command``;
``src/modules/navigator/navigator_main.cpp``): MAV_CMD_MISSION_START with a
valid param1 (first item, -1..count-1) switches to AUTO.MISSION and arms, and
the navigator makes param1 current; MAV_CMD_DO_SET_MISSION_CURRENT and the
legacy MISSION_SET_CURRENT set the current item, which a vehicle in
AUTO.MISSION flies to at once (``Mission::set_current_mission_index``);
MAV_CMD_NAV_TAKEOFF switches an armed vehicle to AUTO.TAKEOFF, which ends in
AUTO.LOITER (Hold).  custom_mode is ``main_mode << 16 | sub_mode << 24``
(``src/modules/commander/px4_custom_mode.h``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .. import mavenums as mav
from .base import (ACCEPTED, CMD_ARM_DISARM, CMD_DO_SET_MISSION_CURRENT, CMD_DO_SET_MODE, CMD_MISSION_START,
                   CMD_NAV_TAKEOFF, ERROR, FENCE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MISSION, RESULT_ACCEPTED,
                   RESULT_DENIED, RESULT_FAILED, RESULT_TEMPORARILY_REJECTED, RESULT_UNSUPPORTED, MissionReject,
                   ProtocolTimes, SimVehicle)

# px4_custom_mode.h
MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_RTL, NAV_LAND, NAV_TAKEOFF = 16, 17, 20, 21, 22
# parse_mavlink_mission_item: the MAV_FRAME_MISSION commands it accepts (those a mission here uses, and a few).
MISSION_FRAME_COMMANDS = frozenset({177, 178, 179, 189, 93, 20, 112, 114, 206, 214})
POSITION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, 19, NAV_LAND, NAV_TAKEOFF, 31, 84, 85})
FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004})


def _f32(v: float) -> float:
    import numpy as np

    return float(np.float32(v))


def _wrap_2pi(a: float) -> float:
    return a if math.isnan(a) else a % (2 * math.pi)


@dataclass(frozen=True)
class Px4Item:
    """A ``mission_item_s`` as stored (only the fields a mission here uses)."""

    nav_cmd: int
    frame: int
    lat: float = 0.0
    lon: float = 0.0
    altitude: float = 0.0
    altitude_is_relative: bool = False
    time_inside: float = 0.0
    acceptance_radius: float = 0.0
    loiter_radius: float = 0.0
    yaw: float = 0.0
    params: tuple[float, ...] = ()  # MAV_FRAME_MISSION: params[0..6]
    vertex_count: int = 0
    circle_radius: float = 0.0
    autocontinue: int = 1


def to_mission_item(msg, *, int_mode: bool) -> Px4Item:
    """``MavlinkMissionManager::parse_mavlink_mission_item``."""
    frame, cmd = msg.frame, msg.command
    global_frames = (0, 3) + ((5, 6) if int_mode else ())
    if frame in global_frames:
        lat, lon = (msg.x * 1e-7, msg.y * 1e-7) if int_mode else (float(msg.x), float(msg.y))
        common = dict(nav_cmd=cmd, frame=frame, lat=lat, lon=lon, altitude=_f32(msg.z),
                      altitude_is_relative=frame in (3, 6), autocontinue=msg.autocontinue)
        yaw = _f32(_wrap_2pi(math.radians(msg.param4)))
        if cmd == NAV_WAYPOINT:
            return Px4Item(**common, time_inside=_f32(msg.param1), acceptance_radius=_f32(msg.param2), yaw=yaw)
        if cmd == NAV_LOITER_UNLIM:
            return Px4Item(**common, loiter_radius=_f32(msg.param3), yaw=yaw)
        if cmd in (NAV_TAKEOFF, NAV_LAND):
            return Px4Item(**common, yaw=yaw)
        if cmd in (5001, 5002):
            return Px4Item(**common, vertex_count=int(msg.param1 + 0.5))
        if cmd in (5003, 5004):
            return Px4Item(**common, circle_radius=_f32(msg.param1))
        if cmd == 5000:
            return Px4Item(**common)
        raise MissionReject(3, f"command {cmd}")  # MAV_MISSION_UNSUPPORTED
    if frame == 2:
        if cmd not in MISSION_FRAME_COMMANDS:
            raise MissionReject(3, f"command {cmd}")
        x, y = (float(msg.x), float(msg.y))
        params = tuple(_f32(v) for v in (msg.param1, msg.param2, msg.param3, msg.param4)) + (x, y, _f32(msg.z))
        return Px4Item(nav_cmd=cmd, frame=2, params=params, autocontinue=msg.autocontinue)
    raise MissionReject(2, f"frame {frame}")  # MAV_MISSION_UNSUPPORTED_FRAME


def to_mavlink(it: Px4Item, *, int_mode: bool) -> dict:
    """``MavlinkMissionManager::format_mavlink_mission_item``."""
    f = dict(frame=it.frame, command=it.nav_cmd, autocontinue=it.autocontinue, param1=0.0, param2=0.0, param3=0.0,
             param4=0.0, x=0, y=0, z=0.0)
    if it.frame == 2:
        p = it.params
        f.update(param1=p[0], param2=p[1], param3=p[2], param4=p[3], x=int(round(p[4])), y=int(round(p[5])),
                 z=p[6])
        return f
    f.update(x=int(round(it.lat * 1e7)), y=int(round(it.lon * 1e7)), z=it.altitude)
    if it.altitude_is_relative:
        f["frame"] = 6 if int_mode else 3
    else:
        f["frame"] = 5 if int_mode else 0
    deg = _f32(math.degrees(it.yaw))
    if it.nav_cmd == NAV_WAYPOINT:
        f.update(param1=it.time_inside, param2=it.acceptance_radius, param4=deg)
    elif it.nav_cmd == NAV_LOITER_UNLIM:
        f.update(param3=it.loiter_radius, param4=deg)
    elif it.nav_cmd in (NAV_TAKEOFF, NAV_LAND):
        f.update(param4=deg)
    elif it.nav_cmd in (5001, 5002):
        f.update(param1=float(it.vertex_count))
    elif it.nav_cmd in (5003, 5004):
        f.update(param1=it.circle_radius)
    return f


def custom_mode(main: str, sub: str | None = None) -> int:
    return (MAIN[main] << 16) | ((AUTO_SUB[sub] << 24) if sub else 0)


class PX4(SimVehicle):
    """PX4 (HEARTBEAT: MAV_AUTOPILOT_PX4; MAV_TYPE_FIXED_WING or, with ``fixed_wing=False``, QUADROTOR)."""

    kind = "px4"
    autopilot = mav.MAV_AUTOPILOT_PX4
    mav_type = mav.MAV_TYPE_FIXED_WING
    times = ProtocolTimes(re_request_s=0.25, upload_timeout_s=5.0)
    default_params = {"FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_MAX": 20.0, "FW_AIRSPD_TRIM": 15.0, "NAV_ACC_RAD": 10.0,
                      "MPC_XY_VEL_MAX": 12.0, "MIS_TAKEOFF_ALT": 2.5, "RTL_RETURN_ALT": 60.0}

    def __init__(self, *args, fixed_wing: bool = True, **kw):
        super().__init__(*args, **kw)
        if not fixed_wing:
            self.mav_type = mav.MAV_TYPE_QUADROTOR
        self.int_mode = False  # MavlinkMissionManager::_int_mode
        self._last_transfer_seq = 0

    def initial_mode(self) -> str:
        return "POSCTL"

    def heartbeat_modes(self) -> tuple[int, int]:
        main, _, sub = self.mode.partition(".")
        return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode(main, sub or None)

    def is_auto(self) -> bool:
        return self.mode == "AUTO.MISSION"

    def request_message(self, seq, mission_type, partner):
        if self.int_mode:
            return self.conn.mav.mission_request_int_encode(partner[0], partner[1], seq, mission_type)
        return self.conn.mav.mission_request_encode(partner[0], partner[1], seq, mission_type)

    def store_item(self, msg, mission_type):
        self.int_mode = msg.get_type() == "MISSION_ITEM_INT"  # handle_mission_item(_int)
        it = to_mission_item(msg, int_mode=self.int_mode)
        if mission_type == MISSION and it.nav_cmd in FENCE_COMMANDS:
            raise MissionReject(ERROR, "a fence item in a mission")
        if mission_type == FENCE and it.nav_cmd in (5001, 5002) and it.vertex_count < 3:
            raise MissionReject(ERROR, "Fence: too few vertices")
        return it

    def item_fields(self, seq, mission_type):
        return to_mavlink(self.missions[mission_type][seq], int_mode=self.int_mode)

    def on_request_int(self) -> None:
        self.int_mode = True

    def _on_mission_request(self, msg, partner) -> None:
        self.int_mode = False
        super()._on_mission_request(msg, partner)

    def commit(self, mission_type, items) -> None:
        super().commit(mission_type, items)
        self._last_transfer_seq = len(items)  # _transfer_seq after the last item
        if mission_type == MISSION:
            self.current_seq = 0

    def on_item_without_transfer(self, msg, partner) -> None:
        if self._last_transfer_seq == msg.seq + 1:
            self._ack(ACCEPTED, msg.mission_type, partner)  # a duplicate of the last item: its ACK was lost
        else:
            self._ack(ERROR, msg.mission_type, partner)

    # ------------------------------------------------------------ vehicle

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.missions[MISSION]):
            return False
        self.change_current(seq)
        return True

    def handle_command(self, command: int, p: list[float]) -> int:
        n = len(self.missions[MISSION])
        if command == CMD_MISSION_START:
            if not n or not (math.isfinite(p[0]) and -1 <= p[0] < n):
                self.statustext("Mission start denied! No valid mission")
                return RESULT_DENIED
            if p[0] >= 0:
                self.current_seq = int(p[0])
                self.note("current", seq=self.current_seq)
            self.set_armed(True)
            if self.landed:
                self.begin_takeoff()  # PX4 climbs to the first item by itself
            self.set_mode_name("AUTO.MISSION")
            return RESULT_ACCEPTED
        if command == CMD_DO_SET_MISSION_CURRENT:
            return RESULT_ACCEPTED if self.set_current(int(p[0])) else RESULT_FAILED
        if command == CMD_ARM_DISARM:
            if p[0] != 1.0 and not self.landed:
                return RESULT_TEMPORARILY_REJECTED
            self.set_armed(p[0] == 1.0)
            return RESULT_ACCEPTED
        if command == CMD_DO_SET_MODE:
            return self._set_mode(p)
        if command == CMD_NAV_TAKEOFF:
            if not self.armed:
                return RESULT_TEMPORARILY_REJECTED
            self.set_mode_name("AUTO.TAKEOFF")
            self.begin_takeoff()
            return RESULT_ACCEPTED
        return RESULT_UNSUPPORTED

    def _set_mode(self, p: list[float]) -> int:
        mains = [k for k, v in MAIN.items() if v == int(p[1])]
        subs = [k for k, v in AUTO_SUB.items() if v == int(p[2])]
        if not mains or (mains[0] == "AUTO" and not subs):
            return RESULT_DENIED
        name = mains[0] + ("." + subs[0] if mains[0] == "AUTO" else "")
        if name == "AUTO.MISSION" and not self.missions[MISSION]:
            return RESULT_DENIED
        self.set_mode_name(name)
        if name == "AUTO.MISSION" and self.armed and self.landed:
            self.begin_takeoff()
        return RESULT_ACCEPTED

    def takeoff_complete(self) -> None:
        super().takeoff_complete()
        if self.mode == "AUTO.TAKEOFF":
            self.set_mode_name("AUTO.LOITER")  # takeoff done: Hold
        elif self.is_auto():
            self.note("leave", seq=self.current_seq)
