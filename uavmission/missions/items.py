"""Mission items: one MAVLink mission per UAV, built from a plan document.

A :class:`Mission` is a typed list of :class:`MissionItem` (the fields of
``MISSION_ITEM_INT``); the ``.plan``, ``.waypoints`` and GeoJSON files and
the MAVLink upload are renderings of it (:mod:`uavmission.formats`,
:mod:`uavmission.link`).  The layout of one UAV's mission::

    [home]           ArduPilot only: seq 0, which the autopilot overwrites
    [takeoff]        MAV_CMD_NAV_TAKEOFF, if asked for
    start            MAV_CMD_NAV_WAYPOINT at the planned start point
    for each leg k:  MAV_CMD_DO_CHANGE_SPEED (leg length / simulated leg duration)
                     MAV_CMD_NAV_WAYPOINT that ends leg k (the last one is the target)
    [end action]     MAV_CMD_NAV_LOITER_UNLIM at the target, or MAV_CMD_NAV_RETURN_TO_LAUNCH

Holding each leg's DO_CHANGE_SPEED value reaches every waypoint at the
simulator's time: the value is the leg's mean speed over its simulated
duration.  The first coordinated item (``Mission.start_seq``) is the first
leg's DO_CHANGE_SPEED; ``uavmission start`` sets every vehicle there.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from typing import Any, Iterable, Literal

import numpy as np

from .. import mavenums as mav
from ..errors import MissionError

# Short names of the MAVLink numbers a mission uses (values from pymavlink, see mavenums).
NAV_WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mav.MAV_CMD_NAV_LOITER_UNLIM
NAV_RETURN_TO_LAUNCH = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED = mav.MAV_CMD_DO_CHANGE_SPEED
FRAME_GLOBAL = mav.MAV_FRAME_GLOBAL  # altitude above mean sea level
FRAME_MISSION = mav.MAV_FRAME_MISSION  # a command without a position
FRAME_GLOBAL_RELATIVE_ALT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT  # altitude above home
# MAV_AUTOPILOT / MAV_TYPE (QGroundControl's firmwareType / vehicleType)
AUTOPILOT_ARDUPILOTMEGA = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
AUTOPILOT_PX4 = mav.MAV_AUTOPILOT_PX4
TYPE_FIXED_WING = mav.MAV_TYPE_FIXED_WING
TYPE_QUADROTOR = mav.MAV_TYPE_QUADROTOR


def command_name(command: int) -> str:
    """``MAV_CMD_NAV_WAYPOINT`` → ``NAV_WAYPOINT`` (the number itself if unknown)."""
    name = mav.enum_name("MAV_CMD", command, strip_prefix=True)
    return str(command) if name.startswith("MAV_CMD ") else name


ALT_FRAMES = {"rel": FRAME_GLOBAL_RELATIVE_ALT, "amsl": FRAME_GLOBAL}
_NAME = re.compile(r"[A-Za-z0-9_.-]{1,64}")
END_ACTIONS = ("loiter", "rtl", "none")


def deg_to_e7(deg: float) -> int:
    """Degrees → MAVLink's integer 1e-7 degrees, rounded (not truncated)."""
    return int(round(deg * 1e7))


def e7_to_deg(v: int) -> float:
    return v / 1e7


def as_float32(v: float) -> float:
    """The value a MAVLink float field carries."""
    return float(np.float32(v))


@dataclass(frozen=True)
class MissionItem:
    """One mission item, as ``MISSION_ITEM_INT`` carries it.

    ``lat_deg``/``lon_deg`` are 0 for items without a position; ``alt_m`` is
    in ``frame``'s datum.  ``kind``, ``leg`` and ``t_s`` (the planned time
    the item is reached, seconds after the coordinated start) describe the
    item to people and to ``validate``; they are not sent.
    """

    seq: int
    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    current: int = 0
    autocontinue: int = 1
    kind: str = ""
    leg: int | None = None
    t_s: float | None = None

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    @property
    def x(self) -> int:
        """Latitude in 1e-7 degrees (``MISSION_ITEM_INT.x``)."""
        return deg_to_e7(self.lat_deg)

    @property
    def y(self) -> int:
        """Longitude in 1e-7 degrees (``MISSION_ITEM_INT.y``)."""
        return deg_to_e7(self.lon_deg)

    @property
    def command_name(self) -> str:
        return command_name(self.command)

    def wire(self) -> tuple:
        """What MAVLink transmits of this item (floats as float32, lat/lon as
        1e-7 integers): two items are the same mission item when these are
        equal.  NaN params compare equal to NaN."""
        p = tuple("nan" if math.isnan(v) else as_float32(v) for v in (*self.params, self.alt_m))
        return (self.command, self.frame, *p[:4], self.x, self.y, p[4], self.autocontinue)


def first_difference(a: Iterable[MissionItem], b: Iterable[MissionItem], *, skip_seq0: bool = False) -> str | None:
    """Describe the first item where missions ``a`` and ``b`` differ on the
    wire (``skip_seq0``: ignore ArduPilot's home at sequence 0), or None."""
    a, b = list(a), list(b)
    if len(a) != len(b):
        return f"{len(a)} items against {len(b)}"
    names = ("command", "frame", "param1", "param2", "param3", "param4", "x (lat 1e-7 deg)",
             "y (lon 1e-7 deg)", "z (alt m)", "autocontinue")
    for i, (ia, ib) in enumerate(zip(a, b)):
        if skip_seq0 and i == 0:
            continue
        wa, wb = ia.wire(), ib.wire()
        for n, va, vb in zip(names, wa, wb):
            if va != vb:
                return f"item {i} ({ia.command_name}): {n} is {va} against {vb}"
    return None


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

    @property
    def home_at_seq0(self) -> bool:
        """ArduPilot keeps home as mission item 0 (and overwrites it)."""
        return self.autopilot == "ardupilot"

    @property
    def fixed_wing(self) -> bool:
        return self.mav_type == TYPE_FIXED_WING

    def with_overrides(self, *, speed_min_m_s: float | None = None, speed_max_m_s: float | None = None,
                       acceptance_radius_m: float | None = None,
                       loiter_radius_m: float | None = None) -> "VehicleProfile":
        changes: dict[str, Any] = {}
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
        takeoff_pitch_deg=15.0),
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

    def __post_init__(self):
        if self.alt_frame not in ALT_FRAMES:
            raise MissionError(f"alt frame {self.alt_frame!r}: allowed are rel, amsl")
        if self.end_action not in END_ACTIONS:
            raise MissionError(f"end action {self.end_action!r}: allowed are {', '.join(END_ACTIONS)}")
        if not (0.0 <= self.target_layer_m <= 500.0):
            raise MissionError(f"target_layer_m = {self.target_layer_m}: allowed is 0 to 500 m")


@dataclass(frozen=True)
class Mission:
    """One UAV's mission.  ``items[i].seq == i``."""

    uav: str
    sysid: int
    profile: VehicleProfile
    alt_frame: str
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float  # AMSL
    items: tuple[MissionItem, ...]
    start_seq: int  # first coordinated item (the first leg's DO_CHANGE_SPEED)
    arrival_s: float  # planned, seconds after the coordinated start
    start_s: float = 0.0  # planned time at the start point (the simulator's launch: 0)
    leg_speeds_m_s: tuple[float, ...] = field(default=())

    @property
    def nav_items(self) -> list[MissionItem]:
        return [it for it in self.items if it.frame != FRAME_MISSION]

    def item_after_home(self) -> list[MissionItem]:
        """The items without ArduPilot's home (what a ``.plan`` lists)."""
        return list(self.items[1:]) if self.profile.home_at_seq0 else list(self.items)


def _num(doc: dict, key: str, where: str) -> float:
    try:
        v = doc[key]
    except (KeyError, TypeError):
        raise MissionError(f"{where}: missing {key!r}") from None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise MissionError(f"{where}: {key} = {v!r} is not a finite number")
    return float(v)


def leg_speeds(points: list[dict], where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leg lengths, durations and speeds ``(n_leg,)`` of a plan document's
    waypoints: length from the ENU points, duration from the simulator's
    planned times ``t_s``."""
    e = np.array([_num(p, "east_m", f"{where} waypoint {i}") for i, p in enumerate(points)])
    n = np.array([_num(p, "north_m", f"{where} waypoint {i}") for i, p in enumerate(points)])
    t = np.array([_num(p, "t_s", f"{where} waypoint {i}") for i, p in enumerate(points)])
    L = np.hypot(np.diff(e), np.diff(n))
    T = np.diff(t)
    if len(points) < 2 or np.any(T <= 0):
        raise MissionError(f"{where}: waypoint times t_s must increase along the path")
    return L, T, L / T


def check_leg_speeds(uav: str, speeds: np.ndarray, prof: VehicleProfile) -> None:
    for k, v in enumerate(speeds):
        # float32: what the autopilot receives.
        v32 = as_float32(v)
        if v32 < as_float32(prof.speed_min_m_s) or v32 > as_float32(prof.speed_max_m_s):
            side, lim, par = (("below", prof.speed_min_m_s, prof.speed_min_param) if v32 < prof.speed_min_m_s
                              else ("above", prof.speed_max_m_s, prof.speed_max_param))
            raise MissionError(
                f"{uav} leg {k + 1} of {len(speeds)}: speed {v:.2f} m/s is {side} the {prof.name} limit {par} = {lim:g} m/s "
                f"(allowed {prof.speed_min_m_s:g}..{prof.speed_max_m_s:g} m/s; override with "
                f"--speed-min/--speed-max or [mission] speed_min_m_s/speed_max_m_s if the vehicle is set up so)")


def build_mission(uav_doc: dict, rank: int, options: MissionOptions, *, layer_base_m: float | None = None) -> Mission:
    """The mission of one UAV of a plan document (``plan.json["uavs"][rank]``).

    ``layer_base_m``: altitude (AMSL) of the lowest layer at the target (the
    highest flight altitude of the team, so layers never coincide when UAVs
    fly at different altitudes); UAV ``rank`` reaches the target at
    ``layer_base_m + rank * target_layer_m``.  Default: its own altitude.
    """
    prof = options.profile
    name = str(uav_doc.get("name", f"uav[{rank}]"))
    where = f"plan.json uavs[{rank}] ({name!r})"
    points = uav_doc.get("waypoints")
    if not isinstance(points, list) or len(points) < 2:
        raise MissionError(f"{where}: 'waypoints' must list at least the start and the target")
    sysid = uav_doc.get("sysid")
    if not isinstance(sysid, int) or not 1 <= sysid <= 255:
        raise MissionError(f"{where}: sysid = {sysid!r}; allowed is an integer 1..255")
    L, T, speeds = leg_speeds(points, where)
    check_leg_speeds(name, speeds, prof)
    # On MAVLink's 1e-7 degree grid, so every rendering carries the same value.
    lat = [e7_to_deg(deg_to_e7(_num(p, "lat_deg", f"{where} waypoint {i}"))) for i, p in enumerate(points)]
    lon = [e7_to_deg(deg_to_e7(_num(p, "lon_deg", f"{where} waypoint {i}"))) for i, p in enumerate(points)]
    t = [_num(p, "t_s", f"{where} waypoint {i}") for i, p in enumerate(points)]
    alt_amsl = _num(uav_doc, "alt_m", where)
    home_alt = _num(uav_doc, "home_alt_m", where) if uav_doc.get("home_alt_m") is not None else 0.0
    frame = ALT_FRAMES[options.alt_frame]

    def z(a_amsl: float) -> float:
        return a_amsl - home_alt if options.alt_frame == "rel" else a_amsl

    # PX4 reads param 4 as a yaw to turn to; NaN keeps its heading mode.
    yaw = math.nan if prof.autopilot == "px4" else 0.0
    items: list[dict] = []
    if prof.home_at_seq0:
        items.append(dict(command=NAV_WAYPOINT, frame=FRAME_GLOBAL, lat_deg=lat[0], lon_deg=lon[0],
                          alt_m=home_alt, kind="home", current=1))
    if options.takeoff:
        items.append(dict(command=NAV_TAKEOFF, frame=frame, param1=prof.takeoff_pitch_deg, param4=yaw,
                          lat_deg=lat[0], lon_deg=lon[0], alt_m=z(alt_amsl), kind="takeoff"))
    items.append(dict(command=NAV_WAYPOINT, frame=frame, param2=prof.acceptance_radius_m, param4=yaw,
                      lat_deg=lat[0], lon_deg=lon[0], alt_m=z(alt_amsl), kind="start", leg=None, t_s=t[0]))
    start_index = len(items)
    n_leg = len(points) - 1
    if options.target_layer_m > 0:
        target_alt = (alt_amsl if layer_base_m is None else max(alt_amsl, layer_base_m)) + rank * options.target_layer_m
    else:
        target_alt = alt_amsl
    for k in range(n_leg):
        items.append(dict(command=DO_CHANGE_SPEED, frame=FRAME_MISSION, param1=float(prof.speed_type),
                          param2=float(speeds[k]), param3=-1.0, param4=0.0, kind="speed", leg=k, t_s=t[k]))
        last = k == n_leg - 1
        items.append(dict(command=NAV_WAYPOINT, frame=frame, param2=prof.acceptance_radius_m, param4=yaw,
                          lat_deg=lat[k + 1], lon_deg=lon[k + 1], alt_m=z(target_alt if last else alt_amsl),
                          kind="target" if last else "waypoint", leg=k, t_s=t[k + 1]))
    if options.end_action == "loiter":
        # Layered altitudes: UAVs arriving together stay apart vertically.
        items.append(dict(command=NAV_LOITER_UNLIM, frame=frame, param3=prof.loiter_radius_m, param4=yaw,
                          lat_deg=lat[-1], lon_deg=lon[-1], alt_m=z(target_alt), kind="loiter"))
    elif options.end_action == "rtl":
        items.append(dict(command=NAV_RETURN_TO_LAUNCH, frame=FRAME_MISSION, kind="rtl"))
    # Floats as MAVLink carries them (float32), so every file and the upload
    # hold the same values, and text renderings round-trip exactly.
    for d in items:
        for key in ("param1", "param2", "param3", "param4", "alt_m"):
            if key in d and not math.isnan(d[key]):
                d[key] = as_float32(d[key])
    mitems = tuple(MissionItem(seq=i, **d) for i, d in enumerate(items))
    return Mission(uav=name, sysid=sysid, profile=prof, alt_frame=options.alt_frame, home_lat_deg=lat[0],
                   home_lon_deg=lon[0], home_alt_m=home_alt, items=mitems, start_seq=start_index,
                   arrival_s=t[-1], start_s=t[0], leg_speeds_m_s=tuple(float(v) for v in speeds))


def build_missions(doc: dict, options: MissionOptions) -> list[Mission]:
    """Every UAV's mission from a ``plan.json`` document."""
    uavs = doc.get("uavs") if isinstance(doc, dict) else None
    if not isinstance(uavs, list) or not uavs or not all(isinstance(u, dict) for u in uavs):
        raise MissionError("plan.json: 'uavs' must list the UAVs of the plan")
    seen: dict[str, int] = {}
    for j, u in enumerate(uavs):
        # Names become file names: keep them to the scenario's pattern.
        name = u.get("name")
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise MissionError(f"plan.json uavs[{j}]: name = {name!r}; allowed are 1 to 64 letters, digits, "
                               f"'_', '.' and '-' (it names the mission files)")
        if name in seen:
            raise MissionError(f"plan.json uavs[{j}]: name {name!r} repeats uavs[{seen[name]}]; each UAV "
                               f"needs its own name")
        seen[name] = j
    base = max(_num(u, "alt_m", f"plan.json uavs[{j}] ({u.get('name')!r})") for j, u in enumerate(uavs))
    return [build_mission(u, j, options, layer_base_m=base) for j, u in enumerate(uavs)]
