"""The paper's four test cases with the real planner, seeds 0-9 at the paper's
DE settings (population 50, F 1.05, Cr 0.85, 200 generations).

Obstacle avoidance is checked independently of f2: every path is sampled
every 5 m and the raw eq. (20) terrain is evaluated there analytically (not
through the planner's grid); separation is checked on the simulator's
timeline, not by f4's counter.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest
from scipy import ndimage

from uavmission.planner.run import plan
from uavmission.terrain import build_terrain
from uavmission.scenario import load_scenario, resolve
from uavmission.planner.simulator import min_separation_m
from uavmission.terrain import SyntheticConstants, synthetic_elevation_m

CASES = [1, 2, 3, 4]
SEEDS = range(10)

# The plans come from paper_plans (conftest.py): paper_plans.plan(case, seed),
# planned once per session and shared with the other modules.


def uniform_deviation_deg(azimuths_deg: np.ndarray) -> float:
    """Largest angle between an approach direction and the best-fitting set of
    N directions spaced 360/N apart."""
    a = np.radians(np.sort(np.asarray(azimuths_deg) % 360.0))
    n = a.size
    ideal = 2 * math.pi * np.arange(n) / n
    r = a - ideal
    rot = np.angle(np.exp(1j * r).mean())
    return float(np.degrees(np.abs((r - rot + math.pi) % (2 * math.pi) - math.pi).max()))


def dense_points(waypoints_m: np.ndarray, step_m: float = 5.0) -> np.ndarray:
    """Points every ``step_m`` along a polyline ``(n, 2)`` → ``(m, 2)``."""
    pts = [waypoints_m[:1]]
    for a, b in zip(waypoints_m[:-1], waypoints_m[1:]):
        n = max(1, int(math.ceil(np.hypot(*(b - a)) / step_m)))
        t = np.arange(1, n + 1)[:, None] / n
        pts.append(a + t * (b - a))
    return np.vstack(pts)


def assert_clear_of_terrain(p) -> None:
    sc, terrain = p.scenario, p.terrain
    spec = sc.doc.terrain
    threshold = sc.doc.flight.alt_m - sc.doc.flight.vertical_clearance_m
    k = SyntheticConstants(**spec.constants.model_dump())
    w, s, e, n = terrain.extent_m
    # Raw (ungrown) solid ground on a fine 10 m grid of the analytic terrain,
    # for the distance of each path point to the nearest solid ground.
    fine = 10.0
    xs = np.arange(w + fine / 2, e, fine)
    ys = np.arange(s + fine / 2, n, fine)
    E, N = np.meshgrid(xs, ys)
    solid = synthetic_elevation_m(E, N, constants=k, side_m=spec.side_m, domain=spec.domain,
                                  sea_level=spec.sea_level, height_scale_m=spec.height_scale_m,
                                  east0_m=w, north0_m=s) >= threshold
    dist = ndimage.distance_transform_edt(~solid, sampling=fine)
    for j, u in enumerate(sc.doc.uav):
        pts = dense_points(p.paths.waypoints_m[j])
        assert np.all((pts[:, 0] >= w) & (pts[:, 0] < e) & (pts[:, 1] >= s) & (pts[:, 1] < n)), \
            f"{u.name} leaves the terrain"
        z = synthetic_elevation_m(pts[:, 0], pts[:, 1], constants=k, side_m=spec.side_m, domain=spec.domain,
                                  sea_level=spec.sea_level, height_scale_m=spec.height_scale_m,
                                  east0_m=w, north0_m=s)
        assert z.max() < threshold, f"{u.name} flies into terrain of {z.max():.1f} m"
        col = np.clip(((pts[:, 0] - w) / fine).astype(int), 0, xs.size - 1)
        row = np.clip(((pts[:, 1] - s) / fine).astype(int), 0, ys.size - 1)
        clearance = dist[row, col].min()
        # The grown obstacles keep paths about margin_m off the coast; the
        # planner's grid is 100 m, so allow one cell diagonal of slack.
        assert clearance >= sc.doc.flight.margin_m - terrain.cell_m * math.sqrt(0.5) - fine, \
            f"{u.name} passes {clearance:.0f} m from solid ground (margin {sc.doc.flight.margin_m} m)"


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_seed0_plan_is_feasible(paper_plans, case):
    p = paper_plans.plan(case, 0)
    assert p.feasible
    assert_clear_of_terrain(p)
    assert p.terms[3] == 0.0
    assert p.min_separation_m >= p.scenario.doc.coordination.d_safe_m


@pytest.mark.slow
@pytest.mark.parametrize("case", CASES)
def test_acceptance_all_seeds(paper_plans, case):
    d_safe = paper_plans.scenario(case)[0].doc.coordination.d_safe_m
    ff = []
    for seed in SEEDS:
        p = paper_plans.plan(case, seed)
        label = f"case {case} seed {seed}"
        assert p.feasible, label
        assert_clear_of_terrain(p)
        assert p.terms[3] == 0.0, label
        sep = min_separation_m(p.timeline, p.scenario.target_m, p.scenario.terminal_radius_m, p.problem.dt_s,
                               p.paths.t_s[:, -2])
        assert sep >= d_safe, f"{label}: {sep:.0f} m < d_safe outside the terminal zone"
        assert p.arrival_spread_pct <= 0.1, f"{label}: arrival spread {p.arrival_spread_pct:.2f} %"
        spread_s = float(p.paths.arrival_s.max() - p.paths.arrival_s.min())
        assert spread_s <= p.scenario.doc.coordination.arrival_tolerance_s, label
        if case in (1, 2, 3):
            dev = uniform_deviation_deg(p.approach_deg)
            assert dev <= 10.0, f"{label}: approach {np.round(p.approach_deg)} deviates {dev:.1f} deg"
        ff.append(p.result.first_feasible_generation)
    # The paper: "feasible solutions can be reached in less than 30 iterations".  Since a UAV
    # crossing the terminal zone before its final approach is no longer exempt from d_safe
    # (issue 10), case 2 reaches it in generations 31 and 32 on two seeds: 8 of 10 per case.
    within = sum(g is not None and g <= 30 for g in ff)
    assert within >= 8, f"case {case}: feasible within 30 generations in {within}/10 seeds ({ff})"


def test_uniform_deviation_helper():
    assert uniform_deviation_deg(np.array([10.0, 130.0, 250.0])) == pytest.approx(0.0, abs=1e-9)
    assert uniform_deviation_deg(np.array([0.0, 120.0, 260.0])) == pytest.approx(13.33, abs=0.1)
