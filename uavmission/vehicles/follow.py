"""The mission-following half of a flying loopback vehicle, shared by every flight model.

:class:`MissionFollower` reads the uploaded mission as the firmware's vehicle
stores it and decides what to fly; a subclass (:class:`~.flying.PointMass`,
:class:`~.jsbsim.JsbsimPlane`, :class:`~.jsbsim.JsbsimCopter`) flies it.  In
AUTO/Mission, armed and in the air, it flies the current mission item:

* NAV_WAYPOINT: towards the waypoint; reached within the acceptance radius
  (the item's param2, else the vehicle's WP_RADIUS / NAV_ACC_RAD, else 30 m)
  or when it passes the line through the waypoint square to the leg
  (ArduPlane's ``verify_nav_wp``: ``Location::past_interval_finish_line``),
  then MISSION_ITEM_REACHED and the next item;
* DO_CHANGE_SPEED: takes the speed at once (type 0 airspeed, type 1 ground
  speed) and goes on — so, as on ArduPlane, the mission's own speed items
  take over again at each leg; the same command by COMMAND_LONG is accepted
  within the vehicle's speed limits and refused (MAV_RESULT_FAILED) outside
  them (ArduPlane ``Plane::do_change_speed`` ignores an airspeed outside
  AIRSPEED_MIN..AIRSPEED_MAX);
* NAV_LOITER_UNLIM / NAV_RTL: flies to the point (home for RTL) and circles it;
* NAV_DELAY: circles the last waypoint until the firmware's vehicle ends the
  delay (:meth:`~.base.SimVehicle.mission_tick`) and makes the next item current.

Out of AUTO, in the air, ``hold`` says what it does: ``"straight"`` keeps its course and
speed (the tests' teams, released within seconds); ``"circle"`` circles (a copter hovers) where
it was when it began holding, as ArduPlane LOITER, ArduCopter LOITER/GUIDED and PX4 Hold do;
``"freeze"`` stops the flight model's clock — the aircraft stays where it is, heading
``start_heading_deg`` at its speed, as the plan's own start assumes (over the start point,
along the first leg), until a mission releases it (``uavmission sim``'s default: a loiter's
turn back onto the first leg would cost seconds the plan does not have).

**Altitudes.** Every NAV item's altitude is flown in the item's frame:
MAV_FRAME_GLOBAL(_INT) (0, 5) above mean sea level, MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)
(3, 6) above the vehicle's home; the terrain frames (10, 11) would need a terrain
model the vehicle does not have and are flown above home (uavmission's missions do
not write them: ``missions.profiles.ALT_FRAMES``).  Along a leg the altitude demand slopes from
the last waypoint's altitude to the next one's in proportion to the distance flown (ArduPlane
``Plane::setup_glide_slope`` / ``set_offset_altitude_location`` above 20 m; ArduCopter's
waypoint legs are straight lines in 3-D), so a waypoint reached at its acceptance radius is
passed near its own altitude; NAV_LOITER_UNLIM and NAV_TAKEOFF take theirs at once, NAV_RTL keeps
the altitude it has (ArduPlane ``RTL_ALTITUDE = -1``).  The climb and sink rates are bounded by
the model.

**Time.** ``speedup`` runs the flight model that many times faster than the
vehicle's loop (the MAVLink side keeps real time: its protocol timeouts, the
HEARTBEAT).  Each call integrates ``speedup × dt`` seconds of flight (``dt``
capped at 0.2 s, as a late tick would otherwise jump), in sub-steps of the
model's ``substep_s``.  ``sim_time_s`` is the flight model's clock; GLOBAL_POSITION_INT's
``time_boot_ms`` counts it.

Positions are kept in a local tangent plane at home on the WGS 84 ellipsoid
(meridian and prime-vertical radii of curvature), independent of
``uavmission.frame``.  At ``telemetry_hz`` (real time) it streams
GLOBAL_POSITION_INT (ground velocity, heading, ``alt`` AMSL and ``relative_alt``
above home), VFR_HUD (airspeed) and ATTITUDE.  ``track`` records ``(t_s, lat_deg,
lon_deg, current_seq)`` (monotonic time) per tick for the tests' separation checks;
``samples`` a :class:`Sample` (flight-model time, altitude, airspeed) per sub-step; ``record=False``
keeps neither (``uavmission sim``, which may run for hours).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from .base import MISSION, RESULT_ACCEPTED, RESULT_FAILED, SimVehicle

__all__ = ["MissionFollower", "NavTarget", "Sample", "item_alt_amsl_m"]

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_RTL, NAV_TAKEOFF, NAV_DELAY, DO_CHANGE_SPEED = 16, 17, 20, 22, 93, 178
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
AMSL_FRAMES = (0, 5)  # MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT
RELATIVE_FRAMES = (3, 6, 10, 11)  # GLOBAL_RELATIVE_ALT(_INT); the terrain frames flown above home (no terrain model)
_A, _F = 6378137.0, 1 / 298.257223563  # WGS 84
_E2 = _F * (2 - _F)


def _radii(lat_deg: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature (m) at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - _E2 * s * s)
    return _A * (1 - _E2) / w ** 3, _A / w


def _deg(v: float) -> float:
    return v / 1e7 if abs(v) > 360 else float(v)  # MISSION_ITEM_INT int32 1e-7°, or degrees


def item_alt_amsl_m(fields: dict, home_alt_m: float) -> float | None:
    """The altitude above mean sea level of a stored item's fields, by its frame (None: no altitude)."""
    frame, z = int(fields.get("frame", 0)), float(fields.get("z", 0.0))
    if not math.isfinite(z):
        return None
    if frame in AMSL_FRAMES:
        return z
    if frame in RELATIVE_FRAMES:
        return home_alt_m + z
    return None


@dataclass(frozen=True)
class NavTarget:
    """What to fly this sub-step: towards ``point`` (east, north m) from ``prev`` (the leg's start,
    None: straight at it) at ``alt_m`` AMSL; ``point`` None: hold the course."""

    point: tuple[float, float] | None
    prev: tuple[float, float] | None
    alt_m: float


@dataclass(frozen=True)
class Sample:
    """One tick of a flight: the flight model's time and state."""

    sim_t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    airspeed_m_s: float
    ground_speed_m_s: float
    seq: int


@dataclass
class MissionFollower:
    """The mission logic; subclasses fly it (:meth:`_fly`) and say where they are."""

    wind_east_m_s: float = 0.0
    wind_north_m_s: float = 0.0
    start: tuple[float, float] | None = None   # (lat, lon) where it is at first; default: home
    start_alt_m: float | None = None            # AMSL altitude at first; default: home's
    airspeed_m_s: float = 15.0                   # the speed it flies until a DO_CHANGE_SPEED
    speed_limits_m_s: tuple[float, float] = (9.0, 22.0)
    telemetry_hz: float = 5.0
    speedup: float = 1.0
    hold_radius_m: float = 60.0                 # circling out of AUTO and on NAV_LOITER/RTL/DELAY
    hold: str = "straight"                      # out of AUTO: "straight", "circle" or "freeze" (above)
    start_heading_deg: float = 0.0              # clockwise from north, at first
    track: list = field(default_factory=list)
    samples: list = field(default_factory=list)
    record: bool = True                         # keep track and samples (False: a long-running sim)
    _init: bool = False

    substep_s = 0.05  # the flight model's integration step (s of its own time)

    # ------------------------------------------------------------ what a flight model provides
    def _start_model(self, v: SimVehicle, alt_m: float) -> None:
        """Set the model up at ``(self.e, self.n)``, ``alt_m``, heading ``self.heading``, airspeed ``self.va``."""
        raise NotImplementedError

    def _fly(self, dt: float, target: NavTarget) -> None:
        """Fly ``dt`` seconds of model time towards ``target``; update e, n, alt_m, heading, ground, va."""
        raise NotImplementedError

    def _set_speed(self, speed_type: int, speed: float) -> None:
        """DO_CHANGE_SPEED (type 0 airspeed, 1 ground speed) of ``speed`` m/s > 0."""
        raise NotImplementedError

    def attitude(self) -> tuple[float, float, float, float, float, float]:
        """(roll, pitch, yaw rad; roll, pitch, yaw rates rad/s) for ATTITUDE."""
        return 0.0, 0.0, self.heading, 0.0, 0.0, 0.0

    def throttle_pct(self) -> int:
        return 50

    # ------------------------------------------------------------ frame
    def _setup(self, v: SimVehicle) -> None:
        self.lat0, self.lon0 = v.home[0], v.home[1]
        self.m_r, self.n_r = _radii(self.lat0)
        lat, lon = self.start if self.start is not None else (self.lat0, self.lon0)
        self.e, self.n = self._enu(lat, lon)
        self.va = self.airspeed_m_s
        self.heading = math.radians(self.start_heading_deg)  # rad, clockwise from north
        self.ground = (0.0, 0.0)
        self.climb_m_s = 0.0
        self.alt_m = float(v.home[2] if self.start_alt_m is None else self.start_alt_m)
        self.alt_cmd_m = self.alt_m
        self.next_telemetry = 0.0
        self.prev_wp: tuple[float, float] | None = (self.e, self.n)
        self.prev_alt_m = self.alt_m  # the altitude of the leg's start (its waypoint's)
        self.hold_at: tuple[float, float] | None = None
        self.sim_time_s = 0.0
        self.wall_flown_s = 0.0
        self.t0 = time.monotonic()
        self._start_model(v, self.alt_m)
        self._init = True

    def _enu(self, lat: float, lon: float) -> tuple[float, float]:
        return (math.radians(lon - self.lon0) * self.n_r * math.cos(math.radians(self.lat0)),
                math.radians(lat - self.lat0) * self.m_r)

    def _geo(self, e: float, n: float) -> tuple[float, float]:
        return (self.lat0 + math.degrees(n / self.m_r),
                self.lon0 + math.degrees(e / (self.n_r * math.cos(math.radians(self.lat0)))))

    # ------------------------------------------------------------ the hooks
    def handle_command(self, v: SimVehicle, command: int, p: list[float]) -> int | None:
        """DO_CHANGE_SPEED by COMMAND_LONG (None: not ours)."""
        if command != DO_CHANGE_SPEED:
            return None
        speed = float(p[1])
        lo, hi = self.speed_limits_m_s
        if not (math.isfinite(speed) and lo <= speed <= hi):
            return RESULT_FAILED
        self._set_speed(int(p[0]), speed)
        return RESULT_ACCEPTED

    def step(self, v: SimVehicle, now_s: float, dt_s: float) -> None:
        if not self._init:
            self._setup(v)
        since = v.taking_off_since
        if since is not None and now_s - since >= 0.2:
            v.takeoff_complete()
        flying = v.armed and not v.landed
        dt = min(max(dt_s, 0.0), 0.2) * self.speedup
        if flying and self.hold == "freeze" and not v.is_auto():
            dt = 0.0  # held as it is: the model's clock stands still
        elif flying:
            self.wall_flown_s += max(dt_s, 0.0)  # against sim_time_s: whether the model keeps up
        while flying and dt > 1e-9:
            h = min(dt, self.substep_s)
            if v.is_auto():
                self.hold_at = None
                self._auto(v, h)
            else:
                self._hold(h)
            self.sim_time_s += h
            dt -= h
            if self.record:  # every sub-step: as dense at any speedup and however late the tick
                lat, lon = self._geo(self.e, self.n)
                self.samples.append(Sample(self.sim_time_s, lat, lon, self.alt_m, self.va,
                                           math.hypot(*self.ground), v.current_seq))
        if flying and self.record:
            lat, lon = self._geo(self.e, self.n)
            self.track.append((now_s, lat, lon, v.current_seq))
        if now_s >= self.next_telemetry:
            self.next_telemetry = now_s + 1.0 / self.telemetry_hz
            self._telemetry(v)

    # ------------------------------------------------------------ the mission
    def _hold(self, dt: float) -> None:
        if self.hold != "circle":
            self._fly(dt, NavTarget(None, None, self.alt_cmd_m))
            return
        if self.hold_at is None:
            self.hold_at = (self.e, self.n)
        self._circle(dt, self.hold_at, self.alt_cmd_m)

    def _auto(self, v: SimVehicle, dt: float) -> None:
        seq = v.current_seq
        if seq >= v.item_count(MISSION):
            self._fly(dt, NavTarget(None, None, self.alt_cmd_m))
            return
        f = v.item_fields(seq, MISSION)
        cmd = f["command"]
        if cmd == DO_CHANGE_SPEED:
            if float(f["param2"]) > 0:
                self._set_speed(int(f["param1"]), float(f["param2"]))
            self._advance(v, seq, reached=False)
            return
        alt = item_alt_amsl_m(f, v.home[2])
        if cmd in (NAV_TAKEOFF, NAV_LOITER_UNLIM) and alt is not None:
            self.alt_cmd_m = alt
        if cmd in (NAV_WAYPOINT, NAV_TAKEOFF):
            if seq == 0 and v.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:  # ArduPilot's item 0 is home: not flown
                self._advance(v, seq, reached=False)
                return
            wp = self._enu(_deg(f["x"]), _deg(f["y"]))
            if cmd == NAV_WAYPOINT and alt is not None:
                self.alt_cmd_m = self._slope_alt_m(wp, alt)
            radius = float(f.get("param2") or 0.0) or float(v.params.get("WP_RADIUS", v.params.get("NAV_ACC_RAD", 30.0)))
            if cmd == NAV_TAKEOFF or self._reached(wp, radius):
                self.prev_wp = wp
                self.prev_alt_m = self.alt_cmd_m if alt is None else alt
                self._advance(v, seq, reached=True)
                return
            self._fly(dt, NavTarget(wp, self.prev_wp, self.alt_cmd_m))
            return
        if cmd == NAV_DELAY:  # the vehicle's mission_tick ends it; hold by circling meanwhile
            if self.prev_wp is None:
                self.prev_wp = (self.e, self.n)
            self._circle(dt, self.prev_wp, self.alt_cmd_m)
            return
        if cmd in (NAV_LOITER_UNLIM, NAV_RTL):
            centre = self._enu(v.home[0], v.home[1]) if cmd == NAV_RTL else self._enu(_deg(f["x"]), _deg(f["y"]))
            self._circle(dt, centre, self.alt_cmd_m)
            return
        self._advance(v, seq, reached=False)  # other DO_ items: nothing to fly

    def _slope_alt_m(self, wp: tuple[float, float], alt_m: float) -> float:
        """The altitude demand on the leg to ``wp`` (at ``alt_m``): the leg's start altitude moved
        towards ``alt_m`` in proportion to the distance flown along the leg."""
        if self.prev_wp is None:
            return alt_m
        le, ln = wp[0] - self.prev_wp[0], wp[1] - self.prev_wp[1]
        length2 = le * le + ln * ln
        if length2 < 1.0:
            return alt_m
        done = ((self.e - self.prev_wp[0]) * le + (self.n - self.prev_wp[1]) * ln) / length2
        return self.prev_alt_m + (alt_m - self.prev_alt_m) * max(0.0, min(1.0, done))

    def _advance(self, v: SimVehicle, seq: int, *, reached: bool) -> None:
        if reached:
            v.reached(seq)
        v.change_current(seq + 1)

    def _reached(self, wp: tuple[float, float], radius: float) -> bool:
        de, dn = wp[0] - self.e, wp[1] - self.n
        if math.hypot(de, dn) <= radius:
            return True
        if self.prev_wp is None:
            return False
        le, ln = wp[0] - self.prev_wp[0], wp[1] - self.prev_wp[1]
        return le * -de + ln * -dn > 0  # past the line through wp square to the leg

    def _circle(self, dt: float, centre: tuple[float, float], alt_m: float) -> None:
        """Circle ``centre`` clockwise at ``hold_radius_m`` (0: hover over it), chasing a point ahead on the circle."""
        radius = self.hold_radius_m
        de, dn = self.e - centre[0], self.n - centre[1]
        r = math.hypot(de, dn)
        if radius <= 0 or r > 1.5 * radius:
            self._fly(dt, NavTarget(centre, None, alt_m))
            return
        ang = math.atan2(de, dn) + math.pi / 2  # tangent, clockwise
        ahead = (centre[0] + radius * math.sin(ang + 0.3), centre[1] + radius * math.cos(ang + 0.3))
        self._fly(dt, NavTarget(ahead, None, alt_m))

    def _telemetry(self, v: SimVehicle) -> None:
        lat, lon = self._geo(self.e, self.n)
        ms = int(self.sim_time_s * 1000) & 0xFFFFFFFF
        hdg = int(round(math.degrees(self.heading) % 360.0 * 100)) % 36000
        ge, gn = self.ground
        v.send(v.conn.mav.global_position_int_encode(
            ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(self.alt_m * 1000)),
            int(round((self.alt_m - v.home[2]) * 1000)), int(round(gn * 100)), int(round(ge * 100)),
            int(round(-self.climb_m_s * 100)), hdg))
        v.send(v.conn.mav.vfr_hud_encode(float(self.va), float(math.hypot(ge, gn)), hdg // 100, self.throttle_pct(),
                                         float(self.alt_m), float(self.climb_m_s)))
        roll, pitch, yaw, p, q, r = self.attitude()
        yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
        v.send(v.conn.mav.attitude_encode(ms, roll, pitch, yaw, p, q, r))
