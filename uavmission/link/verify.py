"""Upload verification under each firmware's storage rules.

An autopilot does not store a mission item as it was sent: it converts it
into its own storage format and converts it back on download.  Comparing
every field exactly (``items.first_difference``) would fail on every real
vehicle; comparing nothing would miss a real change.  :func:`stored_difference`
compares what matters to the flight — the command, the position on the
1e-7° grid, the altitude datum and the altitude at the firmware's
resolution, and the params that firmware stores, each as that firmware
stores it — and names the first real difference: which item, which field,
sent and got.

The rules, read from the upstream sources (``FIRMWARE_RULES``):

* **ArduPilot** (``libraries/AP_Mission/AP_Mission.cpp``,
  ``AP_Mission::mavlink_int_to_mission_cmd`` on upload and
  ``AP_Mission::mission_cmd_to_mavlink_int`` on download):
  item 0 is always the vehicle's home (``AP_Mission::read_cmd_from_storage``
  returns ``AP::ahrs().get_home()`` for index 0), so it is not compared;
  the altitude is kept in an int32 of centimetres (``packet.z * 100``,
  truncated) and returned as ``alt * 0.01f``: compared to 1 cm; commands
  without a location come back with frame 0 (``packet.frame`` is only set
  for commands ``stored_in_location``), so their frame is not compared;
  autocontinue is not stored (always 1).  Per command: NAV_WAYPOINT on
  ArduPlane keeps only param2 (acceptance radius) and param3 (pass-by) as
  whole metres, at most 255, packed into ``p1``; on ArduCopter only param1
  (the delay, whole seconds, a uint16); NAV_LOITER_UNLIM keeps |param3| as
  a uint16 with its sign; NAV_TAKEOFF keeps param1 as a uint16;
  DO_CHANGE_SPEED keeps param1 (uint8 speed type), param2 and param3
  (floats); NAV_RETURN_TO_LAUNCH keeps nothing.
* **PX4** (``src/modules/mavlink/mavlink_mission.cpp``,
  ``MavlinkMissionManager::parse_mavlink_mission_item`` and
  ``format_mavlink_mission_item``): a position item comes back, on a
  MISSION_REQUEST_INT download, in frame 6 (GLOBAL_RELATIVE_ALT_INT) for 3
  and 5 (GLOBAL_INT) for 0 — the same datum; the altitude is a float32,
  exact; NAV_WAYPOINT keeps param1, param2 and param4 (yaw, stored in
  radians wrapped to 0..2π: compared modulo 360° to 1e-3°), not param3;
  NAV_TAKEOFF keeps only param4; NAV_LOITER_UNLIM param3 and param4;
  items in frame 2 (MAV_FRAME_MISSION: DO_CHANGE_SPEED, RTL) keep every
  param as a float.
* **Exact** (MAVSDK's MissionRawServer, the generic autopilot): every field
  as sent (``first_difference``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from ..mavenums import (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4, MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT,
                        MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_MISSION,
                        MAV_TYPE_FIXED_WING)
from ..missions.items import (DO_CHANGE_SPEED, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT,
                              MissionItem, as_float32, first_difference)

MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
MAV_FRAME_GLOBAL_TERRAIN_ALT_INT = 11
# VTOL and fixed-wing types run ArduPlane (MAV_TYPE 1, 19..25).
_PLANE_TYPES = frozenset({MAV_TYPE_FIXED_WING, 19, 20, 21, 22, 23, 24, 25})

# The altitude datum of a position frame (the int and float frames are the same datum).
_DATUM = {MAV_FRAME_GLOBAL: "AMSL", MAV_FRAME_GLOBAL_INT: "AMSL", MAV_FRAME_GLOBAL_RELATIVE_ALT: "above home",
          MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "above home", MAV_FRAME_GLOBAL_TERRAIN_ALT: "above terrain",
          MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: "above terrain"}


def _trunc_u16(v: float) -> float:
    """A float stored in a C uint16 (truncated toward zero; NaN and negatives as 0)."""
    return float(min(65535, max(0, int(v)))) if math.isfinite(v) else 0.0


def _trunc_u8_clip255(v: float) -> float:
    """``uint16_t x = param; x = MIN(0xFF, x)`` (ArduPlane's acceptance radius and pass-by)."""
    return min(255.0, _trunc_u16(v))


def _u8(v: float) -> float:
    return float(int(v) & 0xFF) if math.isfinite(v) else 0.0


def _signed_u16(v: float) -> float:
    """NAV_LOITER_UNLIM param3: |v| in a uint16, the sign in a flag."""
    return math.copysign(_trunc_u16(abs(v)), v) if math.isfinite(v) else 0.0


def _f32(v: float) -> float:
    return v if math.isnan(v) else as_float32(v)


# A stored param: (index 1..4, how the firmware converts the sent value, tolerance)
Param = tuple[int, Callable[[float], float], float]


@dataclass(frozen=True)
class StorageRules:
    """What one firmware keeps of a mission item (see the module docstring)."""

    name: str
    params: dict[int, tuple[Param, ...]]  # command → stored params; unknown commands: all four as floats
    alt_resolution_m: float  # 0: exact (float32)
    home_at_seq0: bool  # item 0 is the vehicle's home, not compared
    keeps_autocontinue: bool
    yaw_param4: frozenset[int] = frozenset()  # commands whose param4 is a yaw (compared modulo 360°)

    def stored_params(self, command: int, frame: int) -> tuple[Param, ...]:
        if self.name == "px4" and frame == MAV_FRAME_MISSION:
            return tuple((k, _f32, 0.0) for k in (1, 2, 3, 4))  # the generic mapping of frame 2
        return self.params.get(command, tuple((k, _f32, 0.0) for k in (1, 2, 3, 4)))


_AP_COMMON: dict[int, tuple[Param, ...]] = {
    NAV_LOITER_UNLIM: ((3, _signed_u16, 0.0),),
    NAV_TAKEOFF: ((1, _trunc_u16, 0.0),),
    DO_CHANGE_SPEED: ((1, _u8, 0.0), (2, _f32, 0.0), (3, _f32, 0.0)),
    NAV_RETURN_TO_LAUNCH: (),
}

FIRMWARE_RULES: dict[str, StorageRules] = {
    "ardupilot-plane": StorageRules(
        "ardupilot-plane", {**_AP_COMMON, NAV_WAYPOINT: ((2, _trunc_u8_clip255, 0.0), (3, _trunc_u8_clip255, 0.0))},
        alt_resolution_m=0.01, home_at_seq0=True, keeps_autocontinue=False),
    "ardupilot-copter": StorageRules(
        "ardupilot-copter", {**_AP_COMMON, NAV_WAYPOINT: ((1, _trunc_u16, 0.0),)},
        alt_resolution_m=0.01, home_at_seq0=True, keeps_autocontinue=False),
    "px4": StorageRules(
        "px4", {NAV_WAYPOINT: ((1, _f32, 0.0), (2, _f32, 0.0), (4, _f32, 1e-3)),
                NAV_TAKEOFF: ((4, _f32, 1e-3),),
                NAV_LOITER_UNLIM: ((3, _f32, 0.0), (4, _f32, 1e-3))},
        alt_resolution_m=0.0, home_at_seq0=False, keeps_autocontinue=True,
        yaw_param4=frozenset({NAV_WAYPOINT, NAV_TAKEOFF, NAV_LOITER_UNLIM})),
}


def firmware_of(autopilot: int, mav_type: int) -> str:
    """The storage rules a vehicle's HEARTBEAT calls for: ``ardupilot-plane``,
    ``ardupilot-copter``, ``px4`` or ``exact`` (any other autopilot)."""
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot-plane" if mav_type in _PLANE_TYPES else "ardupilot-copter"
    if autopilot == MAV_AUTOPILOT_PX4:
        return "px4"
    return "exact"


def _fmt(v: float) -> str:
    return "NaN" if math.isnan(v) else f"{v:.9g}"


def _same(a: float, b: float, tol: float, *, yaw: bool = False) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    d = a - b
    if yaw:
        d = (d + 180.0) % 360.0 - 180.0
    return abs(d) <= tol + 1e-6 * max(1.0, abs(a))


def _item_difference(rules: StorageRules, seq: int, s: MissionItem, g: MissionItem) -> str | None:
    where = f"item {seq} ({s.command_name})"
    if s.command != g.command:
        return f"{where}: command sent {s.command} ({s.command_name}), got {g.command} ({g.command_name})"
    positioned = s.frame != MAV_FRAME_MISSION
    if positioned:
        ds, dg = _DATUM.get(s.frame, f"frame {s.frame}"), _DATUM.get(g.frame, f"frame {g.frame}")
        if ds != dg:
            return f"{where}: altitude frame sent {s.frame} ({ds}), got {g.frame} ({dg})"
        for name, a, b in (("latitude (1e-7 deg)", s.x, g.x), ("longitude (1e-7 deg)", s.y, g.y)):
            if a != b:
                return f"{where}: {name} sent {a}, got {b} ({(b - a) * 1e-7:+.7f} deg)"
        a, b = _f32(s.alt_m), _f32(g.alt_m)
        if not _same(a, b, rules.alt_resolution_m):
            res = f" (the firmware keeps {rules.alt_resolution_m * 100:g} cm)" if rules.alt_resolution_m else ""
            return f"{where}: altitude sent {_fmt(a)} m, got {_fmt(b)} m{res}"
    elif rules.name == "px4" and g.frame != MAV_FRAME_MISSION:
        return f"{where}: frame sent {s.frame}, got {g.frame}"
    for k, conv, tol in rules.stored_params(s.command, s.frame):
        sent, got = s.params[k - 1], g.params[k - 1]
        want = conv(_f32(sent))
        yaw = k == 4 and s.command in rules.yaw_param4
        if not _same(want, _f32(got), tol, yaw=yaw):
            kept = "" if want == _f32(sent) or math.isnan(want) else f", stored as {_fmt(want)}"
            return f"{where}: param{k} sent {_fmt(_f32(sent))}{kept}, got {_fmt(_f32(got))}"
    if rules.keeps_autocontinue and s.autocontinue != g.autocontinue:
        return f"{where}: autocontinue sent {s.autocontinue}, got {g.autocontinue}"
    return None


def stored_difference(sent: Sequence[MissionItem], got: Sequence[MissionItem], firmware: str, *,
                      skip_seq0: bool = False) -> str | None:
    """The first real difference between the mission ``sent`` and the one
    downloaded back (``got``) under ``firmware``'s storage rules
    (``FIRMWARE_RULES``, or ``"exact"``), or None.  ``skip_seq0``: item 0 is
    a home the vehicle overwrites (always so for ArduPilot)."""
    sent, got = list(sent), list(got)
    if firmware == "exact":
        return first_difference(sent, got, skip_seq0=skip_seq0)
    rules = FIRMWARE_RULES[firmware]
    if len(sent) != len(got):
        return f"{len(sent)} items sent, {len(got)} held"
    for i, (s, g) in enumerate(zip(sent, got)):
        if i == 0 and (skip_seq0 or rules.home_at_seq0):
            continue
        diff = _item_difference(rules, i, s, g)
        if diff is not None:
            return diff
    return None


def fence_difference(sent: Sequence[MissionItem], got: Sequence[MissionItem]) -> str | None:
    """The first real difference of a geofence (MAV_MISSION_TYPE_FENCE) downloaded back: the
    command, the vertex on the 1e-7° grid and the vertex count (param1, an integer on every
    firmware: ArduPilot ``AC_PolyFence_loader``, PX4 ``mission_fence_point_s.vertex_count``);
    the frame and altitude of a polygon vertex mean nothing and are not compared."""
    sent, got = list(sent), list(got)
    if len(sent) != len(got):
        return f"{len(sent)} fence items sent, {len(got)} held"
    for i, (s, g) in enumerate(zip(sent, got)):
        where = f"fence item {i} ({s.command_name})"
        if s.command != g.command:
            return f"{where}: command sent {s.command}, got {g.command} ({g.command_name})"
        if (s.x, s.y) != (g.x, g.y):
            return f"{where}: vertex sent {s.x}, {s.y}, got {g.x}, {g.y} (1e-7 deg)"
        if int(s.param1) != int(g.param1):
            return f"{where}: vertex count (param1) sent {int(s.param1)}, got {int(g.param1)}"
    return None
