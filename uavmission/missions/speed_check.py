"""The scenario's speeds against its ``[mission]`` vehicle, before anything is planned.

Every speed a mission commands lies between a UAV's waypoint speeds (each leg's
``MAV_CMD_DO_CHANGE_SPEED`` is the mean of its ends'), so a UAV whose four speed
keys lie within the vehicle profile's limits gets missions the firmware takes.
A key outside them is refused up front (exit 2, the UAV, the key and the limit)
instead of after the optimiser has run; :func:`fit_to_profile` plans within
the limits instead, when the user asks for it (``plan --fit-profile``).
"""

from __future__ import annotations

import logging
from dataclasses import replace

from ..errors import ScenarioError
from .profiles import VehicleProfile, profile

__all__ = ["mission_profile", "speed_problems", "check_speeds", "fit_to_profile"]

log = logging.getLogger(__name__)

SPEED_KEYS = ("speed_min_m_s", "speed_max_m_s", "speed_initial_m_s", "speed_final_m_s")


def mission_profile(doc) -> VehicleProfile:
    """The ``[mission]`` vehicle of a scenario document, with its speed overrides."""
    m = doc.mission
    return profile(m.profile).with_overrides(speed_min_m_s=m.speed_min_m_s, speed_max_m_s=m.speed_max_m_s)


def speed_problems(doc) -> list[tuple[str, str]]:
    """``[(key, message)]`` for every UAV speed outside the mission vehicle's limits."""
    prof = mission_profile(doc)
    out = []
    for i, u in enumerate(doc.uav):
        for key in SPEED_KEYS:
            v = float(getattr(u, key))
            if v > prof.speed_max_m_s + 1e-9:
                side, limit, param = "above", prof.speed_max_m_s, prof.speed_max_param
            elif v < prof.speed_min_m_s - 1e-9:
                side, limit, param = "below", prof.speed_min_m_s, prof.speed_min_param
            else:
                continue
            out.append((f"uav[{i}] ({u.name!r}).{key}",
                        f"{v:g} m/s is {side} the {prof.name} profile's {param} = {limit:g} m/s (the firmware "
                        f"ignores or clamps a DO_CHANGE_SPEED outside {prof.speed_min_m_s:g}..{prof.speed_max_m_s:g} "
                        f"m/s); allowed: {prof.speed_min_m_s:g}..{prof.speed_max_m_s:g} m/s, or set [mission] "
                        f"speed_min_m_s / speed_max_m_s to the vehicle's own limits, or plan with --fit-profile"))
    return out


def check_speeds(loaded) -> None:
    """Raise :class:`~uavmission.errors.ScenarioError` (exit 2) naming every UAV speed key
    outside the ``[mission]`` vehicle's limits."""
    problems = speed_problems(loaded.doc)
    if problems:
        raise ScenarioError("\n".join(f"{loaded.label}: {key}: {msg}" for key, msg in problems))


def fit_to_profile(loaded):
    """The scenario with each UAV's speeds clamped into the ``[mission]`` vehicle's limits (what
    changed is logged); a UAV whose whole range lies outside them is refused."""
    prof = mission_profile(loaded.doc)
    lo, hi = prof.speed_min_m_s, prof.speed_max_m_s
    uavs = []
    for i, u in enumerate(loaded.doc.uav):
        if u.speed_min_m_s > hi or u.speed_max_m_s < lo:
            raise loaded.error(f"uav[{i}] ({u.name!r})", f"its speed range {u.speed_min_m_s:g}..{u.speed_max_m_s:g} "
                                                         f"m/s misses the {prof.name} profile's {lo:g}..{hi:g} m/s")
        new = {k: min(max(float(getattr(u, k)), lo), hi) for k in SPEED_KEYS}
        changed = {k: v for k, v in new.items() if v != float(getattr(u, k))}
        for k, v in changed.items():
            log.warning("%s: uav[%d] (%r).%s = %g m/s planned as %g m/s (the %s profile's limits %g..%g m/s)",
                        loaded.label, i, u.name, k, float(getattr(u, k)), v, prof.name, lo, hi)
        uavs.append(u.model_copy(update=changed) if changed else u)
    return replace(loaded, doc=loaded.doc.model_copy(update={"uav": uavs}))
