"""The paper's cost, eqs. (1)–(10), as a problem object separate from the optimiser.

Design vector layout (``n_var = n_uav * n_free * 3``)::

    x.reshape(n_uav, n_free, 3)[j, k] = (seg_length_m, seg_angle_deg, speed_m_s)

for UAV ``j`` and free waypoint ``k``: the segment from waypoint ``k`` to
``k + 1`` (waypoint 0 is the start), its direction (for ``k = 0`` absolute,
counter-clockwise from east; otherwise relative to the previous segment) and
the speed at its end.  The last leg runs from the last free waypoint to the
target; the start and target speeds are fixed by the scenario.

Wind (the scenario's ``[wind]``): the speeds are airspeeds (the bounds are
the UAVs' airspeed limits) and the timing that f4, f5 and the retime repair
see is that of the ground tracks in the wind, each leg's ground speed
ramping between the ground speeds of its end airspeeds
(:func:`uavmission.flight.ramp_times_s`).  Calm air keeps the paper's
arithmetic bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import _compiled
from ..flight import (Flight, UniformWind, as_wind, leg_ground_speeds_m_s, leg_lengths_m, ramp_durations_s,
                      ramp_times_s)
from ..scenario import ResolvedScenario, free_waypoints_of
from ..terrain import Terrain

N_TERMS = 5
SYNC_WEIGHT_PER_S = 100.0  # cost per second of arrival spread beyond the tolerance (as w4 per step of f4)


@dataclass(frozen=True, eq=False)
class Paths:
    """Decoded paths of one design vector.

    Attributes
    ----------
    waypoints_m : ndarray, shape (n_uav, n_free + 2, 2)
        East/north of start, free waypoints and target.
    speeds_m_s : ndarray, shape (n_uav, n_free + 2)
        Speed at each waypoint.
    t_s : ndarray, shape (n_uav, n_free + 2)
        Planned time at each waypoint (launch at 0).
    leg_length_m, leg_duration_s : ndarray, shape (n_uav, n_free + 1)
    """

    waypoints_m: np.ndarray
    speeds_m_s: np.ndarray
    t_s: np.ndarray
    leg_length_m: np.ndarray
    leg_duration_s: np.ndarray
    wind: UniformWind | None = None  # the wind flown in (None: calm); speeds_m_s are then airspeeds

    @property
    def arrival_s(self) -> np.ndarray:
        return self.t_s[:, -1]

    @property
    def length_m(self) -> np.ndarray:
        return self.leg_length_m.sum(axis=1)

    def flights(self) -> list[Flight]:
        """Each UAV's :class:`~uavmission.flight.Flight` (the ramp law, in ``wind``)."""
        if self.wind is not None:
            return [Flight.ramp(self.waypoints_m[j], self.speeds_m_s[j], wind=self.wind)
                    for j in range(self.speeds_m_s.shape[0])]
        return [Flight.ramp(self.waypoints_m[j], self.speeds_m_s[j],
                            timing=(self.leg_length_m[j], self.leg_duration_s[j], self.t_s[j]))
                for j in range(self.speeds_m_s.shape[0])]


def paths_from_waypoints(waypoints_m: np.ndarray, speeds_m_s: np.ndarray,
                         wind: UniformWind | None = None) -> Paths:
    """Leg timing of waypoints ``(n_uav, n_wp, 2)`` and speeds ``(n_uav, n_wp)``
    (airspeeds in ``wind``), by the flight model."""
    wp = np.ascontiguousarray(waypoints_m, dtype=np.float64)
    v = np.ascontiguousarray(speeds_m_s, dtype=np.float64)
    wind = as_wind(wind)
    L, T, t = ramp_times_s(wp, v, wind)
    return Paths(wp, v, t, L, T, wind)


#: Obstacle growth beyond margin_m, in cells, of the constructive planner's routes (see CoordinationProblem).
GRID_SLACK_CELLS = 0.5 * math.sqrt(2.0) + 0.125
#: The same of the cost's f2 (the DE's grid; legs are judged exactly after it).
COST_SLACK_CELLS = 0.125


class CoordinationProblem:
    """The coordinated path-planning cost over one terrain.

    Parameters
    ----------
    scenario : ResolvedScenario
    terrain : Terrain

    Attributes
    ----------
    lower, upper : ndarray, shape (n_var,)
        Bounds of the design vector.
    weights : ndarray, shape (5,)
    masks : ndarray, shape (n_uav, ny, nx), uint8
        Grown obstacle mask of each UAV (at its flight altitude).
    """

    def __init__(self, scenario: ResolvedScenario, terrain: Terrain):
        doc = scenario.doc
        self.scenario = scenario
        self.terrain = terrain
        self.rows_evaluated = 0  # design vectors through terms(): every cost evaluation, the DE's and the rest
        self.n_uav = scenario.n_uav
        self.n_free = free_waypoints_of(doc)
        self.n_var = self.n_uav * self.n_free * 3
        self.masks, self.route_masks = self._grids(scenario, terrain)
        lo = np.empty((self.n_uav, self.n_free, 3))
        hi = np.empty_like(lo)
        for j, u in enumerate(doc.uav):
            lo[j, :, 0], hi[j, :, 0] = doc.path.seg_length_m
            lo[j, :, 1], hi[j, :, 1] = doc.path.seg_angle_deg
            lo[j, 0, 1], hi[j, 0, 1] = scenario.first_angle_deg[j]
            lo[j, :, 2], hi[j, :, 2] = u.speed_min_m_s, u.speed_max_m_s
        self.lower = lo.ravel()
        self.upper = hi.ravel()
        c = doc.cost
        self.weights = np.array([c.w1, c.w2, c.w3, c.w4, c.w5], dtype=float)
        self.starts = np.ascontiguousarray(scenario.starts_m, dtype=float)
        self.target = np.ascontiguousarray(scenario.target_m, dtype=float)
        self.v0 = np.array([u.speed_initial_m_s for u in doc.uav], dtype=float)
        self.vf = np.array([u.speed_final_m_s for u in doc.uav], dtype=float)
        self.vmin = np.array([u.speed_min_m_s for u in doc.uav], dtype=float)
        self.vmax = np.array([u.speed_max_m_s for u in doc.uav], dtype=float)
        # Half a cell: no cell can be stepped over between two samples.
        self.sample_spacing_m = terrain.cell_m / 2.0
        self.d_safe_m = doc.coordination.d_safe_m
        self.terminal_radius_m = scenario.terminal_radius_m  # the exemption zone of f4
        self.approach_radius_m = scenario.approach_radius_m  # where the constructive planner's slots lie
        self.dt_s = doc.coordination.dt_s
        self.arrival_tolerance_s = doc.coordination.arrival_tolerance_s
        # Coordination is a requirement of the default algorithm: desynchronising is no way out of d_safe.
        self.sync_weight = 0.0 if doc.de.algorithm == "paper" else SYNC_WEIGHT_PER_S
        self.sample_penalty = c.obstacle_sample_penalty
        self.path_penalty = c.obstacle_path_penalty
        # The wind the plan is flown in: speeds are airspeeds, f4 and f5 (and the
        # retime repair) fly the ground tracks in it.  None: calm air.
        w = doc.wind
        self.wind = None if w is None else as_wind(UniformWind.from_metar(w.speed_m_s, w.from_deg))
        self.wind_e_m_s = 0.0 if self.wind is None else float(self.wind.east_m_s)
        self.wind_n_m_s = 0.0 if self.wind is None else float(self.wind.north_m_s)
        if doc.de.algorithm != "paper":  # a start or target the grid's slack closes, though it is clear, is opened
            from .clearance import carve_points

            carve_points(self, self.masks)
            carve_points(self, self.route_masks)

    def _grids(self, scenario: ResolvedScenario, terrain: Terrain) -> tuple[np.ndarray, np.ndarray]:
        """``(masks, route_masks)``, each ``(n_uav, ny, nx)`` uint8: the cost's f2 grid and the
        constructive planner's routes' grid (every route free on it keeps margin_m)."""
        doc = scenario.doc
        masks: list[np.ndarray] = []
        cache: dict = {}
        # Every planner but the paper's: the routes' grid closes a cell whose centre is within
        # margin_m plus half a cell's diagonal (a path point is that far from its cell's centre) and
        # an eighth of a cell (a leg sampled a quarter cell apart strays that far from its samples)
        # of the terrain, judged on sub-cells by the highest terrain within each (clearance.py), so
        # a route free on it keeps margin_m.  The cost's f2 closes only the cells whose centre is
        # within margin_m and an eighth of a cell: narrower water stays open to the DE, and every
        # plan's legs are then checked exactly (clearance.py).  The map's edge: cells closer than margin_m.
        # The paper's DE keeps the paper's model: heights at the mesh points, obstacles grown by the
        # vehicle's margin alone, and the map's edge not grown (off the map stays an obstacle).
        paper = doc.de.algorithm == "paper"
        ny, nx = terrain.shape
        edge = np.minimum.outer(np.minimum(np.arange(ny), ny - 1 - np.arange(ny)),
                                np.minimum(np.arange(nx), nx - 1 - np.arange(nx)))
        if paper:
            self.growth_m = doc.flight.margin_m
            for alt in scenario.alt_m:
                if float(alt) not in cache:
                    cache[float(alt)] = terrain.obstacles(float(alt), doc.flight.vertical_clearance_m,
                                                          self.growth_m, peak=False).astype(np.uint8)
                masks.append(cache[float(alt)])
            border = np.zeros((ny, nx), dtype=np.uint8)
        else:
            from .clearance import altitude_clearances

            self.growth_m = doc.flight.margin_m + COST_SLACK_CELLS * terrain.cell_m
            self._clearances = altitude_clearances(terrain, scenario)
            route_masks = []
            for cl in self._clearances:
                if id(cl) not in cache:
                    cache[id(cl)] = (cl.search_mask(COST_SLACK_CELLS * terrain.cell_m).astype(np.uint8),
                                     cl.search_mask(GRID_SLACK_CELLS * terrain.cell_m).astype(np.uint8))
                masks.append(cache[id(cl)][0])
                route_masks.append(cache[id(cl)][1])
            border = (edge * terrain.cell_m < doc.flight.margin_m + terrain.cell_m / 8.0).astype(np.uint8)
        cost_grid = np.ascontiguousarray(np.stack([m | border for m in masks]))
        return cost_grid, (cost_grid if paper else np.ascontiguousarray(np.stack([m | border for m in route_masks])))

    def terms(self, X: np.ndarray) -> np.ndarray:
        """Cost terms f1…f5 of a population: ``X (pop, n_var)`` → ``(pop, 5)``."""
        X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
        if X.shape[1] != self.n_var:
            raise ValueError(f"design vectors have {X.shape[1]} variables; this problem has {self.n_var}")
        out = np.empty((X.shape[0], N_TERMS))
        t = self.terrain
        self.rows_evaluated += X.shape[0]
        _compiled.kernels().population_terms(
            X, self.starts, self.target, self.v0, self.vf, self.n_free, self.masks,
            t.east0_m, t.north0_m, t.cell_m, self.sample_spacing_m, self.sample_penalty,
            self.path_penalty, self.d_safe_m, self.terminal_radius_m, self.dt_s, self.wind_e_m_s, self.wind_n_m_s,
            out,
        )
        return out

    def retime(self, X: np.ndarray, iterations: int = 48) -> np.ndarray:
        """The repair of the default algorithm: ``X (pop, n_var)`` → the same
        paths with each UAV's speeds re-timed so the team arrives together
        whenever its path lengths and speed limits allow
        (:func:`._kernels.retime_population`); the DE then searches geometry."""
        X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
        out = np.empty_like(X)
        _compiled.kernels().retime_population(X, self.starts, self.target, self.v0, self.vf, self.n_free, self.vmin,
                                              self.vmax, iterations, self.wind_e_m_s, self.wind_n_m_s, out)
        return out

    def arrival_s(self, waypoints_m: np.ndarray, speeds_m_s: np.ndarray) -> np.ndarray:
        """Ramp-law arrival times of paths ``(..., n_wp, 2)`` at waypoint speeds
        ``(..., n_wp)`` (the shapes broadcast, e.g. one UAV's path ``(1, n_wp, 2)``
        against candidate speeds ``(n_cand, n_wp)``) → ``(...)``, flown in the
        problem's wind (NaN where an airspeed cannot hold a track); in calm air
        exactly ``ramp_durations_s(L, v).sum(-1)``.  For the refinement and the
        diagnosis, which re-time paths."""
        L = leg_lengths_m(waypoints_m)
        if self.wind is None:
            return ramp_durations_s(L, speeds_m_s).sum(axis=-1)
        v = np.asarray(speeds_m_s, dtype=float)
        along, cross = self.wind.leg_components(waypoints_m)
        g_in = leg_ground_speeds_m_s(v[..., :-1], along, cross)
        g_out = leg_ground_speeds_m_s(v[..., 1:], along, cross)
        return (2.0 * L / (g_in + g_out)).sum(axis=-1)

    def cost(self, terms: np.ndarray) -> np.ndarray:
        """Weighted sum, eq. (1): ``(pop, 5)`` → ``(pop,)``."""
        return terms @ self.weights

    @staticmethod
    def feasible(terms: np.ndarray) -> np.ndarray:
        """No obstacle sample and no safety violation: ``(pop, 5)`` → ``(pop,)`` bool."""
        return (terms[:, 1] == 0.0) & (terms[:, 3] == 0.0)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``X (pop, n_var)`` → ``(cost (pop,), feasible (pop,) bool)``; with
        ``sync_weight`` (the default algorithm) the cost also grows by that
        much per second of arrival spread beyond the arrival tolerance."""
        terms = self.terms(X)
        cost = self.cost(terms)
        if self.sync_weight > 0:
            X = np.ascontiguousarray(np.atleast_2d(X), dtype=np.float64)
            spread = np.empty(X.shape[0])
            _compiled.kernels().population_spread(X, self.starts, self.target, self.v0, self.vf, self.n_free,
                                                  self.wind_e_m_s, self.wind_n_m_s, spread)
            cost = cost + self.sync_weight * np.maximum(spread - self.arrival_tolerance_s, 0.0)
        return cost, self.feasible(terms)

    def decode(self, x: np.ndarray) -> Paths:
        """One design vector ``(n_var,)`` → its :class:`Paths`."""
        x = np.ascontiguousarray(x, dtype=np.float64).ravel()
        n_wp = self.n_free + 2
        wp = np.empty((self.n_uav, n_wp, 2))
        v = np.empty((self.n_uav, n_wp))
        _compiled.kernels().decode_one(x, self.starts, self.target, self.v0, self.vf, self.n_free, wp, v)
        return paths_from_waypoints(wp, v, self.wind)
