"""Re-fly: the mission files on disk, flown by a point-mass model.

:func:`mission_legs` reads the coordinated legs of a parsed mission file
(:class:`MissionLegs`: the leg end points ``(n_leg + 1, 2)`` in ENU, their
altitudes and acceptance radii, the commanded speed of each leg
``(n_leg,)``).  :func:`refly_plan` flies every UAV's ``.plan`` (else
``.waypoints``) file as :class:`~uavmission.validate.plan.ReflyModel`
says: along the straight legs (exact, with an optional acceleration
limit; a fixed wing at its commanded airspeed in ``plan.wind``, crabbing,
its ground speed following; a multicopter at its commanded ground speed),
or, for fixed-wing profiles with a turn radius, with the turn rate limited
to ``v / r`` (in wind: the course, at ``gs / r``).  A UAV's other rendering of the same mission is
compared with the one flown (:class:`MissionFilesDifferWarning`).
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..missions.formats import MissionFile, read_mission_file
from ..errors import MissionFileError, MissionFilesDifferWarning, ValidationWarning, WindError
from ..flight import Flight, leg_airspeeds_m_s
from ..flight.l1 import fly_l1
from ..flight.model import leg_lengths_m
from ..flight.turns import fly_turning
from ..frame import EnuFrame
from ..missions.items import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_MISSION, NAV_WAYPOINT,
                       first_difference, start_waypoint_seq)
from .plan import PlannedUav, ReflyModel, ValidationPlan
from ..flight import Timeline

log = logging.getLogger(__name__)

__all__ = ["MissionLegs", "mission_legs", "refly_plan"]


@dataclass(frozen=True, eq=False)
class MissionLegs:
    """The coordinated legs of one mission file, as the re-fly reads them.

    ``points_m`` ``(n_leg + 1, 2)``: ENU of the start waypoint and of the
    NAV_WAYPOINT that ends each leg; ``alt_m`` ``(n_leg + 1,)`` above sea
    level; ``accept_m`` ``(n_leg + 1,)`` acceptance radius (param 2);
    ``nav_seq`` ``(n_leg + 1,)`` their item numbers; ``speeds_m_s``
    ``(n_leg,)`` the DO_CHANGE_SPEED in force on each leg and ``speed_seq``
    ``(n_leg,)`` its item number.
    """

    uav: str
    path: Path
    points_m: np.ndarray
    alt_m: np.ndarray
    accept_m: np.ndarray
    nav_seq: np.ndarray
    speeds_m_s: np.ndarray
    speed_seq: np.ndarray

    @property
    def n_leg(self) -> int:
        return int(self.speeds_m_s.size)


_NAV_FRAMES_AMSL = (FRAME_GLOBAL, 5)  # MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT
_NAV_FRAMES_REL = (FRAME_GLOBAL_RELATIVE_ALT, 6)  # ..._RELATIVE_ALT(_INT)


def mission_legs(mf: MissionFile, uav: PlannedUav, frame: EnuFrame) -> MissionLegs:
    """Reconstruct the legs of a mission file: the start NAV_WAYPOINT is item
    ``start_seq − 1`` (the manifest's ``start_seq`` is the first leg's
    DO_CHANGE_SPEED); every NAV_WAYPOINT after it ends a leg, flown at the
    last horizontal speed a DO_CHANGE_SPEED set before it (see
    :func:`_speed_change`).  The first other navigation command (loiter,
    RTL, land …) ends the coordinated legs, and so does a NAV_WAYPOINT after
    the plan's last leg without a DO_CHANGE_SPEED of its own (the run-out
    beyond the target, or the way home; with a run-out in the manifest, any
    such waypoint)."""
    where = f"{mf.path}"
    items = mf.items
    i0 = start_waypoint_seq(items, uav.start_seq)  # start_seq - 1, or - 2 behind an on-board start's NAV_DELAY
    if i0 >= len(items):
        raise MissionFileError(f"{where}: {len(items)} items, but the manifest's start_seq = {uav.start_seq} "
                               f"puts {uav.name}'s start waypoint at item {i0}")
    start = items[i0]
    if start.command != NAV_WAYPOINT:
        raise MissionFileError(f"{where}: item {i0} is {start.command_name}; the manifest's start_seq = "
                               f"{uav.start_seq} makes it {uav.name}'s start NAV_WAYPOINT")
    home_alt = mf.home[2] if mf.home is not None else uav.home_alt_m

    def amsl(it) -> float:
        if it.frame in _NAV_FRAMES_AMSL:
            return float(it.alt_m)
        if it.frame in _NAV_FRAMES_REL:
            return float(it.alt_m) + home_alt
        raise MissionFileError(f"{where}: item {it.seq} ({it.command_name}): altitude frame {it.frame} is not "
                               f"supported; allowed are {FRAME_GLOBAL} (AMSL) and {FRAME_GLOBAL_RELATIVE_ALT} "
                               f"(relative to home)")

    nav = [start]
    speeds: list[float] = []
    speed_seq: list[int] = []
    speed, sseq = None, -1
    for it in items[i0 + 1:]:
        if it.command == DO_CHANGE_SPEED:
            v = _speed_change(it, where)
            if v is not None:
                speed, sseq = v, it.seq
            continue
        if it.frame == FRAME_MISSION:
            continue  # other DO_ commands do not move the vehicle
        if it.command != NAV_WAYPOINT:
            break  # loiter, RTL, land: the coordinated legs are over
        if (len(nav) - 1 == uav.n_leg or (uav.run_out_m > 0 and len(nav) > 1)) and \
                (not speed_seq or sseq == speed_seq[-1]):
            # A waypoint after the target with no speed item of its own: the run-out beyond it, or
            # the way home of the end action (each UAV on its own layer before RTL), not a
            # coordinated leg.  Missions made with a run-out have one: where a leg is missing,
            # the run-out still ends the coordinated legs.
            break
        if speed is None:
            raise MissionFileError(f"{where}: item {it.seq} (NAV_WAYPOINT): no DO_CHANGE_SPEED setting a horizontal "
                                   f"speed (param1 = 0 airspeed or 1 ground speed, param2 > 0) before it after the "
                                   f"start (item {i0}); every leg of a coordinated mission sets its speed")
        nav.append(it)
        speeds.append(speed)
        speed_seq.append(sseq)
    if len(nav) < 2:
        raise MissionFileError(f"{where}: no NAV_WAYPOINT after the start waypoint (item {i0}): nothing to fly")
    lat = np.array([it.lat_deg for it in nav])
    lon = np.array([it.lon_deg for it in nav])
    e, n = frame.horizontal_to_enu(lat, lon)
    return MissionLegs(uav.name, mf.path, np.stack([e, n], axis=1), np.array([amsl(it) for it in nav]),
                       np.array([max(0.0, float(it.param2)) for it in nav]), np.array([it.seq for it in nav]),
                       np.array(speeds), np.array(speed_seq))


_SPEED_TYPES = {0: "airspeed", 1: "ground speed", 2: "climb speed", 3: "descent speed"}


def _speed_change(it, where: str) -> float | None:
    """The horizontal speed a DO_CHANGE_SPEED item sets, or None if it sets
    none, as ArduPilot and PX4 read the item.

    param1 is the speed type: 0 (airspeed) and 1 (ground speed) are the
    horizontal speed the model flies (no wind: the two are the same);
    2 and 3 (climb, descent) change only the vertical speed.  param2 is the
    speed; a value <= 0 (-1: "no change") keeps the speed in force (ArduPlane's
    -2, back to the default airspeed, is not known here: kept too, with a
    warning).  param4 ("relative") is ignored by both firmwares (ArduPilot
    does not read it, PX4 neither): param2 is flown as an absolute speed,
    with a warning."""
    st = it.param1
    kind = _SPEED_TYPES.get(int(st)) if math.isfinite(st) and float(st).is_integer() else None
    what = f"{where}: item {it.seq} (DO_CHANGE_SPEED)"
    if kind is None:
        warnings.warn(f"{what}: speed type param1 = {st:g} is none of 0 (airspeed), 1 (ground speed), 2 (climb), "
                      f"3 (descent); the autopilot ignores it, so does the re-fly", ValidationWarning, stacklevel=4)
        return None
    v = float(it.param2)
    if int(st) in (2, 3):
        log.info("%s: sets the %s (%g m/s), not the horizontal speed", what, kind, v)
        return None
    if not math.isfinite(v) or v <= 0:
        if math.isfinite(v) and abs(v + 2.0) < 1e-6:
            warnings.warn(f"{what}: param2 = -2 returns ArduPlane to its default airspeed (AIRSPEED_CRUISE), which "
                          f"is not known here; re-flown at the speed in force", ValidationWarning, stacklevel=4)
        return None  # -1, 0: no change
    if math.isfinite(it.param4) and it.param4 != 0:
        warnings.warn(f"{what}: param4 = {it.param4:g} (relative speed change) is ignored by ArduPilot and PX4; "
                      f"{v:g} m/s is flown as an absolute {kind}, as they do", ValidationWarning, stacklevel=4)
    return v


def _read_mission(uav: PlannedUav, plan: ValidationPlan) -> MissionFile:
    mf = read_mission_file(uav.mission_path, autopilot=uav.profile.autopilot)
    # The other rendering of the same mission, if the manifest lists it.
    man = next(m for m in plan.doc.missions.uavs if m.name == uav.name)
    for fmt, fname in man.files.items():
        other = plan.plan_dir / str(fname)
        if other == uav.mission_path or not other.is_file():
            continue
        try:
            of = read_mission_file(other, autopilot=uav.profile.autopilot)
        except MissionFileError as exc:
            warnings.warn(f"{exc} (validating {uav.mission_path.name})", MissionFilesDifferWarning, stacklevel=3)
            continue
        diff = first_difference(mf.items, of.items)
        if diff is not None:
            warnings.warn(f"{uav.name}: {uav.mission_path.name} and {other.name} hold different missions "
                          f"({diff}); validating {uav.mission_path.name}", MissionFilesDifferWarning, stacklevel=3)
    return mf


def _turn_timed(legs: MissionLegs, u: PlannedUav, wind) -> tuple[np.ndarray, np.ndarray | None]:
    """The speeds ``(n_leg,)`` at which the straight legs take as long as the fixed wing flying them
    with its turns (``flight.l1``, as the missions allowed for them: the manifest's ``turn_timing``),
    so the re-fly passes each waypoint when the aircraft would, and per leg the ratio of the
    commanded ground speed to that one (None, and the commanded speeds, without the allowance)."""
    turns = u.profile.turns
    if turns is None or legs.n_leg == 0:
        return legs.speeds_m_s, None
    try:
        passes = fly_l1(legs.points_m, legs.speeds_m_s, legs.accept_m, turns, wind)
    except WindError:
        return legs.speeds_m_s, None  # the straight re-fly names the leg the wind defeats
    dur = np.diff(passes)
    if not np.all(np.isfinite(dur)) or np.any(dur <= 0):
        warnings.warn(f"{legs.path}: {legs.uav}: flown with its turns it does not pass every waypoint; "
                      f"re-flown without the turns' time", ValidationWarning, stacklevel=3)
        return legs.speeds_m_s, None
    gs = leg_lengths_m(legs.points_m) / dur
    if wind is None:
        return gs, legs.speeds_m_s / gs
    w_al, w_cr = wind.leg_components(legs.points_m)
    gs_cmd = w_al + np.sqrt(np.maximum(legs.speeds_m_s ** 2 - w_cr ** 2, 0.0))
    return leg_airspeeds_m_s(gs, w_al, w_cr), gs_cmd / gs


def refly_plan(plan: ValidationPlan, model: ReflyModel = ReflyModel()) -> tuple[Timeline, list[MissionLegs]]:
    """Fly every UAV's mission file (see :class:`ReflyModel`).

    Returns the timeline (rows at ``k·dt_s`` while flying, as
    ``timeline.csv``, plus one at each waypoint and at the exact arrival;
    time 0 = the start waypoint) and the legs read from the files.
    """
    dt = plan.dt_s if model.dt_s is None else model.dt_s
    tracks, all_legs = [], []
    for u in plan.uavs:
        mf = _read_mission(u, plan)
        legs = mission_legs(mf, u, plan.frame)
        all_legs.append(legs)
        # A fixed wing holds the commanded airspeed: in wind its ground speed follows; a multicopter
        # holds the commanded ground speed, whatever the wind.
        wind = plan.wind if u.profile.fixed_wing else None
        if model.turn_radius_m is not None and u.profile.fixed_wing:
            tr, arrival = fly_turning(legs.points_m, legs.speeds_m_s, legs.accept_m, legs.alt_m, model.turn_radius_m,
                                      dt, accel_limit_m_s2=model.accel_limit_m_s2, substep_s=model.substep_s, wind=wind)
            if arrival is None:
                warnings.warn(f"{legs.path}: {legs.uav}: the re-fly with a turn radius of {model.turn_radius_m:g} m "
                              f"did not reach the target; the timeline ends where it stopped", ValidationWarning,
                              stacklevel=2)
        else:
            if model.turn_radius_m is not None:
                log.info("%s: %s is not a fixed-wing profile; the turn radius is not used", u.name, u.profile.name)
            # The flight model's constant law: each leg at its DO_CHANGE_SPEED, entered at the acceleration limit.
            speeds, ratio = _turn_timed(legs, u, wind)
            flight = Flight.constant(legs.points_m, speeds, accel_limit_m_s2=model.accel_limit_m_s2,
                                     alt_m=legs.alt_m, wind=wind, who=f"{legs.path.name}: {legs.uav}")
            tr, arrival = flight.track(dt, waypoint_rows=True), flight.arrival_s
            if ratio is not None:  # the aircraft flies its commanded airspeed; the turns take the time
                tr["speed_m_s"] = tr["speed_m_s"] * ratio[np.clip(tr["leg"].astype(int), 0, legs.n_leg - 1)]
        log.info("%s: re-flown %s: %d legs, arrival %s s", u.name, legs.path.name, legs.n_leg,
                 "none" if arrival is None else f"{arrival:.2f}")
        tracks.append(tr)
    return Timeline.from_tracks(plan.names, tracks, plan.frame), all_legs
