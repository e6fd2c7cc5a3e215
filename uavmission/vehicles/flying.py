"""Flight physics for the loopback vehicles: a point mass that flies its
uploaded mission in real time, in a wind the plan does not know.

:class:`PointMass` plugs into :class:`~.base.SimVehicle` as its
:class:`~.base.Dynamics`.  In AUTO/Mission, armed and in the air, it flies
the current mission item:

* NAV_WAYPOINT: towards the waypoint, heading crabbed into the wind so that
  the ground track points at it, the heading turning at most
  ``turn_rate_deg_s``; reached within the acceptance radius (the item's,
  else the vehicle's WP_RADIUS / NAV_ACC_RAD, else 30 m) or when it passes
  the line through the waypoint square to the leg (ArduPlane's
  ``verify_nav_wp``: ``Location::past_interval_finish_line``), then
  MISSION_ITEM_REACHED and the next item;
* DO_CHANGE_SPEED: takes the speed at once (type 0 airspeed; type 1 ground
  speed: the airspeed that flies it on the current course) and goes on —
  so, as on ArduPlane, the mission's own speed items take over again at
  each leg; the same command by COMMAND_LONG is accepted within the
  vehicle's speed limits and refused (MAV_RESULT_FAILED) outside them
  (ArduPlane ``Plane::do_change_speed`` ignores an airspeed outside
  AIRSPEED_MIN..AIRSPEED_MAX);
* NAV_LOITER_UNLIM / NAV_RTL: flies to the point (home for RTL) and circles it;
* NAV_DELAY: circles the last waypoint (where it is, if none) until the firmware's vehicle
  ends the delay (:meth:`~.base.SimVehicle.mission_tick`: at the UTC time, by its own clock)
  and makes the next item current; then it goes on.

The airspeed follows its target as a first-order lag (``airspeed_tau_s``).
Positions are kept in a local tangent plane at home on the WGS 84 ellipsoid
(meridian and prime-vertical radii of curvature), independent of
``uavmission.frame``.  At ``telemetry_hz`` it streams GLOBAL_POSITION_INT
(ground velocity, heading) and VFR_HUD (airspeed); the vehicle's loop sends
MISSION_CURRENT with its HEARTBEAT.  ``track`` records ``(t_s, lat_deg,
lon_deg, current_seq)`` (monotonic time) for the tests' own separation checks.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from .base import MISSION, RESULT_ACCEPTED, RESULT_FAILED, SimVehicle

__all__ = ["PointMass", "flying"]

NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_RTL, NAV_TAKEOFF, NAV_DELAY, DO_CHANGE_SPEED = 16, 17, 20, 22, 93, 178
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
_A, _F = 6378137.0, 1 / 298.257223563  # WGS 84
_E2 = _F * (2 - _F)


def _radii(lat_deg: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature (m) at ``lat_deg``."""
    s = math.sin(math.radians(lat_deg))
    w = math.sqrt(1 - _E2 * s * s)
    return _A * (1 - _E2) / w ** 3, _A / w


def _deg(v: float) -> float:
    return v / 1e7 if abs(v) > 360 else float(v)  # MISSION_ITEM_INT int32 1e-7°, or degrees


@dataclass
class PointMass:
    """A fixed-wing (or multicopter) point mass in a constant wind."""

    wind_east_m_s: float = 0.0
    wind_north_m_s: float = 0.0
    start: tuple[float, float] | None = None   # (lat, lon) where it is at first; default: home
    airspeed_m_s: float = 15.0
    airspeed_tau_s: float = 1.5
    turn_rate_deg_s: float = 25.0
    speed_limits_m_s: tuple[float, float] = (9.0, 22.0)
    telemetry_hz: float = 5.0
    track: list = field(default_factory=list)
    _init: bool = False

    # ------------------------------------------------------------ frame
    def _setup(self, v: SimVehicle) -> None:
        self.lat0, self.lon0 = v.home[0], v.home[1]
        self.m_r, self.n_r = _radii(self.lat0)
        lat, lon = self.start if self.start is not None else (self.lat0, self.lon0)
        self.e, self.n = self._enu(lat, lon)
        self.va = self.airspeed_m_s
        self.va_cmd = self.airspeed_m_s
        self.heading = 0.0  # rad, clockwise from north
        self.ground = (0.0, 0.0)
        self.alt_m = v.home[2]
        self.next_telemetry = 0.0
        self.prev_wp: tuple[float, float] | None = (self.e, self.n)
        self.t0 = time.monotonic()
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
        dt = min(max(dt_s, 0.0), 0.2)
        while dt > 1e-9:
            h = min(dt, 0.05)
            if flying and v.is_auto():
                self._auto(v, h)
            elif flying:
                self._cruise(h, None)  # holding: keep heading and speed
            dt -= h
        if flying:
            lat, lon = self._geo(self.e, self.n)
            self.track.append((now_s, lat, lon, v.current_seq))
        if now_s >= self.next_telemetry:
            self.next_telemetry = now_s + 1.0 / self.telemetry_hz
            self._telemetry(v, now_s)

    # ------------------------------------------------------------ flying
    def _set_speed(self, speed_type: int, speed: float) -> None:
        if speed <= 0:
            return
        if speed_type == 1:  # ground speed: the airspeed that flies it on the current course
            course = math.atan2(self.ground[0], self.ground[1]) if any(self.ground) else self.heading
            we, wn = self.wind_east_m_s, self.wind_north_m_s
            along = we * math.sin(course) + wn * math.cos(course)
            cross = we * math.cos(course) - wn * math.sin(course)
            speed = math.hypot(max(speed - along, 0.1), cross)
        self.va_cmd = speed

    def _auto(self, v: SimVehicle, dt: float) -> None:
        seq = v.current_seq
        if seq >= v.item_count(MISSION):
            self._cruise(dt, None)
            return
        f = v.item_fields(seq, MISSION)
        cmd = f["command"]
        if cmd == DO_CHANGE_SPEED:
            self._set_speed(int(f["param1"]), float(f["param2"]))
            self._advance(v, seq, reached=False)
            return
        if cmd in (NAV_WAYPOINT, NAV_TAKEOFF):
            if seq == 0 and v.autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:  # ArduPilot's item 0 is home: not flown
                self._advance(v, seq, reached=False)
                return
            wp = self._enu(_deg(f["x"]), _deg(f["y"]))
            radius = float(f.get("param2") or 0.0) or float(v.params.get("WP_RADIUS", v.params.get("NAV_ACC_RAD", 30.0)))
            if cmd == NAV_TAKEOFF or self._reached(wp, radius):
                self.prev_wp = wp
                self._advance(v, seq, reached=True)
                return
            self._cruise(dt, wp)
            return
        if cmd == NAV_DELAY:  # the vehicle's mission_tick ends it; hold by circling meanwhile
            if self.prev_wp is None:
                self.prev_wp = (self.e, self.n)
            self._circle(dt, self.prev_wp, 60.0)
            return
        if cmd in (NAV_LOITER_UNLIM, NAV_RTL):
            centre = self._enu(v.home[0], v.home[1]) if cmd == NAV_RTL else self._enu(_deg(f["x"]), _deg(f["y"]))
            self._circle(dt, centre, 60.0)
            return
        self._advance(v, seq, reached=False)  # other DO_ items: nothing to fly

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

    def _cruise(self, dt: float, target: tuple[float, float] | None) -> None:
        we, wn = self.wind_east_m_s, self.wind_north_m_s
        if target is not None:
            course = math.atan2(target[0] - self.e, target[1] - self.n)  # clockwise from north
            cross = we * math.cos(course) - wn * math.sin(course)
            want = course - math.asin(max(-1.0, min(1.0, cross / max(self.va, 1e-3))))
            turn = (want - self.heading + math.pi) % (2 * math.pi) - math.pi
            limit = math.radians(self.turn_rate_deg_s) * dt
            self.heading += max(-limit, min(limit, turn))
        self.va += (self.va_cmd - self.va) * (1.0 - math.exp(-dt / self.airspeed_tau_s))
        ge = self.va * math.sin(self.heading) + we
        gn = self.va * math.cos(self.heading) + wn
        self.ground = (ge, gn)
        self.e += ge * dt
        self.n += gn * dt

    def _circle(self, dt: float, centre: tuple[float, float], radius: float) -> None:
        de, dn = self.e - centre[0], self.n - centre[1]
        r = math.hypot(de, dn)
        if r > 1.5 * radius:
            self._cruise(dt, centre)
            return
        ang = math.atan2(de, dn) + math.pi / 2  # tangent, clockwise
        self._cruise(dt, (centre[0] + radius * math.sin(ang + 0.3), centre[1] + radius * math.cos(ang + 0.3)))

    def _telemetry(self, v: SimVehicle, now_s: float) -> None:
        lat, lon = self._geo(self.e, self.n)
        ms = int((now_s - self.t0) * 1000) & 0xFFFFFFFF
        hdg = int(round(math.degrees(self.heading) % 360.0 * 100)) % 36000
        ge, gn = self.ground
        v.send(v.conn.mav.global_position_int_encode(
            ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(self.alt_m * 1000),
            int((self.alt_m - v.home[2]) * 1000), int(round(gn * 100)), int(round(ge * 100)), 0, hdg))
        v.send(v.conn.mav.vfr_hud_encode(float(self.va), float(math.hypot(ge, gn)), hdg // 100, 50,
                                         float(self.alt_m), 0.0))


def flying(cls: type[SimVehicle]) -> type[SimVehicle]:
    """``cls`` (a firmware's vehicle) whose commands go to its :class:`PointMass`
    first: DO_CHANGE_SPEED by COMMAND_LONG changes the speed it flies."""

    class Flying(cls):  # type: ignore[valid-type, misc]
        def handle_command(self, command: int, p: list[float]) -> int:
            hook = getattr(self.dynamics, "handle_command", None)
            result = None if hook is None else hook(self, command, p)
            return super().handle_command(command, p) if result is None else result

    Flying.__name__ = Flying.__qualname__ = f"Flying{cls.__name__}"
    return Flying
