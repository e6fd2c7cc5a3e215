"""Build the missions of a plan: one :class:`~.items.Mission` per UAV.

Each leg's DO_CHANGE_SPEED is the flight model's mean leg speed (leg length
/ planned leg duration, :func:`uavmission.flight.mean_leg_speeds`), so a
vehicle holding it reaches every waypoint at the planned time.  That is a
ground speed: multicopter profiles (DO_CHANGE_SPEED type 1) command it as it
is.  Fixed-wing profiles hold an airspeed (type 0), so in the plan's wind
(``PlanDocument.wind``) each leg commands the airspeed whose ground speed on
the leg's track is that mean (:func:`leg_speeds_m_s`); the profile's airspeed
limits are checked on those values.

A fixed wing cannot turn on the spot at a waypoint as the timeline does: it
switches legs at its acceptance radius and turns at its bank limit, overshooting
a sharp corner (the more in a tailwind) or cutting a shallow one.  Where the
profile models its turns (:attr:`.VehicleProfile.turns`, ArduPlane's L1) and
``MissionOptions.turn_timing`` is on, each leg's airspeed is then set so that the
aircraft flown so (:func:`uavmission.flight.l1.turn_compensated_airspeeds`, in the
plan's wind) passes every waypoint, the target above all, at its planned time
(:func:`turn_timed_speeds`).  The layout is described in :mod:`.items`.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import MissionError
from ..errors import RunOutWarning, TurnTimingWarning, WindError
from ..flight import UniformWind, as_wind, leg_airspeeds_m_s, mean_leg_speeds
from ..flight.l1 import TARGET_MISS_TOL_M, WAYPOINT_TIME_TOL_S, fly_l1, turn_compensated_airspeeds
from ..frame import EnuFrame
from ..plandir import PlanDocument, UavRecord
from .items import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_MISSION, NAV_DELAY, NAV_LOITER_UNLIM,
                    NAV_RETURN_TO_LAUNCH, NAV_TAKEOFF, NAV_WAYPOINT, Mission, MissionItem, as_float32, deg_to_e7, e7_to_deg)
from .profiles import ALT_FRAMES, MissionOptions, VehicleProfile

__all__ = ["build_mission", "build_missions", "check_leg_speeds", "leg_speeds_m_s", "run_out_length_m",
           "turn_timed_speeds", "turn_timing_miss"]

#: Off the planned time over the target by more than this after the turn allowance: a warning.
TURN_TIMING_WARN_S = 0.5


# plan.json rounds times to 1e-6 s and positions to 1e-3 m: a leg planned at a speed
# limit can come out this far beyond it, and is flown at the limit.
_ROUNDING_M_S = 1e-3


def check_leg_speeds(uav: str, speeds: np.ndarray, prof: VehicleProfile) -> np.ndarray:
    """Every leg speed ``(n_leg,)`` within the profile's limits, as float32
    (what the autopilot receives); returns them, one within
    ``_ROUNDING_M_S`` of a limit set on it."""
    speeds = np.where(np.abs(speeds - prof.speed_max_m_s) <= _ROUNDING_M_S,
                      np.minimum(speeds, prof.speed_max_m_s), speeds)
    speeds = np.where(np.abs(speeds - prof.speed_min_m_s) <= _ROUNDING_M_S,
                      np.maximum(speeds, prof.speed_min_m_s), speeds)
    for k, v in enumerate(speeds):
        v32 = as_float32(v)
        if v32 < as_float32(prof.speed_min_m_s) or v32 > as_float32(prof.speed_max_m_s):
            side, lim, par = (("below", prof.speed_min_m_s, prof.speed_min_param) if v32 < prof.speed_min_m_s
                              else ("above", prof.speed_max_m_s, prof.speed_max_param))
            raise MissionError(
                f"{uav} leg {k + 1} of {len(speeds)}: speed {v:.2f} m/s is {side} the {prof.name} limit {par} = {lim:g} m/s "
                f"(allowed {prof.speed_min_m_s:g}..{prof.speed_max_m_s:g} m/s; override with "
                f"--speed-min/--speed-max or [mission] speed_min_m_s/speed_max_m_s if the vehicle is set up so)")
    return speeds


def leg_speeds_m_s(u: UavRecord, prof: VehicleProfile, wind: UniformWind | None) -> np.ndarray:
    """The DO_CHANGE_SPEED value of each leg ``(n_leg,)`` of ``u``: the mean
    ground speed (leg length / planned duration), or for a fixed-wing profile
    in ``wind`` the airspeed that flies it on the leg's track,
    ``va = sqrt((gs − w_along)² + w_cross²)``."""
    _, _, speeds = mean_leg_speeds(u.points_m, u.t_s)
    wind = as_wind(wind)
    if wind is None or not prof.fixed_wing:
        return speeds
    air = leg_airspeeds_m_s(speeds, *wind.leg_components(u.points_m))
    bad = np.flatnonzero(~np.isfinite(air))
    if bad.size:
        k = int(bad[0])
        raise WindError(f"{u.name} leg {k + 1} of {air.size}: its planned ground speed {speeds[k]:.2f} m/s is not above "
                        f"the tailwind of the plan's wind {wind.text()}; no airspeed flies it (re-plan)")
    return air


def turn_timed_speeds(u: UavRecord, prof: VehicleProfile, speeds_m_s: np.ndarray,
                      wind: UniformWind | None) -> np.ndarray:
    """The leg airspeeds ``(n_leg,)`` of ``u`` that allow for its turns (see the module
    docstring), from the straight legs' ``speeds_m_s (n_leg,)``, within the profile's limits;
    a :class:`~uavmission.errors.TurnTimingWarning` when the target is still passed more than
    :data:`TURN_TIMING_WARN_S` off the plan."""
    return _turn_timed(u, prof, speeds_m_s, wind)[0]


def _turn_timed(u: UavRecord, prof: VehicleProfile, speeds_m_s: np.ndarray,
                wind: UniformWind | None) -> tuple[np.ndarray, float]:
    """:func:`turn_timed_speeds` and how far off the plan the target is passed (s)."""
    t_s = np.asarray(u.t_s, dtype=float)
    accept = np.full(t_s.size, float(prof.acceptance_radius_m))
    va, passes = turn_compensated_airspeeds(u.points_m, t_s, np.asarray(speeds_m_s, dtype=float), accept,
                                            (prof.speed_min_m_s, prof.speed_max_m_s), prof.turns, wind)
    if not np.all(np.isfinite(passes)):
        _turn_warn(f"{u.name}: flown with its turns ({prof.name}: bank {prof.roll_limit_deg:g}°, L1 period "
                   f"{prof.l1_period_s:g} s), it does not come near every waypoint; its legs keep the straight "
                   f"legs' speeds")
        return np.asarray(speeds_m_s, dtype=float), 0.0
    off = float(passes[-1] - t_s[-1])
    err = np.abs(passes[:-1] - t_s[:-1])
    k = int(np.argmax(err)) if err.size else 0
    if abs(off) <= TURN_TIMING_WARN_S and err.size and err[k] > WAYPOINT_TIME_TOL_S:
        _turn_warn(f"{u.name}: to pass the target on time with its turns ({prof.name}: bank "
                   f"{prof.roll_limit_deg:g}°, L1 period {prof.l1_period_s:g} s) within "
                   f"{prof.speed_min_m_s:g}..{prof.speed_max_m_s:g} m/s, it passes its waypoint {k} after the start "
                   f"{passes[k] - t_s[k]:+.1f} s off its planned time (a sharp turn onto a short leg; re-plan "
                   f"with gentler corners, or wider limits)")
    miss = np.empty(t_s.size)
    fly_l1(u.points_m, va, accept, prof.turns, wind, miss_m=miss)
    if not miss[-1] <= TARGET_MISS_TOL_M:
        pts = np.asarray(u.points_m, dtype=float)
        final_m = float(np.hypot(*(pts[-1] - pts[-2])))
        _turn_warn(f"{u.name}: flown with its turns ({prof.name}: bank {prof.roll_limit_deg:g}°, L1 period "
                   f"{prof.l1_period_s:g} s), it passes {miss[-1]:.0f} m from the target: its final leg of "
                   f"{final_m:.0f} m is too short to settle on the approach line after the turn onto it "
                   f"(re-plan with gentler corners or a longer final leg)")
    if abs(off) > TURN_TIMING_WARN_S:
        _turn_warn(f"{u.name}: its turns at the waypoints ({prof.name}: bank {prof.roll_limit_deg:g}°, L1 period "
                   f"{prof.l1_period_s:g} s) cost time its leg speeds cannot make up within "
                   f"{prof.speed_min_m_s:g}..{prof.speed_max_m_s:g} m/s: it passes the target {off:+.1f} s off "
                   f"the planned {t_s[-1]:.1f} s (re-plan with gentler corners, or wider limits)")
    return va, off


def _mission_speeds(u: UavRecord, options: MissionOptions, wind: UniformWind | None) -> tuple[np.ndarray, float]:
    """The legs' speeds ``(n_leg,)`` and the target pass's offset from the plan (s)."""
    prof = options.profile
    speeds = check_leg_speeds(u.name, leg_speeds_m_s(u, prof, wind), prof)
    if options.turn_timing and prof.turns is not None and len(u.t_s) > 1:
        return _turn_timed(u, prof, speeds, wind)
    return speeds, 0.0


def turn_timing_miss(missions: list[Mission], tolerance_s: float) -> str | None:
    """Why ``missions`` flown with their turns miss the arrival tolerance (their predicted target
    passes more than ``tolerance_s`` apart: which UAVs, how far off), or None."""
    off = [m.target_pass_off_s for m in missions]
    if len(off) < 2 or max(off) - min(off) <= tolerance_s:
        return None
    late, early = int(np.argmax(off)), int(np.argmin(off))
    m = missions[late]
    return (f"arrival tolerance: flown with its turns ({m.profile.name}: bank {m.profile.roll_limit_deg:g}°, "
            f"L1 period {m.profile.l1_period_s:g} s) at speeds within its limits, {m.uav} passes the target "
            f"{off[late]:+.1f} s and {missions[early].uav} {off[early]:+.1f} s off the planned "
            f"{m.arrival_s:.1f} s: {max(off) - min(off):.1f} s apart, more than arrival_tolerance_s = "
            f"{tolerance_s:g} s; re-plan with gentler corners, longer final legs or wider speed limits")


def _turn_warn(text: str) -> None:
    warnings.warn(text, TurnTimingWarning, stacklevel=5)


def _target_alt_m(u: UavRecord, rank: int, options: MissionOptions, layer_base_m: float | None) -> float:
    if options.target_layer_m <= 0:
        return u.alt_m
    return (u.alt_m if layer_base_m is None else max(u.alt_m, layer_base_m)) + rank * options.target_layer_m


def _warn(text: str) -> None:
    warnings.warn(text, RunOutWarning, stacklevel=3)


def run_out_length_m(u: UavRecord, prof: VehicleProfile, final_speed_m_s: float) -> float:
    """The run-out of ``u``'s mission beyond its target: what the profile needs
    (:meth:`.VehicleProfile.run_out_m`), cut to the room the plan recorded clear of terrain
    (``run_out_clear_m``); 0 with a warning when that room cannot hold one that outlasts the
    acceptance radius (the vehicle then turns away before the target, as without one)."""
    need = prof.run_out_m(final_speed_m_s)
    room = u.run_out_clear_m
    if room is None:
        _warn(f"{u.name}: plan.json records no clear run-out beyond the target (a plan made before it did); "
              f"no run-out waypoint: the vehicle takes the target as reached up to {prof.acceptance_radius_m:g} m "
              f"early and turns away (re-plan for one)")
        return 0.0
    if room >= need:
        return need
    least = 1.5 * prof.acceptance_radius_m + 10.0
    if room < least:
        _warn(f"{u.name}: beyond the target its approach line comes within the margin of terrain or the map's "
              f"edge after {room:.0f} m (a run-out needs {need:.0f} m, at least {least:.0f} m); no run-out waypoint: "
              f"the vehicle takes the target as reached up to {prof.acceptance_radius_m:g} m early and turns away")
        return 0.0
    _warn(f"{u.name}: the run-out beyond the target is cut to {room:.0f} m by terrain or the map's edge "
          f"({need:.0f} m wanted); the vehicle may turn before it is fully past the target")
    return float(room)


def _run_out_point(u: UavRecord, frame: EnuFrame, length_m: float) -> tuple[float, float]:
    """Lat/lon ``length_m`` beyond the target on the line of the final leg."""
    p = u.points_m
    d = p[-1] - p[-2]
    e, n = p[-1] + d / float(np.hypot(*d)) * length_m
    lat, lon = frame.horizontal_to_geodetic(float(e), float(n))
    return e7_to_deg(deg_to_e7(float(lat))), e7_to_deg(deg_to_e7(float(lon)))


def build_mission(u: UavRecord, rank: int, options: MissionOptions, *, layer_base_m: float | None = None,
                  wind: UniformWind | None = None, frame: EnuFrame | None = None) -> Mission:
    """The mission of UAV ``u``, the ``rank``-th of its plan.

    ``layer_base_m``: altitude (AMSL) of the lowest layer at the target (the
    highest flight altitude of the team, so layers never coincide when UAVs
    fly at different altitudes); UAV ``rank`` reaches the target at
    ``layer_base_m + rank * target_layer_m``.  Default: its own altitude.
    ``wind``: the plan's (fixed-wing legs then command airspeeds,
    :func:`leg_speeds_m_s`).  ``frame``: the plan's ENU frame, which places the run-out
    waypoint (none without it).
    """
    prof = options.profile
    speeds, pass_off_s = _mission_speeds(u, options, wind)
    # On MAVLink's 1e-7 degree grid, so every rendering carries the same value.
    lat = [e7_to_deg(deg_to_e7(p.lat_deg)) for p in u.waypoints]
    lon = [e7_to_deg(deg_to_e7(p.lon_deg)) for p in u.waypoints]
    t = [p.t_s for p in u.waypoints]
    alt_amsl, home_alt = u.alt_m, u.home_alt_m
    frame_id = ALT_FRAMES[options.alt_frame]

    def z(a_amsl: float) -> float:
        return a_amsl - home_alt if options.alt_frame == "rel" else a_amsl

    # PX4 reads param 4 as a yaw to turn to; NaN keeps its heading mode.
    yaw = math.nan if prof.autopilot == "px4" else 0.0
    items: list[dict] = []
    if prof.home_at_seq0:
        items.append(dict(command=NAV_WAYPOINT, frame=FRAME_GLOBAL, lat_deg=lat[0], lon_deg=lon[0],
                          alt_m=home_alt, kind="home", current=1))
    if options.takeoff:
        items.append(dict(command=NAV_TAKEOFF, frame=frame_id, param1=prof.takeoff_pitch_deg, param4=yaw,
                          lat_deg=lat[0], lon_deg=lon[0], alt_m=z(alt_amsl), kind="takeoff"))
    items.append(dict(command=NAV_WAYPOINT, frame=frame_id, param2=prof.acceptance_radius_m, param4=yaw,
                      lat_deg=lat[0], lon_deg=lon[0], alt_m=z(alt_amsl), kind="start", leg=None, t_s=t[0]))
    if options.start_delay_utc is not None:
        # ArduPilot AP_Mission::mavlink_int_to_mission_cmd (MAV_CMD_NAV_DELAY): param1 the delay in seconds
        # (float), param2..4 the UTC hour, minute, second (uint8); ModeAuto::do_nav_delay takes param1 <= 0
        # as "absolute time": AP_RTC::get_time_utc(hour, min, sec, 0), the next such time of day.
        h, mi, sec = options.start_delay_utc
        items.append(dict(command=NAV_DELAY, frame=FRAME_MISSION, param1=-1.0, param2=float(h), param3=float(mi),
                          param4=float(sec), kind="delay", leg=None, t_s=t[0]))
    start_index = len(items)
    n_leg = len(t) - 1
    target_alt = _target_alt_m(u, rank, options, layer_base_m)
    for k in range(n_leg):
        items.append(dict(command=DO_CHANGE_SPEED, frame=FRAME_MISSION, param1=float(prof.speed_type),
                          param2=float(speeds[k]), param3=-1.0, param4=0.0, kind="speed", leg=k, t_s=t[k]))
        last = k == n_leg - 1
        items.append(dict(command=NAV_WAYPOINT, frame=frame_id, param2=prof.acceptance_radius_m, param4=yaw,
                          lat_deg=lat[k + 1], lon_deg=lon[k + 1], alt_m=z(target_alt if last else alt_amsl),
                          kind="target" if last else "waypoint", leg=k, t_s=t[k + 1]))
    run_out = 0.0
    if options.run_out and frame is not None:
        # The final leg's ground speed, flown on over the target (no speed item of its own).
        run_out = run_out_length_m(u, prof, float(mean_leg_speeds(u.points_m, u.t_s)[2][-1]))
        if run_out > 0:
            items.append(dict(items[-1], **dict(zip(("lat_deg", "lon_deg"), _run_out_point(u, frame, run_out))),
                              kind="run_out", leg=None, t_s=None))
    if options.end_action == "loiter":
        # Layered altitudes: UAVs arriving together stay apart vertically.
        items.append(dict(command=NAV_LOITER_UNLIM, frame=frame_id, param3=prof.loiter_radius_m, param4=yaw,
                          lat_deg=lat[-1], lon_deg=lon[-1], alt_m=z(target_alt), kind="loiter"))
    elif options.end_action == "rtl":
        # Home first at the UAV's own layer, then RTL over it: the team does not come home on one
        # altitude (ArduPilot's RTL_ALTITUDE / RTL_ALT and PX4's RTL_RETURN_ALT are one per vehicle type).
        items.append(dict(command=NAV_WAYPOINT, frame=frame_id, param2=prof.acceptance_radius_m, param4=yaw,
                          lat_deg=lat[0], lon_deg=lon[0], alt_m=z(target_alt), kind="return"))
        items.append(dict(command=NAV_RETURN_TO_LAUNCH, frame=FRAME_MISSION, kind="rtl"))
    # Floats as MAVLink carries them (float32), so every file and the upload
    # hold the same values, and text renderings round-trip exactly.
    for d in items:
        for key in ("param1", "param2", "param3", "param4", "alt_m"):
            if key in d and not math.isnan(d[key]):
                d[key] = as_float32(d[key])
    mitems = tuple(MissionItem(seq=i, **d) for i, d in enumerate(items))
    return Mission(uav=u.name, sysid=u.sysid, profile=prof, alt_frame=options.alt_frame, home_lat_deg=lat[0],
                   home_lon_deg=lon[0], home_alt_m=home_alt, items=mitems, start_seq=start_index,
                   arrival_s=t[-1], start_s=t[0], leg_speeds_m_s=tuple(float(v) for v in speeds),
                   start_delay_utc=options.start_delay_utc, run_out_m=run_out, target_pass_off_s=pass_off_s)


def build_missions(doc: PlanDocument, options: MissionOptions) -> list[Mission]:
    """Every UAV's mission of a plan (names and system ids are unique and
    file-safe: :class:`~uavmission.plandir.PlanDocument` checks them)."""
    base = max(u.alt_m for u in doc.uavs)
    wind = doc.planned_wind
    frame = doc.enu_frame()
    return [build_mission(u, j, options, layer_base_m=base, wind=wind, frame=frame) for j, u in enumerate(doc.uavs)]
