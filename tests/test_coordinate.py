"""The live coordinator against flying loopback vehicles (issue: time on target in the real air).

Three ArduPlane-like vehicles (:mod:`uavmission.vehicles.ardupilot` with the
:class:`~uavmission.vehicles.flying.PointMass` physics) fly ``missions/short3.toml``
— planned for calm air — in real time, in a 5 m/s wind from 270° that the plan
does not know.  Three teams fly at once on loopback: one left alone, one kept
by ``uavmission coordinate``, and one whose vehicle stops answering mid-flight.
The ground station runs as separate processes (`upload`, `start`,
`coordinate`), as a user runs it.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from uavmission.coordinate.schedule import UavSchedule, WindEstimator
from uavmission.flight import UniformWind
from uavmission.plandir import load_plan_doc
from uavmission.vehicles.ardupilot import ArduPlane
from uavmission.vehicles.flying import PointMass, flying

ROOT = Path(__file__).resolve().parent.parent
WIND = UniformWind.from_metar(5.0, 270.0)  # unknown to the plan
FlyingArduPlane = flying(ArduPlane)


# --------------------------------------------------------------------------
# The schedule arithmetic

def straight_schedule(**kw) -> UavSchedule:
    # Two legs east, 600 m then 400 m, at 15 and 10 m/s: 40 s + 40 s.
    pts = np.array([[0.0, 0.0], [600.0, 0.0], [1000.0, 0.0]])
    args = dict(name="u", sysid=1, points_m=pts, t_s=np.array([0.0, 40.0, 80.0]), start_seq=2, speed_min_m_s=9.0,
                speed_max_m_s=22.0, airspeed=True, speed_type=0)
    args.update(kw)
    return UavSchedule(**args)


def test_on_schedule_the_command_is_the_planned_speed():
    s = straight_schedule()
    cmd = s.command(20.0, 300.0, 0.0, 0, None)
    assert cmd.eta_error_s == pytest.approx(0.0)
    assert cmd.speed_m_s == pytest.approx(15.0)
    assert s.command(60.0, 800.0, 0.0, 1, None).speed_m_s == pytest.approx(10.0)


def test_a_late_uav_is_sped_up_to_arrive_on_time():
    s = straight_schedule()
    cmd = s.command(30.0, 300.0, 0.0, 0, None)  # 10 s late half way along leg 1
    assert cmd.eta_error_s == pytest.approx(10.0)
    assert 15.0 < cmd.speed_m_s < 22.0 and not cmd.saturated
    # The profile it stands for arrives on time: 300 m at this speed, then 400 m
    # moved the same fraction from 10 m/s towards 22 m/s.
    alpha = (cmd.speed_m_s - 15.0) / (22.0 - 15.0)
    assert 30.0 + 300.0 / cmd.speed_m_s + 400.0 / (10.0 + alpha * 12.0) == pytest.approx(80.0, abs=1e-6)
    early, late = s.window(30.0, 300.0, 0.0, 0, None)
    assert early == pytest.approx(30.0 + 700.0 / 22.0) and late == pytest.approx(30.0 + 700.0 / 9.0)


def test_in_a_headwind_the_airspeed_is_the_ground_speed_plus_the_wind():
    s = straight_schedule()
    cmd = s.command(20.0, 300.0, 0.0, 0, UniformWind(-5.0, 0.0))  # 5 m/s on the nose
    assert cmd.speed_m_s == pytest.approx(20.0)
    cmd = s.command(20.0, 300.0, 0.0, 0, UniformWind(0.0, 3.0))  # 3 m/s across
    assert cmd.speed_m_s == pytest.approx(math.hypot(15.0, 3.0))
    assert cmd.ground_speed_m_s == pytest.approx(15.0)


def test_an_impossible_schedule_is_flown_at_the_limit_and_said():
    s = straight_schedule()
    cmd = s.command(45.0, 100.0, 0.0, 0, None)  # 500 m + 400 m in 35 s: 25.7 m/s, above the 22 m/s limit
    assert cmd.saturated and cmd.speed_m_s == 22.0


def test_the_arrival_is_coordinated_at_the_acceptance_circle():
    s = straight_schedule(acceptance_radius_m=50.0)
    assert s.reported_arrival_s() == pytest.approx(75.0)  # 50 m before the target at 10 m/s
    assert s.command(60.0, 800.0, 0.0, 1, None).speed_m_s == pytest.approx(10.0)


def test_the_wind_estimate_converges_to_the_wind_met():
    est = WindEstimator(None)
    assert est.wind() is None
    for k in range(40):
        heading = math.radians(10.0 * k)  # turning: the wind shows from every side
        va = 15.0
        est.update(float(k), va * math.sin(heading) + 4.0, va * math.cos(heading) - 2.0, va, math.degrees(heading))
    w = est.wind()
    assert w.east_m_s == pytest.approx(4.0, abs=1e-6) and w.north_m_s == pytest.approx(-2.0, abs=1e-6)


# --------------------------------------------------------------------------
# Flying teams

def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def gcs(*args, timeout: float = 300.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "uavmission.cli.main", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env)


class Team:
    """Three flying ArduPlanes holding (LOITER, armed, in the air) at their plan's start points."""

    def __init__(self, plan_dir: Path):
        self.plan_dir = plan_dir
        self.doc = load_plan_doc(plan_dir)
        self.vehicles = []
        for u in self.doc.uavs:
            start = (u.waypoints[0].lat_deg, u.waypoints[0].lon_deg)
            # In the air over its start point at the planned altitude, along its first leg, until
            # released (as the plan's start assumes, and `uavmission sim` does).
            first = u.waypoints[1]
            heading = math.degrees(math.atan2(first.east_m - u.waypoints[0].east_m,
                                              first.north_m - u.waypoints[0].north_m))
            dyn = PointMass(wind_east_m_s=WIND.east_m_s, wind_north_m_s=WIND.north_m_s, start=start,
                            start_alt_m=u.alt_m, hold="freeze", start_heading_deg=heading)
            v = FlyingArduPlane(u.sysid, free_udp_port(), home=(start[0], start[1], 0.0), armed=True, landed=False,
                                mode="LOITER", dynamics=dyn)
            self.vehicles.append(v.__enter__())
        self.connect = [a for v in self.vehicles for a in ("--connect", f"udpout:127.0.0.1:{v.port}")]

    def close(self) -> None:
        for v in self.vehicles:
            if v._thread is not None and v._thread.is_alive():
                v.__exit__(None, None, None)

    def arrivals_s(self) -> dict[str, float | None]:
        """When each vehicle was over the target point, from the common release: the closest
        approach of its own track (densified to 1 cm/s steps), not the moment it reported the
        target reached (up to its acceptance radius early)."""
        out = {}
        lat0, lon0 = self.doc.target.lat_deg, self.doc.target.lon_deg
        for v, m in zip(self.vehicles, self.doc.missions.uavs):
            release = [t for t, d in v.events_of("leave")]
            tr = np.array(v.dynamics.track)
            if not release or tr.shape[0] < 2:
                out[m.name] = None
                continue
            e = (tr[:, 2] - lon0) * 111_320.0 * math.cos(math.radians(lat0))
            n = (tr[:, 1] - lat0) * 111_132.0
            grid = np.arange(tr[0, 0], tr[-1, 0], 0.01)
            d = np.hypot(np.interp(grid, tr[:, 0], e), np.interp(grid, tr[:, 0], n))
            i = int(np.argmin(d))
            out[m.name] = float(grid[i] - release[0]) if d[i] < 30.0 else None
        return out

    def min_separation_m(self, terminal_radius_m: float) -> float:
        """The closest two vehicles came, from their own positions, except while
        one of them is inside the terminal zone on its final leg."""
        doc = self.doc
        lat0, lon0 = doc.target.lat_deg, doc.target.lon_deg
        m_per_deg_lat = 111_132.0
        m_per_deg_lon = 111_320.0 * math.cos(math.radians(lat0))
        tracks = []
        for v, m in zip(self.vehicles, doc.missions.uavs):
            tr = np.array(v.dynamics.track)
            final_seq = m.start_seq + 2 * len(m.leg_speeds_m_s) - 1
            e = (tr[:, 2] - lon0) * m_per_deg_lon
            n = (tr[:, 1] - lat0) * m_per_deg_lat
            exempt = (np.hypot(e, n) < terminal_radius_m) & (tr[:, 3] >= final_seq)
            done = tr[:, 3] > final_seq
            tracks.append((tr[:, 0], e, n, exempt, done))
        t0 = max(tr[0][0] for tr in tracks)
        t1 = min(tr[0][-1] for tr in tracks)
        grid = np.arange(t0, t1, 0.1)
        best = math.inf
        for a in range(len(tracks)):
            for b in range(a + 1, len(tracks)):
                pa = [np.interp(grid, tracks[a][0], x.astype(float)) for x in tracks[a][1:]]
                pb = [np.interp(grid, tracks[b][0], x.astype(float)) for x in tracks[b][1:]]
                d = np.hypot(pa[0] - pb[0], pa[1] - pb[1])
                skip = (pa[2] > 0.5) | (pb[2] > 0.5) | (pa[3] > 0.5) | (pb[3] > 0.5)
                if (~skip).any():
                    best = min(best, float(d[~skip].min()))
        return best


@pytest.fixture(scope="module")
def short3_dirs(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("coordinate")
    first = root / "plan"
    # Flown in a wind the plan does not know, the vehicles stray some 10 m from their planned
    # tracks even when kept on time: the team plans 20 m of margin above d_safe, as a user would.
    text = (ROOT / "missions" / "short3.toml").read_text()
    text = text.replace("d_safe_m = 150.0\n", "d_safe_m = 150.0\nseparation_margin_m = 20.0\n", 1)
    assert "separation_margin_m = 20.0" in text
    src = root / "short3.toml"
    src.write_text(text)
    r = gcs("plan", src, "-o", first, "-q", "--no-images")
    assert r.returncode == 0, r.stderr
    dirs = []
    for name in ("alone", "kept", "lost"):
        d = root / name
        subprocess.run(["cp", "-r", str(first), str(d)], check=True)
        dirs.append(d)
    return dirs


@pytest.mark.slow
def test_three_teams_in_an_unplanned_wind(short3_dirs):
    alone, kept, lost = (Team(d) for d in short3_dirs)
    try:
        for team in (alone, kept, lost):
            r = gcs("upload", team.plan_dir, *team.connect, "-q")
            assert r.returncode == 0, r.stderr
        results: dict[str, subprocess.CompletedProcess] = {}

        def fly(team: Team, key: str, coordinate: bool) -> None:
            r = gcs("start", team.plan_dir, *team.connect, "--json")
            assert r.returncode == 0, r.stderr
            # The common instant, recorded for the coordinator.
            assert json.loads((team.plan_dir / "start.json").read_text())["go_wall_time"] > 0
            if coordinate:
                results[key] = gcs("coordinate", team.plan_dir, *team.connect, "--json", "--lost-after", "3")

        threads = [threading.Thread(target=fly, args=(alone, "alone", False)),
                   threading.Thread(target=fly, args=(kept, "kept", True)),
                   threading.Thread(target=fly, args=(lost, "lost", True))]
        for th in threads:
            th.start()
        time.sleep(35.0)
        lost.vehicles[1].__exit__(None, None, None)  # "east" stops answering mid-flight
        for th in threads:
            th.join(timeout=300)
        # Left alone, the wind scatters the team (a UAV still flying counts as arriving now: a lower bound).
        release = min(t for v in alone.vehicles for t, _ in v.events_of("leave"))
        solo = alone.arrivals_s()
        flown = [time.monotonic() - release if t is None else t for t in solo.values()]
        solo_spread = max(flown) - min(flown)
        print(f"\nwithout the coordinator: arrivals {solo}, spread {'at least ' if None in solo.values() else ''}"
              f"{solo_spread:.2f} s")
        assert solo_spread > 5.0

        # Kept by the coordinator: together within 1 s, d_safe kept.
        r = results["kept"]
        assert r.returncode == 0, r.stderr
        report = json.loads(r.stdout)
        own = kept.arrivals_s()
        own_spread = max(own.values()) - min(own.values())
        terminal = kept.doc.terminal_radius_m
        sep = kept.min_separation_m(terminal)
        print(f"with the coordinator: {report}, vehicles' own arrivals {own}, spread {own_spread:.2f} s, "
              f"min separation {sep:.0f} m (d_safe {kept.doc.d_safe_m:g} m)")
        assert report["spread_s"] <= 1.0 and own_spread <= 1.0
        assert report["speed_commands"] > 0
        assert sep >= kept.doc.d_safe_m
        assert set(report["arrivals_s"]) == {"west", "east", "south"}
        # Its log opens in pymavlink as a telemetry log, with what it saw and what it sent.
        from pymavlink import mavutil

        log = mavutil.mavlink_connection(str(kept.plan_dir / "coordinate.tlog"))
        kinds = set()
        while (msg := log.recv_match()) is not None:
            kinds.add(msg.get_type())
        assert {"GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED", "COMMAND_LONG"} <= kinds
        # ... and validates the flight it coordinated: time 0 at start.json's go time, the arrival over
        # the target (the log runs on past it), every check passing.
        v = gcs("validate", kept.plan_dir, "--log", kept.plan_dir / "coordinate.tlog", "--json", "--no-plot")
        print(v.stdout[-3000:] if v.returncode else "", v.stderr[-2000:])
        assert v.returncode == 0, v.stdout[-3000:] + v.stderr[-2000:]
        vdoc = json.loads(v.stdout)
        assert vdoc["alignment"]["t0_s"] == pytest.approx(json.loads((kept.plan_dir / "start.json").read_text())["go_wall_time"])

        # One vehicle lost: named, the others still kept together, exit 1.
        r = results["lost"]
        assert r.returncode == 1, (r.returncode, r.stderr)
        assert "east" in r.stderr and "lost" in r.stderr
        report = json.loads(r.stdout)
        others = [report["arrivals_s"][n] for n in ("west", "south")]
        assert None not in others and max(others) - min(others) <= 1.0
        assert "Traceback" not in r.stderr
    finally:
        for team in (alone, kept, lost):
            team.close()


def test_a_missing_vehicle_does_not_make_the_others_lost(tmp_path, caplog):
    """One vehicle never answers: looking for it takes the whole discovery
    timeout, and a vehicle found after it is not lost for that.  The one
    heard reports AIRSPEED_MAX = 18: its commands stay within that."""
    from uavmission.coordinate.live import CoordinatorSettings, coordinate
    from uavmission.frame import EnuFrame, GeoPoint
    from uavmission.link.transport import LinkGroup

    start = (37.2, 25.6)
    heard = FlyingArduPlane(2, free_udp_port(), home=(start[0], start[1], 0.0), armed=True, landed=False,
                            mode="LOITER", dynamics=PointMass(start=start), params={"AIRSPEED_MAX": 18.0})
    pts = np.array([[0.0, 0.0], [500.0, 0.0], [900.0, 0.0]])
    sch = [straight_schedule(name="missing", sysid=1, points_m=pts), straight_schedule(name="heard", sysid=2,
                                                                                        points_m=pts)]
    settings = CoordinatorSettings(discover_timeout_s=2.0, lost_after_s=1.0, deadline_s=3.0)
    caplog.set_level("INFO", logger="uavmission.coordinate")
    with heard, LinkGroup.open([f"udpout:127.0.0.1:{free_udp_port()}", f"udpout:127.0.0.1:{heard.port}"]) as group:
        result = coordinate(group, sch, EnuFrame(GeoPoint(37.2, 25.6, 0.0)), planned_wind=None, settings=settings,
                            started_at_utc=time.time())
    assert result.lost == ("missing",)
    assert "heard: speeds within 9..18 m/s, as the vehicle reports" in caplog.text
