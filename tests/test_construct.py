"""The constructive planner: terminal slots, routes, timing, continuous-time
separation, and the diagnosis of scenarios that have no plan."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cli_helpers import assert_exit, invoke
from conftest import MISSIONS
from uavmission.planner.construct import construct
from uavmission.planner.constructive import accepts
from uavmission.planner.cost import CoordinationProblem, paths_from_waypoints
from uavmission.planner.diagnose import grouped_problems
from uavmission.planner.run import plan
from uavmission.planner.separation import Tracks, pair_lower_bound_m
from uavmission.planner.terminal import N_AZIMUTH, min_gap_rad, open_azimuths, slot_sets
from uavmission.scenario import load_scenario, resolve
from uavmission.terrain import build_terrain


def _problem(scenario_path, **settings):
    loaded = load_scenario(scenario_path)
    if settings:
        loaded = loaded.with_settings(**settings)
    sc = resolve(loaded)
    return sc, CoordinationProblem(sc, build_terrain(sc))


RING = """
name = "ring{n}"
[frame]
origin = {{ lat_deg = 37.2, lon_deg = 25.6, alt_m = 0.0 }}
[terrain]
source = "synthetic"
side_m = 20000.0
cells = 160
domain = [-6.0, 6.0]
sea_level = 1.5
height_scale_m = 100.0
constants = {{ a = 1.9, b = 0.7, c = 1.3, d = 2.4, e = 0.7, f = 0.4, g = -0.8 }}
[flight]
alt_m = 60.0
vertical_clearance_m = 50.0
margin_m = 150.0
[target]
east_m = {te}
north_m = {tn}
[path]
free_waypoints = {k}
seg_length_m = [400.0, 3500.0]
[coordination]
d_safe_m = 1500.0
[de]
generations = 40
seed = 1
"""


def _ring(tmp_path, n: int, k: int, seed: int, sea_level: float = 1.5, side: float = 20e3):
    """N starts on a ring 8 km around an open-water target, at random bearings
    and in random order in the file (the kind of scenario the DE alone failed)."""
    rng = np.random.default_rng(seed)
    text = RING.format(n=n, k=k, te=0.0, tn=0.0).replace("sea_level = 1.5", f"sea_level = {sea_level}").replace("side_m = 20000.0", f"side_m = {side}")
    _, probe = _problem(_write(tmp_path, "probe.toml", text + _uavs([(500.0, 0.0)])))
    # The target: the open water farthest from any obstacle.
    t = probe.terrain
    e_c, n_c = t.cell_centres()
    w, so, e, no = t.extent_m
    edge = np.minimum(np.minimum(e_c - w, e - e_c), np.minimum(n_c - so, no - n_c))
    clear = np.minimum(t.clear_distance_m(60.0, 50.0), 0.6 * edge)
    r, c = np.unravel_index(int(np.argmax(clear)), clear.shape)
    target = (t.east0_m + (c + 0.5) * t.cell_m, t.north0_m + (r + 0.5) * t.cell_m)
    text = RING.format(n=n, k=k, te=target[0], tn=target[1]).replace("sea_level = 1.5", f"sea_level = {sea_level}").replace("side_m = 20000.0", f"side_m = {side}")
    radius = 0.85 * min(target[0] - w, e - target[0], target[1] - so, no - target[1])
    starts = []
    for _ in range(20000):
        if len(starts) == n:
            break
        a = rng.uniform(0, 2 * math.pi)
        p = (target[0] + radius * math.cos(a), target[1] + radius * math.sin(a))
        r, c = probe.terrain.cell_index(*p)
        if probe.masks[0, r, c]:
            continue
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) > 0.7 * radius * math.pi / n for q in starts):
            starts.append(p)
    assert len(starts) == n, "the ring has no room for the team"
    return _write(tmp_path, f"ring{n}.toml", text + _uavs(starts))


def _uavs(starts) -> str:
    return "".join(f"""
[[uav]]
name = "u{i}"
sysid = {i + 1}
start = {{ east_m = {e:.1f}, north_m = {n:.1f} }}
speed_initial_m_s = 16.0
speed_final_m_s = 16.0
speed_min_m_s = 12.0
speed_max_m_s = 20.0
""" for i, (e, n) in enumerate(starts))


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_slot_sets_keep_the_minimum_gap_in_open_water():
    sc, p = _problem(MISSIONS / "paper-case3.toml")
    gap = min_gap_rad(p.d_safe_m, p.approach_radius_m)
    # The slots' default radius holds N approaches d_safe + margin apart: the gap d_safe needs is less.
    assert gap < 2 * math.pi / p.n_uav
    assert 2 * p.approach_radius_m * math.sin(math.pi / p.n_uav) == pytest.approx(
        p.d_safe_m + sc.doc.coordination.margin_m)
    # The exempt zone stays the paper's: N approaches exactly d_safe apart at its edge.
    assert 2 * p.terminal_radius_m * math.sin(math.pi / p.n_uav) == pytest.approx(p.d_safe_m)
    free = open_azimuths(p, 1.25 * p.approach_radius_m, 2 * p.terrain.cell_m).all(axis=0)
    sets = slot_sets(free, p.n_uav, gap)
    assert sets
    for s in sets:
        d = np.diff(np.concatenate([s.az_rad, [s.az_rad[0] + 2 * math.pi]]))
        assert d.min() >= gap - 1e-9
        bins = np.floor(s.az_rad * N_AZIMUTH / (2 * math.pi)).astype(int) % N_AZIMUTH
        assert free[bins].all()


@pytest.mark.parametrize("n,k,seed,sea_level,side", [(8, 5, 0, 1.5, 20e3), (8, 5, 1, 50.0, 20e3),
                                                     (12, 6, 2, 50.0, 20e3), (24, 8, 3, 50.0, 40e3)])
def test_a_ring_of_uavs_is_coordinated_with_its_margin(tmp_path, n, k, seed, sea_level, side):
    """Starts at random bearings on a ring (in a random order in the file): over
    open water (sea_level 50, no land) and among the paper's islands."""
    path = _ring(tmp_path, n, k, seed, sea_level, side)
    sc = resolve(load_scenario(path))
    result = plan(sc)
    p = result.problem
    assert result.construction is not None and result.construction.ok
    assert accepts(p, result.x, sc.doc.coordination.margin_m)
    assert result.construction.min_separation_route_m >= p.d_safe_m + sc.doc.coordination.margin_m
    # The approach slots keep the UAVs' angular order around the target (no crossing routes).
    bearing = np.arctan2(p.starts[:, 1] - p.target[1], p.starts[:, 0] - p.target[0])
    slot = np.radians(result.construction.approach_deg)
    order_b = np.argsort(bearing)
    order_s = np.argsort(slot)
    shift = int(np.flatnonzero(order_s == order_b[0])[0])
    assert np.array_equal(np.roll(order_s, -shift), order_b)


def test_the_separation_bound_never_exceeds_the_true_closest_approach():
    """Crossing straight legs at constant speed: the sampled lower bound is at
    most the analytic closest approach, and within the step's slack of it."""
    sc, p = _problem(MISSIONS / "short3.toml")
    rng = np.random.default_rng(5)
    for _ in range(30):
        a0, a1 = rng.uniform(-900, 900, 2), rng.uniform(-900, 900, 2)
        b0, b1 = rng.uniform(-900, 900, 2), rng.uniform(-900, 900, 2)
        va, vb = rng.uniform(11, 20, 2)
        wp = np.zeros((3, 4, 2))
        v = np.zeros((3, 4))
        for j, (s, e, sp) in enumerate(((a0, a1, va), (b0, b1, vb), ((1900, 1900), (1800, 1900), 15.0))):
            wp[j] = [s, s + (np.subtract(e, s)) / 3, s + 2 * (np.subtract(e, s)) / 3, e]
            v[j] = sp
        paths = paths_from_waypoints(wp, v)
        tr = Tracks(p, paths, step_s=0.25)
        bound = pair_lower_bound_m(tr, 0, 1)
        ta, tb = np.linalg.norm(a1 - a0) / va, np.linalg.norm(np.subtract(b1, b0)) / vb
        ua, ub = (a1 - a0) / ta, (np.subtract(b1, b0)) / tb
        t = np.linspace(0, min(ta, tb), 200001)
        d = np.hypot(*((a0 + t[:, None] * ua) - (b0 + t[:, None] * ub)).T)
        in_zone = (np.hypot(*(a0 + t[:, None] * ua).T) < p.terminal_radius_m) | \
                  (np.hypot(*(b0 + t[:, None] * ub).T) < p.terminal_radius_m)
        true_min = float(d.min())
        assert bound <= true_min + 1e-6 or in_zone.any()
        assert bound >= true_min - 0.5 * (40.0) * 0.25 - 1e-6 or in_zone.any()


def _strait3(tmp_path):
    text = (MISSIONS / "unseen-strait.toml").read_text()
    text = text.replace('name = "unseen-strait"', 'name = "strait3"')
    text = text.replace('path = "../', 'path = "' + str(MISSIONS.parent) + '/')
    text += _uavs([(-3100.0, -1400.0)]).replace('name = "u0"', 'name = "uav3"').replace("sysid = 1", "sysid = 3")
    return _write(tmp_path, "strait3.toml", text)


def test_a_strait_too_narrow_for_three_approaches_is_diagnosed(tmp_path):
    out = tmp_path / "out"
    r = invoke("plan", _strait3(tmp_path), "-o", out, "-q", "--no-images", "--generations", "20")
    assert_exit(r, 1)
    first = next(line for line in r.stderr.splitlines() if "error:" in line)
    assert "terminal geometry" in first  # the cause first, before the plan's symptoms
    assert "at most 2 UAVs fit" in first and "3 UAVs fit with d_safe <=" in first
    doc = json.loads((out / "plan.json").read_text())
    kinds = [c["kind"] for c in doc["summary"]["construction"]["causes"]]
    assert kinds[0] == "terminal geometry"


def test_no_common_arrival_names_the_arrival_windows(tmp_path):
    text = (MISSIONS / "paper-case1.toml").read_text()
    # uav3 crawls: at 2-3 m/s it cannot arrive before the others' latest possible arrival.
    head, tail = text.rsplit("[[uav]]", 1)
    tail = (tail.replace("speed_initial_m_s = 15.0", "speed_initial_m_s = 2.5")
            .replace("speed_final_m_s = 15.0", "speed_final_m_s = 2.5")
            .replace("speed_min_m_s = 12.0", "speed_min_m_s = 2.0").replace("speed_max_m_s = 20.0", "speed_max_m_s = 3.0"))
    # A copter team (its profile flies 0.2..20 m/s): the speeds are the vehicles', the windows do not meet.
    path = _write(tmp_path, "slow.toml", head + "[[uav]]" + tail + '\n[mission]\nprofile = "arducopter"\n')
    r = invoke("plan", path, "-o", tmp_path / "out", "-q", "--no-images", "--generations", "20")
    assert_exit(r, 1)
    first = next(line for line in r.stderr.splitlines() if "error:" in line)
    assert "arrival windows" in first and "uav3" in first


def test_free_waypoints_auto_chooses_a_number_that_holds_the_routes(tmp_path):
    sc, _ = _problem(MISSIONS / "unseen-5uav-islands.toml", path={"free_waypoints": "auto"})
    result = plan(sc)
    assert result.construction.ok
    assert isinstance(result.scenario.doc.path.free_waypoints, int)
    assert 1 <= result.problem.n_free <= 12
    assert accepts(result.problem, result.x, result.scenario.doc.coordination.margin_m)


def test_the_same_seed_gives_the_same_constructed_plan():
    sc, _ = _problem(MISSIONS / "paper-case2.toml")
    a, b = plan(sc, generations=30), plan(sc, generations=30)
    assert np.array_equal(a.x, b.x)


def test_constructed_plans_of_the_shipped_scenarios_keep_their_margin():
    for name in ("paper-case1", "paper-case4", "unseen-strait", "unseen-5uav-islands", "short3"):
        sc, p = _problem(MISSIONS / f"{name}.toml")
        c = construct(p, sc.doc.coordination.margin_m)
        assert c.ok, (name, [k.message for k in c.causes])
        assert accepts(p, c.x, sc.doc.coordination.margin_m), name


def test_problems_are_grouped_for_large_teams():
    seps = [f"u{i} and u{i + 1} are {900 + i} m apart at t = 5 s near E0 N0 m (d_safe 1000 m; 1 time step(s) below it)"
            for i in range(40)]
    legs = [f"u{i} leg 2 (waypoint 1 -> 2) crosses terrain of 20 m at E0 N0 m" for i in range(10)]
    cause = "terminal geometry: the open water around the target holds no 64 final approaches"
    out = grouped_problems([cause] + legs + seps)
    assert out[0] == cause
    assert len(out) <= 12
    assert any("40 pairs below d_safe" in line for line in out)
    assert any("and 37 more pairs below d_safe" in line for line in out)


def _cub_problem(tmp_path, wind_from_deg: float, extra: str = ""):
    """missions/short3-j3cub.toml (the J3Cub's speeds and turns) in a 5 m/s wind the plan knows."""
    text = (MISSIONS / "short3-j3cub.toml").read_text()
    path = tmp_path / f"cub-{wind_from_deg:g}.toml"
    path.write_text(text.replace("[de]", f"[wind]\nspeed_m_s = 5.0\nfrom_deg = {wind_from_deg}\n\n[de]", 1)
                    .replace("[mission]\n", "[mission]\n" + extra, 1))
    sc = resolve(load_scenario(path))
    return sc, CoordinationProblem(sc, build_terrain(sc))


def test_a_downwind_uav_is_stretched_by_its_gate_farther_out(tmp_path):
    """West flies with the wind behind it and its route is too short to arrive with east, which
    flies into it: two free segments within ±35° cannot bulge enough, so its gate moves out along
    its radial (the final leg is no free segment).  Before, no plan was constructed ("arrival
    windows") though the DE finds one."""
    sc, problem = _cub_problem(tmp_path, 270.0)
    c = construct(problem, sc.doc.coordination.margin_m)
    assert c.ok, [x.message for x in c.causes]
    assert accepts(problem, c.x, sc.doc.coordination.margin_m)
    paths = problem.decode(c.x)
    final = np.hypot(*(paths.waypoints_m[:, -2] - problem.target).T)
    assert final.max() > c.gate_radius_m + 100.0  # one gate (west's) out beyond the others'


def test_fixed_wing_plans_pass_their_targets_on_time_or_the_missions_say_which_uav_does_not(tmp_path):
    """Flown as ArduPlane turns (flight.l1), with the missions' allowance: a constructed J3Cub plan
    passes its targets within 0.5 s, or the export's TurnTimingWarning names the UAV that does not."""
    import warnings

    from uavmission.errors import TurnTimingWarning
    from uavmission.pipeline import write_plan_dir
    from uavmission.planner.turn_fit import turn_gate_radius_m, turn_shortfall, turns_of

    for wind_from in (0.0, 90.0, 270.0):
        sc, problem = _cub_problem(tmp_path, wind_from)
        turns = turns_of(problem)
        assert turns.roll_limit_deg == 40.0 and turns.period_s == 15.0  # the scenario's [mission]
        c = construct(problem, sc.doc.coordination.margin_m)
        assert c.ok, (wind_from, [x.message for x in c.causes])
        short = {sc.doc.uav[j].name for j, _ in turn_shortfall(problem, c.x, turns)}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            write_plan_dir(plan(sc, terrain=problem.terrain), tmp_path / f"p{wind_from:g}")
        named = {u.name for u in sc.doc.uav for w in caught
                 if issubclass(w.category, TurnTimingWarning) and str(w.message).startswith(u.name + ":")}
        print(wind_from, "short of time:", short or "none", "named:", named or "none")
        assert short <= named, (wind_from, short, named)
    # No turn model (turn timing off): no check, and no room asked for.
    assert turns_of(_cub_problem(tmp_path, 270.0, "turn_timing = false\n")[1]) is None
    sc, problem = _cub_problem(tmp_path, 270.0)
    assert turn_gate_radius_m(problem, turns_of(problem)) > problem.approach_radius_m + 2 * 90.0


def _cub_starts(tmp_path, starts, tag: str):
    """missions/short3-j3cub.toml, calm, with its three starts moved to ``starts`` (east, north m)."""
    import re

    text = (MISSIONS / "short3-j3cub.toml").read_text()
    it = iter(starts)
    text = re.sub(r"start = \{ east_m = [-0-9.]+, north_m = [-0-9.]+ \}",
                  lambda _: "start = {{ east_m = {:.1f}, north_m = {:.1f} }}".format(*next(it)), text)
    path = tmp_path / f"cub-{tag}.toml"
    path.write_text(text)
    sc = resolve(load_scenario(path))
    return sc, CoordinationProblem(sc, build_terrain(sc))


def test_a_cub_sent_round_to_the_far_slot_still_passes_over_the_target(tmp_path):
    """The UAV whose start is nearest can only arrive with the team from the far side: a turn
    of about 140 degrees onto its final leg.  With the gates 271 m out a J3Cub (bank 40°, L1
    15 s) flew that plan 100 m past the target, on time; now the planner moves the gates out
    for that assignment and each Cub, flown with its turns, passes within TARGET_MISS_TOL_M."""
    from uavmission.flight.l1 import TARGET_MISS_TOL_M
    from uavmission.planner.turn_fit import _turn_flights, turns_of

    sc, problem = _cub_starts(tmp_path, [(193.2, -2104.9), (1921.9, 1591.5), (-2392.7, -90.1)], "far")
    c = construct(problem, sc.doc.coordination.margin_m)
    assert c.ok, [x.message for x in c.causes]
    rows = _turn_flights(problem, c.x, turns_of(problem))
    assert len(rows) == 3
    for j, off, _, miss in rows:
        assert miss <= TARGET_MISS_TOL_M and abs(off) <= 0.5, (sc.doc.uav[j].name, off, miss)


def test_cub_teams_pass_over_the_target_or_the_missions_say_which_uav_does_not(tmp_path):
    """Random Cub teams (starts 1.8-2.8 km out, at bearings 90 degrees apart or more): flown
    with their turns, every UAV passes within TARGET_MISS_TOL_M of the target, or the export
    warns by name that it passes wide."""
    import random
    import warnings

    from uavmission.errors import TurnTimingWarning
    from uavmission.flight.l1 import TARGET_MISS_TOL_M
    from uavmission.pipeline import write_plan_dir
    from uavmission.planner.turn_fit import _turn_flights, turns_of

    rng = random.Random(11)
    for k in range(4):
        while True:
            bearings = sorted(rng.uniform(0.0, 360.0) for _ in range(3))
            if min(np.diff(bearings + [bearings[0] + 360.0])) >= 90.0:
                break
        starts = [(r * math.sin(math.radians(b)), r * math.cos(math.radians(b)))
                  for b, r in zip(bearings, (rng.uniform(1800.0, 2800.0) for _ in range(3)))]
        sc, problem = _cub_starts(tmp_path, starts, str(k))
        p = plan(sc, terrain=problem.terrain)
        wide = {sc.doc.uav[j].name for j, _, _, miss in _turn_flights(problem, p.x, turns_of(problem))
                if not miss <= TARGET_MISS_TOL_M}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            write_plan_dir(p, tmp_path / f"p{k}")
        named = {u.name for u in sc.doc.uav for w in caught if issubclass(w.category, TurnTimingWarning)
                 and str(w.message).startswith(u.name + ":") and "from the target" in str(w.message)}
        assert wide == named, (k, wide, named)
