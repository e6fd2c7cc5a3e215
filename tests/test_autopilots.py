"""Upload, verify, preflight and start against firmware-faithful vehicles (``uavmission.vehicles``).

The vehicles store and return items as ArduPlane, ArduCopter and PX4 do
(their modules cite the upstream file and function of each behaviour), so a
verification that compared every field exactly would fail on them; these
tests check that verification passes under each firmware's rules and still
catches a real change, and that ``start`` and ``preflight`` follow each
firmware's rules.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from click.testing import Result

from cli_helpers import as_json, assert_exit, invoke
from mavlink_peers import free_udp_port, wait_until
from uavmission.link.fleet import load_plan_missions, verify_mission
from uavmission.link.mission_protocol import ProtocolTiming
from uavmission.link.transport import LinkGroup
from uavmission.link.verify import firmware_of, stored_difference
from uavmission.missions.export import export_plan_dir
from uavmission.missions.items import MissionItem, first_difference
from uavmission.vehicles import make_vehicle

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
LOCAL = "127.0.0.1"
KINDS = ("ardupilot-plane", "ardupilot-copter", "px4")
# The vehicle profile each kind's missions are exported for.
PROFILE = {"ardupilot-plane": "arduplane", "ardupilot-copter": "arducopter", "px4": "px4-fixedwing"}


def for_kind(plan_dir: Path, kind: str, out: Path, **options) -> Path:
    """``plan_dir``'s missions exported for ``kind``'s profile into ``out``."""
    if out.exists():
        shutil.rmtree(out)
    shutil.copytree(plan_dir, out)
    export_plan_dir(out, vehicle=PROFILE[kind], **options)
    return out


@contextmanager
def fleet(kind: str, n: int = 3, **options):
    """``n`` vehicles of ``kind`` (system ids 1..n) and the --connect options reaching them."""
    ports = [free_udp_port() for _ in range(n)]
    with ExitStack() as stack:
        vs = [stack.enter_context(make_vehicle(kind, k + 1, p, **options)) for k, p in enumerate(ports)]
        yield vs, [a for p in ports for a in ("--connect", f"udpout:{LOCAL}:{p}")]


@pytest.fixture(scope="module")
def kind_dirs(quick_dir, tmp_path_factory) -> dict[str, Path]:
    """The quick plan exported, with a takeoff, for each kind."""
    base = tmp_path_factory.mktemp("kinds")
    return {k: for_kind(quick_dir, k, base / k, takeoff=True) for k in KINDS}


def held(v) -> list[MissionItem]:
    """What a vehicle returns on download, item by item (its own conversion back)."""
    return [MissionItem(seq=i, command=f["command"], frame=f["frame"], param1=f["param1"], param2=f["param2"],
                        param3=f["param3"], param4=f["param4"], lat_deg=f["x"] / 1e7, lon_deg=f["y"] / 1e7,
                        alt_m=f["z"], autocontinue=f.get("autocontinue", 1))
            for i, f in enumerate(v.item_fields(i, 0) for i in range(v.item_count(0)))]


# ------------------------------------------------------------------ 1. verification under each firmware's rules

@pytest.mark.parametrize("kind", KINDS)
def test_paper_cases_upload_and_verify_on_each_firmware(paper_plans, tmp_path, kind):
    """All four paper cases land and verify on three vehicles of each kind,
    although every kind returns the missions converted (an exact comparison
    would refuse them), with the firmware's request messages."""
    with fleet(kind) as (vs, connect):
        for case in (1, 2, 3, 4):
            d = for_kind(paper_plans[case].dir, kind, tmp_path / f"case{case}", takeoff=True)
            r = invoke("upload", d, *connect, "--json")
            assert_exit(r, 0)
            rows = as_json(r)["vehicles"]
            assert all(row["verified"] for row in rows), rows
            for v, m in zip(vs, load_plan_missions(d)):
                assert v.uploads == case
                got = held(v)
                assert first_difference(m.items, got, skip_seq0=True) is not None  # converted, not as sent
                assert stored_difference(m.items, got, kind) is None
        for v in vs:
            if kind == "px4":  # float mode until the first MISSION_ITEM_INT, then int mode
                assert v.requests_sent[0] == "MISSION_REQUEST"
                assert set(v.requests_sent[1:]) == {"MISSION_REQUEST_INT"}
            else:  # ArduPilot: the legacy request for every item
                assert set(v.requests_sent) == {"MISSION_REQUEST"}


@pytest.mark.parametrize("kind", KINDS)
def test_quick_plan_verifies_and_exact_comparison_would_not(kind_dirs, kind):
    with fleet(kind) as (vs, connect):
        r = invoke("upload", kind_dirs[kind], *connect, "--json")
        assert_exit(r, 0)
        for v, m in zip(vs, load_plan_missions(kind_dirs[kind])):
            assert first_difference(m.items, held(v), skip_seq0=True) is not None
            assert stored_difference(m.items, held(v), kind) is None


def _altered(items, seq: int, **change) -> tuple:
    items = list(items)
    items[seq] = dataclasses.replace(items[seq], **change)
    return tuple(items)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("what", ["speed", "position", "command"])
def test_a_real_change_is_caught_and_named(kind_dirs, kind, what):
    """The vehicle holds the uploaded mission; the plan then differs in one
    speed, one position or one command: verification names the item, the
    field, the value sent and the value held."""
    d = kind_dirs[kind]
    with fleet(kind, 1) as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "--only", "uav1", "-q"), 0)
        m = load_plan_missions(d, only=["uav1"])[0]
        speed = next(i for i, it in enumerate(m.items) if it.command == 178)
        wp = next(i for i, it in enumerate(m.items) if it.command == 16 and i > m.start_seq)
        if what == "speed":
            planned = _altered(m.items, speed, param2=m.items[speed].param2 + 1.0)
            want = [f"item {speed} (DO_CHANGE_SPEED): param2 sent {m.items[speed].param2 + 1.0:.9g}",
                    f"got {m.items[speed].param2:.9g}"]
        elif what == "position":
            planned = _altered(m.items, wp, lat_deg=m.items[wp].lat_deg + 1e-5)
            want = [f"item {wp} (NAV_WAYPOINT): latitude (1e-7 deg) sent {m.items[wp].x + 100}", f"got {m.items[wp].x}"]
        else:
            planned = _altered(m.items, wp, command=17)
            want = [f"item {wp} (NAV_LOITER_UNLIM): command sent 17 (NAV_LOITER_UNLIM), got 16 (NAV_WAYPOINT)"]
        with LinkGroup.open([connect[1]]) as group:
            v = group.vehicle(1, 5.0)
            try:
                _, diff = verify_mission(v, dataclasses.replace(m, items=planned), timing=ProtocolTiming())
            finally:
                v.close()
    assert diff is not None
    for w in want:
        assert w in diff, diff


def test_storage_rules_at_the_firmware_resolution():
    wp = MissionItem(seq=1, command=16, frame=3, param2=90.7, param3=0.0, lat_deg=37.2, lon_deg=25.6, alt_m=60.004)
    ap = dataclasses.replace(wp, param2=90.0, alt_m=60.0, autocontinue=1)
    assert stored_difference([wp, wp], [wp, ap], "ardupilot-plane") is None  # truncated metres and centimetres
    assert "param2 sent 90.6999969, stored as 90, got 89" in stored_difference(
        [wp, wp], [wp, dataclasses.replace(ap, param2=89.0)], "ardupilot-plane")
    assert "altitude sent 60.0040016 m, got 59.9799995 m" in stored_difference(
        [wp, wp], [wp, dataclasses.replace(ap, alt_m=59.98)], "ardupilot-plane")
    # ArduCopter keeps only param1 of a waypoint; the datum must stay the same.
    assert stored_difference([wp, wp], [wp, dataclasses.replace(ap, param2=0.0)], "ardupilot-copter") is None
    assert "altitude frame sent 3 (above home), got 0 (AMSL)" in stored_difference(
        [wp, wp], [wp, dataclasses.replace(ap, frame=0)], "ardupilot-copter")
    # PX4: frame 6 for 3, param3 dropped, a yaw of -90 kept as 270.
    px = dataclasses.replace(wp, param3=5.0, param4=-90.0)
    assert stored_difference([px], [dataclasses.replace(px, frame=6, param3=0.0, param4=270.0)], "px4") is None
    assert "autocontinue sent 1, got 0" in stored_difference([px], [dataclasses.replace(px, autocontinue=0)], "px4")
    assert firmware_of(3, 1) == "ardupilot-plane" and firmware_of(3, 2) == "ardupilot-copter"
    assert firmware_of(12, 1) == "px4" and firmware_of(0, 2) == "exact"


# ------------------------------------------------------------------ 3. the start, as each firmware expects

AUTO = {"ardupilot-plane": "AUTO", "ardupilot-copter": "AUTO", "px4": "AUTO.MISSION"}
HOLD = {"ardupilot-plane": "LOITER", "ardupilot-copter": "GUIDED", "px4": "AUTO.LOITER"}


def _leaves(v, seq: int) -> list[float]:
    """When the vehicle began flying item ``seq`` in AUTO."""
    return [t for t, d in v.events_of("leave") if d["seq"] == seq]


def _start(d: Path, connect, *extra) -> Result:
    return invoke("start", d, *connect, "--confirm-timeout", 3, "--json", *extra)


@pytest.mark.parametrize("kind", KINDS)
def test_start_on_the_ground_takes_off_holds_then_releases_all(kind_dirs, kind):
    """Three vehicles on the ground, disarmed, with a takeoff in their
    missions: each takes off and holds outside AUTO; only once all hold is
    any released; all end in AUTO on their first coordinated item."""
    d = kind_dirs[kind]
    with fleet(kind) as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 0)
        out = as_json(r)
        missions = load_plan_missions(d)
        for row, v, m in zip(out["vehicles"], vs, missions):
            assert row["case"] == "ground" and row["release"] == "MAV_CMD_MISSION_START", row
            assert row["result"] == "ACCEPTED" and row["mode_after"] == AUTO[kind], row
            assert v.is_auto() and v.armed and not v.landed and v.current_seq == m.start_seq
            assert len(_leaves(v, m.start_seq)) == 1
            assert not [d for _, d in v.events_of("statustext") if "Missing Takeoff" in d["text"]]
        airborne = max(t for v in vs for t, _ in v.events_of("airborne"))
        assert min(_leaves(v, m.start_seq)[0] for v, m in zip(vs, missions)) > airborne  # all held, then released
        assert out["ack_skew_ms"] is not None and out["ack_skew_ms"] >= 0


@pytest.mark.parametrize("kind", KINDS)
def test_start_of_vehicles_already_in_auto_sets_the_item_only_at_the_instant(kind_dirs, kind):
    """Vehicles flying in AUTO (loitering on an item) would leave as soon as
    their current item is set: it is set once, at the common instant, with
    the acknowledged MAV_CMD_DO_SET_MISSION_CURRENT, and nothing else is sent
    to change their mode."""
    d = kind_dirs[kind]
    with fleet(kind, armed=True, landed=False, mode=AUTO[kind]) as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 0)
        out = as_json(r)
        for row, v, m in zip(out["vehicles"], vs, load_plan_missions(d)):
            assert row["case"] == "auto" and row["release"] == "MAV_CMD_DO_SET_MISSION_CURRENT", row
            assert row["sent_ms"] >= 0 and row["mode_after"] == AUTO[kind]
            commands = [c["command"] for _, c in v.events_of("command")]
            assert commands == [224], commands  # one DO_SET_MISSION_CURRENT, no MISSION_START, no mode change
            assert [d["seq"] for _, d in v.events_of("leave")] == [m.start_seq]


@pytest.mark.parametrize("kind", KINDS)
def test_start_with_one_vehicle_in_auto_and_two_holding(kind_dirs, kind):
    d = kind_dirs[kind]
    ports = [free_udp_port() for _ in range(3)]
    connect = [a for p in ports for a in ("--connect", f"udpout:{LOCAL}:{p}")]
    states = [dict(mode=AUTO[kind]), dict(mode=HOLD[kind]), dict(mode=HOLD[kind])]
    with ExitStack() as stack:
        vs = [stack.enter_context(make_vehicle(kind, k + 1, p, armed=True, landed=False, **s))
              for k, (p, s) in enumerate(zip(ports, states))]
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 0)
        rows = as_json(r)["vehicles"]
        assert [row["case"] for row in rows] == ["auto", "air", "air"]
        assert [row["release"] for row in rows] == ["MAV_CMD_DO_SET_MISSION_CURRENT"] + ["MAV_CMD_MISSION_START"] * 2
        for row, v, m in zip(rows, vs, load_plan_missions(d)):
            assert row["mode_after"] == AUTO[kind] and v.current_seq == m.start_seq
            assert [d["seq"] for _, d in v.events_of("leave")] == [m.start_seq]


def test_arduplane_acknowledges_mission_start_without_auto_and_is_named(kind_dirs):
    """ArduPlane answers MISSION_START ACCEPTED even when it cannot enter
    AUTO (no position estimate): the heartbeats tell, the vehicle is named, exit 1."""
    d = kind_dirs["ardupilot-plane"]
    ports = [free_udp_port() for _ in range(3)]
    connect = [a for p in ports for a in ("--connect", f"udpout:{LOCAL}:{p}")]
    with ExitStack() as stack:
        vs = [stack.enter_context(make_vehicle("ardupilot-plane", k + 1, p, armed=True, landed=False, mode="LOITER",
                                               position_ok=k != 1)) for k, p in enumerate(ports)]
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect, "--confirm-timeout", 1.5)
        assert_exit(r, 1)
        rows = {row["uav"]: row for row in as_json(r)["vehicles"]}
        assert rows["uav2"]["result"] == "ACCEPTED" and rows["uav2"]["mode_after"] is None
        assert "vehicle 2: not in AUTO/Mission after the start within 1.5 s" in rows["uav2"]["error"]
        assert "its HEARTBEAT says LOITER" in rows["uav2"]["error"]
        assert "MAV_CMD_MISSION_START was answered ACCEPTED" in rows["uav2"]["error"]
        assert "uav2: vehicle 2: not in AUTO/Mission" in r.stderr
        assert rows["uav1"]["mode_after"] == rows["uav3"]["mode_after"] == "AUTO"
        assert vs[1].mode == "LOITER" and vs[0].mode == vs[2].mode == "AUTO"


def test_arducopter_refuses_auto_on_the_ground_past_its_takeoff(kind_dirs):
    """The finding behind the takeoff phase: an armed copter on the ground
    whose current item is past NAV_TAKEOFF refuses AUTO ("Missing Takeoff Cmd")."""
    from uavmission.link.commands import arm, command_long, set_current_item, set_mode

    d = kind_dirs["ardupilot-copter"]
    m = load_plan_missions(d, only=["uav1"])[0]
    with fleet("ardupilot-copter", 1, mode="LOITER") as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "--only", "uav1", "-q"), 0)
        with LinkGroup.open([connect[1]]) as group:
            v = group.vehicle(1, 5.0)
            timing = ProtocolTiming(timeout_s=0.5, retries=1)
            assert set_current_item(v, m.start_seq, timing=timing) == "COMMAND_ACK"
            arm(v, timing=timing)
            out = command_long(v, 300, [0, 0], timing=timing, what="MISSION_START")
            assert out.result_name == "FAILED"
            set_current_item(v, 1, timing=timing)  # the takeoff: now AUTO is accepted
            set_mode(v, "ardupilot-copter", "AUTO", timing=timing)
            v.close()
        assert wait_until(lambda: not vs[0].landed, 3.0)  # it took off from item 1
    assert [d["text"] for _, d in vs[0].events_of("statustext")] == ["Auto: Missing Takeoff Cmd"]


def test_start_refuses_a_vehicle_on_the_ground_without_a_takeoff(quick_dir, tmp_path):
    d = for_kind(quick_dir, "ardupilot-copter", tmp_path / "copter")  # no --takeoff
    with fleet("ardupilot-copter") as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 1)
        out = as_json(r)
        assert not out["commanded"]
        assert "vehicle 1 (uav1) is on the ground (STABILIZE, disarmed, on the ground)" in r.stderr
        assert "no NAV_TAKEOFF before item" in r.stderr
        assert all(not v.events_of("takeoff") and not v.armed for v in vs)


# ------------------------------------------------------------------ 4. preflight

def _fastest_leg(d: Path, uav: str = "uav1") -> tuple[int, float]:
    from uavmission.link.preflight import leg_speeds

    legs = leg_speeds(load_plan_missions(d, only=[uav])[0].items)
    leg, _, v = max(legs, key=lambda x: x[2])
    return leg, v


@pytest.mark.parametrize("kind, param", [("ardupilot-plane", "AIRSPEED_MAX"), ("px4", "FW_AIRSPD_MAX")])
def test_preflight_refuses_a_speed_above_the_reported_limit_and_upload_sends_nothing(kind_dirs, kind, param):
    d = kind_dirs[kind]
    leg, v = _fastest_leg(d)
    limit = float(int(v) - 1)
    with fleet(kind, 1, params={param: limit}) as (vs, connect):
        r = invoke("preflight", d, *connect, "--only", "uav1", "--json")
        assert_exit(r, 2)
        row = as_json(r)["vehicles"][0]
        assert row["params"][param] == limit
        refusal = [f for f in row["findings"] if f["refuse"]]
        assert refusal and refusal[0]["parameter"] == param and refusal[0]["value"] == limit
        text = f"vehicle 1 (uav1) leg {leg} of "
        assert text in r.stderr and f"DO_CHANGE_SPEED {v:.2f} m/s is above {param} = {limit:g} m/s" in r.stderr
        r = invoke("upload", d, *connect, "--only", "uav1")
        assert_exit(r, 2)
        assert "preflight refused the mission" in r.stderr and text in r.stderr
        assert vs[0].uploads == 0 and vs[0].requests_sent == []  # no MISSION_COUNT was sent
        assert_exit(invoke("upload", d, *connect, "--only", "uav1", "--no-preflight", "-q"), 0)


def test_preflight_refuses_px4_multicopter_speeds_above_mpc_xy_vel_max(quick_dir, tmp_path):
    d = tmp_path / "mc"
    shutil.copytree(quick_dir, d)
    export_plan_dir(d, vehicle="px4-multicopter", speed_max_m_s=25.0)
    with fleet("px4", 1, fixed_wing=False) as (_, connect):  # MPC_XY_VEL_MAX 12 m/s by default
        r = invoke("preflight", d, *connect, "--only", "uav1")
    assert_exit(r, 2)
    assert "is above MPC_XY_VEL_MAX = 12 m/s; PX4 clamps the cruise speed to it" in r.stderr


def test_preflight_passes_at_the_firmware_defaults_and_warns_what_may_matter(kind_dirs):
    for kind in ("ardupilot-plane", "px4"):
        with fleet(kind, 1) as (_, connect):
            r = invoke("preflight", kind_dirs[kind], *connect, "--only", "uav1")
            assert_exit(r, 0)
            assert " ok " in r.stdout.splitlines()[1], r.stdout
            assert "warn" not in r.stderr
    with fleet("ardupilot-plane", 1, params={"ARSPD_TYPE": 0.0}) as (_, connect):
        r = invoke("upload", kind_dirs["ardupilot-plane"], *connect, "--only", "uav1", "-q")
        assert_exit(r, 0)
    with fleet("ardupilot-plane", 1, params={"ARSPD_TYPE": 0.0}) as (_, connect):
        r = invoke("preflight", kind_dirs["ardupilot-plane"], *connect, "--only", "uav1")
        assert_exit(r, 0)
        assert "ARSPD_TYPE = 0: no airspeed sensor is used" in r.stderr
    leg, v = _fastest_leg(kind_dirs["ardupilot-copter"])
    with fleet("ardupilot-copter", 1, params={"WPNAV_SPEED": 500.0}) as (_, connect):
        r = invoke("preflight", kind_dirs["ardupilot-copter"], *connect, "--only", "uav1")
        assert_exit(r, 0)
        assert f"leg {leg} of" in r.stderr and "is above WPNAV_SPEED = 500 cm/s" in r.stderr


def test_preflight_names_a_parameter_the_vehicle_does_not_answer(kind_dirs):
    from uavmission.link.preflight import check_mission

    m = load_plan_missions(kind_dirs["ardupilot-plane"], only=["uav2"])[0]
    found = check_mission(m, "ardupilot-plane", {"ARSPD_FBW_MIN": 9.0, "ARSPD_FBW_MAX": 22.0})
    assert [f.text for f in found] == ["vehicle 2 (uav2): WP_RADIUS not answered (no PARAM_VALUE): that check "
                                       "was skipped"]
    low = check_mission(m, "ardupilot-plane", {"AIRSPEED_MIN": 30.0, "AIRSPEED_MAX": 40.0, "WP_RADIUS": 90.0})
    assert low and all(f.refuse and f.parameter == "AIRSPEED_MIN" for f in low)
    assert [f.leg for f in low] == list(range(1, len(low) + 1))  # every leg named


# ------------------------------------------------------------------ 5. files every ground station reads the same way

def test_plan_speeds_are_integers_and_mavsdk_still_imports_it(kind_dirs):
    from mavlink_peers import import_qgc_plan
    from uavmission.missions.formats import read_plan

    for kind in ("ardupilot-plane", "px4"):
        path = kind_dirs[kind] / "uav1.plan"
        doc = json.loads(path.read_text())
        for key in ("cruiseSpeed", "hoverSpeed"):
            assert type(doc["mission"][key]) is int, (key, doc["mission"][key])
        ours = read_plan(path)
        got = import_qgc_plan(path.read_text(), autopilot="ardupilot" if kind != "px4" else "px4")
        assert first_difference(ours.items, got, skip_seq0=kind != "px4") is None


def test_px4_waypoints_row_0_is_the_first_item_not_home_at_ground_level(kind_dirs):
    from pymavlink import mavwp

    from uavmission.missions.formats import read_plan, read_waypoints

    d = kind_dirs["px4"]
    path = d / "uav1.waypoints"
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110" and lines[1].startswith("# uavmission home ")
    loader = mavwp.MAVWPLoader()
    loader.load(str(path))  # what MAVProxy would upload: row 0 included
    plan = read_plan(d / "uav1.plan")
    assert loader.count() == len(plan.items) + 1
    w0, w1 = loader.wp(0), loader.wp(1)
    assert (w0.command, w0.frame, w0.x, w0.y, w0.z) == (w1.command, w1.frame, w1.x, w1.y, w1.z)
    assert w0.command == 22 and w0.z > 0  # the takeoff to flight altitude, not a waypoint at the ground
    mf = read_waypoints(path, home_item=False)
    assert first_difference(plan.items, mf.items) is None
    assert mf.home == pytest.approx(plan.home)


def test_waypoints_reader_accepts_the_comment_lines_mavwp_writes(kind_dirs, tmp_path):
    """mavwp's save writes a waypoint's comment as a "# ..." line before its
    row (at 6 decimals, so the rows here are ours and the comments mavwp's)."""
    from pymavlink import mavwp

    from uavmission.missions.formats import read_waypoints

    src = kind_dirs["ardupilot-plane"] / "uav1.waypoints"
    loader = mavwp.MAVWPLoader()
    loader.load(str(src))
    loader.wp(2).comment = "first leg"
    saved = tmp_path / "mavwp.waypoints"
    loader.save(str(saved))
    comment = next(ln for ln in saved.read_text().splitlines() if ln.startswith("#"))
    assert comment == "# first leg"
    lines = src.read_text().splitlines()
    out = tmp_path / "commented.waypoints"
    out.write_text("\n".join(lines[:3] + [comment, ""] + lines[3:]) + "\n")
    got = read_waypoints(out)
    assert first_difference(read_waypoints(src).items, got.items) is None
    bad = tmp_path / "bad.waypoints"
    bad.write_text("\n".join(lines[:3] + [comment, lines[4]]) + "\n")  # row 3 missing
    from uavmission.errors import MissionFileError

    with pytest.raises(MissionFileError, match="line 5: sequence 3, expected 2"):
        read_waypoints(bad)


# ------------------------------------------------------------------ 6. the geofence

def test_plan_carries_the_grown_obstacles_as_exclusion_polygons_mavsdk_reads(kind_dirs):
    import numpy as np

    from mavlink_peers import import_qgc_geofence
    from uavmission.missions.fence import _inside, _path_samples, polygons_from_items
    from uavmission.missions.formats import read_plan
    from uavmission.plandir import load_plan_doc

    d = kind_dirs["ardupilot-plane"]
    doc = load_plan_doc(d)
    frame = doc.frame.enu()
    for u in doc.uavs:
        text = (d / f"{u.name}.plan").read_text()
        polygons = json.loads(text)["geoFence"]["polygons"]
        assert polygons and all(p["inclusion"] is False and len(p["polygon"]) >= 3 for p in polygons)
        ours = read_plan(d / f"{u.name}.plan").fence
        assert len(ours) == sum(len(p["polygon"]) for p in polygons)
        got = import_qgc_geofence(text)
        assert [(g.command, g.x, g.y, int(g.param1)) for g in got] == \
            [(o.command, o.x, o.y, int(o.param1)) for o in ours]
        path = _path_samples(u.points_m, 10.0)  # the planned path stays outside every polygon
        for poly in polygons_from_items(ours):
            lat, lon = np.array(poly.vertices).T
            e, n = frame.horizontal_to_enu(lat, lon)
            assert not _inside(np.column_stack([e, n]), path).any()


@pytest.mark.parametrize("kind", KINDS)
def test_the_geofence_uploads_as_fence_type_and_verifies(kind_dirs, kind):
    from uavmission.vehicles.base import FENCE

    d = kind_dirs[kind]
    with fleet(kind) as (vs, connect):
        r = invoke("upload", d, *connect, "--json")
        assert_exit(r, 0)
        for row, v, m in zip(as_json(r)["vehicles"], vs, load_plan_missions(d)):
            assert row["fence_items"] == len(m.fence) > 0
            held_fence = v.missions[FENCE]
            assert len(held_fence) == len(m.fence)
            assert v.item_count(0) == len(m.items)  # the mission is still there, apart from the fence


def test_a_changed_geofence_is_caught(kind_dirs):
    from uavmission.link.fleet import upload_fence
    from uavmission.vehicles.base import FENCE

    d = kind_dirs["px4"]
    m = load_plan_missions(d, only=["uav1"])[0]
    with fleet("px4", 1) as (vs, connect):
        with LinkGroup.open([connect[1]]) as group:
            v = group.vehicle(1, 5.0)
            assert upload_fence(v, m, timing=ProtocolTiming()) == len(m.fence)
            it = vs[0].missions[FENCE][3]
            vs[0].missions[FENCE][3] = dataclasses.replace(it, lat=it.lat + 1e-5)
            from uavmission.link.mission_protocol import download_mission
            from uavmission.link.verify import fence_difference

            got, _ = download_mission(v, mission_type=1)
            v.close()
    diff = fence_difference(m.fence, got)
    assert diff is not None and diff.startswith("fence item 3 (NAV_FENCE_POLYGON_VERTEX_EXCLUSION): vertex sent")


def test_preflight_warns_when_the_team_would_come_home_on_one_altitude(quick_dir, tmp_path):
    d = for_kind(quick_dir, "ardupilot-copter", tmp_path / "rtl", takeoff=True, end_action="rtl")
    with fleet("ardupilot-copter") as (_, connect):  # RTL_ALT 1500 cm on all three
        r = invoke("preflight", d, *connect)
        assert_exit(r, 0)
        assert "vehicle 1 (uav1): its RTL returns at 15 m AMSL (RTL_ALT = 1500), within 10 m of uav2, uav3" in r.stderr
    ports = [free_udp_port() for _ in range(3)]
    with ExitStack() as stack:
        for k, p in enumerate(ports):
            stack.enter_context(make_vehicle("ardupilot-copter", k + 1, p, params={"RTL_ALT": 3000.0 + 2000 * k}))
        r = invoke("preflight", d, *[a for p in ports for a in ("--connect", f"udpout:{LOCAL}:{p}")])
        assert_exit(r, 0)
        assert "come home on one altitude" not in r.stderr


# ------------------------------------------------------------------ the vehicles' own protocol timing

@pytest.mark.parametrize("kind, first, most_in_1_6_s", [("ardupilot-plane", "MISSION_REQUEST", 3),
                                                         ("px4", "MISSION_REQUEST", 8)])
def test_a_vehicle_re_requests_an_item_at_its_firmwares_pace(kind, first, most_in_1_6_s):
    """After MISSION_COUNT and no item, ArduPilot asks again about once a
    second, PX4 every 250 ms (loose bounds: at least the first repeat)."""
    import time

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega

    port = free_udp_port()
    with make_vehicle(kind, 1, port) as v:
        gcs = mavutil.mavlink_connection(f"udpout:{LOCAL}:{port}", source_system=255, source_component=190)
        gcs.mav = ardupilotmega.MAVLink(gcs, srcSystem=255, srcComponent=190)
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            assert wait_until(lambda: v.conn.clients, 3.0)
            gcs.mav.mission_count_send(1, 1, 3, 0)
            t0 = time.monotonic()
            assert wait_until(lambda: len(v.requests_sent) >= 2, 3.0)
            second = time.monotonic() - t0
            time.sleep(max(0.0, 1.6 - second))
            n = len(v.requests_sent)
        finally:
            gcs.close()
    assert v.requests_sent[0] == first
    assert 2 <= n <= most_in_1_6_s, v.requests_sent
    if kind == "px4":
        assert n >= 4  # 250 ms apart


@pytest.mark.parametrize("kind", ["ardupilot-plane", "ardupilot-copter"])
def test_start_with_mis_restart_1_still_begins_at_the_first_coordinated_item(kind_dirs, kind):
    """MIS_RESTART = 1 makes ArduPilot restart from item 1 on entering AUTO:
    the start puts it back on its first coordinated item at once."""
    d = kind_dirs[kind]
    with fleet(kind, armed=True, landed=False, mode=HOLD[kind], params={"MIS_RESTART": 1.0}) as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 0)
        for row, v, m in zip(as_json(r)["vehicles"], vs, load_plan_missions(d)):
            assert row["release"] == "MAV_CMD_MISSION_START + DO_SET_MISSION_CURRENT", row
            assert v.is_auto() and v.current_seq == m.start_seq
            assert [d["seq"] for _, d in v.events_of("leave")] == [1, m.start_seq]  # restarted, then set


def test_start_falls_back_to_mission_set_current_on_firmware_before_4_4(kind_dirs):
    """ArduPilot before 4.4 answers MAV_CMD_DO_SET_MISSION_CURRENT UNSUPPORTED:
    the legacy MISSION_SET_CURRENT, confirmed by MISSION_CURRENT, sets the item."""
    d = kind_dirs["ardupilot-copter"]
    with fleet("ardupilot-copter", armed=True, landed=False, mode="GUIDED", version=(4, 3)) as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 0)
        for v, m in zip(vs, load_plan_missions(d)):
            results = [(c["command"], c["result"]) for _, c in v.events_of("command")]
            assert (224, 3) in results and (300, 0) in results
            assert v.is_auto() and v.current_seq == m.start_seq
            assert [d["seq"] for _, d in v.events_of("leave")] == [m.start_seq]


@pytest.mark.parametrize("kind, cancel_ack", [("ardupilot-copter", True), ("px4", False)])
def test_an_abandoned_upload_is_given_up_as_the_firmware_does(kind, cancel_ack):
    """ArduPilot gives an upload up with MISSION_ACK(OPERATION_CANCELLED)
    (``MissionItemProtocol::update``), PX4 silently ("Operation timeout");
    the give-up time is shortened here (upstream 8 s and 5 s)."""
    import time

    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega

    from uavmission.vehicles.base import ProtocolTimes

    port = free_udp_port()
    with make_vehicle(kind, 1, port) as v:
        v.times = ProtocolTimes(re_request_s=0.2, upload_timeout_s=0.6)
        gcs = mavutil.mavlink_connection(f"udpout:{LOCAL}:{port}", source_system=255, source_component=190)
        gcs.mav = ardupilotmega.MAVLink(gcs, srcSystem=255, srcComponent=190)
        acks = []
        try:
            gcs.mav.heartbeat_send(6, 8, 0, 0, 4)
            assert wait_until(lambda: v.conn.clients, 3.0)
            gcs.mav.mission_count_send(1, 1, 3, 0)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                m = gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=0.1)
                if m is not None:
                    acks.append(m.type)
            requests = len(v.requests_sent)
        finally:
            gcs.close()
    assert acks == ([15] if cancel_ack else []), acks
    assert 2 <= requests <= 6  # re-requested until it gave up, then no more


@pytest.mark.parametrize("answer", ["unsupported", "silent"])
def test_a_vehicle_without_geofences_is_named_and_the_mission_kept(kind_dirs, answer):
    """A firmware built without fences answers a FENCE MISSION_COUNT with MAV_MISSION_UNSUPPORTED
    (ArduPilot ``libraries/GCS_MAVLink/GCS_Common.cpp``, ``GCS_MAVLINK::handle_common_mission_message``:
    no protocol for the mission type); an older one says nothing.  Either way the error says it was
    the geofence, that the mission is on the vehicle and verified, and how to go on."""
    from uavmission.vehicles.base import FENCE

    d = kind_dirs["ardupilot-plane"]
    with fleet("ardupilot-plane", 1) as (vs, connect):
        v = vs[0]
        plain = v._on_mission_count

        def no_fences(msg, partner):
            if msg.mission_type != FENCE:
                return plain(msg, partner)
            if answer == "unsupported":
                v._ack(2, FENCE, partner)  # MAV_MISSION_UNSUPPORTED

        v._on_mission_count = no_fences
        # Short protocol timeouts: the silent vehicle is given up on sooner (the rules are the same).
        r = invoke("upload", d, *connect, "--only", "uav1", "-q", "--timeout", "0.3", "--retries", "1",
                   "--attempts", "1")
        assert r.exit_code != 0 and "Traceback" not in r.stderr
        assert "geofence" in r.stderr and "uploaded and verified" in r.stderr and "--no-fence" in r.stderr
        if answer == "unsupported":
            assert "does not take geofence missions" in r.stderr
        assert v.item_count(0) > 0  # the mission itself is there
        assert_exit(invoke("upload", d, *connect, "--only", "uav1", "--no-fence", "-q"), 0)


def test_start_takes_an_armed_copter_on_the_ground_without_extended_sys_state_for_landed(kind_dirs):
    """An ArduCopter armed on the ground that never streams EXTENDED_SYS_STATE (nor answers the
    MAV_CMD_REQUEST_MESSAGE for it): its HEARTBEAT says MAV_STATE_STANDBY while landed
    (``GCS_MAVLINK_Copter::vehicle_system_status``), so start takes it off first instead of
    sending MISSION_START at the coordinated item (which ArduCopter refuses: "Auto: Missing
    Takeoff Cmd")."""
    kind = "ardupilot-copter"
    d = kind_dirs[kind]
    with fleet(kind, armed=True, landed=True, extended_sys_state=False) as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        r = _start(d, connect)
        assert_exit(r, 0)
        missions = load_plan_missions(d)
        for row, v, m in zip(as_json(r)["vehicles"], vs, missions):
            assert row["case"] == "ground", row
            assert row["result"] == "ACCEPTED" and row["mode_after"] == AUTO[kind], row
            assert v.is_auto() and not v.landed and v.current_seq == m.start_seq
            assert not [d for _, d in v.events_of("statustext") if "Missing Takeoff" in d["text"]]


def test_the_geofence_simplification_keeps_the_same_vertices_on_both_paths(monkeypatch):
    """Douglas–Peucker in ``missions/fence.py`` runs on Python floats below ``_SMALL`` points and on
    numpy above: the same arithmetic, so the same vertices (grid-like outlines with ties, closed
    loops, long and short) whichever path a polyline takes; and the bounding-box filter before
    the inside test drops only points the even-odd rule leaves outside."""
    import numpy as np

    from uavmission.missions import fence

    rng = np.random.default_rng(2)
    for t in range(300):
        pts = np.cumsum(rng.normal(0.0, 50.0, (int(rng.integers(3, 200)), 2)), axis=0)
        if t % 2:
            pts = np.round(pts / 25.0) * 25.0
        if t % 5 == 0:
            pts[-1] = pts[0]
        tol = float(rng.uniform(1.0, 120.0))
        mixed = fence._simplify(pts, tol)
        monkeypatch.setattr(fence, "_SMALL", 2)  # numpy all the way down
        assert np.array_equal(fence._simplify(pts, tol), mixed), t
        monkeypatch.undo()
        ring = fence._ring(np.vstack([pts, pts[:1]]), tol)
        probe = rng.uniform(pts.min() - 100.0, pts.max() + 100.0, (400, 2))
        inside = fence._inside(ring, probe)
        assert set(map(tuple, probe[inside])) <= set(map(tuple, fence._near_box(ring, probe)))
