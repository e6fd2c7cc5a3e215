"""Firmware-faithful loopback test vehicles: ``ardupilot-plane``, ``ardupilot-copter``, ``px4``.

Each is a pymavlink autopilot on ``udpin:127.0.0.1:PORT`` that stores,
returns, requests, times out, arms, changes mode and starts its mission as
the upstream firmware does (the modules cite the file and function of each
behaviour).  They import nothing of :mod:`uavmission.link`, so the ground
station's bugs cannot hide in them.  Use as context managers::

    with make_vehicle("ardupilot-copter", sysid=2, port=14560) as v:
        ...  # uavmission upload ... --connect udpout:127.0.0.1:14560
"""

from __future__ import annotations

from .ardupilot import ArduCopter, ArduPlane
from .base import Dynamics, SimVehicle, TakeoffOnly
from .px4 import PX4

KINDS: dict[str, type[SimVehicle]] = {"ardupilot-plane": ArduPlane, "ardupilot-copter": ArduCopter, "px4": PX4}

__all__ = ["KINDS", "ArduCopter", "ArduPlane", "Dynamics", "PX4", "SimVehicle", "TakeoffOnly", "make_vehicle"]


def make_vehicle(kind: str, sysid: int, port: int, **options) -> SimVehicle:
    """A vehicle of ``kind`` (a key of :data:`KINDS`) with system id ``sysid`` on loopback ``port``."""
    try:
        cls = KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown vehicle kind {kind!r}; known: {', '.join(KINDS)}") from None
    return cls(sysid, port, **options)
