"""`uavmission start --on-board-at`: the on-board timed start (MAV_CMD_NAV_DELAY to a UTC time).

Three ArduCopter loopback vehicles (ArduPlane skips NAV_DELAY while armed,
``Plane::verify_nav_delay``; PX4 has no absolute-time delay, both refused),
each with its own radio latency: the radio-released start leaves them that
latency apart; the on-board start leaves each at the instant by its own clock.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from contextlib import ExitStack, contextmanager
from datetime import datetime, timezone
from pathlib import Path

import pytest

from cli_helpers import assert_exit, invoke
from mavlink_peers import free_udp_port
from uavmission.cli.start import parse_on_board_at
from uavmission.coordinate.schedule import schedules_of
from uavmission.errors import MissionError, TimingError
from uavmission.link.fleet import load_plan_missions
from uavmission.missions.export import export_plan_dir
from uavmission.missions.items import NAV_DELAY, NAV_WAYPOINT, start_waypoint_seq
from uavmission.missions.profiles import MissionOptions, profile
from uavmission.plandir import load_plan_doc
from uavmission.vehicles import make_vehicle
from uavmission.vehicles.ardupilot import get_time_utc_ms

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
LOCAL = "127.0.0.1"
LATENCY_S = (0.0, 0.05, 0.1)  # each vehicle's radio latency


def _for(quick_dir: Path, out: Path, vehicle: str) -> Path:
    shutil.copytree(quick_dir, out)
    export_plan_dir(out, vehicle=vehicle)
    return out


@contextmanager
def copters(kind: str = "ardupilot-copter"):
    ports = [free_udp_port() for _ in LATENCY_S]
    with ExitStack() as stack:
        vs = [stack.enter_context(make_vehicle(kind, k + 1, p, armed=True, landed=False, mode="GUIDED",
                                               radio_latency_s=lat))
              for k, (p, lat) in enumerate(zip(ports, LATENCY_S))]
        yield vs, [a for p in ports for a in ("--connect", f"udpout:{LOCAL}:{p}")]


def _leave_walls(v, seq: int) -> list[float]:
    return [d["wall"] for _, d in v.events_of("leave") if d["seq"] == seq]


def test_on_board_start_leaves_together_by_each_vehicles_clock(quick_dir, tmp_path):
    d = _for(quick_dir, tmp_path / "copter", "arducopter")
    start_seq0 = load_plan_missions(d)[0].start_seq
    # The radio-released start, for comparison: the latency is the skew.
    with copters() as (vs, connect):
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        assert_exit(invoke("start", d, *connect, "--confirm-timeout", 3, "-q"), 0)
        radio = [_leave_walls(v, start_seq0)[0] for v in vs]
    radio_skew_ms = (max(radio) - min(radio)) * 1e3
    with copters() as (vs, connect):
        r = invoke("start", d, *connect, "--on-board-at", "+3", "--confirm-timeout", 3, "--json")
        assert_exit(r, 0)
        out = json.loads(r.stdout)
        go = out["go_wall_time"]
        assert go == int(go) and out["on_board"] is True
        missions = load_plan_missions(d)
        walls = []
        for v, m in zip(vs, missions):
            assert m.start_seq == start_seq0 + 1  # the NAV_DELAY stands before the first DO_CHANGE_SPEED
            delay = m.items[m.start_seq - 1]
            utc = datetime.fromtimestamp(go, tz=timezone.utc)
            assert (delay.command, delay.param1, delay.param2, delay.param3, delay.param4) == (
                NAV_DELAY, -1.0, utc.hour, utc.minute, utc.second)
            assert m.items[start_waypoint_seq(m.items, m.start_seq)].command == NAV_WAYPOINT
            left = _leave_walls(v, m.start_seq)
            assert len(left) == 1, v.events_of("leave")
            walls.append(left[0])
            assert 0.0 <= left[0] - go < 0.02, (left[0] - go)  # by its own clock, within a tick
            assert v.current_seq == m.start_seq
        on_board_skew_ms = (max(walls) - min(walls)) * 1e3
        assert on_board_skew_ms < 15.0 and on_board_skew_ms < radio_skew_ms / 3, (on_board_skew_ms, radio_skew_ms)
        # start.json holds the instant; the files, manifest and uploads agree.
        rec = json.loads((d / "start.json").read_text())
        assert rec["go_wall_time"] == go and rec["ok"] is True
        doc = load_plan_doc(d)
        assert doc.missions.start_delay_utc == utc.strftime("%Y-%m-%dT%H:%M:%SZ")
        assert [s.start_seq for s in schedules_of(doc)] == [m.start_seq for m in missions]
        sch = schedules_of(doc)[0]
        assert sch.waypoint_of_seq(sch.start_seq - 1) == 0 and sch.leg_of_seq(sch.start_seq - 1) is None
        assert_exit(invoke("upload", d, *connect, "-q"), 0)  # the files still upload and verify
    print(f"skew: radio-released {radio_skew_ms:.1f} ms, on-board {on_board_skew_ms:.2f} ms")


@pytest.mark.parametrize("vehicle", ["px4-fixedwing", "arduplane"])
def test_on_board_start_is_refused_where_the_firmware_cannot(quick_dir, tmp_path, vehicle):
    d = _for(quick_dir, tmp_path / vehicle, vehicle)
    before = (d / "plan.json").read_bytes()
    r = invoke("start", d, "--connect", f"udpout:{LOCAL}:{free_udp_port()}", "--on-board-at", "+5")
    assert_exit(r, 2)
    assert "--on-board-at" in r.stderr and ("PX4" if vehicle.startswith("px4") else "ArduPlane") in r.stderr
    assert (d / "plan.json").read_bytes() == before  # nothing rebuilt
    with pytest.raises(MissionError, match="on-board timed start"):
        MissionOptions(profile=profile(vehicle), start_delay_utc=(1, 2, 3))


@pytest.mark.parametrize("text, why", [("+-5", "in the past"), ("2001-01-01T00:00:00Z", "in the past"),
                                       ("+nan", "not a finite"), ("+1", "too soon"), ("+7200", "too far"),
                                       ("soon", "not a time"), ("2030-01-01T00:00:00+02:00", "not a time")])
def test_on_board_at_is_validated(quick_dir, tmp_path, text, why):
    with pytest.raises(TimingError, match=why):
        parse_on_board_at(text)
    if text == "+nan":
        d = _for(quick_dir, tmp_path / "c", "arducopter")
        r = invoke("start", d, "--connect", f"udpout:{LOCAL}:{free_udp_port()}", "--on-board-at", text)
        assert_exit(r, 2)
        assert "--on-board-at" in r.stderr


def test_on_board_at_rounds_up_to_a_whole_second():
    now = 1_800_000_000.25
    assert parse_on_board_at("+3", now_s=now) == 1_800_000_004.0
    assert parse_on_board_at("2027-01-15T08:00:05Z", now_s=datetime(2027, 1, 15, 8, 0, 0,
                                                                     tzinfo=timezone.utc).timestamp()) % 60 == 5


def test_get_time_utc_is_the_next_such_time_of_day():
    t = datetime(2027, 1, 15, 8, 0, 0, 250_000, tzinfo=timezone.utc).timestamp()
    assert get_time_utc_ms(8, 0, 3, 0, t) == 2750
    assert get_time_utc_ms(7, 59, 59, 0, t) == 86_400_000 - 1250  # just passed: a day later


def test_arduplane_does_not_wait_on_nav_delay_while_armed():
    with make_vehicle("ardupilot-plane", 1, free_udp_port(), armed=True, landed=False, mode="LOITER") as v:
        assert v.nav_delay_over(0, 0, 10_000)
    with make_vehicle("ardupilot-copter", 1, free_udp_port(), armed=True, landed=False, mode="GUIDED") as v:
        assert not v.nav_delay_over(0, 0, 10_000) and v.nav_delay_over(10_001, 0, 10_000)


def test_point_mass_circles_on_the_delay_then_flies_on(quick_dir, tmp_path):
    """A flying ArduCopter (PointMass) waits on the NAV_DELAY circling near its start point and
    heads for its first leg's waypoint at the instant."""
    from uavmission.vehicles.ardupilot import ArduCopter
    from uavmission.vehicles.flying import PointMass, flying

    d = _for(quick_dir, tmp_path / "fly", "arducopter")
    u = load_plan_doc(d).uavs[0]
    start = (u.waypoints[0].lat_deg, u.waypoints[0].lon_deg)
    dyn = PointMass(start=start, speed_limits_m_s=(0.2, 20.0))
    with flying(ArduCopter)(u.sysid, free_udp_port(), home=(start[0], start[1], 0.0), armed=True, landed=False,
                            mode="GUIDED", dynamics=dyn) as v:
        r = invoke("start", d, "--connect", f"udpout:{LOCAL}:{v.port}", "--only", "uav1", "--on-board-at", "+3",
                   "--confirm-timeout", 3, "--json")
        assert_exit(r, 0)
        go = json.loads(r.stdout)["go_wall_time"]
        time.sleep(1.0)
        m = load_plan_missions(d, only=["uav1"])[0]
        left = _leave_walls(v, m.start_seq)
        assert len(left) == 1 and 0.0 <= left[0] - go < 0.02
        t_left = [t for t, dd in v.events_of("leave") if dd["seq"] == m.start_seq][0]
        held = [tr for tr in dyn.track if tr[0] < t_left and tr[3] == m.start_seq - 1]
        assert len(held) > 10  # it flew (circled) on the delay for a while
        lat0, lon0 = start
        far = max(math.hypot((la - lat0) * 111_132.0, (lo - lon0) * 111_320.0 * math.cos(math.radians(lat0)))
                  for _, la, lo, _ in held)
        assert far < 200.0, far  # held near its start point
        assert v.current_seq >= m.start_seq + 1  # on its first leg's waypoint
