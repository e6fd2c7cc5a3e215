"""HEARTBEATs: the one this ground station sends, and what a vehicle's says.

* This ground station is system 255, component 190
  (MAV_COMP_ID_MISSIONPLANNER) by default, and sends a HEARTBEAT as
  MAV_TYPE_GCS / MAV_AUTOPILOT_INVALID once a second
  (:func:`gcs_heartbeat`), so that vehicles see a live GCS.
* Vehicles are found by their HEARTBEAT; :func:`is_vehicle_heartbeat` tells
  them from the other senders of HEARTBEATs (other ground stations,
  gimbals, cameras, companion computers, radios...), and
  :class:`VehicleInfo` keeps what the HEARTBEAT says (autopilot, type).

No pymavlink here: the messages are whatever the link's parser made.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..mavenums import (MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_GENERIC, MAV_AUTOPILOT_INVALID,
                        MAV_AUTOPILOT_PX4, MAV_COMP_ID_GIMBAL, MAV_COMP_ID_MISSIONPLANNER, MAV_STATE_ACTIVE,
                        MAV_TYPE_ADSB, MAV_TYPE_ANTENNA_TRACKER, MAV_TYPE_CAMERA, MAV_TYPE_CHARGING_STATION,
                        MAV_TYPE_GCS, MAV_TYPE_GIMBAL, MAV_TYPE_ONBOARD_CONTROLLER)

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = MAV_COMP_ID_MISSIONPLANNER
HEARTBEAT_PERIOD_S = 1.0
# Not vehicles, though they send HEARTBEATs (pymavlink's probably_vehicle_heartbeat and more).
NOT_VEHICLE_TYPES = frozenset({MAV_TYPE_ANTENNA_TRACKER, MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER, MAV_TYPE_GIMBAL,
                               MAV_TYPE_ADSB, MAV_TYPE_CAMERA, MAV_TYPE_CHARGING_STATION})
AUTOPILOT_NAMES = {MAV_AUTOPILOT_GENERIC: "generic", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot", MAV_AUTOPILOT_PX4: "px4"}


def gcs_heartbeat(mav):
    """This ground station's HEARTBEAT, encoded with ``mav`` (a pymavlink ``MAVLink``)."""
    return mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)


def is_vehicle_heartbeat(msg, compid: int) -> bool:
    """Whether the HEARTBEAT ``msg`` from component ``compid`` is a vehicle's
    (not another ground station, a gimbal, a camera, a companion computer, a radio...)."""
    return not (msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type in NOT_VEHICLE_TYPES
                or compid == MAV_COMP_ID_GIMBAL)


@dataclass(frozen=True)
class VehicleInfo:
    """A vehicle as its HEARTBEAT describes it."""

    sysid: int
    compid: int
    autopilot: int  # MAV_AUTOPILOT
    mav_type: int  # MAV_TYPE
    link: str  # the connection string it was heard on

    @property
    def autopilot_name(self) -> str:
        return AUTOPILOT_NAMES.get(self.autopilot, f"MAV_AUTOPILOT {self.autopilot}")
