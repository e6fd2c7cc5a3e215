"""The one flight model (uavmission.flight): the speed laws by hand, the
numba kernel's copy of the ramp law against it on random paths, the
missions' constant law, wind as ground speed, and timeline.csv in and out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uavmission.errors import TimelineFileError
from uavmission.flight import (Flight, Timeline, UniformWind, mean_leg_speeds, pair_separations, ramp_times_s,
                               read_timeline_csv)
from uavmission.frame import EnuFrame, GeoPoint
from uavmission.planner import _kernels


def random_paths(rng, n_uav=4, n_wp=6):
    wp = np.cumsum(rng.uniform(-2000.0, 2000.0, (n_uav, n_wp, 2)), axis=1)
    v = rng.uniform(9.0, 22.0, (n_uav, n_wp))
    return wp, v


def test_ramp_law_by_hand():
    # 300 m east from 10 to 20 m/s: T = 2 L / (va + vb) = 20 s; then 400 m north at 20 m/s: 20 s.
    f = Flight.ramp(np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 400.0]]), np.array([10.0, 20.0, 20.0]))
    np.testing.assert_allclose(f.t_s, [0.0, 20.0, 40.0])
    r = f.sample(np.array([10.0, 30.0]))
    # At 10 s: s = 10·10 + ½·0.5·10² = 125 m along, speed 15 m/s.
    np.testing.assert_allclose([r["east_m"][0], r["north_m"][0], r["speed_m_s"][0]], [125.0, 0.0, 15.0])
    np.testing.assert_allclose([r["east_m"][1], r["north_m"][1], r["leg"][1]], [300.0, 200.0, 1])


def test_numba_kernel_is_the_flight_model_on_random_paths():
    rng = np.random.default_rng(7)
    for _ in range(20):
        wp, v = random_paths(rng)
        n_uav, n_wp = v.shape
        seg_len, seg_dur, seg_acc, t_start = (np.empty((n_uav, n_wp - 1)) for _ in range(4))
        arrival = np.empty(n_uav)
        _kernels.leg_timing(wp, v, seg_len, seg_dur, seg_acc, t_start, arrival)
        L, T, t = ramp_times_s(wp, v)
        np.testing.assert_array_equal(seg_len, L)  # the same arithmetic: bit for bit
        np.testing.assert_array_equal(seg_dur, T)
        np.testing.assert_array_equal(t_start, t[:, :-1])
        np.testing.assert_array_equal(arrival, t[:, -1])
        out = np.empty(2)
        for j in range(n_uav):
            f = Flight.ramp(wp[j], v[j])
            times = np.sort(rng.uniform(0.0, arrival[j], 25))
            ref = f.sample(times)
            for i, tq in enumerate(times):
                leg = _kernels.position_at(j, tq, wp, v, seg_len, seg_dur, seg_acc, t_start, arrival, out)
                assert leg == ref["leg"][i]
                np.testing.assert_allclose(out, [ref["east_m"][i], ref["north_m"][i]], rtol=0, atol=1e-9)


def test_mean_speeds_keep_the_waypoint_times():
    rng = np.random.default_rng(3)
    wp, v = random_paths(rng, 1, 5)
    ramp = Flight.ramp(wp[0], v[0])
    mission = ramp.mean_speeds()
    np.testing.assert_array_equal(mission.t_s, ramp.t_s)
    L, T, speeds = mean_leg_speeds(wp[0], ramp.t_s)
    np.testing.assert_allclose(mission.v_cruise_m_s, speeds)
    # Flown at those constant speeds the UAV is on each waypoint at its planned time.
    at = mission.sample(ramp.t_s[:-1] + 1e-9)
    np.testing.assert_allclose(np.stack([at["east_m"], at["north_m"]], axis=1), wp[0, :-1], atol=1e-6)
    # Mid-leg the two differ by at most |vb - va| T / 8.
    mid = ramp.t_s[:-1] + 0.5 * T
    a, b = ramp.sample(mid), mission.sample(mid)
    gap = np.hypot(a["east_m"] - b["east_m"], a["north_m"] - b["north_m"])
    assert np.all(gap <= np.abs(np.diff(v[0])) * T / 8 + 1e-6)


def test_constant_law_with_an_acceleration_limit_by_hand():
    # 1000 m at 20 m/s from 10 m/s, 1 m/s²: 10 s and 150 m to speed up, then 850 m / 20 m/s = 42.5 s.
    f = Flight.constant(np.array([[0.0, 0.0], [1000.0, 0.0]]), np.array([20.0]), v_start_m_s=10.0,
                        accel_limit_m_s2=1.0)
    assert f.arrival_s == pytest.approx(52.5)
    r = f.sample(np.array([10.0, 20.0]))
    np.testing.assert_allclose(r["east_m"], [150.0, 350.0])
    np.testing.assert_allclose(r["speed_m_s"], [20.0, 20.0])
    # A leg too short to reach the speed ends during the change: 100 m from 10 m/s at 1 m/s².
    g = Flight.constant(np.array([[0.0, 0.0], [100.0, 0.0]]), np.array([20.0]), v_start_m_s=10.0,
                        accel_limit_m_s2=1.0)
    t = (-10.0 + math.sqrt(100.0 + 200.0)) / 1.0
    assert g.arrival_s == pytest.approx(t)
    assert g.v_end_m_s == pytest.approx(10.0 + t)


@pytest.mark.parametrize("wind, ground", [((5.0, 0.0), 20.0), ((-5.0, 0.0), 10.0), ((0.0, 5.0), math.sqrt(200.0))])
def test_wind_gives_the_ground_speed_along_each_leg(wind, ground):
    """15 m/s of airspeed on an eastbound leg: a tailwind adds, a headwind
    subtracts, a crosswind costs the crab angle."""
    f = Flight.constant(np.array([[0.0, 0.0], [1500.0, 0.0]]), np.array([15.0]), wind=UniformWind(*wind))
    assert f.arrival_s == pytest.approx(1500.0 / ground)
    calm = Flight.constant(np.array([[0.0, 0.0], [1500.0, 0.0]]), np.array([15.0]))
    assert calm.arrival_s == pytest.approx(100.0)


def test_track_rows_and_pair_separation():
    a = Flight.ramp(np.array([[0.0, 0.0], [1000.0, 0.0]]), np.array([10.0, 10.0]))
    b = Flight.ramp(np.array([[0.0, 300.0], [1000.0, 300.0]]), np.array([10.0, 10.0]))
    ta, tb = a.track(1.0), b.track(1.0)
    assert ta["t_s"].size == 101 and ta["t_s"][-1] == 100.0 and ta["leg"][-1] == 1
    seps = pair_separations([ta, tb], [None, None], np.array([5000.0, 0.0]), 100.0, 1.0, final_approach_s=[0.0, 0.0])
    assert len(seps) == 1
    np.testing.assert_allclose(seps[0].distance_m, 300.0)
    assert seps[0].t_s.size == 100 and not seps[0].exempt.any()
    assert seps[0].min_outside() == pytest.approx((300.0, 0))


def test_timeline_csv_round_trip(tmp_path):
    frame = EnuFrame(GeoPoint(37.2, 25.6, 0.0))
    flights = [Flight.ramp(np.array([[0.0, 0.0], [900.0, 400.0], [1500.0, -200.0]]), np.array([12.0, 18.0, 15.0])),
               Flight.ramp(np.array([[-800.0, 100.0], [1500.0, -200.0]]), np.array([14.0, 16.0]))]
    tl = Timeline.from_tracks(("u1", "u2"), [f.track(1.0) for f in flights]).with_geodetic(frame, np.array([60, 80]))
    path = tmp_path / "timeline.csv"
    path.write_text(tl.csv_text(), encoding="utf-8")
    back = read_timeline_csv(path, ("u1", "u2"), frame)
    assert len(back) == len(tl)
    for col in ("t_s", "east_m", "north_m", "alt_m", "speed_m_s"):
        np.testing.assert_allclose(getattr(back, col), getattr(tl, col), atol=5e-3)
    np.testing.assert_array_equal(back.uav, tl.uav)
    with pytest.raises(TimelineFileError, match="line 1: column"):
        bad = tmp_path / "bad.csv"
        bad.write_text("t_s,uav\n0,u1\n", encoding="utf-8")
        read_timeline_csv(bad, ("u1",), frame)


def test_crossing_the_terminal_zone_mid_route_is_not_exempt():
    """UAV a flies straight through the terminal zone on its first leg, then
    turns away and comes back; b holds 900 m south of the target meanwhile.
    While a is in the zone mid-route the pair breaks d_safe = 1250 m; only on
    a's final approach would the zone exempt it."""
    target = np.array([0.0, 0.0])
    a = Flight.ramp(np.array([[-4000.0, 0.0], [3000.0, 0.0], [3000.0, 4000.0], [0.0, 0.0]]),
                    np.array([20.0, 20.0, 20.0, 20.0]))
    b = Flight.ramp(np.array([[-50.0, -900.0], [50.0, -900.0]]), np.array([0.5, 0.5]))  # 200 s near (0, -900)
    ta, tb = a.track(1.0), b.track(1.0)
    new = pair_separations([ta, tb], [None, None], target, 722.0, 1.0, final_approach_s=[a.t_s[-2], b.t_s[-2]])[0]
    anyleg = pair_separations([ta, tb], [None, None], target, 722.0, 1.0, final_approach_s=[0.0, 0.0])[0]
    in_zone = np.hypot(*[np.interp(new.t_s, ta["t_s"], ta[c]) for c in ("east_m", "north_m")]) < 722.0
    close = new.distance_m < 1250.0
    assert np.any(close & in_zone)  # a passes within d_safe of b while inside the zone, mid-route
    assert not np.any(new.exempt & close)  # ...and that is not exempt
    assert new.min_outside()[0] < 1250.0
    assert np.any(anyleg.exempt & close)  # the old any-leg rule would have let it pass
