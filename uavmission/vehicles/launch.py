"""A loopback vehicle of a firmware with a flight model: what ``make_vehicle(..., flight=...)`` and
``uavmission sim`` build.

``flight``:

* ``None`` — firmware-like only (:class:`~.base.TakeoffOnly`: nothing flies; a takeoff completes);
* ``"point-mass"`` — :class:`~.flying.PointMass`, within the vehicle's own speed limits;
* ``"jsbsim"`` — :class:`~.jsbsim.JsbsimPlane` (J3Cub) for a fixed-wing firmware,
  :class:`~.jsbsim.JsbsimCopter` (F450) for a multicopter one.  The vehicle then reports the
  aircraft's own speed range as its limits (ArduPlane AIRSPEED_MIN/AIRSPEED_MAX, PX4
  FW_AIRSPD_MIN/FW_AIRSPD_MAX, ArduCopter WPNAV_SPEED, PX4 MPC_XY_VEL_MAX), so ``preflight`` and
  ``upload`` refuse a mission it cannot fly.

The firmware side (mission protocol, modes, commands) is the kind's, with the flight model's
DO_CHANGE_SPEED command handling first (:func:`~.flying.flying`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .ardupilot import ArduCopter, ArduPlane
from .base import SimVehicle
from .flying import PointMass, flying
from .px4 import PX4

__all__ = ["FLIGHTS", "HOLDS", "MAX_SPEEDUP", "Placement", "build_vehicle", "fixed_wing_kind"]

FLIGHTS = (None, "point-mass", "jsbsim")
#: The largest ``speedup`` (see :mod:`.follow`, "Time").  The MAVLink side keeps real time, so what
#: bounds it is what a ground station still sees and what one process can compute: at 50x a
#: HEARTBEAT (every 0.25 s) comes every 12 s of flight and a GLOBAL_POSITION_INT (5 Hz) every 10 s,
#: a 1.5 km J3Cub leg lasts 1.2 s of wall time (still several of upload's 0.25 s item timeouts and of
#: a command's 1.5 s retry), and three JSBSim aircraft in one process keep up (all flight models of a
#: process share one core: some 180 JSBSim seconds per second in all, 60x for three, 30x for six;
#: beyond that each runs slower than asked, and not evenly).  ``coordinate`` and ``validate --log``
#: compare with the plan's real-time schedule: run the team at 1 for them.
MAX_SPEEDUP = 50.0
_CLASSES = {"ardupilot-plane": ArduPlane, "ardupilot-copter": ArduCopter, "px4": PX4, "px4-copter": PX4}


HOLDS = ("freeze", "circle", "straight")


@dataclass(frozen=True)
class Placement:
    """Where a vehicle is when it starts: home (lat, lon deg, AMSL m) and, flying, its position,
    altitude (AMSL), heading (clockwise from north) and speed (None: the model's) — in the air,
    armed, holding (:mod:`.follow`: ``hold``)."""

    home: tuple[float, float, float]
    start: tuple[float, float] | None = None
    start_alt_m: float | None = None
    heading_deg: float = 0.0
    speed_m_s: float | None = None


def fixed_wing_kind(kind: str) -> bool:
    return kind in ("ardupilot-plane", "px4")


def _limits_params(kind: str, lo: float, hi: float) -> dict[str, float]:
    if kind == "ardupilot-plane":
        return {"AIRSPEED_MIN": lo, "AIRSPEED_MAX": hi}
    if kind == "px4":
        return {"FW_AIRSPD_MIN": lo, "FW_AIRSPD_MAX": hi, "FW_AIRSPD_TRIM": 0.5 * (lo + hi)}
    if kind == "ardupilot-copter":
        return {"WPNAV_SPEED": hi * 100.0}
    return {"MPC_XY_VEL_MAX": hi}


def _dynamics(kind: str, flight: str, place: Placement, wind_en: tuple[float, float], speedup: float,
              speed_limits_m_s: tuple[float, float] | None, hold: str):
    common = dict(wind_east_m_s=wind_en[0], wind_north_m_s=wind_en[1], start=place.start,
                  start_alt_m=place.start_alt_m, speedup=speedup, hold=hold, start_heading_deg=place.heading_deg)
    if flight == "point-mass":
        lo, hi = speed_limits_m_s or ((9.0, 22.0) if fixed_wing_kind(kind) else (0.2, 20.0))
        speed = 15.0 if place.speed_m_s is None else place.speed_m_s
        return PointMass(**common, speed_limits_m_s=(lo, hi), airspeed_m_s=min(max(speed, lo), hi))
    from .jsbsim import JsbsimCopter, JsbsimPlane

    cls = JsbsimPlane if fixed_wing_kind(kind) else JsbsimCopter
    if place.speed_m_s is not None:
        lo, hi = cls.speed_limits_m_s
        common["airspeed_m_s"] = min(max(place.speed_m_s, lo), hi)
    return cls(**common)


def build_vehicle(kind: str, sysid: int, port: int, place: Placement, *, flight: str | None = None,
                  wind_en: tuple[float, float] = (0.0, 0.0), speedup: float = 1.0,
                  speed_limits_m_s: tuple[float, float] | None = None, hold: str = "circle", record: bool = True,
                  **options) -> SimVehicle:
    """A ``kind`` vehicle (``ardupilot-plane``, ``ardupilot-copter``, ``px4``, ``px4-copter``) flown by
    ``flight`` (:data:`FLIGHTS`) in the wind ``wind_en`` (east, north m/s) at ``speedup``; flying, it
    starts in the air, armed, holding (ArduPilot LOITER, PX4 Hold) at ``place.start``.
    ``speed_limits_m_s``: the point mass's (default the firmware's defaults); ``hold``: :data:`HOLDS`;
    ``record``: keep the flown track (:mod:`.follow`)."""
    if kind not in _CLASSES:
        raise ValueError(f"unknown vehicle kind {kind!r}; known: {', '.join(_CLASSES)}")
    if flight not in FLIGHTS:
        raise ValueError(f"unknown flight model {flight!r}; known: point-mass, jsbsim (or None)")
    if not 0 < speedup <= MAX_SPEEDUP:
        raise ValueError(f"speedup {speedup!r}: allowed is above 0 and at most {MAX_SPEEDUP:g}")
    if hold not in HOLDS:
        raise ValueError(f"unknown hold {hold!r}; known: {', '.join(HOLDS)}")
    cls = _CLASSES[kind]
    if kind == "px4-copter":
        options.setdefault("fixed_wing", False)
    if flight is None:
        return cls(sysid, port, home=place.home, **options)
    dyn = _dynamics(kind, flight, place, wind_en, speedup, speed_limits_m_s, hold)
    dyn.record = record
    params = dict(options.pop("params", None) or {})
    if flight == "jsbsim" or speed_limits_m_s is not None:
        params = {**_limits_params(kind, *dyn.speed_limits_m_s), **params}
    mode = "AUTO.LOITER" if cls is PX4 else "LOITER"
    options = {"armed": True, "landed": False, "mode": mode, **options}
    return flying(cls)(sysid, port, home=place.home, dynamics=dyn, params=params, **options)
