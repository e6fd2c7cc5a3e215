"""The turn model: a point mass with a turn-rate limit flying mission legs.

Each leg is flown at its commanded speed (entered at an optional
acceleration limit); the heading turns at most ``v / radius``.  The vehicle
switches to the next leg at the waypoint's acceptance radius or where a turn
of that radius joins the next leg, whichever is farther (as ArduPlane and
PX4 fixed wing do), and tracks the leg line with a look-ahead of one radius.
Used by ``validate``'s re-flight of fixed-wing missions; the straight-line
flight model is :mod:`uavmission.flight.model`.  In a wind the commanded
speeds are airspeeds: the model steers the ground course, crabbing, so its
ground speed on the course is ``w_along + sqrt(va² − w_cross²)``, and the
course turns at most ``gs / radius``.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import WindError
from .model import leg_lengths_m
from .wind import UniformWind, as_wind

__all__ = ["fly_turning"]


def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _ground_speed(v: float, psi: float, wind: UniformWind | None) -> float:
    """Ground speed on course ``psi`` (rad, CCW from east) at airspeed ``v``, crabbing in ``wind``."""
    if wind is None:
        return v
    ce, cn = math.cos(psi), math.sin(psi)
    w_al = wind.east_m_s * ce + wind.north_m_s * cn
    w_cr = wind.north_m_s * ce - wind.east_m_s * cn
    if v <= abs(w_cr) or w_al + math.sqrt(v * v - w_cr * w_cr) <= 0.0:
        raise WindError(f"airspeed {v:.2f} m/s cannot hold a course of {math.degrees(psi) % 360:.0f}° "
                        f"(CCW from east) in the wind {wind.text()}")
    return w_al + math.sqrt(v * v - w_cr * w_cr)


def _switch_distances_m(heading_leg: np.ndarray, accept_m: np.ndarray, radius: float) -> np.ndarray:
    """Distance before each leg's end ``(n_leg,)`` at which the next leg begins."""
    n_leg = heading_leg.size
    switch = np.zeros(n_leg)
    for k in range(n_leg - 1):
        turn = abs(_wrap(heading_leg[k + 1] - heading_leg[k]))
        switch[k] = max(float(accept_m[k + 1]), radius * math.tan(min(turn, math.radians(170)) / 2.0))
    return switch


def fly_turning(points_m: np.ndarray, leg_speeds_m_s: np.ndarray, accept_m: np.ndarray, alt_m: np.ndarray,
                radius_m: float, dt_s: float, *, accel_limit_m_s2: float | None = None, substep_s: float = 0.05,
                wind: UniformWind | None = None):
    """Fly ``points_m (n_wp, 2)`` at ``leg_speeds_m_s (n_leg,)`` with a turn-rate
    limit ``v / radius_m`` (see the module docstring).  ``accept_m (n_wp,)``:
    each waypoint's acceptance radius; ``alt_m (n_wp,)`` the altitudes; in
    ``wind`` the speeds are airspeeds (the track's ``speed_m_s``: ground speed).

    Returns the track (columns ``t_s, east_m, north_m, alt_m, speed_m_s``,
    rows every ``dt_s`` and at the arrival) and the arrival time, None if
    the target was not reached within 20 times the planned flight time.
    """
    P = points_m
    radius, accel, wind = radius_m, accel_limit_m_s2, as_wind(wind)
    n_leg = P.shape[0] - 1
    d = np.diff(P, axis=0)
    L = leg_lengths_m(P)
    u = d / np.where(L > 0, L, 1.0)[:, None]
    heading_leg = np.arctan2(u[:, 1], u[:, 0])
    switch = _switch_distances_m(heading_leg, accept_m, radius)
    h = dt_s / max(1, math.ceil(dt_s / substep_s))
    per_out = int(round(dt_s / h))
    p = P[0].astype(float).copy()
    psi = float(heading_leg[0])
    v = float(leg_speeds_m_s[0])
    k = 0
    t = 0.0
    out = {c: [] for c in ("t_s", "east_m", "north_m", "alt_m", "speed_m_s")}

    def along(k_, p_):
        return float(np.dot(p_ - P[k_], u[k_]))

    def alt_at(k_, p_):
        f = min(max(along(k_, p_) / L[k_], 0.0), 1.0) if L[k_] > 0 else 1.0
        return alt_m[k_] + f * (alt_m[k_ + 1] - alt_m[k_])

    def record(t_, p_, v_, k_):
        out["t_s"].append(t_)
        out["east_m"].append(p_[0])
        out["north_m"].append(p_[1])
        out["alt_m"].append(alt_at(k_, p_))
        out["speed_m_s"].append(v_)

    planned_len = float(L.sum())
    max_steps = int(20.0 * planned_len / max(float(leg_speeds_m_s.min()), 0.1) / h) + 1000
    arrival = None
    step = 0
    record(t, p, _ground_speed(v, psi, wind), k)
    while step < max_steps:
        vc = float(leg_speeds_m_s[k])
        if accel is None:
            v = vc
        else:
            v += max(-accel * h, min(accel * h, vc - v))
        s_along = along(k, p)
        carrot = P[k] + u[k] * min(s_along + radius, L[k] + (radius if k < n_leg - 1 else 0.0))
        want = math.atan2(carrot[1] - p[1], carrot[0] - p[0])
        dpsi = _wrap(want - psi)
        lim = _ground_speed(v, psi, wind) * h / radius
        psi += max(-lim, min(lim, dpsi))
        gs = _ground_speed(v, psi, wind)
        p_new = p + gs * h * np.array([math.cos(psi), math.sin(psi)])
        last = k == n_leg - 1
        rem_new = L[k] - along(k, p_new)
        if last and rem_new <= 0.0:
            rem_old = L[k] - along(k, p)
            f = rem_old / (rem_old - rem_new) if rem_old > rem_new else 1.0
            p = p + f * (p_new - p)
            arrival = t + f * h
            break
        p = p_new
        t += h
        step += 1
        if not last and rem_new <= switch[k]:
            k += 1
        if step % per_out == 0:
            record(step * h, p, gs, k)
    if arrival is not None:
        record(arrival, p, _ground_speed(v, psi, wind), k)
    return {c: np.array(vals, dtype=float) for c, vals in out.items()}, arrival
