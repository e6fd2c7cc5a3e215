"""The fixed wing's turns (``uavmission.flight.l1``) and the leg speeds that allow for them.

A plan's timeline turns on the spot; ArduPlane switches legs at its acceptance radius and turns
at its bank limit under L1.  What a user relies on: straight legs take L / v; a sharp corner
costs time, more with a tailwind into it; the exported airspeeds bring every pass, the target's
above all, back to the planned time within the firmware's speed limits, or a warning names the
UAV; ``validate`` re-flies the missions with the same allowance.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from uavmission.errors import TurnTimingWarning
from uavmission.flight import UniformWind, leg_airspeeds_m_s
from uavmission.flight.l1 import L1Turns, fly_l1, turn_compensated_airspeeds
from uavmission.missions.build import turn_timed_speeds
from uavmission.missions.profiles import PROFILES

CUB = L1Turns(roll_limit_deg=40.0, period_s=15.0)


def corner(turn_deg: float, leg_m: float = 1500.0) -> np.ndarray:
    """Start, a corner after ``leg_m`` east, and a point ``leg_m`` on at ``turn_deg`` to the right."""
    a = np.radians(-turn_deg)
    return np.array([[0.0, 0.0], [leg_m, 0.0], [leg_m + leg_m * np.cos(a), leg_m * np.sin(a)]])


def test_straight_legs_take_their_length_over_their_speed():
    pts = np.array([[0.0, 0.0], [1000.0, 0.0], [2500.0, 0.0]])
    passes = fly_l1(pts, np.array([20.0, 20.0]), np.full(3, 90.0), L1Turns(accel_m_s2=100.0))
    np.testing.assert_allclose(passes, [0.0, 50.0, 125.0], atol=0.05)
    # The next leg's speed takes over where the waypoint is reached: at its acceptance radius.
    passes = fly_l1(pts, np.array([20.0, 25.0]), np.full(3, 90.0), L1Turns(accel_m_s2=100.0))
    np.testing.assert_allclose(passes, [0.0, 910.0 / 20.0 + 90.0 / 25.0, 910.0 / 20.0 + 1590.0 / 25.0], atol=0.05)


@pytest.mark.parametrize("turn_deg", [60.0, 110.0, 150.0])
def test_a_sharp_corner_costs_time_and_a_tailwind_into_it_more(turn_deg):
    pts = corner(turn_deg)
    v = np.array([30.0, 30.0])
    calm = fly_l1(pts, v, np.full(3, 90.0), CUB)
    tail = fly_l1(pts, v, np.full(3, 90.0), CUB, UniformWind(east_m_s=6.0))
    head = fly_l1(pts, v, np.full(3, 90.0), CUB, UniformWind(east_m_s=-6.0))
    straight = 3000.0 / 30.0
    assert np.all(np.isfinite(calm)) and calm[1] < 1500.0 / 30.0  # switched early, at the acceptance radius
    if turn_deg >= 150.0:
        assert calm[2] > straight + 3.0  # the overshoot and the way back
    # A tailwind widens the ground-frame turn: later against its own straight-leg time.
    tail_straight = 1500.0 / 36.0 + 1500.0 / _gs(30.0, 6.0, turn_deg)
    head_straight = 1500.0 / 24.0 + 1500.0 / _gs(30.0, -6.0, turn_deg)
    assert tail[2] - tail_straight > head[2] - head_straight


def _gs(va: float, w_east: float, turn_deg: float) -> float:
    a = np.radians(-turn_deg)
    along, cross = w_east * np.cos(a), -w_east * np.sin(a)
    return along + np.sqrt(va * va - cross * cross)


def test_the_allowance_brings_every_pass_to_the_planned_time():
    pts = np.array([[0.0, 0.0], [1300.0, 200.0], [1900.0, 1300.0], [2600.0, -300.0], [1000.0, -1000.0]])
    t = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T) / 30.0)])
    wind = UniformWind.from_metar(5.0, 270.0)
    w_al, w_cr = wind.leg_components(pts)
    straight = leg_airspeeds_m_s(np.full(4, 30.0), w_al, w_cr)  # 30 m/s over the ground on each leg
    before = fly_l1(pts, straight, np.full(5, 90.0), CUB, wind)
    va, passes = turn_compensated_airspeeds(pts, t, straight, np.full(5, 90.0), (22.0, 36.0), CUB, wind)
    assert np.max(np.abs(before - t)) > 1.0
    np.testing.assert_allclose(passes, t, atol=0.1)
    assert va.min() >= 22.0 and va.max() <= 36.0
    np.testing.assert_allclose(fly_l1(pts, va, np.full(5, 90.0), CUB, wind), passes)  # what it claims


class _Uav:
    """A UavRecord's few fields that the speed allowance reads."""

    def __init__(self, pts, t):
        self.name, self.points_m, self.t_s = "u7", pts, t


def test_limits_that_cannot_hold_the_time_are_named_in_a_warning():
    pts = corner(150.0, 600.0)
    t = np.array([0.0, 20.0, 40.0])
    prof = PROFILES["arduplane"].with_overrides(speed_min_m_s=29.0, speed_max_m_s=31.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        va = turn_timed_speeds(_Uav(pts, t), prof, np.array([30.0, 30.0]), None)
    msgs = [str(w.message) for w in caught if issubclass(w.category, TurnTimingWarning)]
    assert len(msgs) == 1 and "u7" in msgs[0] and "29..31 m/s" in msgs[0], msgs
    assert va.max() == pytest.approx(31.0)


def test_profiles_model_the_turns_of_arduplane_only():
    assert PROFILES["arduplane"].turns == L1Turns(45.0, 17.0)
    assert all(PROFILES[p].turns is None for p in ("arducopter", "px4-fixedwing", "px4-multicopter"))
    with pytest.raises(ValueError, match="not modelled"):
        PROFILES["px4-fixedwing"].with_overrides(roll_limit_deg=30.0)


def _short_final(final_m: float) -> tuple[np.ndarray, np.ndarray]:
    """1500 m east, then a 130° turn onto a final leg of ``final_m``; planned at 30 m/s."""
    a = np.radians(-130.0)
    pts = np.array([[0.0, 0.0], [1500.0, 0.0], [1500.0 + final_m * np.cos(a), final_m * np.sin(a)]])
    return pts, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T) / 30.0)])


@pytest.mark.parametrize("final_m", [400.0, 600.0])
def test_a_short_final_leg_at_its_limit_still_passes_the_target_on_time(final_m):
    """The final leg at 36 m/s cannot make up the turn onto it: the leg before it is flown faster
    instead, so the target is passed on time and the corner a little early."""
    pts, t = _short_final(final_m)
    straight = np.array([30.0, 30.0])
    before = fly_l1(pts, straight, np.full(3, 90.0), CUB)
    va, passes = turn_compensated_airspeeds(pts, t, straight, np.full(3, 90.0), (22.0, 36.0), CUB)
    assert before[-1] - t[-1] > 2.0  # the turn costs seconds
    assert abs(passes[-1] - t[-1]) <= 0.1
    assert va[-1] == pytest.approx(36.0) and va[0] > 30.0 and va.max() <= 36.0
    assert passes[1] < t[1]  # the corner early: the time is made up before it
    np.testing.assert_allclose(fly_l1(pts, va, np.full(3, 90.0), CUB), passes)  # what it claims


def test_a_corner_passed_far_off_its_time_for_the_targets_sake_is_named():
    pts, t = _short_final(250.0)
    prof = PROFILES["arduplane"].with_overrides(speed_min_m_s=22.0, speed_max_m_s=36.0, roll_limit_deg=40.0,
                                                l1_period_s=15.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        turn_timed_speeds(_Uav(pts, t), prof, np.array([30.0, 30.0]), None)
    msgs = [str(w.message) for w in caught if issubclass(w.category, TurnTimingWarning)]
    assert msgs[0].startswith("u7: to pass the target on time") and "waypoint 1" in msgs[0], msgs
    # and, after so sharp a turn onto 250 m, it is still coming back onto the line at the target
    assert len(msgs) == 2 and msgs[1].startswith("u7: flown with its turns") and "m from the target" in msgs[1], msgs
