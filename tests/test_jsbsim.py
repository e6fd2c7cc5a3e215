"""JSBSim 6-DoF vehicles (``uavmission.vehicles.jsbsim``) flying an uploaded mission over MAVLink.

The J3Cub (ArduPlane firmware side) and the F450 (ArduCopter firmware side) are given a short
mission by ``uavmission.link``'s own upload, started with MAV_CMD_MISSION_START, and flown in fast
time (``speedup``) in a wind the mission does not know: every waypoint is reached in order, the
airspeed (ground speed for the copter) settles near each leg's DO_CHANGE_SPEED and the altitude
near the items'.  A short real-time flight checks the MAVLink path (telemetry, a DO_CHANGE_SPEED
by command).  Skipped without the optional extra (``pip install 'uavmission[sim]'``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

pytest.importorskip("jsbsim")

from mavlink_peers import free_udp_port, wait_until  # noqa: E402
from uavmission.link.commands import command_long  # noqa: E402
from uavmission.link.mission_protocol import ProtocolTiming, upload_mission  # noqa: E402
from uavmission.link.transport import LinkGroup  # noqa: E402
from uavmission.mavenums import MAV_CMD_MISSION_START  # noqa: E402
from uavmission.missions.items import (DO_CHANGE_SPEED, FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT,  # noqa: E402
                                       FRAME_MISSION, NAV_LOITER_UNLIM, NAV_WAYPOINT, MissionItem)
from uavmission.vehicles import make_vehicle  # noqa: E402
from uavmission.vehicles.launch import MAX_SPEEDUP  # noqa: E402

HOME = (37.2, 25.6, 40.0)  # AMSL: the relative items fly 40 m above their numbers
M_LAT = 111_132.0
M_LON = 111_320.0 * math.cos(math.radians(HOME[0]))
MAV_CMD_DO_CHANGE_SPEED = 178


def _at(east_m: float, north_m: float) -> tuple[float, float]:
    return HOME[0] + north_m / M_LAT, HOME[1] + east_m / M_LON


def mission(legs, *, radius_m: float, speed_type: int, loiter_radius_m: float = 60.0) -> list[MissionItem]:
    """Home, then per leg a DO_CHANGE_SPEED and a NAV_WAYPOINT ``(east_m, north_m, alt_m, frame)``; a loiter last."""
    items = [MissionItem(seq=0, command=NAV_WAYPOINT, frame=FRAME_GLOBAL, lat_deg=HOME[0], lon_deg=HOME[1],
                         alt_m=HOME[2], current=1)]
    for speed, (e, n, alt, frame) in legs:
        items.append(MissionItem(seq=len(items), command=DO_CHANGE_SPEED, frame=FRAME_MISSION, param1=speed_type,
                                 param2=speed, param3=-1.0))
        lat, lon = _at(e, n)
        items.append(MissionItem(seq=len(items), command=NAV_WAYPOINT, frame=frame, param2=radius_m, lat_deg=lat,
                                 lon_deg=lon, alt_m=alt))
    e, n, alt, frame = legs[-1][1]
    lat, lon = _at(e, n)
    items.append(MissionItem(seq=len(items), command=NAV_LOITER_UNLIM, frame=frame, param3=loiter_radius_m,
                             lat_deg=lat, lon_deg=lon, alt_m=alt))
    return items


def fly(kind: str, items: list[MissionItem], *, speedup: float, timeout_s: float, wind_en=(0.0, 0.0),
        start_alt_m: float = 120.0, during=None):
    """Upload ``items``, start, and wait until the loiter (last item) is current; the vehicle."""
    port = free_udp_port()
    v = make_vehicle(kind, 1, port, flight="jsbsim", home=HOME, start=HOME[:2], start_alt_m=start_alt_m,
                     speedup=speedup, wind_en=wind_en)
    with v, LinkGroup.open([f"udpout:127.0.0.1:{port}"]) as group:
        veh = group.vehicle(1, 5.0)
        timing = ProtocolTiming()
        upload_mission(veh, items, timing=timing)
        out = command_long(veh, MAV_CMD_MISSION_START, [0.0, 0.0], timing=timing, what="MISSION_START")
        assert out.result == 0
        if during is not None:
            during(v, veh, timing)
        assert wait_until(lambda: v.current_seq >= len(items) - 1, timeout_s, 0.05), (v.current_seq, len(items))
    return v


def leg_samples(v, seq: int, settle_s: float):
    """The samples flown towards item ``seq``, without the first ``settle_s`` seconds of the leg."""
    on = [s for s in v.dynamics.samples if s.seq == seq]
    assert on, f"no sample on item {seq}"
    return [s for s in on if s.sim_t_s >= on[0].sim_t_s + settle_s]


def reached_in_order(v) -> list[int]:
    return [d["seq"] for _, d in v.events_of("current")]


def mean(xs) -> float:
    xs = list(xs)
    return sum(xs) / len(xs)


def test_the_j3cub_flies_its_speeds_and_altitudes_through_every_waypoint():
    # Three legs of 1.5 km at 24, 32 and 23 m/s airspeed (its range: 22..36), climbing to 200 m AMSL and
    # down to 160 m, in 5 m/s from the west.
    legs = [(24.0, (0.0, 1500.0, 120.0, FRAME_GLOBAL_RELATIVE_ALT)),
            (32.0, (1500.0, 1500.0, 200.0, FRAME_GLOBAL)),
            (23.0, (1500.0, 0.0, 120.0, FRAME_GLOBAL_RELATIVE_ALT))]
    items = mission(legs, radius_m=90.0, speed_type=0)
    t0 = time.monotonic()
    v = fly("ardupilot-plane", items, speedup=MAX_SPEEDUP, timeout_s=25.0, wind_en=(5.0, 0.0))
    wall = time.monotonic() - t0
    assert reached_in_order(v)[-(len(items) - 1):] == list(range(1, len(items)))  # every item, in order
    for k, (speed, (_, _, alt, frame)) in enumerate(legs):
        seq = 2 + 2 * k
        steady = leg_samples(v, seq, settle_s=25.0)
        va = mean(s.airspeed_m_s for s in steady)
        alt_amsl = alt + (HOME[2] if frame == FRAME_GLOBAL_RELATIVE_ALT else 0.0)
        print(f"leg {k + 1}: commanded {speed} m/s, flown {va:.2f} m/s (min {min(s.airspeed_m_s for s in steady):.2f}, "
              f"max {max(s.airspeed_m_s for s in steady):.2f}), altitude {steady[-1].alt_m:.1f} m (item {alt_amsl} m)")
        assert va == pytest.approx(speed, abs=1.0)
        assert steady[-1].alt_m == pytest.approx(alt_amsl, abs=8.0)
    flown = v.dynamics.samples[-1].sim_t_s
    print(f"J3Cub: {flown:.0f} s flown in {wall:.1f} s of wall time ({flown / wall:.1f}x)")


def test_the_f450_flies_its_ground_speeds_and_altitudes_through_every_waypoint():
    legs = [(6.0, (0.0, 300.0, 80.0, FRAME_GLOBAL_RELATIVE_ALT)),
            (10.0, (300.0, 300.0, 100.0, FRAME_GLOBAL_RELATIVE_ALT)),
            (4.0, (300.0, 150.0, 140.0, FRAME_GLOBAL))]
    items = mission(legs, radius_m=2.0, speed_type=1, loiter_radius_m=0.0)
    v = fly("ardupilot-copter", items, speedup=MAX_SPEEDUP, timeout_s=25.0, wind_en=(0.0, -3.0), start_alt_m=110.0)
    assert reached_in_order(v)[-(len(items) - 1):] == list(range(1, len(items)))
    for k, (speed, (_, _, alt, frame)) in enumerate(legs):
        steady = leg_samples(v, 2 + 2 * k, settle_s=12.0)
        gs = mean(s.ground_speed_m_s for s in steady[: len(steady) * 2 // 3])  # before it slows for the loiter
        alt_amsl = alt + (HOME[2] if frame == FRAME_GLOBAL_RELATIVE_ALT else 0.0)
        print(f"leg {k + 1}: commanded {speed} m/s ground speed, flown {gs:.2f} m/s, altitude {steady[-1].alt_m:.1f} m "
              f"(item {alt_amsl} m)")
        assert gs == pytest.approx(speed, abs=0.6)
        assert steady[-1].alt_m == pytest.approx(alt_amsl, abs=3.0)


def test_in_real_time_the_telemetry_and_a_commanded_speed_go_through_mavlink():
    """Real time: GLOBAL_POSITION_INT reports the altitude flown (AMSL and above home), VFR_HUD the
    airspeed, and a DO_CHANGE_SPEED by COMMAND_LONG is accepted and flown; one outside the J3Cub's
    range is refused."""
    legs = [(25.0, (0.0, 3000.0, 80.0, FRAME_GLOBAL_RELATIVE_ALT))]
    items = mission(legs, radius_m=90.0, speed_type=0)
    seen = {}

    def during(v, veh, timing):
        t, msg = veh.recv_timed(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 3.0)
        seen["alt"], seen["rel"] = msg.alt / 1000.0, msg.relative_alt / 1000.0
        t, hud = veh.recv_timed(lambda m: m.get_type() == "VFR_HUD", 3.0)
        seen["airspeed"] = hud.airspeed
        ok = command_long(veh, MAV_CMD_DO_CHANGE_SPEED, [0.0, 28.0, -1.0], timing=timing, what="DO_CHANGE_SPEED")
        bad = command_long(veh, MAV_CMD_DO_CHANGE_SPEED, [0.0, 50.0, -1.0], timing=timing, what="DO_CHANGE_SPEED")
        seen["results"] = (ok.result, bad.result)
        time.sleep(3.0)
        seen["va"] = v.dynamics.va_cmd
        v.set_current(len(items) - 1)  # done: on to the loiter

    fly("ardupilot-plane", items, speedup=1.0, timeout_s=5.0, during=during, start_alt_m=110.0)
    assert seen["alt"] == pytest.approx(110.0, abs=3.0) and seen["rel"] == pytest.approx(70.0, abs=3.0)
    assert seen["airspeed"] == pytest.approx(25.0, abs=2.0)
    assert seen["results"] == (0, 4)  # ACCEPTED, FAILED (outside AIRSPEED_MIN..AIRSPEED_MAX)
    assert seen["va"] == 28.0


def test_a_wind_aware_plan_flown_by_j3cubs_passes_the_target_on_time(tmp_path):
    """Issue 20: planned for its wind and flown in it without ``coordinate``, each J3Cub passes over
    the target within 2 s of the planned time: the missions' leg speeds allow for the Cubs' turns
    (``flight.l1``; missions/short3-j3cub.toml gives their bank limit and L1 period)."""
    from cli_helpers import assert_exit, invoke
    from uavmission.cli import sim as sim_cli
    from uavmission.flight import UniformWind
    from uavmission.plandir import load_plan_doc

    root = Path(__file__).resolve().parent.parent
    text = (root / "missions" / "short3-j3cub.toml").read_text()
    scn = tmp_path / "cub-wind.toml"
    scn.write_text(text.replace("[de]", "[wind]\nspeed_m_s = 5.0\nfrom_deg = 270.0\n\n[de]", 1))
    plan = tmp_path / "plan"
    assert_exit(invoke("plan", scn, "-o", plan, "-q", "--no-images"), 0)
    doc = load_plan_doc(plan)
    assert doc.missions.turn_timing
    speedup = 25.0
    team = sim_cli._team(plan, "jsbsim", UniformWind.from_metar(5.0, 270.0), speedup, free_udp_port(), "freeze")
    for *_, v in team:
        v.dynamics.record = True
        v.__enter__()
    try:
        connect = [a for (_, _, _, port, _) in team for a in ("--connect", f"udpout:127.0.0.1:{port}")]
        assert_exit(invoke("upload", plan, *connect, "-q"), 0)
        assert_exit(invoke("start", plan, *connect), 0)
        last = {v.sysid: v.item_count(0) - 1 for *_, v in team}
        assert wait_until(lambda: all(v.current_seq >= last[v.sysid] for *_, v in team), 200.0 / speedup + 20, 0.05)
    finally:
        for *_, v in team:
            v.__exit__(None, None, None)
    man = {m.name: m for m in doc.missions.uavs}
    for (name, *_, v), u in zip(team, doc.uavs):
        samples = v.dynamics.samples
        t0 = next(s.sim_t_s for s in samples if s.seq >= man[name].start_seq)  # released
        tgt = u.waypoints[-1]
        k = math.cos(math.radians(tgt.lat_deg))

        def dist(s):
            return math.hypot((s.lat_deg - tgt.lat_deg) * 111_320.0, (s.lon_deg - tgt.lon_deg) * 111_320.0 * k)

        over = min((s for s in samples if s.sim_t_s >= t0), key=dist)
        late = over.sim_t_s - t0 - tgt.t_s
        print(f"{name}: over the target {dist(over):.1f} m, {late:+.2f} s against the planned {tgt.t_s:.2f} s")
        assert dist(over) < 15.0 and abs(late) <= 2.0, (name, late)
