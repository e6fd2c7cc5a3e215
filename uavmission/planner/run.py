"""From a scenario to a timed multi-UAV plan: terrain → problem → DE → simulation."""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .. import _compiled
from .clearance import LegClearance, path_violations
from .cost import CoordinationProblem, Paths
from .de import DEResult, DifferentialEvolution, Generation
from ..errors import FrameError, InfeasiblePlanWarning
from .refine import Refinement, time_on_target_many
from ..scenario import ResolvedScenario
from .construct import Construction
from .constructive import construct_scenario, refine_constructed
from .seeding import GATE_FACTORS, route_population
from .separation import Conflict, Tracks, pair_conflicts
from .simulator import Timeline, min_separation_m, simulate
from ..terrain import Terrain, build_terrain

log = logging.getLogger(__name__)


def _as_given(spec, p: np.ndarray) -> str:
    """The point as the user wrote it (lat/lon or ENU), with its ENU position if given in degrees."""
    if getattr(spec, "lat_deg", None) is not None:
        # As written: a float's repr is the shortest text that reads back to it.
        return (f"lat_deg = {float(spec.lat_deg)!r}, lon_deg = {float(spec.lon_deg)!r} "
                f"(east_m = {p[0]:.1f}, north_m = {p[1]:.1f})")
    return f"east_m = {p[0]:.1f}, north_m = {p[1]:.1f}"


def _swap_hint(sc: ResolvedScenario, terrain: Terrain, spec) -> str:
    """A hint when the point given in degrees would be on the terrain with lat and lon swapped."""
    lat, lon = getattr(spec, "lat_deg", None), getattr(spec, "lon_deg", None)
    if lat is None or abs(lon) > 90:
        return ""
    try:
        e, n = sc.frame.horizontal_to_enu(lon, lat)
    except FrameError:  # a hint only: none where the swapped point has no ENU position
        return ""
    if bool(terrain.contains(float(e), float(n))):
        return f"; with lat and lon swapped (lat_deg = {float(lon)!r}, lon_deg = {float(lat)!r}) it would be on it"
    return ""


def check_points(sc: ResolvedScenario, terrain: Terrain, problem: CoordinationProblem) -> None:
    """Start and target points must be on the terrain and outside obstacles."""
    w, s, e, n = terrain.extent_m
    allowed = f"the terrain covers east {w:.0f}..{e:.0f} m, north {s:.0f}..{n:.0f} m"
    pts = [("target", sc.target_m, None, sc.doc.target)] + [
        (f"uav[{j}] ({u.name!r}).start", sc.starts_m[j], j, u.start) for j, u in enumerate(sc.doc.uav)
    ]
    for key, p, j, spec in pts:
        where = _as_given(spec, p)
        if not bool(terrain.contains(p[0], p[1])):
            raise sc.loaded.error(key, f"{where} is outside the terrain; {allowed}{_swap_hint(sc, terrain, spec)}")
        r, c = terrain.cell_index(p[0], p[1])
        if terrain.blocked is not None and terrain.blocked[r, c]:
            spec = sc.doc.terrain
            raise sc.loaded.error(key, f"{where} is off the DEM's data (outside its footprint or nodata), which "
                                       f"counts as an obstacle (terrain.outside = {getattr(spec, 'outside', None)!r}, "
                                       f"terrain.nodata = {getattr(spec, 'nodata', None)!r}); move it onto the DEM")
        ny, nx = terrain.shape
        if sc.doc.de.algorithm == "paper":  # the paper's grid: the edge cells grown like the obstacles
            edge_m, need_m = (min(r, c, ny - 1 - r, nx - 1 - c) + 1) * terrain.cell_m, problem.growth_m
        else:  # the point itself keeps margin_m (and the samples' slack) from the edge
            edge_m = min(p[0] - w, e - p[0], p[1] - s, n - p[1])
            need_m = sc.doc.flight.margin_m + terrain.cell_m / 8.0
        if edge_m <= need_m:
            raise sc.loaded.error(key, f"{where} is within {need_m:.0f} m of the terrain's edge (off the map "
                                       f"is an obstacle, kept margin_m away like the others); {allowed}")
        for jj in range(sc.n_uav) if j is None else [j]:
            if problem.masks[jj, r, c]:
                elev = terrain.elevation_m[r, c]
                raise sc.loaded.error(
                    key,
                    f"{where} is inside an obstacle for {sc.doc.uav[jj].name!r} (terrain {elev:.0f} m, "
                    f"obstacles are terrain >= alt_m - vertical_clearance_m = "
                    f"{sc.alt_m[jj] - sc.doc.flight.vertical_clearance_m:.0f} m, grown by {problem.growth_m:.0f} m: "
                    f"margin_m = {sc.doc.flight.margin_m:.0f} m plus the grid's slack); move it to open water",
                )


@dataclass(frozen=True, eq=False)
class Plan:
    """A finished plan: the optimiser's result decoded and simulated."""

    scenario: ResolvedScenario
    terrain: Terrain
    problem: CoordinationProblem
    result: DEResult
    x: np.ndarray  # (n_var,) the plan's design vector (after refinement)
    refinement: Refinement | None
    paths: Paths
    timeline: Timeline
    terms: np.ndarray  # (5,)
    seed: int
    optimizer_s: float
    attempts: int = 1  # DE runs made (restarts of the default algorithm + 1)
    construction: Construction | None = None  # the constructive planner's plan or its causes
    source: str = "de"  # where the plan comes from: "construction", "de refinement" or "de"
    kernel_load_s: float = 0.0  # of optimizer_s: loading the compiled kernels (0 when already loaded)
    #: Legs closer to the terrain than margin_m on the exact check (:mod:`.clearance`), though the grid passes.
    clearance: tuple[LegClearance, ...] = ()
    #: Pairs closer than d_safe between the cost's time steps (a plan the DE alone made).
    separation_gaps: tuple[Conflict, ...] = ()
    #: Over every attempt: the DE's generations and cost evaluations (``result`` is the kept one's).
    generations_total: int = 0
    evaluations_total: int = 0
    #: Every cost evaluation within ``optimizer_s`` (the DE's, the time-on-target refinement's, the checks').
    cost_evaluations: int = 0

    @property
    def feasible(self) -> bool:
        return (bool(self.problem.feasible(self.terms[None])[0]) and not self.clearance
                and not self.separation_gaps)

    @property
    def cost(self) -> float:
        return float(self.terms @ self.problem.weights)

    @property
    def arrival_spread_pct(self) -> float:
        a = self.paths.arrival_s
        return float(100.0 * (a.max() - a.min()) / a.max())

    @property
    def min_separation_m(self) -> float:
        # Outside the zone plan.json records (what validate exempts); the planner itself kept d_safe
        # down to the paper's zone, which may be smaller.
        return min_separation_m(self.timeline, self.scenario.target_m, self.scenario.approach_radius_m,
                                self.problem.dt_s, self.paths.t_s[:, -2])

    @property
    def approach_deg(self) -> np.ndarray:
        """Azimuth (deg, CCW from east) of each final approach as seen from the
        target, i.e. of ``last free waypoint - target``, eq. (5)."""
        d = self.paths.waypoints_m[:, -2] - self.paths.waypoints_m[:, -1]
        return np.degrees(np.arctan2(d[:, 1], d[:, 0])) % 360.0


ROUTE_STREAM = 1  # entropy word of the route seeding's random stream (beside the seed)
SPREAD_GOAL_FRACTION = 0.001  # the restarts aim at arrivals within 0.1 % of the flight time
TOT_TOLERANCE_S = 0.1  # arrivals within this count as together (issue: time on target)


def mission_separation_m(problem: CoordinationProblem, x: np.ndarray) -> float:
    """Smallest separation outside the terminal zone, on the planner's time
    grid, when each leg is flown at its mean speed (what the exported
    missions command) instead of the planned linear speed ramp."""
    paths = problem.decode(x)
    tl = simulate(paths, problem.dt_s, tuple(str(j) for j in range(problem.n_uav)), mission_speeds=True)
    return min_separation_m(tl, problem.target, problem.terminal_radius_m, problem.dt_s, paths.t_s[:, -2])


def _refine_best(problem: CoordinationProblem, result: DEResult, n_try: int = 50):
    """Re-time the best few feasible individuals of the final population and
    keep the one that costs least after refinement: the optimiser's best may
    have paths whose lengths no speed schedule can make arrive together."""
    pop, cost, feas = result.population, result.population_cost, result.population_feasible
    order = [i for i in np.argsort(cost, kind="stable") if feas[i]] or [int(np.argmin(cost))]
    seen: list[np.ndarray] = []
    for i in order:
        if not any(np.array_equal(pop[i], s) for s in seen):
            seen.append(pop[i])
            if len(seen) >= n_try:
                break
    refined = time_on_target_many(problem, seen)  # together: one bisection, one batch of the cost
    terms = problem.terms(np.stack([r.x for r in refined]))
    best = None
    for r, t in zip(refined, terms):
        feasible = bool(problem.feasible(t[None])[0])
        # Feasible first, then kept apart as the missions fly it (each leg
        # at its mean speed, not the planned ramp), then arriving together
        # (the point of the refinement), then cost.
        flown_apart = feasible and mission_separation_m(problem, r.x) >= problem.d_safe_m
        key = (not feasible, not flown_apart, r.spread_after_s > TOT_TOLERANCE_S, float(problem.cost(t[None])[0]))
        if best is None or key < best[0]:
            best = (key, r)
    assert best is not None
    return best[1].x, best[1]


#: Time step (s) of the continuous-time separation verdict on a plan the DE alone made.
VERDICT_STEP_S = 0.05


def _exact_problems(problem: CoordinationProblem, x: np.ndarray) -> tuple[tuple[LegClearance, ...], list[Conflict]]:
    """What the grid's verdict misses on a DE plan: legs too close to the terrain itself, and pairs
    closer than d_safe between the cost's time steps (under either speed law); empty: none."""
    paths = problem.decode(x)
    clearance = tuple(path_violations(problem, paths.waypoints_m))
    conflicts = pair_conflicts(Tracks(problem, paths, step_s=min(VERDICT_STEP_S, problem.dt_s)), 0.0)
    return (clearance, conflicts) if (clearance or conflicts) else ()


def _verdict(sc: ResolvedScenario, problem: CoordinationProblem, result: DEResult, x: np.ndarray, source: str,
             feasible: bool) -> tuple[tuple[LegClearance, ...], tuple[Conflict, ...]]:
    """Warn of what breaks the plan ``x``; beyond the grid's verdict ``feasible``, the exact checks
    of every planner but the paper's (which keeps the paper's grid model): the terrain itself,
    and, on a plan the DE alone made (``source`` "de"), separation in continuous time.
    ``(legs too close to the terrain, pairs too close between the time steps)``."""
    if not feasible:
        warnings.warn(f"{sc.name}: {result.message}; the plan crosses an obstacle or breaks d_safe",
                      InfeasiblePlanWarning, stacklevel=3)
        return (), ()
    if sc.doc.de.algorithm == "paper":
        return (), ()
    if source == "de":
        clearance, gaps = _exact_problems(problem, x) or ((), [])
    else:
        clearance, gaps = path_violations(problem, problem.decode(x).waypoints_m), []
    names = [u.name for u in sc.doc.uav]
    for c in clearance[:1]:
        warnings.warn(f"{sc.name}: {names[c.uav]} leg {c.leg + 1} passes {c.distance_m:.0f} m from the "
                      f"terrain (margin_m = {sc.doc.flight.margin_m:g} m)", InfeasiblePlanWarning, stacklevel=3)
    for c in gaps[:1]:
        warnings.warn(f"{sc.name}: {names[c.a]} and {names[c.b]} come within {c.distance_m:.0f} m < d_safe = "
                      f"{problem.d_safe_m:g} m at t = {c.t_s:.1f} s, between the planner's time steps",
                      InfeasiblePlanWarning, stacklevel=3)
    return tuple(clearance), tuple(gaps)


def attempt_seed(seed: int, attempt: int) -> int:
    """The DE seed of restart ``attempt`` (0: ``seed`` itself), derived from the
    one seed so the same seed still gives the same plan, bit for bit."""
    if attempt == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(attempt)]).generate_state(1, np.uint32)[0])


def _solve_once(sc: ResolvedScenario, problem: CoordinationProblem, seed: int, generations: int, population: int,
                callback: Callable[[Generation], object] | None, gate_factor: float = GATE_FACTORS[0]):
    """One DE run and its refinement: ``(result, x, refinement, coordinated)``;
    ``coordinated``: feasible, apart at the missions' speeds and arriving
    within the scenario's ``arrival_tolerance_s``."""
    de = sc.doc.de
    retime = de.algorithm in ("retime", "constructive")  # the constructive fallback is the retime DE
    # A fifth of the initial population starts on the shortest routes around the obstacles.
    initial = (route_population(problem, np.random.default_rng(np.random.SeedSequence([seed, ROUTE_STREAM])),
                                max(1, population // 5), gate_factor=gate_factor) if retime else None)
    solver = DifferentialEvolution(problem, population=population, F=de.F, Cr=de.Cr, seed=seed,
                                   repair=problem.retime if retime else None, repair_once_feasible=True,
                                   initial=initial)
    result = solver.solve(generations, callback=callback)
    x, refinement = result.x, None
    if sc.doc.coordination.time_on_target:
        x, refinement = _refine_best(problem, result)
    terms = problem.terms(x[None])
    arrival = problem.decode(x).arrival_s
    spread = float(arrival.max() - arrival.min())
    apart = (bool(problem.feasible(terms)[0]) and mission_separation_m(problem, x) >= problem.d_safe_m
             and (not retime or not _exact_problems(problem, x)))
    # Coordinated: within the scenario's tolerance; and the restarts aim at 0.1 % of the flight.
    coordinated = apart and spread <= sc.doc.coordination.arrival_tolerance_s
    together = coordinated and spread <= SPREAD_GOAL_FRACTION * float(arrival.max())
    return result, x, refinement, (not coordinated, not together, spread)


def plan(sc: ResolvedScenario, *, seed: int | None = None, generations: int | None = None,
         population: int | None = None, terrain: Terrain | None = None,
         callback: Callable[[Generation], object] | None = None) -> Plan:
    """Plan the scenario; the keyword overrides replace its ``[de]`` values.

    ``"constructive"`` (the default) builds a plan feasible by construction
    (:mod:`.construct`) and lets the DE refine it (:func:`_refine_constructed`);
    when no plan can be constructed it tries the ``"retime"`` DE for two runs
    and keeps the construction's causes for the diagnosis.  ``"retime"``
    restarts the DE (``[de] restarts`` times at most, each from a seed derived
    from ``seed`` and with seed routes through gates at the next radius of
    ``GATE_FACTORS``) while its plan is not coordinated.  ``"paper"`` runs the
    published DE once."""
    de = sc.doc.de
    seed = de.seed if seed is None else seed
    generations = de.generations if generations is None else generations
    population = de.population if population is None else population
    terrain = build_terrain(sc) if terrain is None else terrain
    t0 = time.perf_counter()
    kernel_load_s = _compiled.ensure_loaded()  # inside optimizer_s
    construction = None
    if de.algorithm == "constructive":
        sc, construction = construct_scenario(sc, terrain)
    problem = CoordinationProblem(sc, terrain)
    check_points(sc, terrain, problem)
    if construction is not None and construction.ok:
        result, x, source = refine_constructed(sc, problem, construction, seed, generations, population, callback)
        totals = [result.nit, result.nfev]
        refinement = None
        k = 0
    else:
        attempts = 1 + (de.restarts if de.algorithm == "retime" else 0)
        if construction is not None:  # the DE's last chance where no plan could be constructed
            proven = ({c.kind for c in construction.causes} & {"terminal geometry", "enclosed start"}
                      or (construction.causes and "no common arrival exists" in construction.causes[0].message))
            attempts = 1 if proven else 1 + de.restarts
        best = None
        totals = [0, 0]
        for k in range(attempts):
            result, x, refinement, rank = _solve_once(sc, problem, attempt_seed(seed, k), generations, population,
                                                      callback, GATE_FACTORS[k % len(GATE_FACTORS)])
            totals = [totals[0] + result.nit, totals[1] + result.nfev]
            log.info("%s: attempt %d: %s (%d evaluations)%s", sc.name, k + 1, result.message, result.nfev,
                     "" if refinement is None else f"; time-on-target refinement: {refinement.message}")
            if best is None or rank < best[0]:
                best = (rank, result, x, refinement)
            if not any(rank[:2]):
                break
        _, result, x, refinement = best
        source = "de"
    optimizer_s = time.perf_counter() - t0
    cost_evaluations = problem.rows_evaluated  # within optimizer_s: the DE's, the refinement's, the checks'
    feasible = bool(problem.feasible(problem.terms(x[None]))[0])
    clearance, gaps = _verdict(sc, problem, result, x, source, feasible)
    feasible = feasible and not (clearance or gaps)
    paths = problem.decode(x)
    timeline = simulate(paths, sc.doc.coordination.dt_s, tuple(u.name for u in sc.doc.uav))
    flown = mission_separation_m(problem, x)
    if feasible and flown < problem.d_safe_m:
        warnings.warn(f"{sc.name}: flown at the missions' constant leg speeds, two UAVs come within "
                      f"{flown:.0f} m < d_safe = {problem.d_safe_m:g} m outside the terminal zone",
                      InfeasiblePlanWarning, stacklevel=2)
    terms = problem.terms(x[None])[0]
    return Plan(sc, terrain, problem, result, x, refinement, paths, timeline, terms, int(seed), optimizer_s,
                attempts=k + 1, construction=construction, source=source, kernel_load_s=kernel_load_s,
                clearance=clearance, separation_gaps=gaps, generations_total=totals[0], evaluations_total=totals[1],
                cost_evaluations=cost_evaluations)
