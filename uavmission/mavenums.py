"""MAVLink numbers: every enum value the package uses, in one place.

They are the values of MAVLink's ``common.xml`` (pymavlink's generated
``common`` dialect), written out so that planning and exporting a mission do
not load pymavlink's 80 ms dialect; ``tests/test_export.py`` checks each one
against pymavlink, so no copy drifts from the definitions.  :func:`enum_name`
gives the name of any value of a MAVLink enum (``"MAV_RESULT", 4`` →
``"MAV_RESULT_FAILED"``), from pymavlink, loaded when first asked.
"""

from __future__ import annotations

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_GENERIC = 0
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_CMD_MISSION_START = 300
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_NAV_WAYPOINT = 16
MAV_COMP_ID_GIMBAL = 154
MAV_COMP_ID_MISSIONPLANNER = 190
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_MISSION = 2
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_OPERATION_CANCELLED = 15
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_RALLY = 2
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
MAV_STATE_ACTIVE = 4
MAV_TYPE_ADSB = 27
MAV_TYPE_ANTENNA_TRACKER = 5
MAV_TYPE_CAMERA = 30
MAV_TYPE_CHARGING_STATION = 31
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_GCS = 6
MAV_TYPE_GIMBAL = 26
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_TYPE_QUADROTOR = 2

#: The names above (``tests/test_export.py`` compares each with pymavlink's).
NAMES = tuple(n for n in dir() if n.startswith("MAV_"))


def enum_name(enum: str, value: int, *, strip_prefix: bool = False) -> str:
    """The name of ``value`` in MAVLink enum ``enum`` (``"<enum> <value>"`` if
    unknown); ``strip_prefix`` drops ``"<enum>_"`` (``MAV_RESULT_FAILED`` → ``FAILED``)."""
    from pymavlink.dialects.v20 import common as _common

    entry = _common.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return f"{enum} {value}"
    name = entry.name
    return name[len(enum) + 1:] if strip_prefix and name.startswith(enum + "_") else name
