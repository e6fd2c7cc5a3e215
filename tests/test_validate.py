"""``uavmission validate``: the mission files on disk, recorded timelines and
flight logs checked against the plan (real plans, real files, real MAVLink).

The four paper cases are planned once per session; a test that edits a plan
directory works on a copy.
"""

from __future__ import annotations

import json
import shutil
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from uavmission.cli.main import cli
from uavmission.flight import TIMELINE_COLUMNS
from uavmission.pipeline import write_plan_dir
from uavmission.planner.run import plan as run_plan
from uavmission.scenario import load_scenario, resolve
from uavmission.validate import ReflyModel, Thresholds, load_plan, read_flight_log, refly_plan, validate_plan_dir
from uavmission.errors import FlightLogError, LogClockWarning, LogDamagedWarning, LogMatchWarning, MissionFilesDifferWarning, TimelineFileError, TrackGapWarning

REPO = Path(__file__).resolve().parent.parent
MISSIONS = REPO / "missions"
REAL_LOGS = ("flight.tlog", "flight_logs.tlog", "vtol.tlog", "test.BIN", "sample_px4_events.ulg")
ISLAND = (-4000.0, -500.0)  # on the big western island of the paper's terrain (see test_cli.py)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
T_EPOCH_S = 1_700_000_000.0


def invoke(*args) -> Result:
    return CliRunner().invoke(cli, ["validate", *(str(a) for a in args)])


def assert_input_error(r: Result, *fragments: str) -> str:
    assert r.exit_code == 2, (r.exit_code, r.output)
    assert isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.stderr
    for f in fragments:
        assert f in r.stderr, f"{f!r} not in stderr:\n{r.stderr}"
    return r.stderr


# paper_plans (conftest.py): the paper's four cases (their own seeds), planned
# once per session; ``paper_plans[case].dir`` is the plan directory, with missions.


@pytest.fixture
def case1(paper_plans, tmp_path) -> Path:
    """A copy of paper case 1's plan directory, free to edit."""
    dst = tmp_path / "case1"
    shutil.copytree(paper_plans[1].dir, dst)
    return dst


@pytest.fixture
def case1_straight(paper_plans, tmp_path) -> Path:
    """Paper case 1's missions with the straight legs' speeds (``export --no-turn-timing``): each
    leg's time is its length over its speed, which the re-fly keeps exactly."""
    dst = tmp_path / "case1-straight"
    r = CliRunner().invoke(cli, ["export", str(paper_plans[1].dir), "--no-turn-timing", "-o", str(dst), "-q"])
    assert r.exit_code == 0, r.output
    return dst


def edit_plan_file(path: Path, edit) -> None:
    """Edit a .plan file as a person would: load the JSON, change items, save."""
    doc = json.loads(path.read_text(encoding="utf-8"))
    edit(doc["mission"]["items"])
    path.write_text(json.dumps(doc, indent=4) + "\n", encoding="utf-8")


def nav_items(items: list[dict]) -> list[dict]:
    """The coordinated NAV_WAYPOINTs: the start and each one a DO_CHANGE_SPEED leads to (not the
    run-out beyond the target, which flies on at the last leg's speed)."""
    nav = [it for it in items if it["command"] == 16]
    return nav[:1] + [it for i, it in enumerate(items) if it["command"] == 16 and i > 0 and items[i - 1]["command"] == 178]


def speed_items(items: list[dict]) -> list[dict]:
    return [it for it in items if it["command"] == 178]


def edit_waypoints_file(path: Path, edit) -> None:
    """Edit a QGC WPL 110 file as a person would: change the columns of its rows."""
    lines = path.read_text(encoding="utf-8").splitlines()
    rows = [ln.split("\t") for ln in lines[1:]]
    edit(rows)
    path.write_text("\n".join([lines[0], *("\t".join(r) for r in rows)]) + "\n", encoding="utf-8")


def new_speed_item(items: list[dict], *, speed_type: float, speed: float, relative: float = 0.0) -> dict:
    """A DO_CHANGE_SPEED as QGroundControl adds it."""
    return {"autoContinue": True, "command": 178, "doJumpId": max(it["doJumpId"] for it in items) + 1, "frame": 2,
            "params": [speed_type, speed, -1.0, relative, 0.0, 0.0, 0.0], "type": "SimpleItem"}


def json_report(r: Result) -> dict:
    """stdout as strict JSON (no NaN or Infinity)."""
    def bad(c):
        raise AssertionError(f"{c} in the JSON report")
    return json.loads(r.stdout, parse_constant=bad)


def check(doc: dict, subject: str, name: str) -> dict:
    if "/" in subject or subject == "all":
        return next(c for c in doc["fleet"] if c["subject"] == subject and c["check"] == name)
    u = next(u for u in doc["uavs"] if u["name"] == subject)
    return next(c for c in u["checks"] if c["check"] == name)


# --------------------------------------------------------------- a tlog writer

def write_tlog(plan_dir: Path, path: Path, *, rate_hz: float = 2.0, lead_s: float = 20.0,
               drop_s: tuple[float, float] | None = None, mission_current: bool = True,
               item_reached: bool = True, accept_m: float = 0.0, set_current: bool = False,
               boot_offsets_s=(100.0, 250.0, 50.0)) -> Path:
    """A telemetry log of the re-flown missions as a ground station records it:
    each MAVLink 2 packet (GLOBAL_POSITION_INT at ``rate_hz``, HEARTBEAT and
    MISSION_CURRENT at 1 Hz, MISSION_ITEM_REACHED at each waypoint, a GCS
    heartbeat) after its 8-byte big-endian microsecond timestamp.  The UAVs
    approach their start points for ``lead_s`` before the coordinated start;
    ``drop_s`` leaves out the messages of that time window.  ``accept_m``:
    the autopilot accepts the start waypoint this far before it (ArduPlane's
    WP_RADIUS), so MISSION_CURRENT and MISSION_ITEM_REACHED say so early;
    ``item_reached=False`` leaves out MISSION_ITEM_REACHED; ``set_current``:
    the current item is set to ``start_seq`` at the start (as ``uavmission
    start`` does), the first MISSION_CURRENT after it says so."""
    plan = load_plan(plan_dir)
    tl, legs = refly_plan(plan, ReflyModel(dt_s=1.0 / rate_hz))
    out: list[tuple[float, bytes]] = []
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    for j, u in enumerate(plan.uavs):
        tr, lg = tl.of(j), legs[j]
        mav = mavlink.MAVLink(None, srcSystem=u.sysid, srcComponent=1)

        def pack(msg, mav=mav) -> bytes:
            b = msg.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            return b

        d = (lg.points_m[1] - lg.points_m[0]) / np.hypot(*(lg.points_m[1] - lg.points_m[0]))
        v0 = lg.speeds_m_s[0]
        tb = -np.arange(int(lead_s * rate_hz), 0, -1) / rate_hz
        t = np.concatenate([tb, tr["t_s"]])
        e = np.concatenate([lg.points_m[0, 0] + d[0] * v0 * tb, tr["east_m"]])
        n = np.concatenate([lg.points_m[0, 1] + d[1] * v0 * tb, tr["north_m"]])
        alt = np.concatenate([np.full(tb.size, lg.alt_m[0]), tr["alt_m"]])
        lat, lon = plan.frame.horizontal_to_geodetic(e, n)
        vx, vy = np.gradient(e, t), np.gradient(n, t)
        t_switch = -accept_m / v0
        wp_t = [t_switch] + [float(tr["t_s"][np.argmin(np.hypot(tr["east_m"] - p[0], tr["north_m"] - p[1]))])
                        for p in lg.points_m[1:]]
        last_hb = -np.inf
        for i in range(t.size):
            if t[i] - last_hb >= 1.0:
                last_hb = t[i]
                out.append((t[i], pack(mav.heartbeat_encode(1, 3, 0x81, 10, 4))))  # fixed wing, ArduPilot, AUTO
                if mission_current:
                    done = sum(1 for w in wp_t[1:] if w <= t[i])
                    seq = u.start_seq - 1 if t[i] < t_switch else u.start_seq + 1 + 2 * min(done, lg.n_leg - 1)
                    if set_current and 0.0 <= t[i] < 1.0:
                        seq = u.start_seq
                    out.append((t[i] + 0.001, pack(mav.mission_current_encode(int(seq)))))
            boot_ms = int(round((boot_offsets_s[j] + lead_s + t[i]) * 1000))
            out.append((t[i] + 0.002, pack(mav.global_position_int_encode(
                boot_ms, int(round(lat[i] * 1e7)), int(round(lon[i] * 1e7)), int(round(alt[i] * 1000)),
                int(round((alt[i] - u.home_alt_m) * 1000)), int(vx[i] * 100), int(vy[i] * 100), 0, 0))))
        for k, w in enumerate(wp_t if item_reached else []):
            out.append((w + 0.003, pack(mav.mission_item_reached_encode(int(lg.nav_seq[k])))))
    for s in range(-int(lead_s), int(tl.t_s.max()) + 2):
        out.append((s + 0.5, gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs)))
    out.sort(key=lambda x: x[0])
    with open(path, "wb") as f:
        for t_s, buf in out:
            if drop_s is not None and drop_s[0] <= t_s < drop_s[1]:
                continue
            f.write(struct.pack(">Q", int(round((T_EPOCH_S + t_s) * 1e6))) + buf)
    return path


@pytest.fixture
def case1_tlog(case1, tmp_path) -> Path:
    return write_tlog(case1, tmp_path / "flight.tlog")


# ------------------------------------------------------- the paper's missions

@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_unmodified_paper_missions_pass(paper_plans, case):
    r = invoke(paper_plans[case].dir, "--json", "--no-plot")
    doc = json_report(r)
    assert [c for c in doc["failed"]] == []
    assert r.exit_code == 0, r.output
    for u in doc["uavs"]:
        # The files reproduce the planned waypoint times (flown with ArduPlane's turns, which their
        # leg speeds allow for: within the allowance's 0.02 s and the files' float32 speeds) and the path.
        assert check(doc, u["name"], "timing")["value"] < 0.05
        assert check(doc, u["name"], "cross_track")["value"] < 0.1
        assert all(w["t_flown_s"] is not None for w in u["waypoints"])


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_plans_pass_against_their_own_timeline(paper_plans, case):
    """timeline.csv checked as a recorded timeline: the plan against itself."""
    plan_dir = paper_plans[case].dir
    report = validate_plan_dir(plan_dir, timeline=plan_dir / "timeline.csv")
    assert report.passed, [c.message for c in report.failures]
    doc = json.loads((plan_dir / "plan.json").read_text())
    sep = min(c.value for c in report.fleet if c.check == "separation")
    # The same sampling as the planner: its own minimum separation.
    assert sep == pytest.approx(doc["summary"]["min_separation_m"], abs=0.01)


def test_validation_png_is_written(case1):
    r = invoke(case1)
    assert r.exit_code == 0, r.output
    assert (case1 / "validation.png").read_bytes()[:8] == PNG_SIGNATURE
    assert list(case1.parent.glob(".*.tmp")) == []
    assert "all 22 checks pass" in r.stdout  # 3 UAVs x 6 checks, the arrival spread, 3 pairs


# ------------------------------------------------------- hand-edited missions

def test_leg_speed_20_percent_off_fails_timing_and_names_uav_and_leg(case1_straight):
    case1 = case1_straight
    commanded = []

    def faster(items):
        sp = speed_items(items)[2]  # leg 2's DO_CHANGE_SPEED
        sp["params"][1] *= 1.2
        commanded.append(sp["params"][1])

    edit_plan_file(case1 / "uav2.plan", faster)
    r = invoke(case1, "--json", "--no-plot")
    assert r.exit_code == 3, r.output
    doc = json_report(r)
    timing = check(doc, "uav2", "timing")
    assert not timing["passed"]
    assert timing["where"]["leg"] == 2
    assert "uav2" in timing["message"] and "leg 2" in timing["message"]
    # 20 % faster on leg 2: it takes 1/6 less than planned, and uav2 is that early from there on.
    plan = load_plan(case1)
    t = plan.uavs[1].t_s
    assert timing["value"] == pytest.approx((t[3] - t[2]) / 6.0, abs=0.05)
    for other in ("uav1", "uav3"):
        assert check(doc, other, "timing")["passed"]
    # Within ArduPlane's AIRSPEED_MAX (22 m/s, + the 0.5 m/s tolerance) only timing catches it.
    assert check(doc, "uav2", "speed")["passed"] == (commanded[0] <= 22.5)
    assert not check(doc, "all", "arrival_spread")["passed"]
    # The table names the UAV and the leg too.
    table = invoke(case1, "--no-plot").stdout
    line = next(ln for ln in table.splitlines() if ln.startswith("uav2") and "timing" in ln)
    assert "FAIL" in line and "leg 2" in line


def test_edited_plan_file_differs_from_its_waypoints_file(case1):
    edit_plan_file(case1 / "uav2.plan", lambda items: speed_items(items)[2]["params"].__setitem__(1, 15.0))
    with pytest.warns(MissionFilesDifferWarning, match="uav2.plan and uav2.waypoints"):
        validate_plan_dir(case1)
    # The other rendering, which was not edited, still keeps the plan.
    with pytest.warns(MissionFilesDifferWarning):
        assert validate_plan_dir(case1, mission_format="waypoints").passed


def test_waypoint_moved_onto_an_island_fails_terrain(case1):
    plan = load_plan(case1)
    lat, lon = plan.frame.horizontal_to_geodetic(*ISLAND)

    def onto_island(items):
        wp2 = nav_items(items)[2]  # start, waypoint 1, waypoint 2
        wp2["params"][4], wp2["params"][5] = float(lat), float(lon)

    edit_plan_file(case1 / "uav1.plan", onto_island)
    with pytest.warns(MissionFilesDifferWarning):
        report = validate_plan_dir(case1)
    ter = report.uav("uav1").check("terrain")
    assert not ter.passed
    assert ter.value == 0.0  # inside land at or above alt_m - vertical clearance
    terrain = report.terrain
    # In a cell whose highest terrain reaches the floor (the point itself may be on its shore).
    assert terrain.peak_at(ter.where.east_m, ter.where.north_m) >= 60.0 - 50.0
    assert ter.where.leg in (1, 2)  # on the way to or from the moved waypoint 2
    for other in ("uav2", "uav3"):
        assert report.uav(other).check("terrain").passed
    r = invoke(case1, "--no-plot")
    assert r.exit_code == 3
    assert any(ln.startswith("uav1") and "terrain" in ln and "FAIL" in ln for ln in r.stdout.splitlines())


def test_missions_moved_closer_than_d_safe_fail_separation(case1):
    plan = load_plan(case1)
    u1 = plan.uavs[0]
    # uav2 flies 600 m north of uav1's start and free waypoints, then to the target.
    shadow = u1.waypoints_m[:-1] + [0.0, 600.0]
    lat, lon = plan.frame.horizontal_to_geodetic(shadow[:, 0], shadow[:, 1])

    def move(items):
        for it, la, lo in zip(nav_items(items), lat, lon):
            it["params"][4], it["params"][5] = float(la), float(lo)

    edit_plan_file(case1 / "uav2.plan", move)
    r = invoke(case1, "--json", "--no-plot")
    assert r.exit_code == 3
    sep = check(json_report(r), "uav1/uav2", "separation")
    assert not sep["passed"]
    assert sep["value"] < 1250.0
    assert sep["threshold"] == 1250.0
    assert "uav1/uav2" in sep["message"]
    assert sep["where"]["t_s"] is not None
    # A lower limit passes it: the threshold is settable.
    r2 = invoke(case1, "--json", "--no-plot", "--min-separation", f"{sep['value'] - 1:.1f}")
    assert check(json_report(r2), "uav1/uav2", "separation")["passed"]


def test_mission_flown_at_1_m_fails_terrain_and_altitude(case1):
    """Every NAV altitude of uav1's .plan and .waypoints set to 1 m (AMSL, the
    default frame, or relative; home is at 0 m): the same mission in both
    files, flown into the sea's islands."""
    def plan_low(items):
        for it in items:
            if it["frame"] in (0, 3):
                it["params"][6] = 1.0

    def waypoints_low(rows):
        for r in rows:
            if r[2] in ("0", "3") and r[0] != "0":  # not row 0, the home
                r[10] = "1.000000"

    edit_plan_file(case1 / "uav1.plan", plan_low)
    edit_waypoints_file(case1 / "uav1.waypoints", waypoints_low)
    r = invoke(case1, "--json", "--no-plot")
    assert r.exit_code == 3, r.output
    assert "MissionFilesDifferWarning" not in r.stderr  # both files were edited alike
    doc = json_report(r)
    ter = check(doc, "uav1", "terrain")
    assert not ter["passed"] and ter["value"] == 0.0  # at 1 m every cell is at or above 1 m - clearance
    alt = check(doc, "uav1", "altitude")
    assert not alt["passed"]
    assert alt["value"] == pytest.approx(59.0)  # home at 0 m AMSL: 1 m against the planned 60 m
    assert alt["where"]["waypoint"] == 0
    assert "uav1.plan" in alt["message"] and "59.0 m below the planned 60 m" in alt["message"]
    for other in ("uav2", "uav3"):
        assert check(doc, other, "terrain")["passed"] and check(doc, other, "altitude")["passed"]
    assert sorted(doc["failed"]) == ["uav1: altitude", "uav1: terrain"]
    # The other rendering is checked the same way.
    assert not validate_plan_dir(case1, mission_format="waypoints").uav("uav1").check("terrain").passed


def test_altitude_check_tolerance_and_target_layering(case1):
    plan = load_plan(case1)
    assert [plan.target_alt_m(u) for u in plan.uavs] == [60.0, 80.0, 100.0]  # target_layer_m = 20 by rank

    def wp2_by(metres):
        def edit(items):
            nav_items(items)[2]["params"][6] += metres
        return edit

    edit_plan_file(case1 / "uav1.plan", wp2_by(8.0))  # an intermediate waypoint 8 m above the plan
    with pytest.warns(MissionFilesDifferWarning):
        report = validate_plan_dir(case1)
    alt = report.uav("uav1").check("altitude")
    assert not alt.passed and alt.value == pytest.approx(8.0)
    assert alt.where.waypoint == 2 and alt.where.leg == 1
    assert alt.limit == "60 m (+-5)"
    assert "8.0 m above the planned 60 m" in alt.message
    assert [c.check for c in report.failures] == ["altitude"]
    # The tolerance is settable.
    r = invoke(case1, "--max-alt-error", "10", "--no-plot")
    assert r.exit_code == 0, r.output
    assert any(ln.startswith("uav1") and "altitude" in ln and "PASS" in ln for ln in r.stdout.splitlines())
    edit_plan_file(case1 / "uav1.plan", wp2_by(-12.0))  # 4 m below
    with pytest.warns(MissionFilesDifferWarning):
        report = validate_plan_dir(case1, thresholds=Thresholds(max_alt_error_m=3))
    alt = report.uav("uav1").check("altitude")
    assert not alt.passed and alt.value == pytest.approx(4.0) and "4.0 m below the planned 60 m" in alt.message
    edit_plan_file(case1 / "uav1.plan", wp2_by(4.0))  # back to 60 m

    # Above the plan: allowed at the target up to its layered altitude, not beyond it.
    def target_up(metres):
        def edit(items):
            nav_items(items)[-1]["params"][6] += metres
        return edit

    edit_plan_file(case1 / "uav3.plan", target_up(4.0))  # 104 m: within 100 m + 5
    edit_plan_file(case1 / "uav2.plan", target_up(10.0))  # 90 m: 10 m above its 80 m
    with pytest.warns(MissionFilesDifferWarning):
        report = validate_plan_dir(case1, thresholds=Thresholds(max_alt_error_m=10))
    assert report.uav("uav3").check("altitude").passed
    assert report.uav("uav2").check("altitude").passed  # 10 m: at the limit
    with pytest.warns(MissionFilesDifferWarning):
        report = validate_plan_dir(case1)
    a2 = report.uav("uav2").check("altitude")
    assert not a2.passed and a2.value == pytest.approx(10.0)
    assert "above the planned 80 m (the target's layered altitude)" in a2.message
    assert a2.where.waypoint == plan.uavs[1].n_leg
    assert report.uav("uav3").check("altitude").passed


def test_recorded_timeline_flown_too_low_fails_altitude(case1, tmp_path):
    lines = (case1 / "timeline.csv").read_text().splitlines()
    col = lines[0].split(",").index("alt_m")
    out = [lines[0]]
    for ln in lines[1:]:
        cols = ln.split(",")
        if cols[1] == "uav2":
            cols[col] = "45.00"
        out.append(",".join(cols))
    rec = tmp_path / "low.csv"
    rec.write_text("\n".join(out) + "\n")
    report = validate_plan_dir(case1, timeline=rec)
    alt = report.uav("uav2").check("altitude")
    assert not alt.passed and alt.value == pytest.approx(15.0)
    assert "flown at t = 0.0 s" in alt.message
    assert report.uav("uav1").check("altitude").passed


def add_legs_after_target(items: list[dict], speeds=(14.0, 50.0)) -> None:
    """Two more legs after the target, each a DO_CHANGE_SPEED and a NAV_WAYPOINT 500 m further east."""
    target = nav_items(items)[-1]
    i = items.index(target) + 1
    for k, v in enumerate(speeds, start=1):
        sp = new_speed_item(items, speed_type=0.0, speed=v)
        items.insert(i, sp)
        wp = json.loads(json.dumps(target))
        wp["doJumpId"] = sp["doJumpId"] + 1
        wp["params"][5] += 0.0056 * k
        items.insert(i + 1, wp)
        i += 2


def test_mission_file_with_more_legs_than_the_plan_fails(case1):
    edit_plan_file(case1 / "uav1.plan", add_legs_after_target)
    r = invoke(case1, "--json", "--no-plot")
    assert r.exit_code == 3, r.output
    assert "Traceback" not in r.output
    doc = json_report(r)
    timing = check(doc, "uav1", "timing")
    assert not timing["passed"]
    assert "uav1.plan has 6 coordinated legs, 2 more than the plan's 4" in timing["message"]
    assert timing["where"]["leg"] == 4 and timing["where"]["t_s"] is None
    speed = check(doc, "uav1", "speed")
    assert not speed["passed"] and speed["value"] == pytest.approx(50.0)
    assert speed["where"]["leg"] == 5 and "leg 5 commands 50.00 m/s" in speed["message"]
    assert sorted(doc["failed"]) == ["uav1: speed", "uav1: timing"]
    table = invoke(case1, "--no-plot")
    assert table.exit_code == 3 and "uav1.plan has 6 coordinated legs" in table.stdout


def test_mission_file_with_fewer_legs_than_the_plan_fails(case1):
    def drop_leg_2(items):
        sp = speed_items(items)[2]
        i = items.index(sp)
        del items[i:i + 2]  # leg 2's DO_CHANGE_SPEED and the waypoint it flies to

    edit_plan_file(case1 / "uav2.plan", drop_leg_2)
    with pytest.warns(MissionFilesDifferWarning):
        report = validate_plan_dir(case1)
    timing = report.uav("uav2").check("timing")
    assert not timing.passed
    assert "uav2.plan has 3 coordinated legs, 1 fewer than the plan's 4" in timing.message


# --------------------------------------------------------------- re-fly model

def test_do_change_speed_types_and_no_change_values_as_the_autopilot_reads_them(case1):
    """Speed changes added in QGroundControl: a climb speed (type 2), a
    descent speed (type 3), "no change" (-1), ArduPlane's "default airspeed"
    (-2, warned about) and a relative change (param4 = 1, which ArduPilot and
    PX4 ignore, warned about) leave the legs' horizontal speeds."""
    plan = load_plan(case1)
    _, legs0 = refly_plan(plan)

    def add_speed_items(items):
        sp = speed_items(items)
        sp[3]["params"][3] = 1.0  # leg 3: "relative"
        for leg, (st, v) in ((3, (0.0, -2.0)), (2, (0.0, -1.0)), (1, (3.0, 2.5)), (0, (2.0, 3.0))):
            i = items.index(sp[leg]) + 1
            items.insert(i, new_speed_item(items, speed_type=st, speed=v))

    edit_plan_file(case1 / "uav2.plan", add_speed_items)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, legs = refly_plan(load_plan(case1))
    texts = [str(w.message) for w in caught if not issubclass(w.category, MissionFilesDifferWarning)]
    assert len(texts) == 2
    assert "param4 = 1 (relative speed change) is ignored by ArduPilot and PX4" in texts[0]
    assert "param2 = -2 returns ArduPlane to its default airspeed" in texts[1]
    np.testing.assert_array_equal(legs[1].speeds_m_s, legs0[1].speeds_m_s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the two above
        report = validate_plan_dir(case1)
    assert report.passed, [c.message for c in report.failures]
    assert report.uav("uav2").check("timing").value < 0.01


def test_reflown_speed_at_a_waypoint_is_the_arriving_legs(case1_straight, case1):
    plan = load_plan(case1_straight)
    tl, legs = refly_plan(plan)
    for j, lg in enumerate(legs):
        tr = tl.of(j)
        L = np.hypot(*np.diff(lg.points_m, axis=0).T)
        t_wp = np.concatenate([[0.0], np.cumsum(L / lg.speeds_m_s)])
        for k in range(1, lg.n_leg + 1):
            i = int(np.argmin(np.abs(tr["t_s"] - t_wp[k])))
            assert tr["t_s"][i] == pytest.approx(t_wp[k], abs=1e-6)  # a row on the waypoint
            assert tr["speed_m_s"][i] == pytest.approx(lg.speeds_m_s[k - 1], rel=1e-12)  # the leg arriving there
        assert tr["speed_m_s"][0] == pytest.approx(lg.speeds_m_s[0], rel=1e-12)
    # With the turns' allowance the rows show the commanded speeds too (the turns take the time).
    tl, legs = refly_plan(load_plan(case1))
    for j, lg in enumerate(legs):
        tr = tl.of(j)
        on = tr["leg"] < lg.n_leg
        np.testing.assert_allclose(tr["speed_m_s"][on], lg.speeds_m_s[tr["leg"][on].astype(int)], rtol=1e-9)


def test_turn_radius_and_acceleration_limit_shape_the_reflight(case1):
    plan = load_plan(case1)
    sharp, _ = refly_plan(plan)
    model = ReflyModel(accel_limit_m_s2=0.5, turn_radius_m=60.0, dt_s=0.5)
    turning, legs = refly_plan(plan, model)
    for j in range(3):
        tr = turning.of(j)
        dv = np.abs(np.diff(tr["speed_m_s"])) / np.diff(tr["t_s"])
        assert dv.max() <= 0.5 + 1e-6  # the speed never changes faster than the limit
        assert tr["speed_m_s"].min() >= legs[j].speeds_m_s.min() - 1e-6
    report = validate_plan_dir(case1, model=model)
    xt = [report.uav(n).check("cross_track").value for n in plan.names]
    assert all(0.5 < v < 50.0 for v in xt)  # corners are cut (gentle turns: a few metres), by less than the limit
    assert all(np.isfinite(report.uav(n).t_flown_s).all() for n in plan.names)
    sharp_report = validate_plan_dir(case1)
    assert all(sharp_report.uav(n).check("cross_track").value < 0.1 for n in plan.names)
    # A large radius shows as cross-track error beyond a tight limit.
    tight = validate_plan_dir(case1, model=ReflyModel(turn_radius_m=300.0), thresholds=Thresholds(max_cross_track_m=10))
    assert not tight.uav("uav1").check("cross_track").passed


def test_reflown_timeline_written_and_read_back(case1, tmp_path):
    out = tmp_path / "reflown.csv"
    r = invoke(case1, "--write-timeline", out, "--no-plot")
    assert r.exit_code == 0, r.output
    assert out.read_text().splitlines()[0] == ",".join(TIMELINE_COLUMNS)
    a = validate_plan_dir(case1)
    b = validate_plan_dir(case1, timeline=out)
    assert b.passed
    for n in a.plan.names:
        np.testing.assert_allclose(b.uav(n).t_flown_s, a.uav(n).t_flown_s, atol=0.01)


def test_recorded_csv_late_uav_fails_timing_and_arrival(case1, tmp_path):
    """A recorded timeline in which uav3 flies 10 s behind."""
    lines = (case1 / "timeline.csv").read_text().splitlines()
    out = [lines[0]]
    for ln in lines[1:]:
        cols = ln.split(",")
        if cols[1] == "uav3":
            cols[0] = f"{float(cols[0]) + 10.0:.3f}"
        out.append(",".join(cols))
    rec = tmp_path / "late.csv"
    rec.write_text("\n".join(out) + "\n")
    report = validate_plan_dir(case1, timeline=rec)
    t = report.uav("uav3").check("timing")
    # Waypoint passes are found on the 1 s samples of timeline.csv: to a fraction of a second.
    assert not t.passed and t.value == pytest.approx(10.0, abs=0.25)
    assert report.uav("uav1").check("timing").passed
    spread = next(c for c in report.fleet if c.check == "arrival_spread")
    assert not spread.passed and spread.value == pytest.approx(10.0, abs=0.05)


# ------------------------------------------------------------------- tlogs

def test_tlog_of_reflown_missions_validates(case1, case1_tlog):
    r = invoke(case1, "--log", case1_tlog, "--json", "--no-plot")
    assert r.exit_code == 0, r.output
    doc = json_report(r)
    assert doc["passed"] and doc["source"]["kind"] == "tlog"
    assert [e["rule"] for e in doc["alignment"]["events"]] == ["MISSION_ITEM_REACHED, start pass"] * 3
    assert doc["alignment"]["t0_s"] == pytest.approx(T_EPOCH_S, abs=0.01)
    for u in doc["uavs"]:
        assert check(doc, u["name"], "timing")["value"] < 0.1
        assert check(doc, u["name"], "cross_track")["value"] < 1.0
    # pymavlink's own reader sees the same positions.
    conn = mavutil.mavlink_connection(str(case1_tlog))
    n = 0
    while conn.recv_match(type="GLOBAL_POSITION_INT") is not None:
        n += 1
    conn.close()
    assert n == sum(s.t_log_s.size for s in read_flight_log(case1_tlog).systems.values())


def test_tlog_without_mission_current_aligns_at_the_start_point(case1, tmp_path):
    path = write_tlog(case1, tmp_path / "no-mc.tlog", mission_current=False, item_reached=False)
    report = validate_plan_dir(case1, log_file=path)
    assert [r for _, r, _ in report.alignment.events] == ["start point"] * 3
    assert report.passed, [c.message for c in report.failures]


@pytest.mark.parametrize("item_reached", [True, False])
def test_tlog_start_accepted_at_wp_radius_aligns_at_the_start_pass(case1, tmp_path, item_reached):
    """ArduPlane accepts the start waypoint 90 m (WP_RADIUS) before it, ~6 s
    at 14 m/s, and reports MISSION_CURRENT = start_seq + 1 at ~1 Hz: the
    start is still the pass of the start point."""
    path = write_tlog(case1, tmp_path / "wp-radius.tlog", accept_m=90.0, item_reached=item_reached)
    report = validate_plan_dir(case1, log_file=path)
    rule = "MISSION_ITEM_REACHED" if item_reached else "MISSION_CURRENT"
    assert [r for _, r, _ in report.alignment.events] == [f"{rule}, start pass"] * 3
    assert report.alignment.t0_s == pytest.approx(T_EPOCH_S, abs=0.01)
    assert report.passed, [c.message for c in report.failures]
    for n in report.plan.names:
        assert report.uav(n).check("timing").value < 0.1


def test_tlog_start_set_by_mission_current_is_not_moved(case1, tmp_path):
    """MISSION_CURRENT = start_seq: the current item was set to the first
    leg's DO_CHANGE_SPEED (``uavmission start``); that moment is the start."""
    path = write_tlog(case1, tmp_path / "set-current.tlog", item_reached=False, set_current=True)
    report = validate_plan_dir(case1, log_file=path)
    assert [r for _, r, _ in report.alignment.events] == ["MISSION_CURRENT"] * 3
    assert report.alignment.t0_s == pytest.approx(T_EPOCH_S + 0.001, abs=1e-4)  # the message, not a pass
    assert report.passed, [c.message for c in report.failures]


def test_tlog_boot_clock_aligns_each_vehicle(case1, case1_tlog):
    report = validate_plan_dir(case1, log_file=case1_tlog, clock="boot")
    assert report.alignment.clock == "boot" and report.alignment.t0_s is None
    assert report.passed, [c.message for c in report.failures]


def test_tlog_with_a_30_s_gap_warns_and_gives_a_partial_result(case1, tmp_path):
    path = write_tlog(case1, tmp_path / "gap.tlog", drop_s=(100.0, 130.0))
    with pytest.warns(TrackGapWarning, match=r"no position for 30\.\d s"):
        report = validate_plan_dir(case1, log_file=path)
    assert not report.passed
    for n in report.plan.names:
        cov = report.uav(n).check("coverage")
        assert not cov.passed and 30.0 <= cov.value < 31.0
        assert 99.0 <= cov.where.t_s <= 100.0
        # The rest is still measured: the track after the gap reaches the target.
        assert report.uav(n).check("cross_track").passed
        assert np.isfinite(report.uav(n).t_flown_s[-1])
    r = invoke(case1, "--log", path, "--no-plot")
    assert r.exit_code == 3
    assert "TrackGapWarning" in r.stderr


def test_tlog_cut_in_half_warns_where_it_stopped(case1, case1_tlog, tmp_path):
    data = case1_tlog.read_bytes()
    half = tmp_path / "half.tlog"
    half.write_bytes(data[: len(data) // 2])
    with pytest.warns(LogDamagedWarning, match=rf"cut off at byte {len(data) // 2}"):
        report = validate_plan_dir(case1, log_file=half)
    assert report.source["stopped"] is not None
    for n in report.plan.names:
        u = report.uav(n)
        cov = u.check("coverage")
        assert not cov.passed and "ends at t =" in cov.message
        assert np.isfinite(u.t_flown_s[:2]).all()  # start and waypoint 1 were flown before the cut
        assert np.isnan(u.t_flown_s[-1])  # the target was not
        assert not u.check("timing").passed
    assert not next(c for c in report.fleet if c.check == "arrival_spread").passed
    assert invoke(case1, "--log", half, "--no-plot").exit_code == 3


@pytest.mark.filterwarnings("ignore::uavmission.validate.TrackGapWarning")
def test_tlog_with_damaged_bytes_is_read_past_the_damage(case1, case1_tlog, tmp_path):
    data = bytearray(case1_tlog.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 12_000] = b"\x55" * 12_000  # about 30 s of three UAVs' telemetry
    bad = tmp_path / "damaged.tlog"
    bad.write_bytes(bytes(data))
    with pytest.warns(LogDamagedWarning, match=r"bytes \d+\.\.\d+ \(\d+ bytes\) are not MAVLink packets"):
        report = validate_plan_dir(case1, log_file=bad)
    # A packet the reader does not decode is skipped by its length, its CRC unchecked: one whose
    # tail was overwritten takes up to a packet's length (<= 280 bytes) of the damage with it.
    assert 12_000 - 280 <= report.source["damaged_bytes"] < 12_200
    for n in report.plan.names:
        u = report.uav(n)
        assert not u.check("coverage").passed
        assert np.isfinite(u.t_flown_s[-1])  # read on after the damage, to the target


def test_log_without_position_messages_is_bad_input(case1, tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "heartbeats.tlog"
    with open(path, "wb") as f:
        for i in range(20):
            f.write(struct.pack(">Q", int((T_EPOCH_S + i) * 1e6)) + mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav))
    with pytest.raises(FlightLogError, match="no position messages"):
        read_flight_log(path)
    assert_input_error(invoke(case1, "--log", path), str(path), "no position messages", "GLOBAL_POSITION_INT")


def test_cut_off_log_without_positions_keeps_the_cut_off_warning(case1, tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    data = b"".join(struct.pack(">Q", int((T_EPOCH_S + i) * 1e6)) + mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)
                    for i in range(20))
    path = tmp_path / "cut-heartbeats.tlog"
    cut = len(data) - 7
    path.write_bytes(data[:cut])
    with pytest.warns(LogDamagedWarning, match=rf"cut off at byte {cut}"):
        with pytest.raises(FlightLogError, match="no position messages"):
            validate_plan_dir(case1, log_file=path)
    err = assert_input_error(invoke(case1, "--log", path), "no position messages")
    assert f"LogDamagedWarning: {path}: the log is cut off at byte {cut}" in err


# ------------------------------------------------------------ the real logs

@pytest.mark.parametrize("name", REAL_LOGS)
def test_real_logs_are_read_without_crashing(case1, shared_data, name):
    path = shared_data("logs", name)
    r = invoke(case1, "--log", path, "--no-plot")
    # They are not of our missions: uav1 has their system id but flies on another continent.
    err = assert_input_error(r, str(path), "no UAV of this plan in the log", "system id 1", "km")
    assert "uav2 (sysid 2) not in the log" in err


def test_real_tlog_positions_agree_with_pymavlink(shared_data):
    path = shared_data("logs", "flight_logs.tlog")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogDamagedWarning)  # it holds non-MAVLink bytes too
        flog = read_flight_log(path)
    conn = mavutil.mavlink_connection(str(path))
    lat = []
    while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        if m.get_srcSystem() == 1 and (m.lat or m.lon):
            lat.append(m.lat * 1e-7)
    conn.close()
    np.testing.assert_allclose(np.sort(flog.systems[1].lat_deg), np.sort(lat))
    assert set(flog.systems[1].current_seq) >= set(range(0, 9))


def test_real_dataflash_log_is_read(shared_data):
    path = shared_data("logs", "test.BIN")
    flog = read_flight_log(path)
    assert flog.kind == "dataflash" and list(flog.systems) == [1]  # SYSID_THISMAV = 1
    s = flog.systems[1]
    assert s.t_log_s.size == 23  # its POS records
    assert np.all(np.abs(s.lat_deg + 35.3626) < 0.001) and np.all(np.diff(s.t_boot_s) > 0)


@pytest.mark.filterwarnings("ignore::uavmission.validate.LogDamagedWarning")  # it holds non-MAVLink bytes
@pytest.mark.filterwarnings("ignore::uavmission.validate.LogClockWarning")  # asserted below
def test_real_tlog_partial_match(tmp_path, shared_data):
    """A plan placed where the rover of flight_logs.tlog drove: its system 1
    is uav1 of the plan, uav2 and uav3 are not in the log."""
    path = shared_data("logs", "flight_logs.tlog")
    from uavmission.frame import EnuFrame, GeoPoint

    rover = EnuFrame(GeoPoint(40.0717074, -105.2298786))  # where MISSION_CURRENT reaches item 2
    lat, lon = rover.horizontal_to_geodetic(4583.0, -2917.0)  # so that uav1's start (-4583, 2917) is there
    text = (MISSIONS / "paper-case1.toml").read_text()
    old = "origin = { lat_deg = 37.20, lon_deg = 25.60, alt_m = 0.0 }"
    assert old in text
    scenario = tmp_path / "rover.toml"
    scenario.write_text(text.replace(old, f"origin = {{ lat_deg = {float(lat):.9f}, lon_deg = {float(lon):.9f}, "
                                          f"alt_m = 0.0 }}"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        write_plan_dir(run_plan(resolve(load_scenario(scenario)), generations=20), tmp_path / "rover", images=False)
    with pytest.warns(LogMatchWarning, match=r"uav[23] \(system id [23]\) is not in the log") as caught:
        report = validate_plan_dir(tmp_path / "rover", log_file=path)
    assert sum(issubclass(w.category, LogMatchWarning) for w in caught) == 2
    assert [(n, r) for n, r, _ in report.alignment.events] == [("uav1", "MISSION_CURRENT")]
    assert report.uav("uav1").check("timing").where is not None
    assert not report.uav("uav1").check("coverage").passed  # a rover does not fly the plan
    assert report.uav("uav2").check("coverage").value is None
    assert not report.passed
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        validate_plan_dir(tmp_path / "rover", log_file=path)
    assert any(issubclass(w.category, LogClockWarning) for w in caught)  # SITL ran faster than real time
    r = invoke(tmp_path / "rover", "--log", path, "--json")
    assert r.exit_code == 3
    doc = json_report(r)
    assert check(doc, "uav2", "coverage")["message"] == "uav2: no positions in the log flight_logs.tlog"
    assert (tmp_path / "rover" / "validation.png").read_bytes()[:8] == PNG_SIGNATURE


# --------------------------------------------------------------- bad input

def test_missing_plan_dir(tmp_path):
    assert_input_error(invoke(tmp_path / "nope"), str(tmp_path / "nope"), "no such plan directory")


def test_missing_mission_file(case1):
    (case1 / "uav2.plan").unlink()
    assert_input_error(invoke(case1), str(case1 / "uav2.plan"), "no such mission file")


def test_damaged_mission_file(case1):
    (case1 / "uav3.plan").write_text("{ not json")
    assert_input_error(invoke(case1), str(case1 / "uav3.plan"), "not valid JSON")


def test_missing_log_and_timeline_files(case1, tmp_path):
    assert_input_error(invoke(case1, "--log", tmp_path / "none.tlog"), "no such log file")
    assert_input_error(invoke(case1, "--timeline", tmp_path / "none.csv"), "no such timeline file")


def test_csv_with_wrong_columns(case1, tmp_path):
    bad = tmp_path / "wrong.csv"
    bad.write_text("time,uav,x,y\n0,uav1,1,2\n")
    with pytest.raises(TimelineFileError):
        validate_plan_dir(case1, timeline=bad)
    err = assert_input_error(invoke(case1, "--timeline", bad), str(bad), "t_s", "east_m", "missing")
    assert ",".join(TIMELINE_COLUMNS) in err  # what is allowed


def test_csv_with_a_bad_value_names_the_line(case1, tmp_path):
    lines = (case1 / "timeline.csv").read_text().splitlines()
    cols = lines[5].split(",")
    cols[2] = "abc"
    lines[5] = ",".join(cols)
    bad = tmp_path / "value.csv"
    bad.write_text("\n".join(lines) + "\n")
    assert_input_error(invoke(case1, "--timeline", bad), str(bad), "line 6", "east_m", "'abc'")


def test_csv_with_a_byte_order_mark_is_read(case1, tmp_path):
    """Excel's "CSV UTF-8" starts with a byte-order mark."""
    bom = tmp_path / "excel.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + (case1 / "timeline.csv").read_bytes())
    assert validate_plan_dir(case1, timeline=bom).passed


@pytest.mark.parametrize("where, value, fragments", [
    (("missions", "uavs", 0, "home", "alt_m"), "abc", ("missions.uavs[0].home.alt_m = 'abc'",)),
    (("uavs", 1, "home_alt_m"), "abc", None),  # only read when the manifest has no home altitude
    (("dt_s",), "abc", ("dt_s = 'abc'",)),
    (("dt_s",), 0, ("dt_s = 0", ">= 0.001")),
    (("scenario", "resolved", "flight", "margin_m"), "abc", ("scenario.resolved.flight.margin_m = 'abc'",)),
    (("scenario", "resolved", "flight", "vertical_clearance_m"), [1], ("vertical_clearance_m = [1]",)),
    (("missions", "target_layer_m"), "20", ("missions.target_layer_m = '20'",)),
])
def test_damaged_plan_json_value_names_the_key(case1, where, value, fragments):
    doc = json.loads((case1 / "plan.json").read_text())
    d = doc
    for k in where[:-1]:
        d = d[k]
    d[where[-1]] = value
    if where == ("uavs", 1, "home_alt_m"):
        doc["missions"]["uavs"][1]["home"].pop("alt_m")
        fragments = ("uavs[1].home_alt_m = 'abc'",)
    (case1 / "plan.json").write_text(json.dumps(doc))
    assert_input_error(invoke(case1, "--no-plot"), str(case1 / "plan.json"), *fragments, "expected")


def test_timeline_and_log_together(case1, case1_tlog):
    assert_input_error(invoke(case1, "--timeline", case1 / "timeline.csv", "--log", case1_tlog), "not both")


def test_plan_dir_without_missions_manifest(case1):
    doc = json.loads((case1 / "plan.json").read_text())
    doc.pop("missions")
    (case1 / "plan.json").write_text(json.dumps(doc))
    assert_input_error(invoke(case1), "no 'missions' manifest", "uavmission export")


@pytest.mark.filterwarnings("ignore::uavmission.errors.InfeasiblePlanWarning")
def test_altitude_check_follows_the_exporters_layers_with_per_uav_altitudes(tmp_path):
    """UAVs flying at 100, 80 and 60 m reach the target on layers from the
    highest altitude up (export); the altitude check expects exactly that."""
    from uavmission.scenario import parse_scenario

    text = (MISSIONS / "paper-case1.toml").read_text()
    text = text.replace('name = "uav1"', 'name = "uav1"\nalt_m = 100.0', 1).replace(
        'name = "uav2"', 'name = "uav2"\nalt_m = 80.0', 1)
    sc = resolve(parse_scenario(text, "alts.toml"))
    write_plan_dir(run_plan(sc, generations=5), tmp_path / "p", images=False)
    report = validate_plan_dir(tmp_path / "p")
    alt = {u.name: next(c for c in u.checks if c.check == "altitude") for u in report.uavs}
    assert all(c.passed for c in alt.values()), [c.message for c in alt.values()]


def test_the_table_stays_aligned_with_long_names_and_gives_lat_lon(case1):
    from dataclasses import replace

    from uavmission.validate.report import format_table

    report = validate_plan_dir(case1)
    long = "north/northwest-approach-uav"
    uavs = tuple(replace(u, checks=tuple(replace(c, subject=c.subject.replace("uav1", long)) for c in u.checks))
                 for u in report.uavs)
    table = format_table(replace(report, uavs=uavs)).splitlines()
    head = next(i for i, ln in enumerate(table) if ln.startswith("subject"))
    rows = table[head:table.index("", head)]
    assert any(ln.startswith(long) for ln in rows)
    # Every row's result column starts where the header's does: nothing runs into the next column.
    col = rows[0].index("result")
    assert all(ln[col:col + 4] in ("resu", "PASS", "FAIL") for ln in rows), "\n".join(rows)
    assert all(ln[col - 2:col] == "  " for ln in rows)
    # A place is also given in lat/lon where the check has one.
    assert any(ln.rstrip().endswith(")") and "(37." in ln for ln in rows), "\n".join(rows)
