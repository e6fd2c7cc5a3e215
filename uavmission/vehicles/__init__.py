"""Firmware-faithful loopback test vehicles: ``ardupilot-plane``, ``ardupilot-copter``, ``px4``
(and ``px4-copter``, PX4 as a quadrotor), optionally flying.

Each is a pymavlink autopilot on ``udpin:127.0.0.1:PORT`` that stores,
returns, requests, times out, arms, changes mode and starts its mission as
the upstream firmware does (the modules cite the file and function of each
behaviour).  They import nothing of :mod:`uavmission.link`, so the ground
station's bugs cannot hide in them.  Use as context managers::

    with make_vehicle("ardupilot-copter", sysid=2, port=14560) as v:
        ...  # uavmission upload ... --connect udpout:127.0.0.1:14560

``make_vehicle(kind, sysid, port, flight="point-mass" | "jsbsim", ...)`` makes one that flies
its mission (:mod:`.launch`: :class:`~.flying.PointMass`, or JSBSim's J3Cub / F450 from
:mod:`.jsbsim`, which needs the optional extra ``sim``), in the air and holding at ``start``.
"""

from __future__ import annotations

from .ardupilot import ArduCopter, ArduPlane
from .base import Dynamics, SimVehicle, TakeoffOnly
from .px4 import PX4

KINDS: dict[str, type[SimVehicle]] = {"ardupilot-plane": ArduPlane, "ardupilot-copter": ArduCopter, "px4": PX4,
                                      "px4-copter": PX4}

__all__ = ["KINDS", "ArduCopter", "ArduPlane", "Dynamics", "PX4", "SimVehicle", "TakeoffOnly", "make_vehicle"]


def make_vehicle(kind: str, sysid: int, port: int, *, flight: str | None = None, **options) -> SimVehicle:
    """A vehicle of ``kind`` (a key of :data:`KINDS`) with system id ``sysid`` on loopback ``port``.

    ``flight`` ``"point-mass"`` or ``"jsbsim"``: flying (:func:`.launch.build_vehicle`; options
    ``home``, ``start``, ``start_alt_m``, ``wind_en``, ``speedup``, ``speed_limits_m_s``)."""
    if kind not in KINDS:
        raise ValueError(f"unknown vehicle kind {kind!r}; known: {', '.join(KINDS)}")
    if flight is not None or kind == "px4-copter":
        from .launch import Placement, build_vehicle

        place = Placement(options.pop("home", (37.2, 25.6, 0.0)), options.pop("start", None),
                          options.pop("start_alt_m", None))
        return build_vehicle(kind, sysid, port, place, flight=flight, **options)
    return KINDS[kind](sysid, port, **options)
