"""MAVLink numbers, taken from pymavlink's generated ``common`` dialect.

One place for every enum value the package uses, so no module keeps a hand
copy that could drift from the MAVLink definitions.  :func:`enum_name` gives
the name of any value of a MAVLink enum (``"MAV_RESULT", 4`` → ``"MAV_RESULT_FAILED"``).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as _common
from pymavlink.dialects.v20.common import (  # noqa: F401  (re-exported)
    MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_GENERIC, MAV_AUTOPILOT_INVALID, MAV_AUTOPILOT_PX4,
    MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_DO_SET_MISSION_CURRENT, MAV_CMD_MISSION_START, MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_COMP_ID_GIMBAL,
    MAV_COMP_ID_MISSIONPLANNER, MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_FRAME_MISSION, MAV_MISSION_ACCEPTED, MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY, MAV_RESULT_ACCEPTED,
    MAV_RESULT_IN_PROGRESS, MAV_STATE_ACTIVE, MAV_TYPE_ADSB, MAV_TYPE_ANTENNA_TRACKER, MAV_TYPE_CAMERA,
    MAV_TYPE_CHARGING_STATION, MAV_TYPE_FIXED_WING, MAV_TYPE_GCS, MAV_TYPE_GIMBAL, MAV_TYPE_ONBOARD_CONTROLLER,
    MAV_TYPE_QUADROTOR,
)


def enum_name(enum: str, value: int, *, strip_prefix: bool = False) -> str:
    """The name of ``value`` in MAVLink enum ``enum`` (``"<enum> <value>"`` if
    unknown); ``strip_prefix`` drops ``"<enum>_"`` (``MAV_RESULT_FAILED`` → ``FAILED``)."""
    entry = _common.enums.get(enum, {}).get(int(value))
    if entry is None or entry.name.endswith("_ENUM_END"):
        return f"{enum} {value}"
    name = entry.name
    return name[len(enum) + 1:] if strip_prefix and name.startswith(enum + "_") else name
