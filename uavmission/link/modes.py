"""Flight modes as the ground station reads them from a HEARTBEAT and sets them with MAV_CMD_DO_SET_MODE.

ArduPilot puts its mode number in ``custom_mode`` (``ArduPlane/mode.h`` and
``ArduCopter/mode.h``, ``enum Mode::Number``); PX4 puts
``main_mode << 16 | sub_mode << 24`` (``src/modules/commander/px4_custom_mode.h``).
A vehicle flies its mission in ArduPilot's AUTO and PX4's AUTO.MISSION.
Written here from the upstream headers, independently of the test vehicles
(``uavmission.vehicles``), so that one's mistake is the other's failure.
"""

from __future__ import annotations

from dataclasses import dataclass

ARDUPLANE_MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "TRAINING": 3, "ACRO": 4, "FBWA": 5, "FBWB": 6,
                   "CRUISE": 7, "AUTOTUNE": 8, "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13,
                   "AVOID_ADSB": 14, "GUIDED": 15}
ARDUCOPTER_MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
                    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "POSHOLD": 16, "BRAKE": 17, "SMART_RTL": 21}
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED = 1, 128
AUTO_NAME = {"ardupilot-plane": "AUTO", "ardupilot-copter": "AUTO", "px4": "AUTO.MISSION"}


def _table(firmware: str) -> dict[str, int]:
    return ARDUPLANE_MODES if firmware == "ardupilot-plane" else ARDUCOPTER_MODES


def mode_name(firmware: str, custom_mode: int) -> str:
    """The mode a HEARTBEAT's ``custom_mode`` names (``"mode N"`` if unknown)."""
    if firmware == "px4":
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        name = PX4_MAIN.get(main, f"main mode {main}")
        return f"{name}.{PX4_AUTO_SUB.get(sub, sub)}" if main == 4 else name
    if firmware.startswith("ardupilot"):
        names = {v: k for k, v in _table(firmware).items()}
        return names.get(custom_mode, f"mode {custom_mode}")
    return f"custom mode {custom_mode}"


def set_mode_params(firmware: str, name: str) -> list[float]:
    """MAV_CMD_DO_SET_MODE's param1..3 for mode ``name``."""
    if firmware == "px4":
        main, _, sub = name.partition(".")
        m = {v: k for k, v in PX4_MAIN.items()}[main]
        s = {v: k for k, v in PX4_AUTO_SUB.items()}[sub] if sub else 0
        return [float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(m), float(s)]
    return [float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(_table(firmware)[name]), 0.0]


#: HEARTBEAT.system_status values (MAV_STATE).
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4


@dataclass(frozen=True)
class VehicleState:
    """What a vehicle's HEARTBEAT (and EXTENDED_SYS_STATE) say about it."""

    sysid: int
    firmware: str  # ardupilot-plane, ardupilot-copter, px4, exact
    base_mode: int
    custom_mode: int
    system_status: int
    landed: bool | None  # None: no EXTENDED_SYS_STATE heard
    t_s: float = 0.0  # monotonic arrival of the HEARTBEAT

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return mode_name(self.firmware, self.custom_mode)

    @property
    def known(self) -> bool:
        """Whether the modes of this firmware are known here (ArduPilot, PX4)."""
        return self.firmware in AUTO_NAME

    @property
    def in_auto(self) -> bool:
        return self.known and self.mode == AUTO_NAME[self.firmware]

    @property
    def on_ground(self) -> bool:
        """Landed by EXTENDED_SYS_STATE; without it, an ArduPilot vehicle by its HEARTBEAT's
        system_status (MAV_STATE_STANDBY while landed: ``GCS_MAVLINK_Copter::vehicle_system_status``
        says so while ``ap.land_complete``, ArduPlane's only ACTIVE while flying); else disarmed
        (an armed vehicle of another firmware without it counts as flying)."""
        if self.landed is not None:
            return self.landed
        if self.firmware.startswith("ardupilot") and self.system_status in (MAV_STATE_STANDBY, MAV_STATE_ACTIVE):
            return self.system_status == MAV_STATE_STANDBY
        return not self.armed

    def describe(self) -> str:
        where = "on the ground" if self.on_ground else "in the air"
        return f"{self.mode}, {'armed' if self.armed else 'disarmed'}, {where}"
