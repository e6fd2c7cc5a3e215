"""Where each UAV stands against its planned schedule, and the speed that
brings it back onto the common arrival time (no I/O: the live loop in
:mod:`.live` feeds it what the vehicles report).

The plan fixes, for UAV ``j``, its waypoints ``points_m (n_wp, 2)`` (ENU, start
first, target last) and the times ``t_s (n_wp,)`` at which it passes them; the
missions fly each leg at one constant ground speed (leg length / planned leg
duration, :func:`uavmission.flight.mean_leg_speeds`), so the planned time of
a point on leg ``k`` at fraction ``f`` of its length is
``t_s[k] + f (t_s[k+1] − t_s[k])``.

**Progress.** A position (and the leg the vehicle reports flying, from
MISSION_CURRENT) is projected on that leg: along-track distance ``s`` and
the planned time ``t_plan(s)``.  The ETA error is ``t_now − t_plan``:
positive means late.

**Command.** What is left is flown straight to the end of the current leg
(the autopilot switches legs at its acceptance radius and cuts the corner),
then along the planned legs to the vehicle's closest approach to the target
point, its arrival: over the target when the mission has a run-out beyond
it (the vehicle flies on through), else at the acceptance circle, where it
turns away (:attr:`UavSchedule.arrival_offset_m`).  Each leg left starts from the speed that flies
its planned ground speed in the wind the vehicle meets (an airspeed for
fixed wing, :func:`uavmission.flight.leg_airspeeds_m_s`); all are moved one
common fraction of the way towards the top or bottom limit, found by
bisection so that the arrival is the common time ``T`` (the planner's
re-timing, in flight).  The current leg's speed is the command; a fraction
at its bound says the schedule cannot be kept from here, and
:meth:`UavSchedule.window` gives the arrivals that can.

**Wind.** :class:`WindEstimator` takes the ground velocity and the airspeed
along the heading a vehicle reports (GLOBAL_POSITION_INT, VFR_HUD) and
keeps a smoothed wind vector; until it has seen enough it answers the
plan's wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..flight import UniformWind, leg_airspeeds_m_s
from ..flight import leg_ground_speeds_m_s as ground_speeds_in_wind
from ..plandir import ManifestUav, PlanDocument, UavRecord

__all__ = ["UavSchedule", "SpeedCommand", "WindEstimator", "schedules_of"]


@dataclass(frozen=True)
class SpeedCommand:
    """What the coordinator asks of one UAV at one instant."""

    leg: int                 # 0-based leg it flies
    eta_error_s: float       # t_now − t_plan: positive = late
    ground_speed_m_s: float  # the ground speed that arrives on time
    speed_m_s: float         # the DO_CHANGE_SPEED value (airspeed for fixed wing), within limits
    saturated: bool          # the limit cut it: the schedule cannot be kept from here


@dataclass(frozen=True, eq=False)
class UavSchedule:
    """One UAV's planned schedule and the layout of its mission."""

    name: str
    sysid: int
    points_m: np.ndarray     # (n_wp, 2) ENU, start .. target
    t_s: np.ndarray          # (n_wp,) planned time at each waypoint
    start_seq: int           # mission seq of leg 0's DO_CHANGE_SPEED
    speed_min_m_s: float
    speed_max_m_s: float
    airspeed: bool           # DO_CHANGE_SPEED holds airspeed (fixed wing) or ground speed
    speed_type: int          # DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed
    # The vehicle takes a waypoint as reached up to this far before it (the item's acceptance
    # radius) and switches to the next leg there.
    acceptance_radius_m: float = 0.0
    # The mission's run-out beyond the target (0: none, missions.build): with one the vehicle flies
    # on over the target, so its arrival, the closest approach to the target point, is at the
    # target; without one it turns away at the acceptance circle, and its arrival is there.
    run_out_m: float = 0.0

    @property
    def n_leg(self) -> int:
        return self.points_m.shape[0] - 1

    @property
    def arrival_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def leg_lengths_m(self) -> np.ndarray:
        return np.hypot(*np.diff(self.points_m, axis=0).T)

    @property
    def leg_ground_speeds_m_s(self) -> np.ndarray:
        return self.leg_lengths_m / np.diff(self.t_s)

    def target_seq(self) -> int:
        """Mission seq of the NAV_WAYPOINT at the target."""
        return self.start_seq + 2 * self.n_leg - 1

    def leg_of_seq(self, seq: int) -> int | None:
        """The leg a vehicle flies while its current item is ``seq`` (None
        before the coordinated legs; ``n_leg`` once past the target)."""
        if seq < self.start_seq:
            return None
        return min((seq - self.start_seq) // 2, self.n_leg)

    def waypoint_of_seq(self, seq: int) -> int | None:
        """The plan's waypoint index a reached NAV_WAYPOINT ``seq`` stands for."""
        if seq == self.start_seq - 1:
            return 0
        k = seq - self.start_seq
        if k >= 1 and k % 2 == 1 and (k + 1) // 2 <= self.n_leg:
            return (k + 1) // 2
        return None

    def progress(self, east_m: float, north_m: float, leg: int) -> tuple[float, float]:
        """``(fraction of leg done in [0, 1], planned time at that point)``."""
        k = int(min(max(leg, 0), self.n_leg - 1))
        a, b = self.points_m[k], self.points_m[k + 1]
        d = b - a
        ll = float(d @ d)
        f = 0.0 if ll <= 0 else float(np.clip(((east_m - a[0]) * d[0] + (north_m - a[1]) * d[1]) / ll, 0.0, 1.0))
        return f, float(self.t_s[k] + f * (self.t_s[k + 1] - self.t_s[k]))

    @property
    def arrival_offset_m(self) -> float:
        """How far before the target point the vehicle's closest approach to it is: 0 with a
        run-out, else its acceptance radius (where it turns away)."""
        return 0.0 if self.run_out_m > 0 else self.acceptance_radius_m

    def reported_arrival_s(self) -> float:
        """The planned time of this UAV's closest approach to the target point (its arrival: over
        the target with a run-out, at the acceptance circle without one)."""
        return self.arrival_s - self.arrival_offset_m / float(self.leg_ground_speeds_m_s[-1])

    def _remaining_legs(self, east_m: float, north_m: float, k: int, wind: UniformWind | None):
        """Legs ``k..`` from here: lengths still to fly (straight to the end of
        leg ``k``, then the planned legs, the last one to the closest approach
        to the target, :attr:`arrival_offset_m`), the wind along and across each, and the speed (airspeed in
        ``wind`` for fixed wing) that flies each at its planned ground speed;
        each ``(n_leg - k,)``."""
        pts = np.vstack([[east_m, north_m], self.points_m[k + 1:]])
        lengths = np.hypot(*np.diff(pts, axis=0).T)
        lengths[-1] = max(lengths[-1] - self.arrival_offset_m, 0.0)
        planned_gs = self.leg_ground_speeds_m_s[k:]
        if self.airspeed and wind is not None and not wind.calm:
            along, cross = wind.leg_components(self.points_m[k:])
            planned = leg_airspeeds_m_s(planned_gs, along, cross)
            planned = np.where(np.isfinite(planned), planned, self.speed_min_m_s)
        else:
            along = cross = np.zeros_like(planned_gs)
            planned = planned_gs
        return lengths, along, cross, np.clip(planned, self.speed_min_m_s, self.speed_max_m_s)

    def _profile(self, planned: np.ndarray, along, cross, alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """Speeds moved a fraction ``alpha`` of the way to the top (``alpha`` > 0)
        or bottom (< 0) limit, and their ground speeds."""
        hi, lo = self.speed_max_m_s, self.speed_min_m_s
        speed = planned + alpha * (hi - planned) if alpha >= 0 else planned + alpha * (planned - lo)
        if self.airspeed:
            gs = ground_speeds_in_wind(speed, along, cross)
            gs = np.where(np.isfinite(gs) & (gs > 0.1), gs, 0.1)  # cannot hold the track: barely moves
        else:
            gs = speed
        return speed, gs

    def _arrival(self, t_now_s: float, legs, alpha: float) -> float:
        lengths, along, cross, planned = legs
        return t_now_s + float(np.sum(lengths / self._profile(planned, along, cross, alpha)[1]))

    def window(self, t_now_s: float, east_m: float, north_m: float, leg: int,
               wind: UniformWind | None) -> tuple[float, float]:
        """The earliest and latest arrival (closest approach to the target) this UAV
        can still make, at its top and bottom speed on every leg left."""
        legs = self._remaining_legs(east_m, north_m, int(min(max(leg, 0), self.n_leg - 1)), wind)
        return self._arrival(t_now_s, legs, 1.0), self._arrival(t_now_s, legs, -1.0)

    def _keep_schedule(self, t_now_s, east_m, north_m, k, wind, shift_s, legs) -> tuple[float, float] | None:
        """``(speed, ground speed)`` that reaches the end of leg ``k`` (where the
        autopilot switches, at its acceptance radius) at its planned time
        shifted by ``shift_s``: on schedule at every waypoint, the team keeps
        the separations the plan proved.  None on the last leg, within 2 s of
        the switch, or beyond the limits (then the arrival alone is aimed at)."""
        if k >= self.n_leg - 1:
            return None
        gs_plan = float(self.leg_ground_speeds_m_s[k])
        r = self.acceptance_radius_m
        to_switch = max(float(np.hypot(*(self.points_m[k + 1] - (east_m, north_m)))) - r, 0.0)
        left = self.t_s[k + 1] - r / gs_plan + shift_s - t_now_s
        if left < 2.0:
            return None
        gs = to_switch / left
        if self.airspeed and wind is not None and not wind.calm:
            speed = float(leg_airspeeds_m_s(np.array([gs]), legs[1][:1], legs[2][:1])[0])
        else:
            speed = gs
        if not (math.isfinite(speed) and self.speed_min_m_s <= speed <= self.speed_max_m_s):
            return None
        return speed, gs

    def command(self, t_now_s: float, east_m: float, north_m: float, leg: int, wind: UniformWind | None,
                arrival_s: float | None = None) -> SpeedCommand:
        """The speed that brings this UAV to its closest approach to the target
        at ``arrival_s`` (default: when its plan has it there) from
        where it is now: every leg left is moved one common fraction of the
        way from its planned speed towards its top or bottom limit (as the
        planner's re-timing does), the fraction found by bisection; the
        current leg's speed is the command."""
        k = int(min(max(leg, 0), self.n_leg - 1))
        T = self.reported_arrival_s() if arrival_s is None else arrival_s
        _, t_plan = self.progress(east_m, north_m, k)
        legs = self._remaining_legs(east_m, north_m, k, wind)
        on_time = self._keep_schedule(t_now_s, east_m, north_m, k, wind, T - self.reported_arrival_s(), legs)
        if on_time is not None:
            return SpeedCommand(k, t_now_s - t_plan, on_time[1], on_time[0], False)
        T = max(T, t_now_s + 0.5)  # half a second: the least the control counts on
        early, late = self._arrival(t_now_s, legs, 1.0), self._arrival(t_now_s, legs, -1.0)
        if early >= T:
            alpha, saturated = 1.0, early > T + 0.25
        elif late <= T:
            alpha, saturated = -1.0, late < T - 0.25
        else:
            a_lo, a_hi = -1.0, 1.0
            for _ in range(40):
                a = 0.5 * (a_lo + a_hi)
                if self._arrival(t_now_s, legs, a) > T:
                    a_lo = a  # too late: faster
                else:
                    a_hi = a
            alpha, saturated = 0.5 * (a_lo + a_hi), False
        speed, gs = self._profile(legs[3], legs[1], legs[2], alpha)
        return SpeedCommand(k, t_now_s - t_plan, float(gs[0]), float(speed[0]), saturated)


def schedules_of(doc: PlanDocument, plan_dir: str | Path = "PLAN_DIR") -> list[UavSchedule]:
    """Every UAV's schedule, from ``plan.json`` and its missions manifest
    (a :class:`~uavmission.errors.PlanDirError` if it has none)."""
    by_name: dict[str, UavRecord] = {u.name: u for u in doc.uavs}
    return [_schedule(by_name[m.name], m, doc) for m in doc.require_missions(plan_dir).uavs]


def _schedule(u: UavRecord, m: ManifestUav, doc: PlanDocument) -> UavSchedule:
    prof = doc.missions.profile
    fixed_wing = prof.speed_type == 0  # DO_CHANGE_SPEED type 0: the autopilot holds airspeed
    return UavSchedule(
        name=u.name, sysid=u.sysid, points_m=np.asarray(u.points_m, dtype=float),
        t_s=np.asarray(u.t_s, dtype=float) - float(u.t_s[0]), start_seq=m.start_seq,
        speed_min_m_s=float(prof.speed_min_m_s), speed_max_m_s=float(prof.speed_max_m_s),
        airspeed=fixed_wing, speed_type=int(prof.speed_type), acceptance_radius_m=float(prof.acceptance_radius_m),
        run_out_m=float(m.run_out_m))


class WindEstimator:
    """A smoothed wind vector from ground velocity minus air velocity.

    ``update(ground_e, ground_n, airspeed, heading_deg)``: heading clockwise
    from true north (as MAVLink reports it).  ``wind()`` answers the prior
    (the plan's wind, or calm) until ``min_samples`` samples came in."""

    def __init__(self, prior: UniformWind | None, *, time_constant_s: float = 8.0, min_samples: int = 3):
        self.prior = prior
        self.tau_s = time_constant_s
        self.min_samples = min_samples
        self.n = 0
        self._e = 0.0 if prior is None else prior.east_m_s
        self._n = 0.0 if prior is None else prior.north_m_s
        self._last_t: float | None = None

    def update(self, t_s: float, ground_e: float, ground_n: float, airspeed_m_s: float, heading_deg: float) -> None:
        if not all(math.isfinite(v) for v in (ground_e, ground_n, airspeed_m_s, heading_deg)):
            return
        h = math.radians(heading_deg)
        we = ground_e - airspeed_m_s * math.sin(h)
        wn = ground_n - airspeed_m_s * math.cos(h)
        if self.n == 0:
            self._e, self._n = we, wn
        else:
            dt = 1.0 if self._last_t is None else max(t_s - self._last_t, 0.0)
            a = 1.0 - math.exp(-dt / self.tau_s)
            self._e += a * (we - self._e)
            self._n += a * (wn - self._n)
        self._last_t = t_s
        self.n += 1

    def wind(self) -> UniformWind | None:
        if self.n < self.min_samples:
            return self.prior
        return UniformWind(round(self._e, 3), round(self._n, 3))
