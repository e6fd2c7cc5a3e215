"""How a fixed wing really flies a mission's corners: ArduPlane's L1 guidance on a kinematic aircraft.

The plan's timeline turns on the spot at every waypoint.  An aircraft cannot: it
takes a waypoint as reached at its acceptance radius (``WP_RADIUS``, the item's
param2) or once past the line through it square to the leg
(``ArduPlane/commands_logic.cpp``, ``Plane::verify_nav_wp``), then turns onto
the next leg under L1 (:func:`l1_lateral_accel`, after
``libraries/AP_L1_Control/AP_L1_Control.cpp``, ``AP_L1_Control::update_waypoint``)
at a bank of at most ``LIM_ROLL_CD``.  A sharp corner flown so overshoots and
comes back, the more in a tailwind (the ground-frame turn is wider): seconds
that the straight legs do not have.

:func:`fly_l1` flies one UAV's legs so and returns when it passes each waypoint
(its closest approach).  The aircraft is kinematic: the L1 demand becomes a bank
``atan(a / g)`` within the roll limit, which the aircraft reaches as a
first-order lag (``roll_tau_s``); it turns its air heading at ``g · tan(φ) / va``,
flies each leg's commanded airspeed (reached at ``accel_m_s2``, as TECS moves its
speed demand) and drifts with the wind.  Settled on a leg (on its line, wings
level, at its speed) it skips ahead to just before the next switch: the
straight parts cost nothing.  :func:`turn_compensated_airspeeds` sets each leg's
airspeed so that the flight passes every waypoint, the target above all, at the
planned time (``missions.build``).  The JSBSim J3Cub (:mod:`uavmission.vehicles.jsbsim`)
flies the same L1 law on a 6-DoF airframe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import _compiled
from .wind import UniformWind

__all__ = ["FIRMWARE_TURNS", "L1Settings", "L1Turns", "TARGET_MISS_TOL_M", "WAYPOINT_TIME_TOL_S", "fly_l1", "l1_lateral_accel",
           "turn_compensated_airspeeds"]

G = 9.80665
#: Off its planned time by more than this at a waypoint before the target, a turn-timed flight is
#: off schedule (``validate``'s default ``--max-time-error``).
WAYPOINT_TIME_TOL_S = 2.0
#: Passing the target farther than this from the point, a turn-timed flight misses it: the final
#: leg was too short for the aircraft to settle on the approach line after the turn onto it.
TARGET_MISS_TOL_M = 10.0


@dataclass(frozen=True)
class L1Settings:
    """``NAVL1_PERIOD`` (ArduPlane's default 17 s; shorter for a small model) and ``NAVL1_DAMPING``."""

    period_s: float = 17.0
    damping: float = 0.75


def _cross(a: tuple[float, float], b: tuple[float, float]) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _dot(a: tuple[float, float], b: tuple[float, float]) -> float:
    return a[0] * b[0] + a[1] * b[1]


def l1_lateral_accel(pos_ne: tuple[float, float], vel_ne: tuple[float, float], target_ne: tuple[float, float],
                     prev_ne: tuple[float, float] | None, s: L1Settings = L1Settings()) -> float:
    """The lateral acceleration demand (m/s², positive: to the right) that flies the leg
    ``prev_ne`` → ``target_ne`` (``prev_ne`` None: straight at ``target_ne``)."""
    gs = max(math.hypot(*vel_ne), 0.1)
    l1_dist = max(s.damping * s.period_s * gs / math.pi, 0.1)
    k_l1 = 4.0 * s.damping * s.damping
    ab = None
    if prev_ne is not None:
        ab_vec = (target_ne[0] - prev_ne[0], target_ne[1] - prev_ne[1])
        ab_len = math.hypot(*ab_vec)
        if ab_len > 1e-3:
            ab = (ab_vec[0] / ab_len, ab_vec[1] / ab_len)
    if ab is None:  # no leg: fly to the point
        prev_ne, ab_len = target_ne, 0.0
    a_air = (pos_ne[0] - prev_ne[0], pos_ne[1] - prev_ne[1])
    wp_a_dist = math.hypot(*a_air)
    along = _dot(a_air, ab) if ab is not None else 0.0
    if ab is None or (wp_a_dist > l1_dist and along / max(wp_a_dist, 1.0) < -0.7071):
        # fly to A (the start of the leg, or the point itself)
        if wp_a_dist < 1e-3:
            return 0.0
        unit = (-a_air[0] / wp_a_dist, -a_air[1] / wp_a_dist)
        nu = math.atan2(_cross(vel_ne, unit), _dot(vel_ne, unit))
    elif along > ab_len + gs * 3.0:
        # past B: fly to B
        b_air = (pos_ne[0] - target_ne[0], pos_ne[1] - target_ne[1])
        d = max(math.hypot(*b_air), 1e-3)
        unit = (-b_air[0] / d, -b_air[1] / d)
        nu = math.atan2(_cross(vel_ne, unit), _dot(vel_ne, unit))
    else:
        xtrack_err = _cross(a_air, ab)
        nu2 = math.atan2(_cross(vel_ne, ab), _dot(vel_ne, ab))
        sine_nu1 = max(-0.7071, min(0.7071, xtrack_err / l1_dist))
        nu = math.asin(sine_nu1) + nu2
    nu = max(-1.5708, min(1.5708, nu))
    return k_l1 * gs * gs / l1_dist * math.sin(nu)



@dataclass(frozen=True)
class L1Turns:
    """How a fixed wing turns.  Defaults: ArduPlane's parameter defaults (``LIM_ROLL_CD``
    4500, ``NAVL1_PERIOD`` 17, ``NAVL1_DAMPING`` 0.75); ``roll_tau_s`` and ``accel_m_s2``: how
    fast the airframe follows its bank and airspeed demands."""

    roll_limit_deg: float = 45.0
    period_s: float = 17.0
    damping: float = 0.75
    roll_tau_s: float = 0.5
    accel_m_s2: float = 1.0

    def __post_init__(self):
        for name, lo, hi in (("roll_limit_deg", 5.0, 80.0), ("period_s", 1.0, 100.0), ("damping", 0.3, 2.0),
                             ("roll_tau_s", 0.0, 10.0), ("accel_m_s2", 0.01, 100.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"L1Turns.{name} = {v!r}: allowed is {lo:g} to {hi:g}")

    @property
    def l1(self) -> L1Settings:
        return L1Settings(self.period_s, self.damping)


#: The turns of each ``[mission] profile`` that models them, at the firmware's parameter defaults
#: (ArduPlane: LIM_ROLL_CD 4500, NAVL1_PERIOD 17); ``missions.profiles`` and the planner read them here.
FIRMWARE_TURNS = {"arduplane": L1Turns(roll_limit_deg=45.0, period_s=17.0)}


def _legs_with_run_on(points_m, airspeeds_m_s, accept_m, turns: L1Turns, run_on_m: float | None):
    """The legs as lists, with the run-on point beyond the target (see :func:`fly_l1`)."""
    pts = [tuple(map(float, p)) for p in np.asarray(points_m, dtype=float)]
    va_leg = [float(v) for v in airspeeds_m_s]
    (pe, pn), (te, tn) = pts[-2], pts[-1]
    d = max(math.hypot(te - pe, tn - pn), 1e-9)
    l1_of = turns.damping * turns.period_s / math.pi  # L1 distance per m/s of ground speed
    extra = max(run_on_m if run_on_m is not None else (3.0 + l1_of) * va_leg[-1], 1.0)
    pts.append((te + (te - pe) / d * extra, tn + (tn - pn) / d * extra))
    va_leg.append(va_leg[-1])
    acc = [float(a) for a in accept_m][:-1] + [0.0, 0.0]  # the target is flown over, its closest approach measured
    return pts, va_leg, acc


def fly_l1(points_m: np.ndarray, airspeeds_m_s: np.ndarray, accept_m: np.ndarray, turns: L1Turns = L1Turns(),
           wind: UniformWind | None = None, *, run_on_m: float | None = None, dt_s: float = 0.1,
           miss_m: np.ndarray | None = None) -> np.ndarray:
    """Fly the legs ``points_m (n_wp, 2)`` (east, north m; the first the start, the last the
    target) at ``airspeeds_m_s (n_leg,)`` (calm air: ground speeds), each waypoint reached at
    ``accept_m (n_wp,)`` or once past it (see the module docstring).

    It starts at the first point heading along the first leg at the first airspeed.  After the
    target it flies on along the final leg's line (``run_on_m`` beyond it, default 3 s of
    airspeed plus one L1 distance, as a run-out waypoint) until past its closest approach.

    Returns the times ``(n_wp,)`` (s from the start) of the closest approach to each waypoint
    (the first: 0), interpolated within the step; NaN for one it never came near before the
    time ran out (twice the legs' length at the slowest ground speed, plus 2 minutes).
    ``miss_m (n_wp,)``, if given, is filled with the closest approaches' distances (m; inf for
    a waypoint it never came near).
    """
    pts, va_leg, acc = _legs_with_run_on(points_m, airspeeds_m_s, accept_m, turns, run_on_m)
    we, wn = (wind.east_m_s, wind.north_m_s) if wind is not None else (0.0, 0.0)
    length = sum(math.dist(a, b) for a, b in zip(pts[:-2], pts[1:-1]))
    t_max = 2.0 * length / max(min(va_leg) - math.hypot(we, wn), 1.0) + 120.0
    lag = 1.0 if turns.roll_tau_s <= 0 else 1.0 - math.exp(-dt_s / turns.roll_tau_s)
    out = np.empty(len(pts) - 1)
    miss = np.empty(len(pts) - 1) if miss_m is None else miss_m
    _compiled.kernels().fly_l1_steps(np.array(pts, dtype=np.float64), np.array(va_leg, dtype=np.float64),
                                     np.array(acc, dtype=np.float64), float(we), float(wn), t_max,
                                     math.radians(turns.roll_limit_deg), lag, turns.accel_m_s2 * dt_s,
                                     float(turns.period_s), float(turns.damping), float(dt_s), out, miss)
    return out


def turn_compensated_airspeeds(points_m: np.ndarray, t_s: np.ndarray, airspeeds_m_s: np.ndarray,
                               accept_m: np.ndarray, limits_m_s: tuple[float, float], turns: L1Turns = L1Turns(),
                               wind: UniformWind | None = None, *, rounds: int = 6,
                               tol_s: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Each leg's airspeed ``(n_leg,)`` so that :func:`fly_l1` passes every waypoint at its
    planned time ``t_s (n_wp,)``, starting from ``airspeeds_m_s (n_leg,)`` (the straight legs'):
    each leg's ground speed is scaled by its flown time (from the pass of its first waypoint
    to that of its last) over the planned one, within ``limits_m_s``; a few rounds, as the turns
    change with the speeds.  Where a leg at its limit leaves the target pass more than ``tol_s``
    off (a sharp turn onto a short final leg costs more than that leg can make up), every leg's
    airspeed is then scaled by one factor, within the limits, that puts the target pass on time
    (:func:`_on_target`): the target above all, the waypoints before it a little early or late.
    Returns the airspeeds and the passes they fly ``(n_wp,)``."""
    lo, hi = limits_m_s
    pts = np.asarray(points_m, dtype=float)
    t_s = np.asarray(t_s, dtype=float)
    va = np.asarray(airspeeds_m_s, dtype=float).copy()
    we, wn = (wind.east_m_s, wind.north_m_s) if wind is not None else (0.0, 0.0)
    d = np.diff(pts, axis=0)
    u = d / np.maximum(np.hypot(*d.T), 1e-9)[:, None]
    w_al, w_cr = u[:, 0] * we + u[:, 1] * wn, u[:, 1] * we - u[:, 0] * wn
    plan = np.maximum(np.diff(t_s), 1e-6)
    passes = fly_l1(pts, va, accept_m, turns, wind)
    for _ in range(rounds):
        if not np.all(np.isfinite(passes)) or np.max(np.abs(passes - t_s)) <= tol_s:
            break
        gs = w_al + np.sqrt(np.maximum(va * va - w_cr * w_cr, 0.0))
        va_new = np.clip(np.hypot(gs * np.diff(passes) / plan - w_al, w_cr), lo, hi)
        if np.array_equal(va_new, va):
            break
        va = va_new
        passes = fly_l1(pts, va, accept_m, turns, wind)
    if np.all(np.isfinite(passes)) and abs(passes[-1] - t_s[-1]) > tol_s:
        va, passes = _on_target(pts, t_s[-1], va, passes, accept_m, (lo, hi), turns, wind, tol_s)
    return va, passes


def _on_target(pts: np.ndarray, t_target_s: float, va: np.ndarray, passes: np.ndarray, accept_m: np.ndarray,
               limits_m_s: tuple[float, float], turns: L1Turns, wind: UniformWind | None,
               tol_s: float, iterations: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """The airspeeds ``clip(s · va, limits)`` of the one factor ``s`` whose flight passes the
    target at ``t_target_s`` (regula falsi, Illinois, on the target pass's time), or of the
    limit factor nearest to it; ``(airspeeds, passes)``, the given ones if none is nearer."""
    lo, hi = limits_m_s

    def off(s: float) -> tuple[float, np.ndarray, np.ndarray]:
        v = np.clip(va * s, lo, hi)
        p = fly_l1(pts, v, accept_m, turns, wind)
        return (float(p[-1] - t_target_s) if np.isfinite(p[-1]) else math.nan), v, p

    f1 = float(passes[-1] - t_target_s)
    # Late: faster, up to every leg at the top of its range; early: slower, down to the bottom.
    s_end = hi / float(va.min()) if f1 > 0 else lo / float(va.max())
    f_end, v_end, p_end = off(s_end)
    best = (abs(f1), va, passes)
    if math.isnan(f_end):
        return va, passes
    if abs(f_end) < best[0]:
        best = (abs(f_end), v_end, p_end)
    if f_end * f1 > 0:  # even the limit does not reach the planned time: as near as it gets
        return best[1], best[2]
    a, fa, b, fb, side = 1.0, f1, s_end, f_end, 0
    for _ in range(iterations):
        c = b - fb * (b - a) / (fb - fa)
        fc, vc, pc = off(c)
        if math.isnan(fc):
            break
        if abs(fc) < best[0]:
            best = (abs(fc), vc, pc)
        if abs(fc) <= tol_s:
            break
        if fc * fb < 0:
            a, fa = b, fb
            side = 0
        else:  # Illinois: halve the kept end's value when the same end is kept twice
            fa = fa / 2.0 if side == -1 else fa
            side = -1
        b, fb = c, fc
    return best[1], best[2]
