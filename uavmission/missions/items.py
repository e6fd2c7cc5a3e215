"""Mission items: one MAVLink mission per UAV (built by :mod:`.build`).

A :class:`Mission` is a typed list of :class:`MissionItem` (the fields of
``MISSION_ITEM_INT``); the ``.plan``, ``.waypoints`` and GeoJSON files and
the MAVLink upload are renderings of it (:mod:`uavmission.formats`,
:mod:`uavmission.link`).  The layout of one UAV's mission::

    [home]           ArduPilot only: seq 0, which the autopilot overwrites
    [takeoff]        MAV_CMD_NAV_TAKEOFF, if asked for
    start            MAV_CMD_NAV_WAYPOINT at the planned start point
    [on-board start] MAV_CMD_NAV_DELAY until a UTC time of day (param1 -1, param2..4 hour, minute,
                     second), if asked for (``MissionOptions.start_delay_utc``, ``uavmission start
                     --on-board-at``): the vehicle waits on it and leaves at that instant by its own clock
    for each leg k:  MAV_CMD_DO_CHANGE_SPEED (leg length / simulated leg duration)
                     MAV_CMD_NAV_WAYPOINT that ends leg k (the last one is the target)
    [run-out]        MAV_CMD_NAV_WAYPOINT beyond the target on the final approach line, with no
                     speed item of its own (``MissionOptions.run_out``): the vehicle, which takes
                     the target as reached up to its acceptance radius early, flies on over it
                     at the last leg's speed (:meth:`.VehicleProfile.run_out_m`)
    [end action]     MAV_CMD_NAV_LOITER_UNLIM at the target (on the UAV's altitude layer), or
                     MAV_CMD_NAV_WAYPOINT over home on that layer, then MAV_CMD_NAV_RETURN_TO_LAUNCH

Holding each leg's DO_CHANGE_SPEED value reaches every waypoint at the
simulator's time: the value is the leg's mean speed over its simulated
duration.  The first coordinated item (``Mission.start_seq``) is the first
leg's DO_CHANGE_SPEED; ``uavmission start`` sets every vehicle there.  The
start waypoint is item ``start_seq - 1``, or ``start_seq - 2`` when the
NAV_DELAY stands at ``start_seq - 1`` (:func:`start_waypoint_seq`); its
completion is the coordinated start (``coordinate``'s ``waypoint_of_seq``
reads MISSION_ITEM_REACHED of ``start_seq - 1`` as waypoint 0 reached).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from .. import mavenums as mav
from .profiles import VehicleProfile

# Short names of the MAVLink numbers a mission uses (values from pymavlink, see mavenums).
NAV_WAYPOINT = mav.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = mav.MAV_CMD_NAV_LOITER_UNLIM
NAV_RETURN_TO_LAUNCH = mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_TAKEOFF = mav.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED = mav.MAV_CMD_DO_CHANGE_SPEED
NAV_DELAY = 93  # MAV_CMD_NAV_DELAY (common.xml; not among mavenums' names)
FRAME_GLOBAL = mav.MAV_FRAME_GLOBAL  # altitude above mean sea level
FRAME_MISSION = mav.MAV_FRAME_MISSION  # a command without a position
FRAME_GLOBAL_RELATIVE_ALT = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT  # altitude above home


def command_name(command: int) -> str:
    """``MAV_CMD_NAV_WAYPOINT`` → ``NAV_WAYPOINT`` (the number itself if unknown)."""
    name = mav.enum_name("MAV_CMD", command, strip_prefix=True)
    return str(command) if name.startswith("MAV_CMD ") else name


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


FLOAT32_MAX = 3.4028234663852886e38
_UINT = {"seq": 0xFFFF, "command": 0xFFFF, "frame": 0xFF, "current": 0xFF, "autocontinue": 0xFF}


def wire_problem(it: MissionItem) -> str | None:
    """Why ``it`` cannot be sent in MISSION_ITEM_INT (None if it can): the
    integers must fit their fields (seq and command uint16; frame, current,
    autocontinue uint8; x, y int32) and the floats float32 (NaN allowed,
    as "unset")."""
    for name, top in _UINT.items():
        v = getattr(it, name)
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 <= v <= top:
            return f"{name} {v!r} does not fit MAVLink's {'uint16' if top > 255 else 'uint8'} (0..{top})"
    for name in ("param1", "param2", "param3", "param4", "alt_m"):
        v = getattr(it, name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            return f"{name} {v!r} is not a number"
        if math.isinf(v) or (not math.isnan(v) and abs(v) > FLOAT32_MAX):
            return f"{name} {v!r} does not fit MAVLink's float32 (|v| <= {FLOAT32_MAX:.4g}, or NaN)"
    for name, deg in (("latitude", it.lat_deg), ("longitude", it.lon_deg)):
        if not math.isfinite(deg) or not -2 ** 31 <= deg_to_e7(deg) < 2 ** 31:
            return f"{name} {deg!r} does not fit MAVLink's int32 of 1e-7 degrees"
    return None


def start_waypoint_seq(items, start_seq: int) -> int:
    """The item number of the start NAV_WAYPOINT: ``start_seq - 1``, or ``start_seq - 2`` when item
    ``start_seq - 1`` is the on-board start's NAV_DELAY."""
    i = start_seq - 1
    if 0 < i < len(items) and items[i].command == NAV_DELAY:
        return i - 1
    return i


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
    fence: tuple[MissionItem, ...] = field(default=())  # MAV_MISSION_TYPE_FENCE items (missions.fence)
    start_delay_utc: tuple[int, int, int] | None = None  # the on-board start's NAV_DELAY (hour, min, sec UTC)
    run_out_m: float = 0.0  # the run-out NAV_WAYPOINT this far beyond the target (0: none)
    #: How far off ``arrival_s`` the vehicle's own turns put its target pass (turn timing, s;
    #: 0 where the turns are not modelled or the allowance holds the time).
    target_pass_off_s: float = 0.0

    @property
    def nav_items(self) -> list[MissionItem]:
        return [it for it in self.items if it.frame != FRAME_MISSION]

    def item_after_home(self) -> list[MissionItem]:
        """The items without ArduPilot's home (what a ``.plan`` lists)."""
        return list(self.items[1:]) if self.profile.home_at_seq0 else list(self.items)
