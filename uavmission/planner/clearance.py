"""The planner's side of the exact terrain check (:mod:`uavmission.clearance`).

The terrain is judged on sub-cells (:meth:`.Terrain.fine_solid`).  The planner's two
grids come from them (:meth:`.TerrainClearance.search_mask`): the constructive
routes' grid closes a cell whose centre is within ``margin_m`` plus half a cell's
diagonal and an eighth of a cell of a solid sub-cell, so a route free on it keeps
``margin_m``; the cost's f2 grid closes only those within ``margin_m`` plus an eighth
of a cell.  Every plan's legs are then checked exactly (:func:`path_violations`),
and starts and targets that keep ``margin_m`` are opened on both grids
(:func:`carve_points`).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np

from ..clearance import TerrainClearance, square_distance_m
from ..terrain import Terrain

__all__ = ["LegClearance", "RUN_OUT_CLEAR_MAX_M", "TerrainClearance", "carve_points", "path_violations",
           "problem_clearances", "run_out_clear_m"]

#: The longest run-out recorded (plandir.UavRecord.run_out_clear_m): more than any vehicle
#: profile's run-out needs (missions.profiles.VehicleProfile.run_out_m).
RUN_OUT_CLEAR_MAX_M = 1000.0


@dataclass(frozen=True)
class LegClearance:
    """The closest point of one leg to the terrain, when it is closer than ``margin_m`` allows."""

    uav: int
    leg: int  # 0-based: waypoint ``leg`` -> ``leg + 1``
    east_m: float
    north_m: float
    distance_m: float  # to the nearest solid cell's square or the map's edge (0: inside one)
    required_m: float


def problem_clearances(problem) -> list[TerrainClearance]:
    """One :class:`TerrainClearance` per UAV of a :class:`.CoordinationProblem` (shared by altitude)."""
    cache = getattr(problem, "_clearances", None)
    if cache is None:
        cache = altitude_clearances(problem.terrain, problem.scenario)
        problem._clearances = cache
    return cache


#: Terrain → {(alt_m, vertical clearance, margin): TerrainClearance}: the planner builds a problem
#: several times over one terrain (a check, each count of free waypoints); the distance
#: transforms are made once.
_BY_TERRAIN: "weakref.WeakKeyDictionary[Terrain, dict]" = weakref.WeakKeyDictionary()


def altitude_clearances(terrain: Terrain, scenario) -> list[TerrainClearance]:
    """One :class:`TerrainClearance` per UAV of a resolved scenario, shared by altitude."""
    fl = scenario.doc.flight
    by_alt = _BY_TERRAIN.setdefault(terrain, {})
    out = []
    for alt in scenario.alt_m:
        key = (float(alt), float(fl.vertical_clearance_m), float(fl.margin_m))
        if key not in by_alt:
            by_alt[key] = TerrainClearance(terrain, *key)
        out.append(by_alt[key])
    return out


def carve_points(problem, masks: np.ndarray) -> None:
    """Open, in UAV ``j``'s grid ``masks[j]`` (in place), the cells within reach of its start and
    of the target that the grid's slack closes although the point itself is clear: every cell
    meeting the disc around the point whose radius is its exact clearance less ``margin_m`` (and the
    samples' slack).  Points in that disc keep ``margin_m``; the rest of such a cell is judged by the
    exact check of the legs.  A point that is not clear stays closed (``check_points`` refuses it)."""
    t = problem.terrain
    cl = problem_clearances(problem)
    c = t.cell_m
    ny, nx = t.shape
    for j in range(problem.n_uav):
        for p in (problem.starts[j], problem.target):
            if not bool(t.contains(p[0], p[1])):
                continue
            r0, c0 = (int(v) for v in t.cell_index(p[0], p[1]))
            if not masks[j, r0, c0]:
                continue
            d = cl[j].nearest_m(p, problem.growth_m + 2.0 * c)
            # Points within rho of p keep margin_m (the legs' check still judges them exactly).
            rho = (problem.growth_m + 2.0 * c if math.isinf(d) else d) - cl[j].margin_m
            if rho <= 0:
                continue
            k = int(min(math.ceil(rho / c) + 1, max(ny, nx)))
            ra, rb, ca, cb = max(r0 - k, 0), min(r0 + k + 1, ny), max(c0 - k, 0), min(c0 + k + 1, nx)
            rr, cc = np.mgrid[ra:rb, ca:cb]
            x0 = t.east0_m + cc * c
            y0 = t.north0_m + rr * c
            meets = square_distance_m(p[0], p[1], x0, y0, c) < rho
            masks[j, ra:rb, ca:cb][meets] = 0


def path_violations(problem, waypoints_m: np.ndarray) -> list[LegClearance]:
    """Every leg of ``waypoints_m (n_uav, n_wp, 2)`` closer to the terrain than ``margin_m``
    allows, its closest point each."""
    cl = problem_clearances(problem)
    out = []
    for j, wp in enumerate(np.asarray(waypoints_m)):
        for k in range(len(wp) - 1):
            w = cl[j].worst_on_leg(wp[k], wp[k + 1])
            if w is not None:
                out.append(LegClearance(j, k, float(w[1][0]), float(w[1][1]), w[0], cl[j].margin_m))
    return out


def run_out_clear_m(problem, waypoints_m: np.ndarray) -> np.ndarray:
    """How far beyond the target each UAV's final approach line, continued, keeps ``margin_m``
    from the terrain and the map's edge: ``(n_uav,)``, at most :data:`RUN_OUT_CLEAR_MAX_M`.

    The samples are a quarter cell apart; the distance field is 1-Lipschitz, so an interval
    whose two samples both keep ``margin_m + h / 2`` keeps ``margin_m`` throughout."""
    cl = problem_clearances(problem)
    out = np.zeros(len(cl))
    for j, wp in enumerate(np.asarray(waypoints_m)):
        a, b = wp[-2], wp[-1]
        d = b - a
        n = float(np.hypot(*d))
        if n <= 0:
            continue
        pts = cl[j].leg_samples(b, b + d / n * RUN_OUT_CLEAR_MAX_M)
        h = RUN_OUT_CLEAR_MAX_M / max(len(pts) - 1, 1)
        bad = np.flatnonzero(cl[j].distance_m(pts) < cl[j].margin_m + 0.5 * h)
        # Clear up to the sample before the first one that might not keep the margin.
        out[j] = RUN_OUT_CLEAR_MAX_M if bad.size == 0 else max(float(bad[0] - 1) * h, 0.0)
    return out
