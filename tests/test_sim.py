"""``uavmission sim`` and the flying vehicles' altitudes.

* The point-mass vehicles fly the missions' altitudes (the items' frames, a glide slope between
  waypoints, a bounded climb), and ``validate --timeline`` of what they flew reports the real
  terrain clearance, not 0 m.
* ``uavmission sim PLAN_DIR --duration`` starts a team that ``upload`` reaches on loopback, as a
  user runs it (separate processes); Ctrl-C ends it with exit 0, SIGTERM with 143; bad options
  exit 2 naming the option and what is allowed; ``--vehicles jsbsim`` without jsbsim says how to
  install it.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cli_helpers import assert_exit, invoke
from mavlink_peers import free_udp_port, wait_until
from uavmission.cli import sim as sim_cli
from uavmission.link.fleet import load_plan_missions
from uavmission.plandir import load_plan_doc
from uavmission.vehicles.follow import item_alt_amsl_m
from uavmission.vehicles.launch import MAX_SPEEDUP, Placement, build_vehicle

ROOT = Path(__file__).resolve().parent.parent


def gcs(*args, timeout: float = 120.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "uavmission.cli.main", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def short3(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("sim") / "short3"
    r = invoke("plan", ROOT / "missions" / "short3.toml", "-o", d, "-q", "--no-images")
    assert_exit(r, 0)
    return d


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_the_speedup_limits_agree():
    assert sim_cli.MAX_SPEEDUP == MAX_SPEEDUP


def test_point_masses_fly_the_missions_altitudes_and_validate_sees_the_clearance(short3, tmp_path):
    d = _copy(short3, tmp_path / "plan")
    doc = load_plan_doc(d)
    missions = {m.name: m for m in load_plan_missions(d)}
    target_seq = {m.name: m.start_seq + 2 * len(m.leg_speeds_m_s) - 1 for m in doc.missions.uavs}
    team = []
    for u in doc.uavs:
        # At the mission's altitude; east and south climb to their target layers (20 and 40 m up) on the last leg.
        place = Placement((u.waypoints[0].lat_deg, u.waypoints[0].lon_deg, u.home_alt_m),
                          (u.waypoints[0].lat_deg, u.waypoints[0].lon_deg), u.alt_m)
        team.append(build_vehicle("ardupilot-plane", u.sysid, free_udp_port(), place, flight="point-mass",
                                  speedup=MAX_SPEEDUP, hold="freeze"))
    connect = [a for v in team for a in ("--connect", f"udpout:127.0.0.1:{v.port}")]
    for v in team:
        v.__enter__()
    try:
        assert_exit(invoke("upload", d, *connect, "-q"), 0)
        assert_exit(invoke("start", d, *connect), 0)
        last = {v.sysid: v.item_count(0) - 1 for v in team}  # the loiter (or RTL) at the end
        assert wait_until(lambda: all(v.current_seq >= last[v.sysid] for v in team), 20.0, 0.05)
    finally:
        for v in team:
            v.__exit__(None, None, None)
    rows = []
    for u, v in zip(doc.uavs, team):
        m = missions[u.name]
        samples = v.dynamics.samples
        t0 = next(s.sim_t_s for s in samples if s.seq >= m.start_seq)
        # Over each waypoint (the closest approach to it), the altitude flown is the item's.
        for it in m.items[m.start_seq + 1:target_seq[u.name] + 1]:
            if it.command != 16:
                continue
            near = min(samples, key=lambda s: (s.lat_deg - it.lat_deg) ** 2
                       + ((s.lon_deg - it.lon_deg) * math.cos(math.radians(it.lat_deg))) ** 2)
            want = item_alt_amsl_m(dict(frame=it.frame, z=it.alt_m), u.home_alt_m)
            print(f"{u.name} item {it.seq}: flown {near.alt_m:.1f} m, the item's {want:.1f} m")
            assert near.alt_m == pytest.approx(want, abs=4.0), (u.name, it.seq)
        # The flight from the release to 5 s past the target (not the loiter after it).
        t_end = next(s.sim_t_s for s in samples if s.seq > target_seq[u.name]) + 5.0
        rows += [(s.sim_t_s - t0, u.name, "", "", s.lat_deg, s.lon_deg, s.alt_m, s.ground_speed_m_s, -1)
                 for s in samples if t0 <= s.sim_t_s <= t_end]
    rows.sort(key=lambda r: (r[0], r[1]))

    def checks(flown_rows, name: str) -> list[dict]:
        path = tmp_path / name
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "uav", "east_m", "north_m", "lat_deg", "lon_deg", "alt_m", "speed_m_s", "leg"])
            w.writerows(flown_rows)
        r = invoke("validate", d, "--timeline", path, "--json", "--max-time-error", "1000")
        return [c for u in json.loads(r.stdout)["uavs"] for c in u["checks"] if c["check"] == "terrain"]

    # What they flew clears the terrain by the plan's margin (open water: no terrain within reach) ...
    flown = checks(rows, "flown.csv")
    print([c["message"] for c in flown])
    assert len(flown) == 3 and all(c["passed"] for c in flown), flown
    # ... where the same tracks at the home altitude (the vehicles before) touch the sea: 0 m.
    at_home = checks([r[:6] + (0.0,) + r[7:] for r in rows], "at-home.csv")
    assert len(at_home) == 3 and not any(c["passed"] for c in at_home)
    assert all(c["value"] == 0.0 for c in at_home), at_home


def _start_sim(plan: Path, *extra) -> tuple[subprocess.Popen, list[str]]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "uavmission.cli.main", "sim", str(plan), *map(str, extra)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            break
        lines.append(line.rstrip("\n"))
        if line.startswith("Ctrl-C"):
            break
    return p, lines


def _close(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.kill()
        p.wait(timeout=10)
    p.stdout.close()
    p.stderr.close()


def _connect_of(lines: list[str]) -> list[str]:
    row = lines[lines.index("Connect with:") + 1]
    return row.split()


def test_sim_starts_a_team_that_upload_reaches(short3, tmp_path):
    d = _copy(short3, tmp_path / "plan")
    base = free_udp_port()
    p, lines = _start_sim(d, "--duration", 6, "--base-port", base, "--wind", "5@270")
    try:
        assert len(lines) >= 6, (lines, p.stderr.read() if p.poll() is not None else "")
        assert "a wind of 5.0 m/s from 270° the plan does not know" in lines[0]
        connect = _connect_of(lines)
        assert connect == [a for k in range(3) for a in ("--connect", f"udpout:127.0.0.1:{base + k}")]
        r = gcs("upload", d, *connect, "-q")
        assert r.returncode == 0, r.stderr
        assert "3 of 3 vehicles hold their planned mission" in r.stdout
        assert p.wait(timeout=30) == 0
        assert "Traceback" not in p.stderr.read()
    finally:
        _close(p)


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 0), (signal.SIGTERM, 143)])
def test_ctrl_c_ends_the_sim_quietly(short3, sig, code):
    p, lines = _start_sim(short3, "--vehicles", "firmware", "--base-port", free_udp_port())
    try:
        assert lines and lines[-1].startswith("Ctrl-C"), lines
        p.send_signal(sig)
        assert p.wait(timeout=10) == code
        err = p.stderr.read()
        assert "Traceback" not in err
    finally:
        _close(p)


@pytest.mark.parametrize("args, words", [
    (("--speedup", "0"), ["--speedup", "0.01"]),
    (("--speedup", str(MAX_SPEEDUP * 2)), ["--speedup", f"{MAX_SPEEDUP:g}"]),
    (("--speedup", "nan"), ["--speedup", "finite"]),
    (("--vehicles", "xplane"), ["--vehicles", "firmware", "flying", "jsbsim"]),
    (("--wind", "5@400"), ["--wind", "0 to 360"]),
    (("--wind", "fast"), ["--wind", "SPEED@FROM"]),
    (("--base-port", "80"), ["--base-port", "1024"]),
    (("--base-port", "65534"), ["--base-port", "65535"]),
    (("--duration", "-1"), ["--duration"]),
])
def test_bad_options_exit_2_naming_them(short3, args, words):
    r = invoke("sim", short3, *args)
    assert_exit(r, 2)
    for w in words:
        assert w in r.stderr, (w, r.stderr)


def test_a_missing_plan_and_a_plan_without_missions_exit_2(tmp_path, short3):
    r = invoke("sim", tmp_path / "nowhere", "--duration", 1)
    assert_exit(r, 2)
    assert "nowhere" in r.stderr
    d = _copy(short3, tmp_path / "bare")
    doc = json.loads((d / "plan.json").read_text())
    doc.pop("missions")
    (d / "plan.json").write_text(json.dumps(doc))
    r = invoke("sim", d, "--duration", 1)
    assert_exit(r, 2)
    assert "uavmission export" in r.stderr


def test_a_port_in_use_exits_2_naming_base_port(short3):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        r = invoke("sim", short3, "--vehicles", "firmware", "--base-port", port, "--duration", 1)
    assert_exit(r, 2)
    assert f"--base-port {port}" in r.stderr and "choose another" in r.stderr


def test_jsbsim_missing_says_how_to_install_it(short3, monkeypatch):
    monkeypatch.setitem(sys.modules, "jsbsim", None)  # import jsbsim raises ImportError
    r = invoke("sim", short3, "--vehicles", "jsbsim", "--duration", 1)
    assert_exit(r, 2)
    assert "pip install 'uavmission[sim]'" in r.stderr


def test_jsbsim_team_warns_of_speeds_outside_the_j3cubs_range(short3):
    pytest.importorskip("jsbsim")
    r = invoke("sim", short3, "--vehicles", "jsbsim", "--duration", 0.5, "--base-port", free_udp_port())
    assert_exit(r, 0)
    assert "outside the JSBSim aircraft's 22..36 m/s" in r.stderr
    assert "Connect with:" in r.stdout
