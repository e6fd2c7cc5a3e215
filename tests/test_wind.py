"""Issue 12, items 1 and 2: wind in the plan and in validation.

The convention (METAR ``from_deg`` against ENU vectors), the flight model's
airspeed + wind, the planner's kernels and retime repair in wind (and bit for
bit in calm air), plan.json's wind record, the missions' per-leg airspeeds,
and the acceptance: a plan made for 6 m/s from 250° and exported for
ArduPlane re-flies in that wind on schedule; a calm plan re-flown in it
scatters and ``validate --wind 6@250`` exits 3.
"""

from __future__ import annotations

import json
import math
import shutil
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from uavmission.cli.main import cli
from uavmission.errors import PlanDirError, ScenarioError, ValidationInputError, WindError
from uavmission.flight import Flight, UniformWind, leg_airspeeds_m_s, leg_ground_speeds_m_s, ramp_times_s
from uavmission.flight.l1 import fly_l1
from uavmission.missions.profiles import PROFILES
from uavmission.pipeline import write_plan_dir
from uavmission.plandir import load_plan_doc, plan_json_text
from uavmission.planner import _kernels
from uavmission.planner.cost import CoordinationProblem
from uavmission.planner.run import plan as run_plan
from uavmission.scenario import load_scenario, parse_scenario, resolve
from uavmission.terrain import build_terrain
from uavmission.validate import ReflyModel, parse_wind, validate_plan_dir

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "missions"
SHORT = MISSIONS / "short3-wind.toml"
CASE1_WIND = MISSIONS / "paper-case1-wind.toml"
ARDUPLANE = (9.0, 22.0)  # AIRSPEED_MIN, AIRSPEED_MAX


def validate(*args):
    return CliRunner().invoke(cli, ["validate", *(str(a) for a in args)])


def _plan_dir(loaded, out: Path, **kw) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = run_plan(resolve(loaded), **kw)
        write_plan_dir(p, out, images=False)
    return out


def _calm(loaded):
    """The same scenario without its [wind] section."""
    return replace(loaded, doc=loaded.doc.model_copy(update={"wind": None}))


@pytest.fixture(scope="module")
def short_wind(tmp_path_factory) -> Path:
    """short3-wind planned in its wind (6 m/s from 250°), missions for ArduPlane."""
    return _plan_dir(load_scenario(SHORT), tmp_path_factory.mktemp("short-wind") / "plan")


@pytest.fixture(scope="module")
def short_calm(tmp_path_factory) -> Path:
    """The same case planned in calm air."""
    return _plan_dir(_calm(load_scenario(SHORT)), tmp_path_factory.mktemp("short-calm") / "plan")


# ------------------------------------------------------------------ convention

@pytest.mark.parametrize("from_deg, east, north", [(270.0, 6.0, 0.0), (90.0, -6.0, 0.0), (0.0, 0.0, -6.0),
                                                   (360.0, 0.0, -6.0), (180.0, 0.0, 6.0)])
def test_metar_direction_is_where_the_wind_blows_from(from_deg, east, north):
    """From 270° (a west wind) the air moves towards +east; from north towards −north."""
    w = UniformWind.from_metar(6.0, from_deg)
    assert (w.east_m_s, w.north_m_s) == (east, north)
    assert w.speed_m_s == 6.0
    assert w.from_deg == pytest.approx(from_deg % 360.0)


def test_wind_from_250_blows_towards_070():
    w = UniformWind.from_metar(6.0, 250.0)
    towards_ccw_from_east = math.degrees(math.atan2(w.north_m_s, w.east_m_s))
    assert towards_ccw_from_east == pytest.approx(20.0)  # bearing 070 = 20° CCW from east
    assert UniformWind(w.east_m_s, w.north_m_s).from_deg == pytest.approx(250.0)


def test_validate_wind_option_is_parsed_the_same_way():
    assert parse_wind("5@270") == UniformWind.from_metar(5.0, 270.0)
    assert parse_wind("calm").calm
    for bad in ("5", "5@", "x@270", "5@400", "-1@90", "nan@90"):
        with pytest.raises(ValidationInputError, match="--wind"):
            parse_wind(bad)


# ------------------------------------------------------------------ flight model

def test_tail_head_and_crosswind_on_one_leg():
    """15 m/s airspeed eastbound in 5 m/s: 20 downwind, 10 upwind, sqrt(200) across."""
    leg = np.array([[0.0, 0.0], [1500.0, 0.0]])
    for from_deg, gs in ((270.0, 20.0), (90.0, 10.0), (180.0, math.sqrt(200.0))):
        f = Flight.constant(leg, np.array([15.0]), wind=UniformWind.from_metar(5.0, from_deg))
        assert f.arrival_s == pytest.approx(1500.0 / gs)


def test_airspeed_and_ground_speed_invert_each_other():
    rng = np.random.default_rng(3)
    va = rng.uniform(9.0, 22.0, 200)
    along, cross = rng.uniform(-6.0, 6.0, 200), rng.uniform(-6.0, 6.0, 200)
    keep = np.hypot(along, cross) < 6.0
    gs = leg_ground_speeds_m_s(va, along, cross)
    np.testing.assert_allclose(leg_airspeeds_m_s(gs, along, cross)[keep], va[keep], rtol=1e-12)


def test_an_airspeed_below_the_crosswind_is_refused_by_name():
    north_leg = np.array([[0.0, 0.0], [0.0, 1000.0], [500.0, 1000.0]])
    with pytest.raises(WindError, match=r"uavX leg 1 of 2: airspeed 10.00 m/s cannot hold its track.*crosswind 12.00"):
        Flight.constant(north_leg, np.array([10.0, 15.0]), wind=UniformWind(12.0, 0.0), who="uavX")


def test_ramp_law_in_wind_ramps_the_ground_speed_of_each_leg():
    wp = np.array([[0.0, 0.0], [1000.0, 0.0], [1000.0, 800.0]])
    v = np.array([12.0, 16.0, 14.0])
    w = UniformWind.from_metar(5.0, 270.0)  # tailwind on leg 0, crosswind on leg 1
    f = Flight.ramp(wp, v, wind=w)
    g1 = math.sqrt(16.0 ** 2 - 25.0)
    assert f.leg_duration_s[0] == pytest.approx(2000.0 / (17.0 + 21.0))
    assert f.leg_duration_s[1] == pytest.approx(1600.0 / (g1 + math.sqrt(14.0 ** 2 - 25.0)))
    _, T, t = ramp_times_s(wp, v, w)
    np.testing.assert_array_equal(t, f.t_s)
    # A constant airspeed per leg that keeps those times: the missions' airspeeds.
    air = leg_airspeeds_m_s(f.leg_length_m / f.leg_duration_s, *w.leg_components(wp))
    c = Flight.constant(wp, air, wind=w)
    np.testing.assert_allclose(c.t_s, f.t_s, atol=1e-9)
    assert Flight.ramp(wp, v, wind=UniformWind()).t_s.tolist() == Flight.ramp(wp, v).t_s.tolist()


# ------------------------------------------------------------------ planner

def _problem(wind: tuple[float, float] | None):
    loaded = load_scenario(MISSIONS / "paper-case1.toml")
    if wind is not None:
        from uavmission.scenario import WindSection
        loaded = replace(loaded, doc=loaded.doc.model_copy(
            update={"wind": WindSection(speed_m_s=wind[0], from_deg=wind[1])}))
    sc = resolve(loaded)
    return CoordinationProblem(sc, build_terrain(sc))


def _population(P, n=64, seed=1):
    rng = np.random.default_rng(seed)
    return P.lower + rng.random((n, P.n_var)) * (P.upper - P.lower)


def test_calm_wind_section_is_bit_for_bit_the_calm_planner():
    """[wind] speed 0 takes the calm arithmetic: terms, repair and spread identical."""
    a, b = _problem(None), _problem((0.0, 250.0))
    assert b.wind is None
    X = _population(a)
    np.testing.assert_array_equal(a.terms(X), b.terms(X))
    np.testing.assert_array_equal(a.retime(X), b.retime(X))
    np.testing.assert_array_equal(a.evaluate(X)[0], b.evaluate(X)[0])


def test_kernel_timing_and_positions_match_the_flight_model_in_wind():
    P = _problem((6.0, 250.0))
    X = _population(P, 16)
    n_wp = P.n_free + 2
    for x in X:
        paths = P.decode(x)  # the flight model in wind
        wp = np.empty((P.n_uav, n_wp, 2))
        v = np.empty((P.n_uav, n_wp))
        _kernels.decode_one(x, P.starts, P.target, P.v0, P.vf, P.n_free, wp, v)
        shp = (P.n_uav, n_wp - 1)
        L, T, acc, v0, t0 = (np.empty(shp) for _ in range(5))
        arrival = np.empty(P.n_uav)
        assert _kernels.leg_timing_wind(wp, v, P.wind_e_m_s, P.wind_n_m_s, L, T, acc, v0, t0, arrival)
        np.testing.assert_allclose(arrival, paths.arrival_s, rtol=1e-12)
        out = np.empty(2)
        for j, f in enumerate(paths.flights()):
            for tq in np.linspace(0.0, f.arrival_s * 0.999, 23):
                _kernels.position_at(j, tq, wp, v0, L, T, acc, t0, arrival, out)
                s = f.sample(np.array([tq]))
                np.testing.assert_allclose(out, [s["east_m"][0], s["north_m"][0]], atol=1e-6)


def test_retime_repair_makes_the_ground_arrivals_common_in_wind():
    P = _problem((6.0, 250.0))
    X = P.retime(_population(P, 40))
    spreads = np.array([np.ptp(P.decode(x).arrival_s) for x in X])

    def arrival_at(x, which):  # every free-waypoint airspeed at its top (bottom), by the flight model
        y = x.reshape(P.n_uav, P.n_free, 3).copy()
        y[:, :, 2] = (P.vmax if which == "top" else P.vmin)[:, None]
        return P.decode(y.ravel()).arrival_s

    common = np.array([arrival_at(x, "top").max() < arrival_at(x, "bottom").min() - 1e-6 for x in X])
    # Where the paths in the wind allow a common arrival, the repair makes it, exactly.
    assert common.sum() >= 5
    assert spreads[common].max() < 1e-6
    spread = np.empty(X.shape[0])
    _kernels.population_spread(X, P.starts, P.target, P.v0, P.vf, P.n_free, P.wind_e_m_s, P.wind_n_m_s, spread)
    np.testing.assert_allclose(spread, spreads, atol=1e-9)
    # The same paths judged in calm air are not together: the wind changed the timing.
    calm = _problem(None)
    assert np.median([np.ptp(calm.decode(x).arrival_s) for x in X]) > 1.0


def test_scenario_wind_section_is_validated():
    text = (MISSIONS / "paper-case1.toml").read_text()
    ok = parse_scenario(text.replace("[cost]", "[wind]\nspeed_m_s = 6.0\nfrom_deg = 250.0\n\n[cost]"))
    assert ok.doc.wind.speed_m_s == 6.0 and ok.doc.wind.from_deg == 250.0
    with pytest.raises(ScenarioError, match=r"wind.from_deg = 400"):
        parse_scenario(text.replace("[cost]", "[wind]\nspeed_m_s = 6.0\nfrom_deg = 400.0\n\n[cost]"))
    with pytest.raises(ScenarioError, match=r"wind.speed_m_s = 12 is not below uav\[0\] \('uav1'\).speed_min_m_s = 12"):
        parse_scenario(text.replace("[cost]", "[wind]\nspeed_m_s = 12.0\nfrom_deg = 250.0\n\n[cost]"))
    with pytest.raises(ScenarioError, match="unknown key 'wind.direction'"):
        parse_scenario(text.replace("[cost]", "[wind]\nspeed_m_s = 6.0\ndirection = 250.0\n\n[cost]"))


def test_same_seed_same_wind_plan_bit_for_bit():
    sc = resolve(load_scenario(SHORT))
    terrain = build_terrain(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = run_plan(sc, terrain=terrain, generations=40)
        b = run_plan(sc, terrain=terrain, generations=40)
    assert a.x.tobytes() == b.x.tobytes()


# ------------------------------------------------------------------ plan.json and missions

def test_plan_json_records_the_wind_and_old_files_load(short_wind, short_calm, tmp_path):
    doc = load_plan_doc(short_wind)
    assert doc.wind is not None and (doc.wind.speed_m_s, doc.wind.from_deg) == (6.0, 250.0)
    assert doc.planned_wind == UniformWind.from_metar(6.0, 250.0)
    doc.check_times()  # the times follow from the airspeeds in that wind
    raw = json.loads((short_calm / "plan.json").read_text())
    assert "wind" not in raw and "wind" not in raw["scenario"]["resolved"]  # a calm file is as before
    assert load_plan_doc(short_calm).planned_wind is None
    # A plan.json of a wind plan whose wind was dropped no longer follows from its times.
    damaged = tmp_path / "damaged"
    shutil.copytree(short_wind, damaged)
    raw = json.loads((damaged / "plan.json").read_text())
    del raw["wind"], raw["scenario"]["resolved"]["wind"]
    (damaged / "plan.json").write_text(json.dumps(raw))
    with pytest.raises(PlanDirError, match="flight model reaches it"):
        load_plan_doc(damaged).check_times()
    assert plan_json_text(doc) == (short_wind / "plan.json").read_text()


def test_fixed_wing_missions_command_airspeeds_multicopters_ground_speeds(short_wind, tmp_path):
    # Straight legs (no allowance for the turns): each leg's airspeed flies its mean ground speed.
    r = CliRunner().invoke(cli, ["export", str(short_wind), "--no-turn-timing", "-o", str(tmp_path / "straight"), "-q"])
    assert r.exit_code == 0, r.output
    doc = load_plan_doc(tmp_path / "straight")
    assert doc.missions.turn_timing is False
    wind = doc.planned_wind
    for m in doc.missions.uavs:
        u = doc.uav(m.name)
        L = np.hypot(*np.diff(u.points_m, axis=0).T)
        gs = L / np.diff(u.t_s)
        air = np.asarray(m.leg_speeds_m_s)
        np.testing.assert_allclose(air, leg_airspeeds_m_s(gs, *wind.leg_components(u.points_m)), atol=1e-5)
        assert ARDUPLANE[0] <= air.min() and air.max() <= ARDUPLANE[1]
        assert np.abs(air - gs).max() > 1.0  # in 6 m/s of wind, airspeed and ground speed differ
    # As written by `plan` (turn timing on): the airspeeds at which ArduPlane, turning at its bank
    # limit under L1 in that wind, passes every waypoint at its planned time.
    doc = load_plan_doc(short_wind)
    assert doc.missions.turn_timing is True
    turns = PROFILES["arduplane"].turns
    for m in doc.missions.uavs:
        u = doc.uav(m.name)
        air = np.asarray(m.leg_speeds_m_s)
        assert ARDUPLANE[0] <= air.min() and air.max() <= ARDUPLANE[1]
        passes = fly_l1(u.points_m, air, np.full(len(u.t_s), 90.0), turns, wind)
        np.testing.assert_allclose(passes, u.t_s, atol=0.1)
    # A multicopter holds ground speed (downwind above the airspeeds: its limit raised for the test).
    r = CliRunner().invoke(cli, ["export", str(short_wind), "--vehicle", "arducopter", "--speed-max", "30",
                                 "-o", str(tmp_path / "copter"), "-q"])
    assert r.exit_code == 0, r.output
    cdoc = load_plan_doc(tmp_path / "copter")
    for m in cdoc.missions.uavs:
        u = cdoc.uav(m.name)
        gs = np.hypot(*np.diff(u.points_m, axis=0).T) / np.diff(u.t_s)
        np.testing.assert_allclose(m.leg_speeds_m_s, gs, atol=1e-5)


# ------------------------------------------------------------------ acceptance

def _schedule(report):
    err = np.concatenate([u.time_error_s for u in report.uavs])
    arrivals = [u.t_flown_s[-1] for u in report.uavs]
    return float(np.nanmax(np.abs(err))), float(np.ptp(arrivals))


def test_wind_plan_reflown_in_its_wind_keeps_the_schedule(short_wind):
    """Independently re-flown (mission files from disk, constant airspeed per
    leg, crabbing in 6 m/s from 250°): every waypoint within 1 s, spread <= 1 s."""
    report = validate_plan_dir(short_wind)
    worst, spread = _schedule(report)
    assert worst <= 1.0 and spread <= 1.0, (worst, spread)
    assert report.passed, [c.message for c in report.failures]
    assert report.source["wind"]["flown"]["text"] == "6.0 m/s from 250°"
    r = validate(short_wind, "--no-plot")
    assert r.exit_code == 0, r.output
    assert "wind: planned 6.0 m/s from 250°, flown 6.0 m/s from 250°" in r.output
    # In calm air the same missions (airspeeds) scatter.
    assert validate(short_wind, "--no-plot", "--wind", "calm", "-q").exit_code == 3


def test_calm_plan_in_the_wind_scatters_and_exits_3(short_calm):
    r = validate(short_calm, "--no-plot", "--wind", "6@250", "--json")
    assert r.exit_code == 3, r.output
    doc = json.loads(r.stdout)
    spread = next(c for c in doc["fleet"] if c["check"] == "arrival_spread")
    assert not spread["passed"] and spread["value"] > 5.0
    assert max(abs(u["arrival_error_s"]) for u in doc["uavs"]) > 3.0
    assert doc["source"]["wind"]["planned"]["text"] == "calm"
    table = validate(short_calm, "--no-plot", "--wind", "6@250")
    assert table.exit_code == 3 and "waypoint time errors" in table.output and "flown 6.0 m/s from 250°" in table.output
    assert validate(short_calm, "--no-plot", "-q").exit_code == 0  # in its own (calm) air it keeps the plan


def test_validate_refuses_a_wind_the_vehicles_cannot_fly(short_calm):
    r = validate(short_calm, "--no-plot", "--wind", "25@250")
    assert r.exit_code == 2, r.output
    assert "cannot hold its track in the wind 25.0 m/s from 250°" in r.stderr
    r = validate(short_calm, "--no-plot", "--wind", "6-250")
    assert r.exit_code == 2 and "expected SPEED@FROM" in r.stderr


def test_paper_case1_in_wind_acceptance(tmp_path, paper_plans):
    """paper-case1-wind (6 m/s from 250°, ArduPlane 9-22 m/s): re-flown in
    its wind on schedule; the calm case 1 re-flown in it exits 3."""
    d = _plan_dir(load_scenario(CASE1_WIND), tmp_path / "plan")
    report = validate_plan_dir(d)
    worst, spread = _schedule(report)
    assert worst <= 1.0 and spread <= 1.0, (worst, spread)
    assert report.passed, [c.message for c in report.failures]
    r = validate(paper_plans[1].dir, "--no-plot", "--wind", "6@250", "--json")
    assert r.exit_code == 3
    spread = next(c for c in json.loads(r.stdout)["fleet"] if c["check"] == "arrival_spread")
    assert spread["value"] > 10.0


def test_turn_model_flies_airspeed_in_the_wind():
    from uavmission.flight.turns import fly_turning

    leg = np.array([[0.0, 0.0], [1500.0, 0.0]])
    args = (np.array([15.0]), np.array([10.0, 10.0]), np.array([60.0, 60.0]), 80.0, 1.0)
    _, calm = fly_turning(leg, *args)
    _, down = fly_turning(leg, *args, wind=UniformWind.from_metar(5.0, 270.0))
    _, up = fly_turning(leg, *args, wind=UniformWind.from_metar(5.0, 90.0))
    assert calm == pytest.approx(100.0, abs=0.1)
    assert down == pytest.approx(75.0, abs=0.1) and up == pytest.approx(150.0, abs=0.1)
    with pytest.raises(WindError, match="cannot hold a course"):
        fly_turning(leg, *args, wind=UniformWind.from_metar(16.0, 90.0))


def test_speed_check_judges_a_fixed_wing_by_its_airspeed(short_wind):
    report = validate_plan_dir(short_wind)
    commanded = max(max(m.leg_speeds_m_s) for m in report.plan.doc.missions.uavs)
    ground = float(np.nanmax(report.flown.speed_m_s))
    assert ground > commanded + 0.5  # downwind the ground speed exceeds every airspeed commanded
    for u in report.uavs:
        c = u.check("speed")
        assert c.passed and c.value <= commanded + 1e-3, c.message
    with_turns = validate_plan_dir(short_wind, model=ReflyModel(turn_radius_m=80.0))
    assert all(u.check("speed").passed for u in with_turns.uavs)


def test_plan_json_wind_must_agree_with_its_scenario(short_wind, tmp_path):
    d = tmp_path / "edited"
    shutil.copytree(short_wind, d)
    raw = json.loads((d / "plan.json").read_text())
    raw["wind"]["from_deg"] = 70.0
    (d / "plan.json").write_text(json.dumps(raw))
    with pytest.raises(PlanDirError, match=r"wind = 6 m/s from 70 deg differs from scenario.resolved.wind"):
        load_plan_doc(d)


def test_problem_arrival_for_the_refinement_is_the_flight_models():
    """``CoordinationProblem.arrival_s`` (for refine/diagnose, which re-time paths):
    in calm air the refinement's own sum bit for bit, in wind the decoded arrivals."""
    from uavmission.flight import ramp_durations_s

    calm, windy = _problem(None), _problem((6.0, 250.0))
    for P in (calm, windy):
        for x in _population(P, 8):
            paths = P.decode(x)
            got = P.arrival_s(paths.waypoints_m, paths.speeds_m_s)
            if P.wind is None:
                # The sum the refinement used before it asked the problem.
                assert got.tobytes() == ramp_durations_s(paths.leg_length_m, paths.speeds_m_s).sum(axis=-1).tobytes()
            else:
                np.testing.assert_allclose(got, paths.arrival_s, rtol=1e-12)
            # One path against several candidate speed rows (the refinement's bisection).
            cand = np.repeat(paths.speeds_m_s[:1], 3, axis=0)
            np.testing.assert_allclose(P.arrival_s(paths.waypoints_m[:1], cand), paths.arrival_s[0], rtol=1e-12)
