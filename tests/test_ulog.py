"""``uavmission validate --log`` on PX4 ULogs (``.ulg``), read with pyulog.

The ULogs are written here to the documented file format (``ulog_writer.py``,
PX4's message definitions) from the re-flown PX4 fixed-wing missions of paper
case 1 (planned and exported through the CLI once per module), one file per
vehicle as PX4 logs them, and validated alone or as a directory of them.
"""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from ulog_writer import (AIRSPEED_VALIDATED, MISSION_RESULT, SENSOR_GPS, VEHICLE_GLOBAL_POSITION,
                         VEHICLE_GLOBAL_POSITION_V1_10, sensor_gps, ulog_bytes, write_ulog)
from uavmission.cli.main import cli
from uavmission.errors import FlightLogError, LogClockWarning, LogDamagedWarning, LogMatchWarning
from uavmission.validate import ReflyModel, load_plan, read_flight_log, refly_plan, validate_plan_dir

REPO = Path(__file__).resolve().parent.parent
T_EPOCH_S = 1_700_000_000.0
BOOT_S = (100.0, 250.0, 50.0)  # each vehicle's time since boot at the start of its lead-in


def invoke(*args) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def px4_plan(tmp_path_factory) -> Path:
    """Paper case 1 planned and exported for PX4 fixed wings, as a user does it."""
    d = tmp_path_factory.mktemp("px4") / "case1"
    r = invoke("plan", REPO / "missions" / "paper-case1.toml", "-o", d, "-q", "--no-images")
    assert r.exit_code == 0, r.output
    r = invoke("export", d, "--vehicle", "px4-fixedwing")
    assert r.exit_code == 0, r.output
    return d


@pytest.fixture
def plan_dir(px4_plan, tmp_path) -> Path:
    dst = tmp_path / "case1"
    shutil.copytree(px4_plan, dst)
    return dst


_REFLOWN: dict = {}


def reflown(plan_dir: Path, rate_hz: float):
    """The plan and its re-flown missions (the copies of one plan directory fly alike: once)."""
    key = ((plan_dir / "plan.json").read_bytes(), rate_hz)
    if key not in _REFLOWN:
        plan = load_plan(plan_dir)
        _REFLOWN[key] = (plan, *refly_plan(plan, ReflyModel(dt_s=1.0 / rate_hz)))
    return _REFLOWN[key]


def flight_topics(plan_dir: Path, j: int, *, rate_hz: float = 5.0, lead_s: float = 20.0,
                  shift_east_m: float = 0.0, legacy: bool = False, gps_name: str = "vehicle_gps_position"):
    """UAV ``j``'s re-flown mission as PX4 logs it: (start time µs, [(topic, rows)]) on its boot
    clock (``BOOT_S[j]`` at the start of a ``lead_s`` lead-in towards its start point), GPS UTC
    time ``T_EPOCH_S`` at the coordinated start.  ``legacy``: the older vehicle_global_position
    with ``vel_n``/``vel_e`` (else the current one; the ground speed is then in the GPS topic)."""
    plan, tl, legs = reflown(plan_dir, rate_hz)
    u, tr, lg = plan.uavs[j], tl.of(j), legs[j]
    d = (lg.points_m[1] - lg.points_m[0]) / np.hypot(*(lg.points_m[1] - lg.points_m[0]))
    v0 = lg.speeds_m_s[0]
    tb = -np.arange(int(lead_s * rate_hz), 0, -1) / rate_hz
    t = np.concatenate([tb, tr["t_s"]])
    e = np.concatenate([lg.points_m[0, 0] + d[0] * v0 * tb, tr["east_m"]]) + shift_east_m
    n = np.concatenate([lg.points_m[0, 1] + d[1] * v0 * tb, tr["north_m"]])
    alt = np.concatenate([np.full(tb.size, lg.alt_m[0]), tr["alt_m"]])
    lat, lon = plan.frame.horizontal_to_geodetic(e, n)
    ve, vn = np.gradient(e, t), np.gradient(n, t)
    boot_us = np.round((BOOT_S[j] + lead_s + t) * 1e6).astype(np.int64)
    utc_us = np.round((T_EPOCH_S + t) * 1e6).astype(np.int64)
    if legacy:
        gpos = (VEHICLE_GLOBAL_POSITION_V1_10, dict(timestamp=boot_us, time_utc_usec=utc_us, lat=lat, lon=lon,
                                                    alt=alt, vel_n=vn, vel_e=ve, eph=0.5, epv=0.8))
    else:
        gpos = (VEHICLE_GLOBAL_POSITION, dict(timestamp=boot_us, timestamp_sample=boot_us - 3000, lat=lat, lon=lon,
                                              alt=alt, alt_ellipsoid=alt + 35.0, lat_lon_valid=np.ones(t.size),
                                              alt_valid=np.ones(t.size), eph=np.full(t.size, 0.5)))
    gps = (sensor_gps(gps_name) if gps_name != "vehicle_gps_position" else SENSOR_GPS,
           dict(timestamp=boot_us + 1000, timestamp_sample=boot_us, latitude_deg=lat, longitude_deg=lon,
                altitude_msl_m=alt, fix_type=np.full(t.size, 3), vel_m_s=np.hypot(ve, vn), vel_n_m_s=vn,
                vel_e_m_s=ve, vel_ned_valid=np.ones(t.size), timestamp_time_relative=np.full(t.size, -1000),
                time_utc_usec=utc_us, satellites_used=np.full(t.size, 12)))
    air = (AIRSPEED_VALIDATED, dict(timestamp=boot_us + 2000, true_airspeed_m_s=np.hypot(ve, vn),
                                    indicated_airspeed_m_s=np.hypot(ve, vn) * 0.98,
                                    calibrated_airspeed_m_s=np.hypot(ve, vn) * 0.98,
                                    airspeed_source=np.ones(t.size)))
    # mission_result as navigator publishes it: on each change of the current item (the start
    # waypoint, start_seq - 1, then the NAV_WAYPOINT of each leg), seq_reached the item just reached.
    wp_t = [0.0] + [float(tr["t_s"][np.argmin(np.hypot(tr["east_m"] - p[0], tr["north_m"] - p[1]))])
                    for p in lg.points_m[1:]]
    mt = [t[0]] + wp_t
    cur = [u.start_seq - 1] + [int(lg.nav_seq[min(k + 1, lg.n_leg)]) for k in range(len(wp_t))]
    reached = [-1] + [int(s) for s in lg.nav_seq]
    mres = (MISSION_RESULT, dict(timestamp=np.round((BOOT_S[j] + lead_s + np.array(mt)) * 1e6).astype(np.int64),
                                 seq_current=np.array(cur), seq_reached=np.array(reached),
                                 seq_total=np.full(len(mt), 11), valid=np.ones(len(mt)),
                                 mission_update_counter=np.ones(len(mt))))
    return int(boot_us[0]) - 500_000, [gpos, gps, air, mres]


def write_flight(plan_dir: Path, path: Path, j: int, *, params: dict | None = None, **kw) -> Path:
    start_us, topics = flight_topics(plan_dir, j, **kw)
    sysid = reflown(plan_dir, kw.get("rate_hz", 5.0))[0].uavs[j].sysid
    return write_ulog(path, start_us=start_us, topics=topics,
                      info={"sys_name": "PX4", "ver_hw": "PX4_SITL", "sys_uuid": f"uav{j}"},
                      params={"MAV_SYS_ID": sysid, "FW_AIRSPD_TRIM": 15.0} if params is None else params)


def write_fleet(plan_dir: Path, d: Path, **kw) -> Path:
    d.mkdir(exist_ok=True)
    for j in range(len(reflown(plan_dir, kw.get("rate_hz", 5.0))[0].uavs)):
        write_flight(plan_dir, d / f"log_{j}_2023-11-14-22-13-20.ulg", j, **kw)
    return d


# ---------------------------------------------------------------- the written file itself

def test_written_ulog_loads_in_pyulog_with_px4_names_and_types(plan_dir, tmp_path):
    from pyulog import ULog

    path = write_flight(plan_dir, tmp_path / "uav1.ulg", 0)
    u = ULog(str(path))
    assert not u.file_corruption
    assert u.initial_parameters["MAV_SYS_ID"] == 1 and u.msg_info_dict["sys_name"] == "PX4"
    names = {d.name for d in u.data_list}
    assert names == {"vehicle_global_position", "vehicle_gps_position", "airspeed_validated", "mission_result"}
    gp = u.get_dataset("vehicle_global_position").data
    fmt = dict((n, t) for t, _, n in u.message_formats["vehicle_global_position"].fields)
    assert (fmt["timestamp"], fmt["lat"], fmt["alt"], fmt["lat_lon_valid"]) == ("uint64_t", "double", "float", "bool")
    assert gp["lat"].dtype == np.float64 and gp["alt"].dtype == np.float32
    mr = u.get_dataset("mission_result").data
    assert mr["seq_reached"].dtype == np.int32 and mr["seq_current"].dtype == np.uint16
    assert mr["seq_reached"][0] == -1
    g = u.get_dataset("vehicle_gps_position").data
    assert g["time_utc_usec"][0] == int(round((T_EPOCH_S - 20.0) * 1e6))
    # what the reader takes is what pyulog reads
    s = read_flight_log(path).systems[1]
    np.testing.assert_array_equal(s.lat_deg, gp["lat"])
    np.testing.assert_allclose(s.t_boot_s, gp["timestamp"] * 1e-6)
    np.testing.assert_allclose(s.t_log_s - s.t_boot_s, T_EPOCH_S - BOOT_S[0] - 20.0, atol=1e-6)


# ---------------------------------------------------------------- flights against the plan

def test_fleet_of_ulogs_following_the_plan_validates(plan_dir, tmp_path):
    d = write_fleet(plan_dir, tmp_path / "logs")
    flog = read_flight_log(d)
    assert flog.kind == "ulog" and sorted(flog.systems) == [1, 2, 3]
    s = flog.systems[2]
    assert s.airspeed_m_s is not None and np.nanmax(s.airspeed_m_s) > 10.0
    assert set(s.current_seq) >= {0, 2} and s.reached_seq.size >= 5
    assert np.nanmax(np.abs(s.speed_m_s - s.airspeed_m_s)) < 0.5  # ground speed from the GPS velocity
    r = invoke("validate", plan_dir, "--log", d, "--json", "--no-plot")
    assert r.exit_code == 0, r.output
    report = validate_plan_dir(plan_dir, log_file=d)
    assert report.passed and report.source["kind"] == "ulog"
    # mission_result: the start waypoint reached (seq_reached) as the current item moved on to the first leg
    assert [rule for _, rule, _ in report.alignment.events] == ["MISSION_ITEM_REACHED, start pass"] * 3
    assert report.alignment.t0_s == pytest.approx(T_EPOCH_S, abs=1e-3)  # the GPS UTC clock
    for name in report.plan.names:
        assert report.uav(name).check("timing").passed


def test_single_ulog_validates_its_vehicle_and_misses_the_others(plan_dir, tmp_path):
    path = write_flight(plan_dir, tmp_path / "uav1.ulg", 0, legacy=True)  # vel_n / vel_e in the position topic
    with pytest.warns(LogMatchWarning) as caught:
        report = validate_plan_dir(plan_dir, log_file=path)
    assert sorted(str(w.message).split(": ")[-1] for w in caught if w.category is LogMatchWarning) == [
        "uav2 (system id 2) is not in the log", "uav3 (system id 3) is not in the log"]
    u1 = report.uav("uav1")
    assert all(c.passed for c in u1.checks), [c.message for c in u1.checks if not c.passed]
    assert report.uav("uav2").check("coverage").value is None and not report.passed
    assert invoke("validate", plan_dir, "--log", path, "--no-plot").exit_code == 3


def test_boot_clock_and_sensor_gps(plan_dir, tmp_path):
    d = write_fleet(plan_dir, tmp_path / "logs", gps_name="sensor_gps")
    report = validate_plan_dir(plan_dir, log_file=d, clock="boot")
    assert report.passed and report.alignment.clock == "boot"
    assert report.alignment.events[1][2] == pytest.approx(BOOT_S[1] + 20.0, abs=1e-3)


def test_flight_shifted_off_the_plan_fails_cross_track(plan_dir, tmp_path):
    d = tmp_path / "logs"
    write_fleet(plan_dir, d)
    write_flight(plan_dir, d / "log_1_2023-11-14-22-13-20.ulg", 1, shift_east_m=150.0)
    r = invoke("validate", plan_dir, "--log", d, "--no-plot")
    assert r.exit_code == 3, r.output
    report = validate_plan_dir(plan_dir, log_file=d)
    u2 = report.uav("uav2")
    xt = u2.check("cross_track")
    assert not xt.passed and 50.0 < xt.value <= 150.5  # 150 m east: its share across the legs
    for name in ("uav1", "uav3"):
        assert report.uav(name).check("cross_track").passed


def test_late_vehicle_fails_timing_and_arrival(plan_dir, tmp_path):
    d = write_fleet(plan_dir, tmp_path / "logs")
    start_us, topics = flight_topics(plan_dir, 2)
    late = 10_000_000  # uav3's GPS says its flight began 10 s after the others'
    topics[1][1]["time_utc_usec"] = topics[1][1]["time_utc_usec"] + late
    write_ulog(d / "log_2_2023-11-14-22-13-20.ulg", start_us=start_us, topics=topics, params={"MAV_SYS_ID": 3})
    report = validate_plan_dir(plan_dir, log_file=d)
    assert not report.uav("uav3").check("timing").passed and report.uav("uav1").check("timing").passed
    assert not next(c for c in report.fleet if c.check == "arrival_spread").passed


# ---------------------------------------------------------------- damaged files

def test_truncated_ulog_validates_what_it_holds(plan_dir, tmp_path):
    d = write_fleet(plan_dir, tmp_path / "logs")
    f = d / "log_0_2023-11-14-22-13-20.ulg"
    data = f.read_bytes()
    cut = len(data) // 2 + 7
    f.write_bytes(data[:cut])
    with pytest.warns(LogDamagedWarning, match=rf"cut off at byte {cut}: the message at byte \d+ is incomplete"):
        report = validate_plan_dir(plan_dir, log_file=d)
    assert report.source["stopped"] is not None and report.source["damaged_bytes"] > 0
    u = report.uav("uav1")
    assert not u.check("coverage").passed and np.isfinite(u.t_flown_s[:2]).all() and np.isnan(u.t_flown_s[-1])
    assert report.uav("uav2").check("coverage").passed
    r = invoke("validate", plan_dir, "--log", d, "--no-plot")
    assert r.exit_code == 3 and "LogDamagedWarning" in r.stderr and "Traceback" not in r.output


def test_damage_in_the_middle_is_skipped_to_the_next_sync(plan_dir, tmp_path):
    path = write_flight(plan_dir, tmp_path / "uav1.ulg", 0)
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 300] = b"\xee" * 300  # an unknown message type: pyulog searches the next sync message
    path.write_bytes(bytes(data))
    with pytest.warns(LogDamagedWarning, match="damaged data from byte"):
        flog = read_flight_log(path)
    s = flog.systems[1]
    full = read_flight_log(write_flight(plan_dir, tmp_path / "whole.ulg", 0)).systems[1]
    assert full.lat_deg.size - 20 < s.lat_deg.size < full.lat_deg.size  # read on after the damage
    assert s.t_boot_s[-1] == full.t_boot_s[-1]


def test_ulog_stopped_by_a_short_message_keeps_what_was_read(plan_dir, tmp_path):
    """pyulog ends its reading, silently, at a dropout message too short to hold its duration."""
    path = write_flight(plan_dir, tmp_path / "uav1.ulg", 0)
    data = path.read_bytes()
    mid = data.index(b"\x00S" + bytes([0x2F, 0x73]), len(data) // 2) - 1  # a sync message near the middle
    path.write_bytes(data[:mid] + b"\x01\x00O\x00" + data[mid:])  # 'O' with 1 byte of payload
    with pytest.warns(LogDamagedWarning, match=r"reading stopped at a damaged message before byte"):
        s = read_flight_log(path).systems[1]
    assert 0.3 < s.t_log_s.size / 1500 < 0.7


def test_ulog_without_positions_is_bad_input(plan_dir, tmp_path):
    _, topics = flight_topics(plan_dir, 0)
    path = write_ulog(tmp_path / "nopos.ulg", start_us=1, topics=topics[2:], params={"MAV_SYS_ID": 1})
    with pytest.raises(FlightLogError, match="no vehicle_global_position data"):
        read_flight_log(path)
    r = invoke("validate", plan_dir, "--log", path, "--no-plot")
    assert r.exit_code == 2 and "Traceback" not in r.output
    assert str(path) in r.stderr and "airspeed_validated, mission_result" in r.stderr
    d = tmp_path / "d"
    write_fleet(plan_dir, d)
    shutil.copy(path, d / "zz.ulg")
    assert invoke("validate", plan_dir, "--log", d, "--no-plot").exit_code == 2


def test_not_a_ulog_and_unreadable_ulog_are_bad_input(plan_dir, tmp_path):
    bad = tmp_path / "x.ulg"
    bad.write_bytes(b"not a ulog at all")
    r = invoke("validate", plan_dir, "--log", bad, "--no-plot")
    assert r.exit_code == 2 and "ULog magic" in r.stderr
    bad.write_bytes(b"ULog\x01\x12\x35\x01\x00")
    r = invoke("validate", plan_dir, "--log", bad, "--no-plot")
    assert r.exit_code == 2 and "header is cut off" in r.stderr and "Traceback" not in r.output
    empty = tmp_path / "empty"
    empty.mkdir()
    r = invoke("validate", plan_dir, "--log", empty, "--no-plot")
    assert r.exit_code == 2 and "without PX4 ULogs" in r.stderr


def test_pyulog_failure_part_way_keeps_what_came_before(plan_dir, tmp_path, monkeypatch):
    import pyulog

    path = write_flight(plan_dir, tmp_path / "uav1.ulg", 0)
    real = pyulog.ULog
    size = path.stat().st_size

    def flaky(fh, *a, **kw):
        if len(fh.getvalue()) == size:  # the whole file: fail half way, as on a damaged message
            fh.read(size // 2)
            raise ValueError("bad message")
        return real(fh, *a, **kw)

    monkeypatch.setattr(pyulog, "ULog", flaky)
    with pytest.warns(LogDamagedWarning, match=r"pyulog failed at byte \d+ \(ValueError: bad message\)"):
        s = read_flight_log(path).systems[1]
    assert 0.3 < s.t_log_s.size / 1500 < 0.7


def test_duplicate_system_ids_and_missing_utc(plan_dir, tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    write_flight(plan_dir, d / "a.ulg", 0, params={})
    write_flight(plan_dir, d / "b.ulg", 1, params={})
    with pytest.raises(FlightLogError, match=r"a.ulg and b.ulg are both system id 1 \(one has no MAV_SYS_ID"):
        read_flight_log(d)
    start_us, topics = flight_topics(plan_dir, 0)
    topics[1][1]["time_utc_usec"] = np.zeros_like(topics[1][1]["time_utc_usec"])  # no GPS time yet
    path = write_ulog(tmp_path / "noutc.ulg", start_us=start_us, topics=topics, params={"MAV_SYS_ID": 1})
    with pytest.warns(LogClockWarning, match="no GPS UTC time"):
        s = read_flight_log(path).systems[1]
    np.testing.assert_array_equal(s.t_log_s, s.t_boot_s)


def test_real_px4_ulog_is_read(shared_data, plan_dir):
    path = shared_data("logs", "sample_px4_events.ulg")
    flog = read_flight_log(path)
    s = flog.systems[1]  # MAV_SYS_ID = 1
    assert flog.kind == "ulog" and np.all(np.abs(s.lat_deg - 47.3977) < 0.01)  # PX4 SITL's home, Zurich
    assert s.t_log_s[0] == pytest.approx(1710773351.0, abs=60)  # 2024-03-18, from sensor_gps UTC
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogMatchWarning)
        r = invoke("validate", plan_dir, "--log", path, "--no-plot")
    assert r.exit_code == 2 and "no UAV of this plan in the log" in r.stderr and "km" in r.stderr
