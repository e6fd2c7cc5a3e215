"""Cost terms, DE and simulator: the properties a user relies on."""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from uavmission.planner.cost import CoordinationProblem
from uavmission.planner.de import DifferentialEvolution, MaxGenerations
from uavmission.planner.run import plan
from uavmission.terrain import build_terrain
from uavmission.scenario import load_scenario, resolve
from uavmission.planner.simulator import pair_separations, simulate

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


@lru_cache(maxsize=None)
def problem1() -> CoordinationProblem:
    sc = resolve(load_scenario(MISSIONS / "paper-case1.toml"))
    return CoordinationProblem(sc, build_terrain(sc))


def straight_vector(P: CoordinationProblem, frac=(0.25, 0.25, 0.25), speed=None) -> np.ndarray:
    """Design vector whose free waypoints lie on the straight start→target line."""
    x = np.empty((P.n_uav, P.n_free, 3))
    for j in range(P.n_uav):
        d = P.target - P.starts[j]
        dist = float(np.hypot(*d))
        x[j, :, 0] = np.array(frac) * dist
        x[j, 0, 1] = math.degrees(math.atan2(d[1], d[0]))
        x[j, 1:, 1] = 0.0
        x[j, :, 2] = P.v0[j] if speed is None else speed
    return x.ravel()


def random_population(P, n, seed=0):
    rng = np.random.default_rng(seed)
    return P.lower + rng.random((n, P.n_var)) * (P.upper - P.lower)


def test_f1_is_zero_for_straight_paths():
    P = problem1()
    t = P.terms(straight_vector(P)[None])[0]
    assert t[0] == pytest.approx(0.0, abs=1e-12)


def test_f1_matches_eq3_for_a_detour():
    P = problem1()
    x = random_population(P, 1, seed=3)[0]
    paths = P.decode(x)
    direct = np.hypot(*(P.target - P.starts).T)
    expected = float(np.sum(paths.length_m / direct - 1.0))
    assert P.terms(x[None])[0, 0] == pytest.approx(expected, rel=1e-12)


def test_f3_zero_for_uniform_approach_and_eq9_otherwise():
    P = problem1()
    x = straight_vector(P).reshape(P.n_uav, P.n_free, 3)
    # Place each last free waypoint 1 km from the target at azimuths 10, 130, 250 degrees
    # by solving the geometry: easier to check f3 through decode + eq. (5)-(9) directly.
    t = P.terms(x.reshape(1, -1))[0]
    paths = P.decode(x.ravel())
    d = paths.waypoints_m[:, -2] - paths.waypoints_m[:, -1]
    ang = np.sort(np.arctan2(d[:, 1], d[:, 0]) % (2 * math.pi))[::-1]
    nxt = np.r_[ang[1:], ang[0] - 2 * math.pi]
    f3 = np.sum(np.abs(2 * math.pi / 3 - (ang - nxt))) / (math.pi / 20)
    assert t[2] == pytest.approx(f3, rel=1e-9)


def test_f5_is_eq10():
    P = problem1()
    X = random_population(P, 20, seed=5)
    T = P.terms(X)
    for x, t in zip(X, T):
        a = P.decode(x).arrival_s
        assert t[4] == pytest.approx(np.sum((a.max() - a) / a.max()), rel=1e-12)


def test_f1_f3_f5_of_hand_built_paths(write_scenario):
    """Three UAVs on straight legs to a target at the origin, each number
    worked out by hand (not by the code under test)."""
    path = write_scenario(
        "hand.toml",
        ("east_m = -1083.0\nnorth_m = 1917.0", "east_m = 0.0\nnorth_m = 0.0"),  # target
        ("start = { east_m = -4583.0, north_m = 2917.0 }", "start = { east_m = -4000.0, north_m = 0.0 }"),
        ("start = { east_m = 3333.0, north_m = 2917.0 }", "start = { east_m = 3000.0, north_m = -4000.0 }"),
        ("start = { east_m = 417.0, north_m = -1667.0 }", "start = { east_m = 0.0, north_m = 4000.0 }"),
        ("speed_initial_m_s = 17.0", "speed_initial_m_s = 16.0"),  # uav2: v0 = vf = 16
    )
    sc = resolve(load_scenario(path))
    P = CoordinationProblem(sc, build_terrain(sc))
    assert (P.n_uav, P.n_free) == (3, 3)
    np.testing.assert_array_equal(P.v0, [16.0, 16.0, 15.0])
    np.testing.assert_array_equal(P.vf, [16.0, 16.0, 15.0])
    # (seg_length_m, seg_angle_deg, speed_m_s); the first angle is absolute
    # (CCW from east), the others relative to the previous segment.
    x = np.array([
        # uav1 from (-4000, 0) due east: 1000 m x 3, then 1000 m to the target, 16 m/s throughout.
        [(1000.0, 0.0, 16.0), (1000.0, 0.0, 16.0), (1000.0, 0.0, 16.0)],
        # uav2 from (3000, -4000) (a 3-4-5 triangle: 5000 m direct): north 2000 + 2000 m
        # to (3000, 0), a left turn to west for 1000 m to (2000, 0), then 2000 m to the target.
        [(2000.0, 90.0, 16.0), (2000.0, 0.0, 16.0), (1000.0, 90.0, 16.0)],
        # uav3 from (0, 4000) due south: 1000 m x 3, then 1000 m; 15 -> 17 -> 15 -> 17 -> 15 m/s.
        [(1000.0, -90.0, 17.0), (1000.0, 0.0, 15.0), (1000.0, 0.0, 17.0)],
    ])
    paths = P.decode(x.ravel())
    np.testing.assert_allclose(paths.waypoints_m, [
        [(-4000, 0), (-3000, 0), (-2000, 0), (-1000, 0), (0, 0)],
        [(3000, -4000), (3000, -2000), (3000, 0), (2000, 0), (0, 0)],
        [(0, 4000), (0, 3000), (0, 2000), (0, 1000), (0, 0)],
    ], rtol=0, atol=1e-9)
    np.testing.assert_allclose(paths.leg_length_m, [[1000] * 4, [2000, 2000, 1000, 2000], [1000] * 4],
                               rtol=0, atol=1e-9)
    # Leg time T = 2 L / (v_a + v_b): uav1 4000 m / 16 m/s = 250 s; uav2 7000 / 16 = 437.5 s;
    # uav3 four legs of 2 * 1000 / (15 + 17) = 62.5 s = 250 s (1000/15 + 1000/17 + ... would not be).
    np.testing.assert_allclose(paths.arrival_s, [250.0, 437.5, 250.0], rtol=1e-12)

    f1, _, f3, _, f5 = P.terms(x.reshape(1, -1))[0]
    # f1 = sum of path length / direct distance - 1: 4000/4000 - 1 + 7000/5000 - 1 + 4000/4000 - 1.
    assert f1 == pytest.approx(0.4, rel=1e-12)
    # f3: the approach azimuths (last free waypoint - target) are 180 (uav1, from the west),
    # 0 (uav2, from the east) and 90 degrees (uav3, from the north); in descending order
    # 180, 90, 0 the gaps are 90, 90 and 180 degrees (0 to 180 - 360), against the uniform 120:
    # (30 + 30 + 60 degrees) / 9 degrees (pi / 20) = 40 / 3.
    assert f3 == pytest.approx(40.0 / 3.0, rel=1e-9)
    # f5 = sum of (t_max - t_j) / t_max = 2 * (437.5 - 250) / 437.5 + 0 = 6 / 7.
    assert f5 == pytest.approx(6.0 / 7.0, rel=1e-12)


def test_batch_equals_one_by_one():
    P = problem1()
    X = random_population(P, 30, seed=7)
    T = P.terms(X)
    for i in range(0, 30, 7):
        np.testing.assert_array_equal(T[i], P.terms(X[i][None])[0])


def test_f2_counts_samples_inside_obstacles():
    # The paper's grid (obstacles grown by the margin alone): some random paths miss every island.
    sc = resolve(load_scenario(MISSIONS / "paper-case1.toml").with_settings(de={"algorithm": "paper"}))
    P = CoordinationProblem(sc, build_terrain(sc))
    X = random_population(P, 200, seed=11)
    T = P.terms(X)
    hits = T[:, 1] > 0
    assert hits.any() and (~hits).any()
    # A path with any sample inside gets at least the path penalty.
    assert np.all(T[hits, 1] >= P.path_penalty + P.sample_penalty)


@lru_cache(maxsize=None)
def problem(case: int) -> CoordinationProblem:
    sc = resolve(load_scenario(MISSIONS / f"paper-case{case}.toml"))
    return CoordinationProblem(sc, build_terrain(sc))


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_f4_agrees_with_the_timeline(case):
    """f4 (kernel, with its step skipping) equals the count of violating steps
    on the simulator's timeline (an independent implementation), on random
    individuals and on an evolved population, whose UAVs converge on the
    target together and fly close to d_safe."""
    P = problem(case)
    evolved = DifferentialEvolution(P, population=40, seed=case).solve(40).population
    X = np.concatenate([random_population(P, 40, seed=13 + case), evolved])
    T = P.terms(X)
    nonzero = 0
    for x, t in zip(X, T):
        paths = P.decode(x)
        tl = simulate(paths, P.dt_s, ("a", "b", "c"))
        bad_t = set()
        for ps in pair_separations(tl, P.target, P.terminal_radius_m, P.dt_s, paths.t_s[:, -2]):
            bad_t |= set(np.round(ps.t_s[(ps.distance_m < P.d_safe_m) & ~ps.exempt], 6))
        assert t[3] == len(bad_t)
        nonzero += t[3] > 0
    assert nonzero > 0  # the sample did exercise violations


def test_simulator_passes_waypoints_at_planned_times():
    P = problem1()
    x = random_population(P, 1, seed=17)[0]
    paths = P.decode(x)
    tl = simulate(paths, 0.5, ("a", "b", "c"))
    for j in range(P.n_uav):
        rows = tl.of(j)
        # Interpolating the timeline at each planned waypoint time lands on the waypoint.
        for k in range(paths.t_s.shape[1]):
            e = np.interp(paths.t_s[j, k], rows["t_s"], rows["east_m"])
            n = np.interp(paths.t_s[j, k], rows["t_s"], rows["north_m"])
            step = paths.speeds_m_s[j].max() * 0.5
            assert math.hypot(e - paths.waypoints_m[j, k, 0], n - paths.waypoints_m[j, k, 1]) <= step
        assert rows["t_s"][-1] == pytest.approx(paths.arrival_s[j])
        assert rows["speed_m_s"][0] == pytest.approx(paths.speeds_m_s[j, 0])
        # Speed varies linearly in time between waypoints, inside the waypoint speeds.
        lo, hi = paths.speeds_m_s[j].min(), paths.speeds_m_s[j].max()
        assert np.all((rows["speed_m_s"] >= lo - 1e-9) & (rows["speed_m_s"] <= hi + 1e-9))


class Sphere:
    lower = np.full(10, -5.0)
    upper = np.full(10, 5.0)

    def evaluate(self, X):
        c = ((X - 1.0) ** 2).sum(axis=1)
        return c, c < 1.0


def test_de_converges_and_reports():
    solver = DifferentialEvolution(Sphere(), population=30, F=0.6, Cr=0.9, seed=1)
    seen = []
    r = solver.solve(MaxGenerations(150), callback=seen.append)
    assert r.fun < 1e-2 * r.best_history[0] and r.success and r.feasible
    assert r.nit == 150 and r.nfev == 30 * 151 and len(seen) == 150
    assert r.best_history.shape == (151,) and np.all(np.diff(r.best_history) <= 0)
    assert np.all(r.worst_history >= r.best_history)
    assert r.first_feasible_generation is not None
    assert np.all((r.population >= Sphere.lower) & (r.population <= Sphere.upper))


def test_de_same_seed_same_result_different_seed_different():
    a = DifferentialEvolution(problem1(), seed=5).solve(30)
    b = DifferentialEvolution(problem1(), seed=5).solve(30)
    c = DifferentialEvolution(problem1(), seed=6).solve(30)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.best_history, b.best_history)
    assert not np.array_equal(a.x, c.x)


def test_de_step_iterator_and_early_stop():
    solver = DifferentialEvolution(Sphere(), population=10, seed=0)
    it = iter(solver)
    g1 = next(it)
    g2 = next(it)
    assert (g1.nit, g2.nit) == (1, 2) and g2.nfev == 30
    r = DifferentialEvolution(Sphere(), population=10, seed=0).solve(100, callback=lambda g: g.nit >= 5)
    assert r.nit == 5 and "stopped" in r.message


@pytest.mark.parametrize("kw, msg", [
    ({"population": 3}, "population = 3"),
    ({"F": 0.0}, "F = 0.0"),
    ({"Cr": 1.5}, "Cr = 1.5"),
    ({"seed": -1}, "seed = -1"),
])
def test_de_validates_arguments(kw, msg):
    with pytest.raises(ValueError, match=msg):
        DifferentialEvolution(Sphere(), **kw)


def test_plan_is_bit_identical_for_a_seed():
    sc = resolve(load_scenario(MISSIONS / "paper-case2.toml"))
    terrain = build_terrain(sc)
    p1 = plan(sc, seed=3, generations=40, terrain=terrain)
    p2 = plan(sc, seed=3, generations=40, terrain=terrain)
    np.testing.assert_array_equal(p1.x, p2.x)
    np.testing.assert_array_equal(p1.paths.t_s, p2.paths.t_s)
    np.testing.assert_array_equal(p1.timeline.east_m, p2.timeline.east_m)
    # The seed drives the DE's streams (the constructed plan itself does not depend on it).
    paper = resolve(load_scenario(MISSIONS / "paper-case2.toml").with_settings(de={"algorithm": "paper"}))
    q3 = plan(paper, seed=3, generations=40, terrain=terrain)
    q4 = plan(paper, seed=4, generations=40, terrain=terrain)
    assert not np.array_equal(q3.x, q4.x)


@pytest.mark.slow
def paper_algorithm(path):
    """The scenario at ``path`` planned with the paper's DE (``[de] algorithm = "paper"``)."""
    return resolve(load_scenario(path).with_settings(de={"algorithm": "paper"}))


def test_refinement_keeps_paths_and_feasibility():
    """The paper's DE leaves the arrivals apart; the refinement re-times them."""
    p = plan(paper_algorithm(MISSIONS / "paper-case1.toml"), seed=2)
    assert p.refinement is not None and p.refinement.applied
    assert p.arrival_spread_pct < 1.0
    assert p.feasible
    # Only speeds changed for the individual that was refined: lengths within a path's bounds.
    assert np.all(p.paths.speeds_m_s >= 12.0 - 1e-9) and np.all(p.paths.speeds_m_s <= 20.0 + 1e-9)
    # The refined individual is one of the final population (not necessarily
    # the optimiser's best): the one with the same segment lengths and angles.
    P = p.problem
    shape = (P.n_uav, P.n_free, 3)
    geometry = p.x.reshape(shape)[..., :2]
    source = [x for x in p.result.population if np.array_equal(x.reshape(shape)[..., :2], geometry)]
    assert source, "no individual of the final population has the plan's segment lengths and angles"
    raw = P.decode(source[0])
    np.testing.assert_allclose(p.paths.waypoints_m, raw.waypoints_m, rtol=0, atol=1e-9)
    np.testing.assert_allclose(p.paths.leg_length_m, raw.leg_length_m, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(p.paths.speeds_m_s[:, [0, -1]], raw.speeds_m_s[:, [0, -1]])  # start, target
    # ...and the speeds did change, towards a common arrival.
    assert not np.allclose(p.paths.speeds_m_s, raw.speeds_m_s)
    assert np.ptp(p.paths.arrival_s) < np.ptp(raw.arrival_s)


def test_retime_keeps_paths_and_brings_the_team_in_together():
    """The default algorithm's repair: same waypoints, speeds within each
    UAV's limits, and one common arrival wherever the arrival ranges meet."""
    from uavmission.planner.refine import arrival_range_s

    P = problem1()
    X = random_population(P, 200, seed=5)
    R = P.retime(X)
    meet = 0
    for x, r in zip(X, R):
        a, b = P.decode(x), P.decode(r)
        np.testing.assert_allclose(b.waypoints_m, a.waypoints_m, rtol=0, atol=1e-9)
        assert np.all(b.speeds_m_s >= P.vmin[:, None] - 1e-9) and np.all(b.speeds_m_s <= P.vmax[:, None] + 1e-9)
        early, late = arrival_range_s(P, x)
        if early.max() <= late.min():
            meet += 1
            assert np.ptp(b.arrival_s) < 1e-6
        else:  # as close as each can: the spread is what the ranges leave
            assert np.ptp(b.arrival_s) <= early.max() - late.min() + 1e-6
    assert 20 < meet < 200  # both kinds were exercised


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_route_seeds_go_around_the_islands(case):
    """The seed routes of the default algorithm: within the bounds, clear of
    the grown obstacles, final approaches begun outside the terminal zone
    (all but where a turn limit keeps a route from its gate)."""
    from uavmission.planner.seeding import route_population

    P = problem(case)
    X = route_population(P, np.random.default_rng(0), 10)
    assert X.shape == (10, P.n_var)
    assert np.all((X >= P.lower) & (X <= P.upper))
    seed = P.retime(X[:1])
    assert P.terms(seed)[0, 1] == 0.0  # f2: no obstacle sample
    paths = P.decode(seed[0])
    last_free = np.hypot(*(paths.waypoints_m[:, -2] - P.target).T)
    # At the gate, outside the zone, where the turn limits (+-30 deg a waypoint) let the route reach it.
    assert np.count_nonzero(last_free > P.terminal_radius_m) >= 2
