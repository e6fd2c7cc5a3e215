"""Whether a fixed wing can fly a plan's corners on time: the constructive planner's turn check.

The missions of a fixed wing whose turns are modelled (``flight.l1``: ArduPlane) set each
leg's airspeed so that the aircraft, turning at its bank limit under L1, passes every waypoint
at its planned time (``missions.build``).  That cannot work when the final leg is too short for
the turn onto it: the aircraft overshoots the gate's turn and is still coming back onto the
approach line when it reaches the target (seconds late, off the point).  :func:`turn_shortfall`
names the UAVs of a design vector whose target pass stays more than ``tol_s`` off after the
allowance, or more than ``TARGET_MISS_TOL_M`` from the point, so the planner can move the gates out (:func:`turn_gate_radius_m`: room for the
widest turn and the L1 settling) before it hands over such a plan.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from ..flight import leg_airspeeds_m_s
from ..flight.l1 import (FIRMWARE_TURNS, TARGET_MISS_TOL_M, WAYPOINT_TIME_TOL_S, L1Turns, fly_l1,
                         turn_compensated_airspeeds)
from ..scenario import ACCEPTANCE_RADIUS_M

__all__ = ["TurnShortPlans", "turn_gate_radius_m", "turn_shortfall", "turns_of"]

G = 9.80665
#: A target pass this far off the plan (s) after the turn allowance counts as short.
TURN_TOL_S = 0.5
log = logging.getLogger("uavmission.planner.construct")  # its messages are the constructive planner's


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


def turn_shortfall(problem, x: np.ndarray, turns: L1Turns, tol_s: float = TURN_TOL_S) -> list[tuple[int, float]]:
    """``(uav index, s off)`` for each UAV of ``x (n_var,)`` that passes its target more than
    ``tol_s`` off the planned time (or not near it: inf), or more than
    :data:`~uavmission.flight.l1.TARGET_MISS_TOL_M` from the point, or a waypoint before it more
    than :data:`~uavmission.flight.l1.WAYPOINT_TIME_TOL_S` off, even with the turn allowance, its
    airspeeds within ``[mission]``'s limits (default: its own speed range)."""
    return _short(_turn_flights(problem, x, turns), tol_s)


def _short(rows: list[tuple[int, float, float, float]], tol_s: float) -> list[tuple[int, float]]:
    return [(j, off) for j, off, before, miss in rows
            if abs(off) > tol_s or not before <= WAYPOINT_TIME_TOL_S or not miss <= TARGET_MISS_TOL_M]


def _rank(rows: list[tuple[int, float, float, float]], tol_s: float) -> tuple[int, int, float]:
    """How badly the flights ``rows`` (:func:`_turn_flights`) go, to keep the least bad of the short
    plans: the UAVs that miss the target point, those off its time, then the worst waypoint error
    before it (s); lower is better."""
    return (sum(not miss <= TARGET_MISS_TOL_M for *_, miss in rows), sum(abs(off) > tol_s for _, off, *_ in rows),
            max((before for _, _, before, _ in rows), default=0.0))


def _turn_flights(problem, x: np.ndarray, turns: L1Turns) -> list[tuple[int, float, float, float]]:
    """Per UAV of ``x`` flown with the turn allowance: ``(index, target pass off the plan s,
    worst waypoint before it off s, the target pass's distance from the point m)``."""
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
        accept = np.full(t.size, acc)
        va_t, passes = turn_compensated_airspeeds(pts, t, va, accept, (min(lo, va.min()), max(hi, va.max())),
                                                  turns, problem.wind)
        off = float(passes[-1] - t[-1]) if np.isfinite(passes[-1]) else math.inf
        before = float(np.max(np.abs(passes[:-1] - t[:-1]), initial=0.0))
        miss = np.empty(t.size)
        fly_l1(pts, va_t, accept, turns, problem.wind, miss_m=miss)
        out.append((j, off, before if math.isfinite(before) else math.inf, float(miss[-1])))
    return out


class TurnShortPlans:
    """The constructed plans whose turns fly short (:func:`turn_shortfall`) for the constructive
    planner: the least bad kept (:func:`_rank`: over the target first), and the slot
    assignment of the first, built again first at the gates moved out for it; its routes made
    the timing work, only its final legs were too short, and the assignments the planner ranks
    first may be the ones whose arrival windows do not meet."""

    def __init__(self, problem):
        self.problem, self.turns = problem, turns_of(problem)
        self.best, self.first, self._rank, self._az = None, False, None, None

    def offer(self, result, az: np.ndarray) -> bool:
        """Whether the plan ``result`` (of slot azimuths ``az (n_uav,)``) flies short; kept if so."""
        if self.turns is None:
            return False
        rows = _turn_flights(self.problem, result.x, self.turns)  # flown once, for both verdicts
        if not _short(rows, TURN_TOL_S):
            return False
        rank = _rank(rows, TURN_TOL_S)
        self.first = self.best is None
        if self.first:
            self._az = np.asarray(az, dtype=float)
        if self.first or rank < self._rank:
            self.best, self._rank = result, rank
        return True

    def wider_gates(self, R: float, radii: list[float]) -> list[float]:
        """The gate radii to try after a short plan at gate radius ``R`` (``radii``: those the
        planner tries already): out towards :func:`turn_gate_radius_m`, unless one is that far."""
        wide = turn_gate_radius_m(self.problem, self.turns)
        if wide <= R or any(r >= wide for r in radii):
            return []
        log.info("%s: a final leg of %.0f m is too short for the turn onto it; gates out to %.0f m",
                 self.problem.scenario.name, R - self.problem.approach_radius_m, wide)
        return [R + f * (wide - R) for f in (0.5, 1.0, 1.5)]

    def again_at(self, free: np.ndarray) -> list[np.ndarray]:
        """The first short plan's assignment to build again at a gate radius whose open azimuths
        are ``free (n_uav, n_az)``: ``[az]`` if each of its gates is open there, else ``[]``."""
        if self._az is None:
            return []
        idx = np.round(np.mod(self._az, 2 * math.pi) / (2 * math.pi) * free.shape[1]).astype(int) % free.shape[1]
        return [self._az] if bool(free[np.arange(free.shape[0]), idx].all()) else []
