"""Whether a fixed wing can fly a plan's corners on time: the constructive planner's turn check.

The missions of a fixed wing whose turns are modelled (``flight.l1``: ArduPlane) set each
leg's airspeed so that the aircraft, turning at its bank limit under L1, passes every waypoint
at its planned time (``missions.build``).  That cannot work when the final leg is too short for
the turn onto it: the aircraft overshoots the gate's turn and is still coming back onto the
approach line when it reaches the target (seconds late, off the point).  :func:`turn_shortfall`
names the UAVs of a design vector whose target pass stays more than ``tol_s`` off after the
allowance, so the planner can move the gates out (:func:`turn_gate_radius_m`: room for the
widest turn and the L1 settling) before it hands over such a plan.
"""

from __future__ import annotations

import math

import numpy as np

from ..flight import leg_airspeeds_m_s
from ..flight.l1 import FIRMWARE_TURNS, WAYPOINT_TIME_TOL_S, L1Turns, turn_compensated_airspeeds
from ..scenario import ACCEPTANCE_RADIUS_M

__all__ = ["turn_gate_radius_m", "turn_shortfall", "turns_of"]

G = 9.80665


def turns_of(problem) -> L1Turns | None:
    """The turn model the scenario's missions will allow for (None: not a modelled fixed wing,
    or ``[mission] turn_timing = false``)."""
    m = problem.scenario.doc.mission
    base = FIRMWARE_TURNS.get(m.profile)
    if base is None or not m.turn_timing:
        return None
    return L1Turns(roll_limit_deg=float(m.roll_limit_deg if m.roll_limit_deg is not None else base.roll_limit_deg),
                   period_s=float(m.l1_period_s if m.l1_period_s is not None else base.period_s))


def turn_gate_radius_m(problem, turns: L1Turns) -> float:
    """A gate radius with room, inside the gate, for the widest turn onto the final leg and the
    L1 settling after it: terminal radius + acceptance radius + 2 turn radii + one L1 distance,
    at the fastest ground speed (the fastest UAV with the wind behind it)."""
    m = problem.scenario.doc.mission
    w = 0.0 if problem.wind is None else math.hypot(problem.wind.east_m_s, problem.wind.north_m_s)
    v = max(float(u.speed_max_m_s) for u in problem.scenario.doc.uav) + w
    radius = v * v / (G * math.tan(math.radians(turns.roll_limit_deg)))
    l1 = turns.damping * turns.period_s * v / math.pi
    acc = float(m.acceptance_radius_m if m.acceptance_radius_m is not None else ACCEPTANCE_RADIUS_M.get(m.profile, 0.0))
    return problem.approach_radius_m + acc + 2.0 * radius + l1


def turn_shortfall(problem, x: np.ndarray, turns: L1Turns, tol_s: float = 0.5) -> list[tuple[int, float]]:
    """``(uav index, s off)`` for each UAV of ``x (n_var,)`` that passes its target more than
    ``tol_s`` off the planned time (or not near it: inf), or a waypoint before it more than
    :data:`~uavmission.flight.l1.WAYPOINT_TIME_TOL_S` off, even with the turn allowance, its
    airspeeds within ``[mission]``'s limits (default: its own speed range)."""
    m = problem.scenario.doc.mission
    paths = problem.decode(x)
    acc = float(m.acceptance_radius_m if m.acceptance_radius_m is not None else ACCEPTANCE_RADIUS_M.get(m.profile, 0.0))
    out = []
    for j, u in enumerate(problem.scenario.doc.uav):
        pts, t = paths.waypoints_m[j], paths.t_s[j]
        gs = paths.leg_length_m[j] / np.maximum(paths.leg_duration_s[j], 1e-9)
        va = gs if problem.wind is None else leg_airspeeds_m_s(gs, *problem.wind.leg_components(pts))
        if not np.all(np.isfinite(va)):
            continue  # the mission check names a leg no airspeed flies
        lo = float(m.speed_min_m_s if m.speed_min_m_s is not None else u.speed_min_m_s)
        hi = float(m.speed_max_m_s if m.speed_max_m_s is not None else u.speed_max_m_s)
        _, passes = turn_compensated_airspeeds(pts, t, va, np.full(t.size, acc), (min(lo, va.min()), max(hi, va.max())),
                                               turns, problem.wind)
        off = float(passes[-1] - t[-1]) if np.isfinite(passes[-1]) else math.inf
        before = float(np.max(np.abs(passes[:-1] - t[:-1]), initial=0.0))
        if abs(off) > tol_s or not before <= WAYPOINT_TIME_TOL_S:
            out.append((j, off))
    return out
