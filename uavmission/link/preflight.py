"""Preflight: the vehicle parameters that decide whether the mission flies as planned.

Each vehicle's parameters are read with PARAM_REQUEST_READ
(:func:`uavmission.link.commands.read_params`) and the mission's legs checked
against them (:func:`check_mission`).  A **refusal** means the mission would
not fly as planned:

* ArduPlane: a DO_CHANGE_SPEED airspeed outside AIRSPEED_MIN..AIRSPEED_MAX
  (ARSPD_FBW_MIN/MAX before 4.5) is ignored, not clamped
  (``ArduPlane/commands_logic.cpp``, ``Plane::do_change_speed``);
* ArduCopter: a speed below 20 cm/s is ignored (``AC_WPNav::set_speed_xy``,
  ``WPNAV_WP_SPEED_MIN``);
* PX4 fixed wing: an airspeed outside FW_AIRSPD_MIN..FW_AIRSPD_MAX is clamped;
  PX4 multicopter: a speed above MPC_XY_VEL_MAX is clamped.

A **warning** may matter: ArduPlane without an airspeed sensor in use
(ARSPD_TYPE 0 or ARSPD_USE 0: the airspeed items then only steer an
estimate), ArduCopter legs above WPNAV_SPEED (flown, but faster than the
vehicle's own waypoint speed), a waypoint radius (WP_RADIUS, NAV_ACC_RAD,
where the item does not set its own) at least half the shortest leg, missions
ending in RTL whose vehicles return at one altitude (RTL_ALT, RTL_ALTITUDE or
ALT_HOLD_RTL, RTL_RETURN_ALT above each home: the team must not come home on
one altitude), and a parameter the vehicle did not answer.  Vehicles whose autopilot is neither
ArduPilot nor PX4 are not checked.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from dataclasses import replace as dataclass_replace
from typing import Any, Sequence

from ..errors import UavMissionError
from ..missions.items import DO_CHANGE_SPEED, NAV_WAYPOINT
from .commands import read_params
from .fleet import DISCOVER_TIMEOUT_S, UavMission, _naming, run_all
from .mission_protocol import ProtocolTiming
from .transport import LinkGroup
from .verify import firmware_of

log = logging.getLogger(__name__)

PARAMS = {
    "ardupilot-plane": ("AIRSPEED_MIN", "AIRSPEED_MAX", "ARSPD_FBW_MIN", "ARSPD_FBW_MAX", "ARSPD_TYPE", "ARSPD_USE",
                        "WP_RADIUS", "RTL_ALTITUDE", "ALT_HOLD_RTL"),
    "ardupilot-copter": ("WPNAV_SPEED", "RTL_ALT"),
    "px4-fixedwing": ("FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "NAV_ACC_RAD", "RTL_RETURN_ALT"),
    "px4-multicopter": ("MPC_XY_VEL_MAX", "NAV_ACC_RAD", "RTL_RETURN_ALT"),
}
# The return altitude (metres above home) of an RTL: (parameter, its unit in metres), first found wins.
RETURN_ALT = {"ardupilot-plane": (("RTL_ALTITUDE", 1.0), ("ALT_HOLD_RTL", 0.01)),
              "ardupilot-copter": (("RTL_ALT", 0.01),), "px4-fixedwing": (("RTL_RETURN_ALT", 1.0),),
              "px4-multicopter": (("RTL_RETURN_ALT", 1.0),)}
RETURN_SEPARATION_M = 10.0  # two vehicles returning closer than this in altitude share one
# The parameters a check needs, each with its older name where it was renamed.
REQUIRED = {
    "ardupilot-plane": (("AIRSPEED_MIN", "ARSPD_FBW_MIN"), ("AIRSPEED_MAX", "ARSPD_FBW_MAX"), ("WP_RADIUS",)),
    "ardupilot-copter": (("WPNAV_SPEED",),),
    "px4-fixedwing": (("FW_AIRSPD_MIN",), ("FW_AIRSPD_MAX",), ("NAV_ACC_RAD",)),
    "px4-multicopter": (("MPC_XY_VEL_MAX",), ("NAV_ACC_RAD",)),
}
# One parameter's names across firmware versions: the firmware answers only the one it has.
ALTERNATIVES = {"ardupilot-plane": (("AIRSPEED_MIN", "ARSPD_FBW_MIN"), ("AIRSPEED_MAX", "ARSPD_FBW_MAX"),
                                    ("RTL_ALTITUDE", "ALT_HOLD_RTL"))}
EARTH_RADIUS_M = 6371008.8


@dataclass(frozen=True)
class Finding:
    uav: str
    sysid: int
    refuse: bool  # False: a warning
    parameter: str
    value: float | None
    leg: int | None  # 1-based; None: the whole mission
    text: str

    def as_dict(self) -> dict[str, Any]:
        return {"refuse": self.refuse, "parameter": self.parameter, "value": self.value, "leg": self.leg,
                "text": self.text}


@dataclass(frozen=True)
class PreflightRow:
    uav: str
    sysid: int
    kind: str | None  # ardupilot-plane, ardupilot-copter, px4-fixedwing, px4-multicopter, exact
    params: dict[str, float] = field(default_factory=dict)
    findings: tuple[Finding, ...] = ()
    error: str | None = None

    @property
    def refused(self) -> bool:
        return any(f.refuse for f in self.findings)

    def as_dict(self) -> dict[str, Any]:
        return {"uav": self.uav, "sysid": self.sysid, "kind": self.kind, "params": self.params,
                "findings": [f.as_dict() for f in self.findings], "error": self.error}


@dataclass(frozen=True)
class PreflightResult:
    rows: tuple[PreflightRow, ...]

    @property
    def refusals(self) -> list[Finding]:
        return [f for r in self.rows for f in r.findings if f.refuse]

    @property
    def warnings(self) -> list[Finding]:
        return [f for r in self.rows for f in r.findings if not f.refuse]


def preflight_kind(autopilot: int, mav_type: int) -> str:
    fw = firmware_of(autopilot, mav_type)
    if fw == "px4":
        return "px4-fixedwing" if mav_type in (1, 19, 20, 21, 22, 23, 24, 25) else "px4-multicopter"
    return fw


def leg_speeds(items) -> list[tuple[int, int, float]]:
    """(leg 1.., speed type, m/s) of each DO_CHANGE_SPEED, in mission order."""
    return [(k + 1, int(it.param1), float(it.param2))
            for k, it in enumerate(it for it in items if it.command == DO_CHANGE_SPEED)]


def _distance_m(a, b) -> float:
    lat = math.radians((a.lat_deg + b.lat_deg) / 2)
    dn = math.radians(b.lat_deg - a.lat_deg) * EARTH_RADIUS_M
    de = math.radians(b.lon_deg - a.lon_deg) * EARTH_RADIUS_M * math.cos(lat)
    return math.hypot(dn, de)


def _radius_findings(m: UavMission, name: str, value: float, start: int, say) -> list[Finding]:
    """A waypoint radius (the item's, else the parameter) of half the shortest leg or more."""
    wps = [it for it in m.items[start:] if it.command == NAV_WAYPOINT]
    out = []
    for k, (a, b) in enumerate(zip(wps, wps[1:])):
        radius = b.param2 if b.param2 > 0 else value
        length = _distance_m(a, b)
        if length > 0 and radius >= length / 2:
            whose = "the item's" if b.param2 > 0 else name
            out.append(say(False, name, value, k + 1, f"the waypoint radius {radius:g} m ({whose}) is at least "
                                                      f"half the leg's {length:.0f} m: reached early"))
    return out


def _limits(kind: str, params: dict[str, float]) -> tuple[tuple[str, float] | None, tuple[str, float] | None, str]:
    """(lower (name, m/s), upper (name, m/s), what the firmware does outside)."""
    def get(*names, scale=1.0):
        return next(((n, params[n] * scale) for n in names if n in params), None)

    if kind == "ardupilot-plane":
        return (get("AIRSPEED_MIN", "ARSPD_FBW_MIN"), get("AIRSPEED_MAX", "ARSPD_FBW_MAX"),
                "ArduPlane ignores a DO_CHANGE_SPEED airspeed outside them")
    if kind == "ardupilot-copter":
        return ("WPNAV_WP_SPEED_MIN (20 cm/s)", 0.2), None, "ArduCopter ignores a speed below it"
    if kind == "px4-fixedwing":
        return get("FW_AIRSPD_MIN"), get("FW_AIRSPD_MAX"), "PX4 clamps the cruise airspeed to them"
    return None, get("MPC_XY_VEL_MAX"), "PX4 clamps the cruise speed to it"


def vehicle_speed_limits(vehicle, *, timing: ProtocolTiming) -> tuple[float | None, float | None]:
    """The speed limits (m/s) the vehicle itself reports (PARAM_REQUEST_READ of
    its firmware's parameters, see :data:`PARAMS`); None where it has none or
    does not answer."""
    kind = preflight_kind(vehicle.info.autopilot, vehicle.info.mav_type)
    if kind not in REQUIRED:
        return None, None
    names = [n for group in REQUIRED[kind] for n in group if n not in ("WP_RADIUS", "NAV_ACC_RAD")]
    lo, hi, _ = _limits(kind, read_params(vehicle, names, timing=timing, tries=1,
                                          alternatives=[g for g in REQUIRED[kind] if len(g) > 1]))
    return (None if lo is None else lo[1]), (None if hi is None else hi[1])


def check_mission(m: UavMission, kind: str, params: dict[str, float]) -> list[Finding]:
    """Every refusal and warning for mission ``m`` on a vehicle of ``kind`` with ``params``."""
    def say(refuse, name, value, leg, text):
        where = f"vehicle {m.sysid} ({m.name})" + (f" leg {leg} of {n_legs}" if leg else "")
        return Finding(m.name, m.sysid, refuse, name, value, leg, f"{where}: {text}")

    legs = leg_speeds(m.items)
    n_legs = len(legs)
    out = [say(False, names[0], None, None, f"{' / '.join(names)} not answered (no PARAM_VALUE): that check was "
                                           f"skipped") for names in REQUIRED.get(kind, ())
           if not any(n in params for n in names)]
    low, high, outside = _limits(kind, params)
    for leg, _type, v in legs:
        for bound, below in ((low, True), (high, False)):
            if bound is not None and (v < bound[1] - 1e-3 if below else v > bound[1] + 1e-3):
                out.append(say(True, bound[0], bound[1], leg,
                               f"DO_CHANGE_SPEED {v:.2f} m/s is {'below' if below else 'above'} {bound[0]} = "
                               f"{bound[1]:g} m/s; {outside}"))
        if kind == "ardupilot-copter" and "WPNAV_SPEED" in params and v > params["WPNAV_SPEED"] / 100 + 1e-3:
            out.append(say(False, "WPNAV_SPEED", params["WPNAV_SPEED"], leg,
                           f"DO_CHANGE_SPEED {v:.2f} m/s is above WPNAV_SPEED = {params['WPNAV_SPEED']:g} cm/s; "
                           f"ArduCopter flies it, faster than its own waypoint speed"))
    if kind == "ardupilot-plane":
        no_sensor = [(n, params[n]) for n in ("ARSPD_TYPE", "ARSPD_USE") if params.get(n, 1.0) == 0]
        if no_sensor:
            n, val = no_sensor[0]
            out.append(say(False, n, val, None, f"{n} = {val:g}: no airspeed sensor is used, so the DO_CHANGE_SPEED "
                                                f"airspeeds have no effect on the speed flown"))
    radius = {"ardupilot-plane": "WP_RADIUS", "px4-fixedwing": "NAV_ACC_RAD", "px4-multicopter": "NAV_ACC_RAD"}
    if kind in radius and radius[kind] in params:
        out += _radius_findings(m, radius[kind], params[radius[kind]], m.start_seq, say)
    return out


def preflight_one(group: LinkGroup, m: UavMission, *, timing: ProtocolTiming,
                  discover_timeout_s: float = DISCOVER_TIMEOUT_S) -> PreflightRow:
    try:
        v = group.vehicle(m.sysid, discover_timeout_s)
    except UavMissionError as exc:
        return PreflightRow(m.name, m.sysid, None, error=_naming(exc, m))
    try:
        kind = preflight_kind(v.info.autopilot, v.info.mav_type)
        if kind not in PARAMS:
            return PreflightRow(m.name, m.sysid, kind)
        params = read_params(v, PARAMS[kind], timing=timing, alternatives=ALTERNATIVES.get(kind, ()))
        return PreflightRow(m.name, m.sysid, kind, params, tuple(check_mission(m, kind, params)))
    except UavMissionError as exc:
        return PreflightRow(m.name, m.sysid, None, error=_naming(exc, m))
    finally:
        v.close()


def return_altitudes(rows: Sequence[PreflightRow], missions: Sequence[UavMission]) -> list[Finding]:
    """Vehicles whose missions end with an RTL and whose return altitudes (AMSL: home + the RTL
    altitude parameter) lie within RETURN_SEPARATION_M of another's: the team would come home on
    one altitude."""
    ret = {}
    for r, m in zip(rows, missions):
        if not any(it.command == 20 for it in m.items) or r.kind not in RETURN_ALT:
            continue
        found = next(((n, r.params[n], unit) for n, unit in RETURN_ALT[r.kind] if n in r.params), None)
        if found is None or found[1] < 0:  # ALT_HOLD_RTL -1: the altitude it has
            continue
        name, value, unit = found
        ret[m.name] = (m, name, value, value * unit + (m.home[2] if m.home else 0.0))
    out = []
    for a, (m, name, value, alt) in ret.items():
        near = [b for b, (_, _, _, other) in ret.items() if b != a and abs(other - alt) < RETURN_SEPARATION_M]
        if near:
            out.append(Finding(m.name, m.sysid, False, name, value, None,
                               f"vehicle {m.sysid} ({m.name}): its RTL returns at {alt:.0f} m AMSL ({name} = "
                               f"{value:g}), within {RETURN_SEPARATION_M:g} m of {', '.join(near)}: the team would "
                               f"come home on one altitude; give each vehicle its own"))
    return out


def preflight_fleet(group: LinkGroup, missions: Sequence[UavMission], *, timing: ProtocolTiming = ProtocolTiming(),
                    discover_timeout_s: float = DISCOVER_TIMEOUT_S) -> PreflightResult:
    """Read every vehicle's parameters and check its mission, all vehicles at once."""
    rows = run_all(group, [lambda m=m: preflight_one(group, m, timing=timing, discover_timeout_s=discover_timeout_s)
                           for m in missions], "uavmission-preflight")
    shared = {}
    for f in return_altitudes(rows, missions):
        shared.setdefault(f.uav, []).append(f)
    rows = [dataclass_replace(r, findings=r.findings + tuple(shared.get(r.uav, ()))) for r in rows]
    return PreflightResult(tuple(rows))
