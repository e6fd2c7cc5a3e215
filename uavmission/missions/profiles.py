"""Vehicle profiles: how each autopilot family reads a mission.

A :class:`VehicleProfile` holds what differs between ArduPlane, ArduCopter,
PX4 fixed wing and PX4 multicopter: home at sequence 0, the DO_CHANGE_SPEED
speed type, the firmware's speed limits and radii (their parameter defaults,
overridable).  :class:`MissionOptions` are the export's choices.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

from .. import mavenums as mav
from ..errors import MissionError
from ..flight.l1 import FIRMWARE_TURNS, L1Turns

ALT_FRAMES = {"rel": mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, "amsl": mav.MAV_FRAME_GLOBAL}
END_ACTIONS = ("loiter", "rtl", "none")
AUTOPILOT_ARDUPILOTMEGA = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
AUTOPILOT_PX4 = mav.MAV_AUTOPILOT_PX4
TYPE_FIXED_WING = mav.MAV_TYPE_FIXED_WING
TYPE_QUADROTOR = mav.MAV_TYPE_QUADROTOR


@dataclass(frozen=True)
class VehicleProfile:
    """How one autopilot family reads a mission.

    Speed limits and radii default to the firmware's parameter defaults
    (named in ``speed_min_param`` / ``speed_max_param``); override them with
    :meth:`with_overrides` when the vehicle is configured otherwise.
    """

    name: str
    autopilot: Literal["ardupilot", "px4"]
    mav_autopilot: int
    mav_type: int
    speed_type: int  # DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed
    speed_min_m_s: float
    speed_max_m_s: float
    speed_min_param: str
    speed_max_param: str
    acceptance_radius_m: float
    loiter_radius_m: float
    cruise_speed_m_s: float
    hover_speed_m_s: float
    takeoff_pitch_deg: float = 0.0
    # How the fixed wing turns (flight.l1): LIM_ROLL_CD and NAVL1_PERIOD; None: not modelled.
    roll_limit_deg: float | None = None
    l1_period_s: float | None = None

    @property
    def turns(self) -> L1Turns | None:
        """The turn model the missions' leg speeds allow for (:mod:`uavmission.flight.l1`), or None."""
        if not self.fixed_wing or self.roll_limit_deg is None or self.l1_period_s is None:
            return None
        return L1Turns(roll_limit_deg=self.roll_limit_deg, period_s=self.l1_period_s)

    @property
    def home_at_seq0(self) -> bool:
        """ArduPilot keeps home as mission item 0 (and overwrites it)."""
        return self.autopilot == "ardupilot"

    @property
    def fixed_wing(self) -> bool:
        return self.mav_type == TYPE_FIXED_WING

    @property
    def timed_start_refusal(self) -> str | None:
        """Why this firmware cannot hold a mission on board until an absolute UTC time
        (MAV_CMD_NAV_DELAY, param1 = -1, param2..4 = hour, minute, second), or None if it can.

        * ArduCopter: ``ArduCopter/mode_auto.cpp`` ``ModeAuto::do_nav_delay`` takes the delay from
          ``AP::rtc().get_time_utc(hour, min, sec, 0)`` when param1 <= 0 and ``ModeAuto::verify_nav_delay``
          waits for it, armed or not: supported.
        * ArduPlane: ``ArduPlane/commands_logic.cpp`` ``Plane::verify_nav_delay`` returns true at once
          "while armed" (the nav controller must run), so a flying plane does not wait.
        * PX4: ``src/modules/navigator/mission_block.cpp`` ``MissionBlock::is_mission_item_reached`` takes
          NAV_CMD_DELAY as reached at once and then waits ``get_time_inside`` = max(param1, 0) seconds:
          a relative delay only, no absolute time.
        """
        if self.autopilot == "px4":
            return (f"{self.name} (PX4) has no absolute-time NAV_DELAY: its navigator waits param1 seconds "
                    f"after the item is reached (mission_block.cpp), which the radio latency still skews")
        if self.fixed_wing:
            return (f"{self.name} (ArduPlane) skips NAV_DELAY while armed (Plane::verify_nav_delay: \"don't "
                    f"delay while armed\"), so a flying plane would leave at once")
        return None

    def run_out_m(self, speed_m_s: float) -> float:
        """How far beyond the target the run-out waypoint goes, for a final leg flown at
        ``speed_m_s``, so that the vehicle crosses the target on its approach line at that speed.

        * Fixed wing (ArduPlane ``Plane::verify_nav_wp``, PX4 ``MissionBlock::is_mission_item_reached``):
          the next item becomes current up to the acceptance radius (WP_RADIUS, NAV_ACC_RAD; PX4
          also its L1/NPFG turn distance, taken as at least 50 m here) *before* a waypoint.  The
          run-out must not be reached before the target is crossed: twice that radius, then two
          seconds of straight flight before the turn to the end action.
        * Multicopter (ArduCopter ``AC_WPNav``, which brakes only for the last waypoint, at
          WPNAV_ACCEL 2.5 m/s²; PX4 at MPC_ACC_HOR 3 m/s²): the braking distance v² / (2 · 2.5 m/s²)
          plus the acceptance radius, and the same two seconds."""
        v = max(float(speed_m_s), 0.0)
        if self.fixed_wing:
            return 2.0 * max(self.acceptance_radius_m, 50.0) + 2.0 * v
        return v * v / (2.0 * 2.5) + self.acceptance_radius_m + 2.0 * v

    def with_overrides(self, *, speed_min_m_s: float | None = None, speed_max_m_s: float | None = None,
                       acceptance_radius_m: float | None = None,
                       loiter_radius_m: float | None = None, roll_limit_deg: float | None = None,
                       l1_period_s: float | None = None) -> "VehicleProfile":
        changes: dict[str, Any] = {}
        for key, v, lo, hi in (("roll_limit_deg", roll_limit_deg, 5.0, 80.0), ("l1_period_s", l1_period_s, 1.0, 100.0)):
            if v is None:
                continue
            if getattr(self, key) is None:
                raise MissionError(f"vehicle profile {self.name}: {key} = {v}: its turns are not modelled "
                                   f"(allowed only for arduplane)")
            if not lo <= float(v) <= hi:
                raise MissionError(f"vehicle profile {self.name}: {key} = {v}: allowed is {lo:g} to {hi:g}")
            changes[key] = float(v)
        if speed_min_m_s is not None:
            changes.update(speed_min_m_s=float(speed_min_m_s), speed_min_param="speed_min_m_s (override)")
        if speed_max_m_s is not None:
            changes.update(speed_max_m_s=float(speed_max_m_s), speed_max_param="speed_max_m_s (override)")
        if acceptance_radius_m is not None:
            changes["acceptance_radius_m"] = float(acceptance_radius_m)
        if loiter_radius_m is not None:
            changes["loiter_radius_m"] = float(loiter_radius_m)
        prof = replace(self, **changes)
        if prof.speed_min_m_s > prof.speed_max_m_s:
            raise MissionError(f"vehicle profile {self.name}: speed_min_m_s = {prof.speed_min_m_s} is above "
                               f"speed_max_m_s = {prof.speed_max_m_s}")
        return prof


PROFILES: dict[str, VehicleProfile] = {
    # ArduPlane: DO_CHANGE_SPEED type 0 sets the target airspeed; a value
    # outside AIRSPEED_MIN..AIRSPEED_MAX is ignored, not clamped, and type 1
    # is only a minimum ground speed, so airspeed it is.  WP_RADIUS 90 m,
    # WP_LOITER_RAD 60 m.
    "arduplane": VehicleProfile(
        "arduplane", "ardupilot", AUTOPILOT_ARDUPILOTMEGA, TYPE_FIXED_WING, speed_type=0,
        speed_min_m_s=9.0, speed_max_m_s=22.0, speed_min_param="AIRSPEED_MIN", speed_max_param="AIRSPEED_MAX",
        acceptance_radius_m=90.0, loiter_radius_m=60.0, cruise_speed_m_s=15.0, hover_speed_m_s=5.0,
        takeoff_pitch_deg=15.0, roll_limit_deg=FIRMWARE_TURNS["arduplane"].roll_limit_deg,
        l1_period_s=FIRMWARE_TURNS["arduplane"].period_s),
    # ArduCopter: types 0 and 1 both set the horizontal speed; WPNAV_SPEED
    # accepts 20..2000 cm/s; WPNAV_RADIUS 200 cm.
    "arducopter": VehicleProfile(
        "arducopter", "ardupilot", AUTOPILOT_ARDUPILOTMEGA, TYPE_QUADROTOR, speed_type=1,
        speed_min_m_s=0.2, speed_max_m_s=20.0, speed_min_param="WPNAV_SPEED minimum (20 cm/s)",
        speed_max_param="WPNAV_SPEED maximum (2000 cm/s)", acceptance_radius_m=2.0, loiter_radius_m=0.0,
        cruise_speed_m_s=10.0, hover_speed_m_s=10.0),
    # PX4 fixed wing: param 2 becomes the cruise airspeed, kept within
    # FW_AIRSPD_MIN..FW_AIRSPD_MAX (10..20 m/s); NAV_ACC_RAD 10 m,
    # NAV_LOITER_RAD 80 m.
    "px4-fixedwing": VehicleProfile(
        "px4-fixedwing", "px4", AUTOPILOT_PX4, TYPE_FIXED_WING, speed_type=0,
        speed_min_m_s=10.0, speed_max_m_s=20.0, speed_min_param="FW_AIRSPD_MIN", speed_max_param="FW_AIRSPD_MAX",
        acceptance_radius_m=10.0, loiter_radius_m=80.0, cruise_speed_m_s=15.0, hover_speed_m_s=5.0,
        takeoff_pitch_deg=15.0),
    # PX4 multicopter: param 2 becomes the cruise speed, limited by
    # MPC_XY_VEL_MAX (12 m/s); NAV_ACC_RAD 10 m.
    "px4-multicopter": VehicleProfile(
        "px4-multicopter", "px4", AUTOPILOT_PX4, TYPE_QUADROTOR, speed_type=1,
        speed_min_m_s=0.5, speed_max_m_s=12.0, speed_min_param="minimum cruise speed (0.5 m/s)",
        speed_max_param="MPC_XY_VEL_MAX", acceptance_radius_m=10.0, loiter_radius_m=0.0,
        cruise_speed_m_s=5.0, hover_speed_m_s=5.0),
}


def profile(name: str) -> VehicleProfile:
    try:
        return PROFILES[name]
    except KeyError:
        raise MissionError(f"unknown vehicle profile {name!r}; known profiles: {', '.join(PROFILES)}") from None


@dataclass(frozen=True)
class MissionOptions:
    profile: VehicleProfile
    alt_frame: Literal["rel", "amsl"] = "rel"
    end_action: Literal["loiter", "rtl", "none"] = "loiter"
    takeoff: bool = False
    target_layer_m: float = 20.0
    geofence: bool = True  # the grown obstacles as exclusion polygons (missions.fence)
    # A NAV_WAYPOINT beyond the target on the final approach line (VehicleProfile.run_out_m), so the
    # vehicle crosses the target at the planned time instead of turning away at its acceptance radius.
    run_out: bool = True
    # Fixed-wing legs' airspeeds allow for the turns the aircraft flies at the waypoints
    # (VehicleProfile.turns, flight.l1), so it passes them, and the target, at the planned times.
    turn_timing: bool = True
    # On-board timed start: a MAV_CMD_NAV_DELAY until this UTC time of day (hour, minute, second)
    # right after the start waypoint (missions.items); None: no delay item.
    start_delay_utc: tuple[int, int, int] | None = None
    start_delay_at_s: float | None = None  # the same instant as time.time() (recorded in the manifest)

    def __post_init__(self):
        if self.alt_frame not in ALT_FRAMES:
            raise MissionError(f"alt frame {self.alt_frame!r}: allowed are rel, amsl")
        if self.end_action not in END_ACTIONS:
            raise MissionError(f"end action {self.end_action!r}: allowed are {', '.join(END_ACTIONS)}")
        if not (0.0 <= self.target_layer_m <= 500.0):
            raise MissionError(f"target_layer_m = {self.target_layer_m}: allowed is 0 to 500 m")
        if self.start_delay_utc is not None:
            hms = self.start_delay_utc
            if (len(hms) != 3 or any(isinstance(v, bool) or not isinstance(v, int) for v in hms)
                    or not (0 <= hms[0] <= 23 and 0 <= hms[1] <= 59 and 0 <= hms[2] <= 59)):
                raise MissionError(f"start_delay_utc = {hms!r}: allowed is (hour 0..23, minute 0..59, "
                                   f"second 0..59), whole numbers (ArduPilot stores them as uint8)")
            refusal = self.profile.timed_start_refusal
            if refusal is not None:
                raise MissionError(f"on-board timed start: {refusal}; allowed only for arducopter")
