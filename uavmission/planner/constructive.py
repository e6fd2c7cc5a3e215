"""The default algorithm around :func:`.construct.construct`: free waypoints
``"auto"``, and the paper's DE refining the constructed plan."""

from __future__ import annotations

import logging
from typing import Callable

import numpy as np

from .construct import MAX_FREE_WAYPOINTS, Construction, construct, needed_free_waypoints
from .clearance import path_violations
from .cost import CoordinationProblem
from .de import DEResult, DifferentialEvolution, Generation, Stagnation
from .routes import RoutePlanner
from .separation import Tracks, pair_conflicts
from ..scenario import ResolvedScenario, resolve
from ..terrain import Terrain

log = logging.getLogger(__name__)

__all__ = ["construct_scenario", "refine_constructed", "accepts"]

#: How many of the DE's best feasible individuals are checked against the constructed plan.
N_CANDIDATES = 8
#: Generations the refinement goes on without a lower best cost before it stops.
REFINE_PATIENCE = 25


def _with_k(sc: ResolvedScenario, k: int) -> ResolvedScenario:
    return resolve(sc.loaded.with_settings(path={"free_waypoints": int(k)}))


def _auto_start(problem: CoordinationProblem) -> int:
    """The fewest free waypoints the straight-in or shortest routes to the target suggest."""
    from .construct import _gate_radius

    rp = RoutePlanner(problem, _gate_radius(problem, 1.25))
    routes = []
    for j in range(problem.n_uav):
        d = problem.target - problem.starts[j]
        gate = problem.target - rp.gate_radius_m * d / max(float(np.hypot(*d)), 1e-9)
        r = rp.route(j, gate)
        routes.append(np.array([problem.starts[j], gate]) if r is None else r)
    need = needed_free_waypoints(problem, rp, routes, start_k=2)
    return max([k for k in need if k is not None] or [3])


def construct_scenario(sc: ResolvedScenario, terrain: Terrain) -> tuple[ResolvedScenario, Construction]:
    """The constructed plan of ``sc`` (its free waypoints chosen when ``"auto"``):
    ``(the scenario with its free waypoints, construction)``."""
    margin = sc.doc.coordination.margin_m
    if sc.doc.path.free_waypoints != "auto":
        return sc, construct(CoordinationProblem(sc, terrain), margin)
    k0 = _auto_start(CoordinationProblem(sc, terrain))
    first = None
    for k in range(k0, min(k0 + 3, MAX_FREE_WAYPOINTS) + 1):
        sck = _with_k(sc, k)
        c = construct(CoordinationProblem(sck, terrain), margin)
        log.info("%s: free_waypoints = auto: %d %s", sc.name, k, "fits" if c.ok else "does not fit")
        if c.ok:
            return sck, c
        first = first or (sck, c)
    return first


def accepts(problem: CoordinationProblem, x: np.ndarray, margin_m: float) -> bool:
    """Whether ``x (n_var,)`` is a coordinated plan with the planned margin:
    f2 = f4 = 0, arrivals within 0.1 % of the flight (and the tolerance), every
    pair apart in continuous time under both speed laws."""
    terms = problem.terms(x[None])
    if not problem.feasible(terms)[0]:
        return False
    paths = problem.decode(x)
    a = paths.arrival_s
    if a.max() - a.min() > min(problem.arrival_tolerance_s, 0.001 * a.max()):
        return False
    if path_violations(problem, paths.waypoints_m):
        return False
    return not pair_conflicts(Tracks(problem, paths, step_s=min(0.25, problem.dt_s)), margin_m)


def refine_constructed(sc: ResolvedScenario, problem: CoordinationProblem, construction: Construction, seed: int,
                       generations: int, population: int,
                       callback: Callable[[Generation], object] | None) -> tuple[DEResult, np.ndarray, str]:
    """The paper's DE (with the arrival re-timing repair) from a population
    holding the constructed plan; its best feasible individuals replace the
    constructed plan only if they cost less and :func:`accepts` them.
    ``(result, x, source)``."""
    de = sc.doc.de
    x0 = construction.x
    solver = DifferentialEvolution(problem, population=population, F=de.F, Cr=de.Cr, seed=seed,
                                   repair=problem.retime, repair_once_feasible=True, initial=x0[None])
    # The constructed plan is already coordinated: the DE stops once it stops improving.
    result = solver.solve(Stagnation(generations, REFINE_PATIENCE), callback=callback)
    cost0 = float(problem.evaluate(x0[None])[0][0])
    order = [i for i in np.argsort(result.population_cost, kind="stable") if result.population_feasible[i]]
    margin = sc.doc.coordination.margin_m
    for i in order[:N_CANDIDATES]:
        x = result.population[i]
        if result.population_cost[i] < cost0 - 1e-9 and accepts(problem, x, margin):
            return result, x.copy(), "de refinement"
        if result.population_cost[i] >= cost0 - 1e-9:
            break
    return result, x0.copy(), "construction"
