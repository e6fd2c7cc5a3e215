"""Export: the mission files load unchanged in MAVSDK and pymavlink, keep the
planned timing, follow each autopilot's conventions, and fail cleanly."""

from __future__ import annotations

import json
import math
import shutil
import socket
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink import mavwp

from uavmission.cli.main import cli
from uavmission.missions.export import export_plan_dir
from uavmission.missions.formats import read_plan, read_waypoints
from uavmission.frame import EnuFrame, GeoPoint
from uavmission.missions.items import DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, NAV_LOITER_UNLIM, NAV_RETURN_TO_LAUNCH, NAV_WAYPOINT, as_float32, deg_to_e7, e7_to_deg
from uavmission.missions.profiles import PROFILES
from uavmission.pipeline import write_plan_dir
from uavmission.planner.run import plan
from uavmission.scenario import load_scenario, resolve

CASES = (1, 2, 3, 4)
MISSIONS = Path(__file__).resolve().parents[1] / "missions"

# paper_plans (conftest.py): each paper case planned at its own settings
# (seed 0), written with its missions (arduplane, the scenario default);
# ``p, d = paper_plans[case]``.


@pytest.fixture(scope="module")
def mavsdk_system():
    """A MAVSDK ground station connected to a MAVSDK autopilot on loopback:
    MissionRaw needs a system to exist before it can import a plan."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    gcs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    gcs.add_any_connection(f"udpin://127.0.0.1:{port}")
    cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
    cfg.system_id = 42
    ap = Mavsdk(cfg)
    ap.add_any_connection(f"udpout://127.0.0.1:{port}")
    system = gcs.first_autopilot(10.0)
    assert system is not None, "no MAVSDK autopilot seen on loopback"
    yield system
    gcs.destroy()
    ap.destroy()


def mission_of(plan_dir: Path, uav: str) -> list:
    from uavmission.missions.build import build_missions
    from uavmission.missions.profiles import MissionOptions, profile
    from uavmission.plandir import load_plan_doc

    doc = load_plan_doc(plan_dir)
    man = doc.missions
    opts = MissionOptions(profile=profile(man.profile.name).with_overrides(
        speed_min_m_s=man.profile.speed_min_m_s, speed_max_m_s=man.profile.speed_max_m_s),
        alt_frame=man.alt_frame, end_action=man.end_action, takeoff=man.takeoff,
        target_layer_m=man.target_layer_m)
    return {m.uav: m for m in build_missions(doc, opts)}[uav]


def invoke(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


# ------------------------------------------------------------ independent parsers

def same_float32(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == as_float32(b)


@pytest.mark.parametrize("vehicle", ["arduplane", "px4-fixedwing"])
@pytest.mark.parametrize("case", CASES)
def test_plan_files_import_in_mavsdk_with_the_same_items(paper_plans, mavsdk_system, case, vehicle, tmp_path):
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    p, d = paper_plans[case]
    if vehicle != "arduplane":  # the scenario's profile; others re-exported
        export_plan_dir(d, tmp_path, vehicle=vehicle, alt_frame="amsl")
        d = tmp_path
    mr = MissionRaw(mavsdk_system)
    for u in p.scenario.doc.uav:
        m = mission_of(d, u.name)
        got = mr.import_qgroundcontrol_mission_from_string((d / f"{u.name}.plan").read_text()).mission_items
        want = m.item_after_home()  # a .plan holds home in plannedHomePosition, not in its items
        assert len(got) == len(want)
        for g, w in zip(got, want):
            assert (g.command, g.frame, g.autocontinue) == (w.command, w.frame, w.autocontinue)
            assert (g.x, g.y) == (w.x, w.y)  # positions to the 1e-7 degree
            assert abs(e7_to_deg(g.x) - w.lat_deg) <= 1e-7 and abs(e7_to_deg(g.y) - w.lon_deg) <= 1e-7
            assert g.z == as_float32(w.alt_m)
            for gv, wv in zip((g.param1, g.param2, g.param3, g.param4), w.params):
                assert same_float32(gv, wv)  # speeds (param2 of DO_CHANGE_SPEED) exact; PX4's yaw NaN
        speeds = [g.param2 for g in got if g.command == DO_CHANGE_SPEED]
        assert speeds == [as_float32(v) for v in m.leg_speeds_m_s]
        assert len(speeds) == p.scenario.doc.path.free_waypoints + 1


@pytest.mark.parametrize("case", CASES)
def test_waypoints_files_load_in_pymavlink_with_the_same_items(paper_plans, case):
    p, d = paper_plans[case]
    for u in p.scenario.doc.uav:
        m = mission_of(d, u.name)
        loader = mavwp.MAVWPLoader()
        n = loader.load(str(d / f"{u.name}.waypoints"))
        assert n == len(m.items)  # ArduPilot: row 0 is home and part of the mission
        for i, w in enumerate(m.items):
            g = loader.wp(i)
            assert (g.seq, g.command, g.frame, g.autocontinue) == (i, w.command, w.frame, w.autocontinue)
            assert abs(g.x - w.lat_deg) < 0.5e-7 and abs(g.y - w.lon_deg) < 0.5e-7
            assert deg_to_e7(g.x) == w.x and deg_to_e7(g.y) == w.y
            assert as_float32(g.z) == as_float32(w.alt_m)
            assert [as_float32(v) for v in (g.param1, g.param2, g.param3, g.param4)] == \
                [as_float32(v) for v in w.params]


# ------------------------------------------------------------------ timing

def point_mass_times(path: Path, frame: EnuFrame) -> np.ndarray:
    """Times a point mass holding each DO_CHANGE_SPEED value reaches the
    NAV_WAYPOINTs after the start, flying the file as pymavlink reads it."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))
    items = [loader.wp(i) for i in range(1, loader.count())]  # row 0: home
    nav = [it for it in items if it.command == NAV_WAYPOINT]
    t, times, speed = 0.0, [0.0], None
    pos = frame.horizontal_to_enu(nav[0].x, nav[0].y)
    for it in items[items.index(nav[0]) + 1:]:
        if it.command == DO_CHANGE_SPEED:
            speed = it.param2
        elif it.command == NAV_WAYPOINT:
            nxt = frame.horizontal_to_enu(it.x, it.y)
            t += math.hypot(nxt[0] - pos[0], nxt[1] - pos[1]) / speed
            times.append(t)
            pos = nxt
    return np.array(times)


@pytest.mark.parametrize("case", CASES)
def test_point_mass_on_the_speed_schedule_keeps_the_simulated_times(paper_plans, case, tmp_path):
    """The straight legs' speeds (``--no-turn-timing``): a point mass holding each reaches every
    waypoint at the simulated time.  (As ``plan`` writes them, the speeds allow for ArduPlane's
    turns: tests/test_l1.py, tests/test_wind.py.)"""
    p, d0 = paper_plans[case]
    d = tmp_path / "straight"
    r = CliRunner().invoke(cli, ["export", str(d0), "--no-turn-timing", "-o", str(d), "-q"])
    assert r.exit_code == 0, r.output
    arrivals = []
    for j, u in enumerate(p.scenario.doc.uav):
        t = point_mass_times(d / f"{u.name}.waypoints", p.scenario.frame)
        sim = p.paths.t_s[j]
        # One NAV_WAYPOINT more: the run-out beyond the target, flown on at the last leg's speed.
        assert t.shape == (sim.size + 1,)
        t = t[:-1]
        assert np.max(np.abs(t - sim)) < 0.5
        arrivals.append(t[-1])
    arrivals = np.array(arrivals)
    # Time on target: after refinement the UAVs arrive together.
    assert 100.0 * (arrivals.max() - arrivals.min()) / arrivals.max() <= 0.1
    assert p.arrival_spread_pct <= 0.1


# ------------------------------------------------------------------ profiles

def test_ardupilot_has_home_at_seq0_and_px4_has_none(paper_plans, tmp_path):
    p, d = paper_plans[1]
    for name in PROFILES:
        out = tmp_path / name
        missions, _ = export_plan_dir(d, out, vehicle=name, speed_max_m_s=25.0)
        for m, u in zip(missions, p.scenario.doc.uav):
            doc = json.loads((out / f"{u.name}.plan").read_text())
            assert doc["mission"]["firmwareType"] == m.profile.mav_autopilot
            home = doc["mission"]["plannedHomePosition"]
            first = m.items[0]
            start = p.scenario.frame.horizontal_to_geodetic(*p.paths.waypoints_m[m.sysid - 1, 0])
            if m.profile.autopilot == "ardupilot":
                assert (first.seq, first.command, first.frame, first.kind) == (0, NAV_WAYPOINT, FRAME_GLOBAL, "home")
                assert [first.lat_deg, first.lon_deg, first.alt_m] == pytest.approx(home, abs=1e-7)
                assert len(doc["mission"]["items"]) == len(m.items) - 1
                assert read_plan(out / f"{u.name}.plan").items[0].kind == "home"  # re-inserted on reading
            else:
                assert all(it.kind != "home" for it in m.items)
                assert first.kind == "start" and first.seq == 0
                assert len(doc["mission"]["items"]) == len(m.items)
                assert read_waypoints(out / f"{u.name}.waypoints", home_item=False).items[0].command == NAV_WAYPOINT
            assert first.lat_deg == pytest.approx(start[0], abs=1e-7)


def test_arduplane_speeds_stay_within_airspeed_limits(paper_plans):
    lim = PROFILES["arduplane"]
    for c in CASES:
        p, d = paper_plans[c]
        for u in p.scenario.doc.uav:
            # The files on disk, as pymavlink reads them.
            loader = mavwp.MAVWPLoader()
            loader.load(str(d / f"{u.name}.waypoints"))
            speeds = [loader.wp(i) for i in range(loader.count()) if loader.wp(i).command == DO_CHANGE_SPEED]
            assert len(speeds) == p.scenario.doc.path.free_waypoints + 1
            for it in speeds:
                assert it.param1 == 0.0  # airspeed: the only type ArduPlane takes as a target
                assert lim.speed_min_m_s <= it.param2 <= lim.speed_max_m_s
            plan_speeds = [it.param2 for it in read_plan(d / f"{u.name}.plan").items if it.command == DO_CHANGE_SPEED]
            assert plan_speeds == [as_float32(it.param2) for it in speeds]  # the same float32 on the wire


def test_a_speed_outside_the_limits_is_an_error_naming_uav_leg_and_limit(paper_plans, tmp_path):
    p, d = paper_plans[1]
    work = tmp_path / "plan"
    shutil.copytree(d, work)
    before = {f.name: f.read_bytes() for f in work.iterdir()}
    r = invoke("export", work, "--vehicle", "px4-multicopter")
    assert r.exit_code == 2, r.output
    assert "MPC_XY_VEL_MAX = 12 m/s" in r.stderr and "leg 1 of 4" in r.stderr and "uav1" in r.stderr
    assert "Traceback" not in r.output
    r = invoke("export", work, "--speed-max", "14")
    assert r.exit_code == 2
    assert "speed_max_m_s (override) = 14 m/s" in r.stderr
    # Nothing was touched by the failed exports.
    assert {f.name: f.read_bytes() for f in work.iterdir()} == before
    # With the vehicle's real limit given, it exports.
    r = invoke("export", work, "--vehicle", "px4-multicopter", "--speed-max", "20", "-q")
    assert r.exit_code == 0, r.stderr


def test_alt_frames_and_layered_loiter(paper_plans, tmp_path):
    p, d = paper_plans[2]
    rel, _ = export_plan_dir(d, tmp_path / "rel", alt_frame="rel", target_layer_m=25.0)
    amsl, _ = export_plan_dir(d, tmp_path / "amsl", alt_frame="amsl")
    for j, (mr, ma) in enumerate(zip(rel, amsl)):
        nav_r = [it for it in mr.items if it.kind in ("start", "waypoint")]
        nav_a = [it for it in ma.items if it.kind in ("start", "waypoint")]
        assert {it.frame for it in nav_r} == {FRAME_GLOBAL_RELATIVE_ALT}
        assert {it.frame for it in nav_a} == {FRAME_GLOBAL}
        for a, b in zip(nav_r, nav_a):
            assert b.alt_m == pytest.approx(a.alt_m + mr.home_alt_m, abs=1e-3)
        loiter = mr.items[-1]
        assert loiter.command == NAV_LOITER_UNLIM
        assert loiter.alt_m == pytest.approx(nav_r[0].alt_m + 25.0 * j, abs=1e-3)
    alts = [m.items[-1].alt_m + m.home_alt_m for m in rel]
    assert len(set(np.round(alts, 3))) == len(alts)  # every UAV on its own layer at the target


def test_amsl_is_the_default_and_each_uav_comes_home_on_its_own_layer(paper_plans, tmp_path):
    p, d = paper_plans[1]
    default, _ = export_plan_dir(d, tmp_path / "default")
    assert {it.frame for m in default for it in m.items if it.kind in ("start", "waypoint", "target")} == {FRAME_GLOBAL}
    rtl, _ = export_plan_dir(d, tmp_path / "rtl", end_action="rtl", target_layer_m=20.0)
    homes = []
    for m in rtl:
        ret, last = m.items[-2], m.items[-1]
        assert last.command == NAV_RETURN_TO_LAUNCH and ret.kind == "return" and ret.command == NAV_WAYPOINT
        assert (ret.lat_deg, ret.lon_deg) == (m.items[m.start_seq - 1].lat_deg, m.items[m.start_seq - 1].lon_deg)
        assert ret.alt_m == pytest.approx(m.items[-3].alt_m)  # home at its layer of the target
        homes.append(ret.alt_m)
    assert len(set(np.round(homes, 3))) == len(homes)  # no two on one altitude
    # The way home is the end action, not a coordinated leg: the missions still validate.
    r = invoke("validate", tmp_path / "rtl", "--no-plot", "-q")
    assert r.exit_code == 0, r.output


# ------------------------------------------------------------------ files and errors

def test_manifest_lists_files_sysids_profile_and_times(paper_plans):
    p, d = paper_plans[3]
    man = json.loads((d / "plan.json").read_text())["missions"]
    assert man["profile"]["name"] == "arduplane"
    for j, (u, mu) in enumerate(zip(p.scenario.doc.uav, man["uavs"])):
        assert (mu["name"], mu["sysid"], mu["profile"]) == (u.name, u.sysid, "arduplane")
        assert mu["files"] == {"plan": f"{u.name}.plan", "waypoints": f"{u.name}.waypoints"}
        assert all((d / f).is_file() for f in mu["files"].values())
        assert mu["planned_start_s"] == 0.0
        assert mu["planned_arrival_s"] == pytest.approx(p.paths.arrival_s[j], abs=1e-5)
        items = read_plan(d / mu["files"]["plan"]).items
        assert items[mu["start_seq"]].command == DO_CHANGE_SPEED  # first coordinated item
        assert items[mu["start_seq"] - 1].command == NAV_WAYPOINT
    assert man["geojson"] == "mission.geojson"


@pytest.mark.parametrize("vehicle", ["arduplane", "arducopter", "px4-fixedwing", "px4-multicopter"])
def test_run_out_waypoint_continues_the_final_approach_beyond_the_acceptance_radius(paper_plans, tmp_path, vehicle):
    """The mission flies on over the target: one NAV_WAYPOINT after it, on the final leg's line,
    beyond twice the acceptance radius for fixed wing, with no speed item of its own (so the
    last leg's speed holds through the target), read back by pymavlink's mavwp."""
    p, d = paper_plans[1]
    out = tmp_path / vehicle
    r = invoke("export", d, "--vehicle", vehicle, "-o", out, "-q", "--speed-min", 5, "--speed-max", 25)
    assert r.exit_code == 0, r.output
    prof = PROFILES[vehicle]
    man = json.loads((out / "plan.json").read_text())["missions"]
    for j, u in enumerate(p.scenario.doc.uav):
        loader = mavwp.MAVWPLoader()
        loader.load(str(out / f"{u.name}.waypoints"))
        items = [loader.wp(i) for i in range(loader.count())]
        nav = [i for i, it in enumerate(items) if it.command == NAV_WAYPOINT]
        t_i, r_i = nav[-2], nav[-1]  # the target, then the run-out
        assert r_i == t_i + 1 and items[r_i + 1].command != DO_CHANGE_SPEED
        pts = np.array([p.scenario.frame.horizontal_to_enu(items[i].x, items[i].y) for i in (nav[-3], t_i, r_i)])
        a, b = pts[1] - pts[0], pts[2] - pts[1]
        off_line_m = (a[0] * b[1] - a[1] * b[0]) / np.hypot(*a)
        assert abs(off_line_m) < 0.05 and a @ b > 0  # straight on (1e-7° is about a centimetre)
        length = float(np.hypot(*b))
        assert length == pytest.approx(man["uavs"][j]["run_out_m"], abs=0.05)
        assert length >= (2 * max(prof.acceptance_radius_m, 50.0) if prof.fixed_wing else 20.0)
    # --no-run-out: the mission ends at the target as before.
    r = invoke("export", d, "--vehicle", vehicle, "-o", tmp_path / "none", "--no-run-out", "-q", "--speed-min", 5, "--speed-max", 25)
    assert r.exit_code == 0, r.output
    man = json.loads((tmp_path / "none" / "plan.json").read_text())["missions"]
    assert not man["run_out"] and all(u["run_out_m"] == 0 for u in man["uavs"])


def test_geojson_is_rfc7946_lon_lat(paper_plans):
    p, d = paper_plans[1]
    doc = json.loads((d / "mission.geojson").read_text())
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    lines = [f for f in doc["features"] if f["geometry"]["type"] == "LineString" and f["properties"]["kind"] == "path"]
    assert [f["properties"]["uav"] for f in lines] == [u.name for u in p.scenario.doc.uav]
    run_outs = [f for f in doc["features"] if f["properties"].get("kind") == "run_out"]
    assert [f["properties"]["uav"] for f in run_outs] == [u.name for u in p.scenario.doc.uav]
    for j, f in enumerate(lines):
        lat, lon = p.scenario.frame.horizontal_to_geodetic(p.paths.waypoints_m[j, :, 0], p.paths.waypoints_m[j, :, 1])
        np.testing.assert_allclose(np.array(f["geometry"]["coordinates"]), np.c_[lon, lat], atol=1e-7)
    points = [f for f in doc["features"] if f["geometry"]["type"] == "Point" and "uav" in f["properties"]]
    assert len(points) == sum(p.paths.waypoints_m.shape[1] for _ in p.scenario.doc.uav)
    for f in points:
        assert set(f["properties"]) >= {"uav", "sysid", "seq", "t_s", "speed_m_s"}
        assert f["properties"]["speed_m_s"] > 0
    target = [f for f in doc["features"] if f["properties"].get("kind") == "target" and "uav" not in f["properties"]]
    assert len(target) == 1
    t = json.loads((d / "plan.json").read_text())["target"]
    assert target[0]["geometry"]["coordinates"] == pytest.approx([t["lon_deg"], t["lat_deg"]])


def test_reexport_replaces_files_and_drops_formats_not_asked_for(paper_plans, tmp_path):
    p, d = paper_plans[4]
    work = tmp_path / "plan"
    shutil.copytree(d, work)
    r = invoke("export", work, "--vehicle", "px4-fixedwing", "--formats", "plan", "--alt-frame", "amsl", "-q")
    assert r.exit_code == 0, r.stderr
    assert json.loads((work / "uav1.plan").read_text())["mission"]["firmwareType"] == 12
    assert not (work / "uav1.waypoints").exists() and not (work / "mission.geojson").exists()
    man = json.loads((work / "plan.json").read_text())["missions"]
    assert man["profile"]["name"] == "px4-fixedwing" and man["formats"] == ["plan"]
    assert list(tmp_path.glob(".*.tmp")) == []


@pytest.mark.parametrize("damage, message", [
    ("missing", "no such plan directory"),
    ("no-plan-json", "plan.json: missing"),
    ("bad-json", "not valid JSON"),
    ("schema", "expected 'uavmission.plan/1'"),
    ("edited-time", "the plan was edited or damaged"),
    ("bad-home-alt", "uavs[0].home_alt_m = 'abc': expected a finite number"),
    ("bad-target", "target.lat_deg = 'x': expected a finite number"),
    ("bad-mission-key", "scenario.resolved.mission.target_layer_m"),
    ("path-in-name", "uavs[1].name = '../evil'"),
    ("duplicate-name", "name 'uav1' repeats uavs[0]"),
])
def test_a_missing_or_damaged_plan_directory_exits_2(paper_plans, tmp_path, damage, message):
    _, d = paper_plans[1]
    work = tmp_path / "plan"
    if damage != "missing":
        shutil.copytree(d, work)
    pj = work / "plan.json"
    if damage == "no-plan-json":
        pj.unlink()
    elif damage == "bad-json":
        pj.write_text(pj.read_text()[:-200])
    elif damage == "schema":
        doc = json.loads(pj.read_text())
        doc["schema"] = "something/else"
        pj.write_text(json.dumps(doc))
    elif damage != "missing":
        doc = json.loads(pj.read_text())
        if damage == "edited-time":
            doc["uavs"][1]["waypoints"][2]["t_s"] += 0.5  # still in order, no longer the flight model's
        elif damage == "bad-home-alt":
            doc["uavs"][0]["home_alt_m"] = "abc"
        elif damage == "bad-target":
            doc["target"]["lat_deg"] = "x"
        elif damage == "bad-mission-key":
            doc["scenario"]["resolved"]["mission"]["target_layer_m"] = "x"
        elif damage == "path-in-name":
            doc["uavs"][1]["name"] = "../evil"
        elif damage == "duplicate-name":
            doc["uavs"][1]["name"] = "uav1"
        pj.write_text(json.dumps(doc))
    before = {f.name: f.read_bytes() for f in work.iterdir()} if work.exists() else {}
    r = invoke("export", work)
    assert r.exit_code == 2, r.output
    assert message in r.stderr
    assert "Traceback" not in r.output
    assert ({f.name: f.read_bytes() for f in work.iterdir()} if work.exists() else {}) == before
    assert not (tmp_path / "evil.plan").exists()


def test_unknown_profile_and_format_exit_2(paper_plans):
    _, d = paper_plans[1]
    r = invoke("export", d, "--vehicle", "arducoptr")
    assert r.exit_code == 2 and "arducoptr" in r.output
    r = invoke("export", d, "--formats", "plan,kml")
    assert r.exit_code == 2 and "unknown format 'kml'" in r.stderr


# ------------------------------------------------------------------ coordinates

_FRAME = EnuFrame(GeoPoint(37.20, 25.60, 0.0))


@settings(max_examples=300, deadline=None)
@given(st.floats(-5000.0, 5000.0), st.floats(-5000.0, 5000.0))
def test_enu_to_mavlink_integer_degrees_and_back_within_1_cm(e, n):
    lat, lon = _FRAME.horizontal_to_geodetic(e, n)
    lat_q, lon_q = e7_to_deg(deg_to_e7(float(lat))), e7_to_deg(deg_to_e7(float(lon)))
    e2, n2 = _FRAME.horizontal_to_enu(lat_q, lon_q)
    assert math.hypot(float(e2) - e, float(n2) - n) < 0.01


def test_degrees_are_rounded_not_truncated():
    assert deg_to_e7(25.59999996) == 255999999 + 1
    assert deg_to_e7(-25.59999996) == -256000000
    assert deg_to_e7(37.20000004) == 372000000


def test_takeoff_comes_first_and_shifts_the_coordinated_start(paper_plans, tmp_path):
    from uavmission.missions.items import NAV_TAKEOFF

    _, d = paper_plans[1]
    plain, _ = export_plan_dir(d, tmp_path / "a")
    with_to, _ = export_plan_dir(d, tmp_path / "b", takeoff=True, vehicle="arduplane")
    for a, b in zip(plain, with_to):
        assert b.items[1].command == NAV_TAKEOFF and b.items[1].param1 == 15.0  # after home, pitch 15 deg
        assert b.start_seq == a.start_seq + 1
        assert b.items[b.start_seq].command == DO_CHANGE_SPEED
        assert [it.wire() for it in b.items[2:]] == [it.wire() for it in a.items[1:]]


@pytest.mark.filterwarnings("ignore::uavmission.errors.InfeasiblePlanWarning")
def test_layers_at_the_target_stay_apart_when_uavs_fly_at_different_altitudes(tmp_path):
    text = (MISSIONS / "paper-case1.toml").read_text()
    text = text.replace('name = "uav1"', 'name = "uav1"\nalt_m = 100.0', 1).replace(
        'name = "uav2"', 'name = "uav2"\nalt_m = 80.0', 1)
    assert text.count("alt_m = 100.0") == 1 and text.count("alt_m = 80.0") == 1
    from uavmission.scenario import parse_scenario
    sc = resolve(parse_scenario(text, "alts.toml"))
    write_plan_dir(plan(sc, generations=5), tmp_path / "p", images=False)
    missions, _ = export_plan_dir(tmp_path / "p", alt_frame="amsl", target_layer_m=20.0)
    loiter = [m.items[-1].alt_m for m in missions]
    assert loiter == [100.0, 120.0, 140.0]  # from the highest flight altitude up, one layer each
    for m, alt in zip(missions, (100.0, 80.0, 60.0)):
        assert {it.alt_m for it in m.items if it.kind in ("start", "waypoint")} == {alt}


@pytest.mark.filterwarnings("ignore::uavmission.errors.InfeasiblePlanWarning")
def test_scenario_overrides_belong_to_the_scenario_vehicle(tmp_path, case1_text):
    from uavmission.scenario import parse_scenario
    sc = resolve(parse_scenario(case1_text + "\n[mission]\nacceptance_radius_m = 33.0\n", "r.toml"))
    write_plan_dir(plan(sc, generations=5), tmp_path / "p", images=False)
    radius = lambda ms: {it.param2 for m in ms for it in m.items if it.command == NAV_WAYPOINT and it.kind != "home"}
    assert radius(export_plan_dir(tmp_path / "p", tmp_path / "a")[0]) == {33.0}
    assert radius(export_plan_dir(tmp_path / "p", tmp_path / "b", vehicle="px4-fixedwing")[0]) == {10.0}
    assert radius(export_plan_dir(tmp_path / "p", tmp_path / "c", vehicle="px4-fixedwing",
                                  acceptance_radius_m=25.0)[0]) == {25.0}


@pytest.mark.parametrize("edit, message", [
    (lambda items: items[0]["params"].__setitem__(4, None), "mission.items[0]: latitude nan is not valid"),
    (lambda items: items[2]["params"].__setitem__(5, float("inf")), "is not a finite number"),
    (lambda items: items[2]["params"].__setitem__(4, 95.0), "latitude 95.0 is not valid"),
])
def test_a_plan_file_with_a_bad_position_is_refused(paper_plans, tmp_path, edit, message):
    from uavmission.errors import MissionFileError

    _, d = paper_plans[1]
    doc = json.loads((d / "uav1.plan").read_text())
    edit(doc["mission"]["items"])
    path = tmp_path / "uav1.plan"
    path.write_text(json.dumps(doc))  # json writes inf as Infinity, which json.loads reads back
    with pytest.raises(MissionFileError, match=message.replace("[", r"\[").replace("]", r"\]")):
        read_plan(path)


def test_a_waypoints_file_with_nan_position_is_refused(paper_plans, tmp_path):
    from uavmission.errors import MissionFileError

    _, d = paper_plans[1]
    lines = (d / "uav1.waypoints").read_text().splitlines()
    cols = lines[2].split("\t")
    cols[8] = "nan"
    lines[2] = "\t".join(cols)
    path = tmp_path / "uav1.waypoints"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(MissionFileError, match="line 3: latitude nan is not valid"):
        read_waypoints(path)


def test_real_mission_files_from_qgc_and_mission_planner_are_read(shared_data):
    """Files QGroundControl, Mission Planner and ArduPilot wrote: the simple
    ones parse item for item as pymavlink reads them; a survey (complex
    item) is refused with a message that says so."""
    from uavmission.errors import MissionFileError

    shared_missions = shared_data("missions")  # ../shared/data/missions
    plans = sorted(shared_missions.rglob("*.plan"))
    wpls = [p for p in shared_missions.rglob("*") if p.suffix in (".waypoints", ".txt")]
    assert plans and wpls
    for p in wpls:
        mf = read_waypoints(p)
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(p)) == len(mf.items)
        for i, it in enumerate(mf.items):
            g = loader.wp(i)
            assert (g.command, g.frame) == (it.command, it.frame)
            assert deg_to_e7(g.x) == it.x and deg_to_e7(g.y) == it.y
    read = 0
    for p in plans:
        doc = json.loads(p.read_text())
        if any(i.get("type") != "SimpleItem" for i in doc["mission"]["items"]):
            with pytest.raises(MissionFileError, match="only SimpleItem"):
                read_plan(p)
            continue
        mf = read_plan(p)
        simple = doc["mission"]["items"]
        offset = 1 if mf.autopilot == "ardupilot" else 0  # home re-inserted at seq 0
        assert len(mf.items) == len(simple) + offset
        for raw, it in zip(simple, mf.items[offset:]):
            assert (it.command, it.frame) == (raw["command"], raw["frame"])
            assert it.lat_deg == raw["params"][4] and it.lon_deg == raw["params"][5]
        read += 1
    assert read >= 2


def test_the_mavlink_numbers_are_pymavlinks():
    """uavmission.mavenums writes MAVLink's numbers out (planning does not load pymavlink); each is
    the value of pymavlink's generated common dialect, and enum_name reads its names."""
    from pymavlink.dialects.v20 import common

    from uavmission import mavenums

    assert len(mavenums.NAMES) >= 35
    for name in mavenums.NAMES:
        assert getattr(mavenums, name) == getattr(common, name), name
    assert mavenums.enum_name("MAV_RESULT", 4) == "MAV_RESULT_FAILED"
    assert mavenums.enum_name("MAV_RESULT", 4, strip_prefix=True) == "FAILED"
    assert mavenums.enum_name("MAV_RESULT", 999) == "MAV_RESULT 999"


def test_missions_whose_turns_miss_the_arrival_tolerance_are_named(quick_dir, tmp_path):
    """Predicted target passes (turn timing) more than arrival_tolerance_s apart: which UAVs, how far."""
    from dataclasses import replace

    from uavmission.missions.build import turn_timing_miss

    missions, _ = export_plan_dir(quick_dir, tmp_path / "m", vehicle="arduplane")
    assert turn_timing_miss(missions, 1.0) is None  # the allowance holds every target pass
    off = [replace(m, target_pass_off_s=s) for m, s in zip(missions, (0.4, -0.5, 0.0))]
    assert turn_timing_miss(off, 1.0) is None  # 0.9 s apart: within the tolerance
    off = [replace(m, target_pass_off_s=s) for m, s in zip(missions, (0.1, 1.6, -0.2))]
    why = turn_timing_miss(off, 1.0)
    assert why.startswith("arrival tolerance:") and "uav2 passes the target +1.6 s" in why and "uav1" not in why
    assert "uav3 -0.2 s" in why and "1.8 s apart" in why and "arrival_tolerance_s = 1 s" in why


def test_export_writes_missions_that_miss_the_tolerance_but_exits_1(quick_dir, tmp_path, monkeypatch):
    """Never a success for missions that miss the tolerance as flown: every file is written for
    inspection, and `export` exits 1 naming the constraint."""
    from uavmission.missions import export as export_mod

    monkeypatch.setattr(export_mod, "turn_timing_miss",
                        lambda missions, tol: f"arrival tolerance: {missions[0].uav} late (tolerance {tol:g} s)")
    out = tmp_path / "x"
    r = CliRunner().invoke(cli, ["export", str(quick_dir), "-o", str(out), "--vehicle", "arduplane"])
    assert r.exit_code == 1, r.output
    assert "not coordinated: arrival tolerance: uav1 late (tolerance 1 s)" in r.stderr
    assert {"uav1.plan", "uav1.waypoints", "plan.json"} <= {p.name for p in out.iterdir()}
    assert "Traceback" not in r.stderr


def test_plan_writes_missions_that_miss_the_tolerance_but_exits_1(tmp_path, monkeypatch):
    from uavmission.missions import export as export_mod

    monkeypatch.setattr(export_mod, "turn_timing_miss", lambda missions, tol: f"arrival tolerance: {missions[-1].uav} late")
    out = tmp_path / "p"
    r = CliRunner().invoke(cli, ["plan", str(Path(__file__).resolve().parent.parent / "missions" / "short3.toml"),
                                 "-o", str(out), "--no-images", "-q"])
    assert r.exit_code == 1, r.output
    assert "not coordinated: arrival tolerance: " in r.stderr and "Traceback" not in r.stderr
    assert (out / "plan.json").is_file() and any(p.suffix == ".plan" for p in out.iterdir())
