"""Flight physics for the loopback vehicles: a point mass that flies its
uploaded mission in real time, in a wind the plan does not know.

:class:`PointMass` plugs into :class:`~.base.SimVehicle` as its
:class:`~.base.Dynamics`; what it flies (the mission items, DO_CHANGE_SPEED,
the acceptance radius and ArduPlane's pass-the-waypoint rule, the items'
altitudes in their frames) is :class:`~.follow.MissionFollower`'s.  It flies
towards its target with the heading crabbed into the wind so that the ground
track points at it, the heading turning at most ``turn_rate_deg_s``; the
airspeed follows its target as a first-order lag (``airspeed_tau_s``) and the
altitude climbs or sinks towards the item's at most ``climb_rate_m_s``
(``sink_rate_m_s``), as a first-order lag of ``alt_tau_s`` near it.  A ground
speed (DO_CHANGE_SPEED type 1) becomes the airspeed that flies it on the
current course in the wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .base import SimVehicle
from .follow import MissionFollower, NavTarget, Sample

__all__ = ["PointMass", "Sample", "flying"]


@dataclass
class PointMass(MissionFollower):
    """A fixed-wing (or multicopter) point mass in a constant wind."""

    airspeed_tau_s: float = 1.5
    turn_rate_deg_s: float = 25.0
    climb_rate_m_s: float = 5.0
    sink_rate_m_s: float = 5.0
    alt_tau_s: float = 3.0

    def _start_model(self, v: SimVehicle, alt_m: float) -> None:
        self.va_cmd = self.airspeed_m_s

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

    def _fly(self, dt: float, target: NavTarget) -> None:
        we, wn = self.wind_east_m_s, self.wind_north_m_s
        if target.point is not None:
            course = math.atan2(target.point[0] - self.e, target.point[1] - self.n)  # clockwise from north
            cross = we * math.cos(course) - wn * math.sin(course)
            want = course - math.asin(max(-1.0, min(1.0, cross / max(self.va, 1e-3))))
            turn = (want - self.heading + math.pi) % (2 * math.pi) - math.pi
            limit = math.radians(self.turn_rate_deg_s) * dt
            self.heading += max(-limit, min(limit, turn))
        self.va += (self.va_cmd - self.va) * (1.0 - math.exp(-dt / self.airspeed_tau_s))
        # Climb towards the item's altitude: a lag near it, the rate limits far from it.
        rate = (target.alt_m - self.alt_m) / self.alt_tau_s
        self.climb_m_s = max(-self.sink_rate_m_s, min(self.climb_rate_m_s, rate))
        self.alt_m += self.climb_m_s * dt
        ge = self.va * math.sin(self.heading) + we
        gn = self.va * math.cos(self.heading) + wn
        self.ground = (ge, gn)
        self.e += ge * dt
        self.n += gn * dt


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
