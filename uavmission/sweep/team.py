"""What a sweep needs of a plan directory: :class:`Team`.

Everything comes through the public readers: ``plan.json`` and its missions
manifest by :func:`uavmission.plandir.load_plan_doc` (via
:func:`uavmission.validate.load_plan`), the coordinator's schedules by
:func:`uavmission.coordinate.schedule.schedules_of` (the same objects
``coordinate`` flies), the limits by :meth:`uavmission.validate.Thresholds.resolved`
and the terrain as ``validate`` rebuilds it.  The mission layout (which leg
flies which DO_CHANGE_SPEED) is the manifest's ``leg_speeds_m_s``; no
sequence number is assumed.

Per-UAV arrays are padded to the longest mission: ``L`` legs, ``L + 1``
waypoints; ``n_leg[j]`` says how many are real.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..coordinate.schedule import UavSchedule, schedules_of
from ..errors import PlanDirError
from ..validate import Thresholds, load_plan

__all__ = ["Team", "load_team"]

# Turn-rate defaults when the sweep gives none (vehicles.flying.PointMass's 25 deg/s for a fixed wing).
FIXED_WING_TURN_DEG_S = 25.0
MULTICOPTER_TURN_DEG_S = 90.0


@dataclass(frozen=True, eq=False)
class Team:
    """The plan as the fast-time model flies it (shapes: ``J`` UAVs, ``L`` legs)."""

    plan_dir: Path
    name: str
    names: tuple[str, ...]
    schedules: tuple[UavSchedule, ...]
    profile: str                 # the manifest's vehicle profile
    fixed_wing: bool
    points_m: np.ndarray         # (J, L + 1, 2) ENU; padding repeats the target
    t_s: np.ndarray              # (J, L + 1) planned times from the common start (0); padding repeats the last
    n_leg: np.ndarray            # (J,) int
    leg_speeds_m_s: np.ndarray   # (J, L) the missions' DO_CHANGE_SPEED per leg (manifest); padding 0
    speed_min_m_s: np.ndarray    # (J,)
    speed_max_m_s: np.ndarray    # (J,)
    speed_type: np.ndarray       # (J,) DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed
    acceptance_radius_m: float   # the profile's (what the schedules and the vehicles use by default)
    run_out_m: np.ndarray        # (J,) the missions' run-out beyond the target (manifest; 0: none)
    run_out_point_m: np.ndarray  # (J, 2) where it ends, on the final leg's line (the target without one)
    alt_m: np.ndarray            # (J,) flight altitude AMSL
    target_m: np.ndarray         # (2,)
    planned_wind: tuple[float, float] | None  # (east, north) m/s the plan was made for; None: calm
    # The limits the three probabilities are against (validate's, resolved for this plan).
    arrival_tolerance_s: float
    d_safe_m: float
    terminal_radius_m: float
    vertical_clearance_m: float
    speed_tolerance_m_s: float
    # The terrain: highest elevation within each cell, +inf where blocked (off the map counts as solid).
    terrain_top_m: np.ndarray    # (ny, nx)
    terrain_east0_m: float
    terrain_north0_m: float
    terrain_cell_m: float

    @property
    def n_uav(self) -> int:
        return len(self.names)

    @property
    def last_wp(self) -> np.ndarray:
        """``(J,)`` index of the last waypoint flown to, counted like legs (the run-out's is ``n_leg``)."""
        return self.n_leg + (self.run_out_m > 0)

    @property
    def planned_arrival_s(self) -> float:
        return float(max(s.arrival_s for s in self.schedules))

    @property
    def deadline_s(self) -> float:
        """When a run gives up on a UAV that has not arrived (the live coordinator's default deadline)."""
        a = self.planned_arrival_s
        return a + max(60.0, 0.5 * a)


def _pad(rows: list[np.ndarray], width: int, fill_last: bool) -> np.ndarray:
    out = []
    for r in rows:
        r = np.asarray(r, dtype=float)
        pad = np.repeat(r[-1:], width - r.shape[0], axis=0) if fill_last else np.zeros((width - r.shape[0],) + r.shape[1:])
        out.append(np.concatenate([r, pad], axis=0))
    return np.stack(out)


def load_team(plan_dir: str | Path, terrain=None) -> Team:
    """Read ``plan_dir`` (a :class:`~uavmission.errors.PlanDirError` names what is wrong)."""
    plan_dir = Path(plan_dir)
    vp = load_plan(plan_dir)
    doc = vp.doc
    schedules = tuple(schedules_of(doc, plan_dir))
    man = doc.require_missions(plan_dir)
    leg_speeds = []
    for mu, s in zip(man.uavs, schedules):
        if len(mu.leg_speeds_m_s) != s.n_leg:
            raise PlanDirError(f"{plan_dir / 'plan.json'}: missions.uavs[{mu.name}].leg_speeds_m_s has "
                               f"{len(mu.leg_speeds_m_s)} speeds; its plan has {s.n_leg} legs")
        leg_speeds.append(np.asarray(mu.leg_speeds_m_s, dtype=float))
    n_wp = max(s.points_m.shape[0] for s in schedules)
    run_out = np.array([s.run_out_m for s in schedules], dtype=float)
    ends = []
    for s, r in zip(schedules, run_out):
        d = s.points_m[-1] - s.points_m[-2]  # missions.build: the run-out on the line of the final leg
        ends.append(s.points_m[-1] + (d / float(np.hypot(*d)) * r if r > 0 else 0.0))
    th = Thresholds().resolved(vp)
    if terrain is None:
        terrain = vp.terrain()
    top = np.asarray(terrain.elevation_m if terrain.peak_m is None else terrain.peak_m, dtype=float)
    top = np.where(terrain.blocked, np.inf, top)
    wind = doc.planned_wind
    prof = man.profile
    return Team(
        plan_dir=plan_dir, name=vp.name, names=tuple(s.name for s in schedules), schedules=schedules,
        profile=prof.name, fixed_wing=prof.speed_type == 0,
        points_m=_pad([s.points_m for s in schedules], n_wp, True), t_s=_pad([s.t_s for s in schedules], n_wp, True),
        n_leg=np.array([s.n_leg for s in schedules], dtype=np.int64),
        leg_speeds_m_s=_pad(leg_speeds, n_wp - 1, False),
        speed_min_m_s=np.array([s.speed_min_m_s for s in schedules]),
        speed_max_m_s=np.array([s.speed_max_m_s for s in schedules]),
        speed_type=np.array([s.speed_type for s in schedules], dtype=np.int64),
        acceptance_radius_m=float(prof.acceptance_radius_m), run_out_m=run_out, run_out_point_m=np.array(ends),
        alt_m=np.array([doc.uav(n).alt_m for n in (s.name for s in schedules)], dtype=float),
        target_m=np.asarray(doc.target_m, dtype=float),
        planned_wind=None if wind is None else (float(wind.east_m_s), float(wind.north_m_s)),
        arrival_tolerance_s=float(th.max_arrival_spread_s), d_safe_m=float(th.min_separation_m),
        terminal_radius_m=float(th.terminal_radius_m), vertical_clearance_m=float(vp.vertical_clearance_m),
        speed_tolerance_m_s=float(th.speed_tolerance_m_s), terrain_top_m=top,
        terrain_east0_m=float(terrain.east0_m), terrain_north0_m=float(terrain.north0_m),
        terrain_cell_m=float(terrain.cell_m))


def default_turn_rate_deg_s(team: Team) -> float:
    return FIXED_WING_TURN_DEG_S if team.fixed_wing else MULTICOPTER_TURN_DEG_S


def finite_or(v: float, default: float) -> float:
    return v if math.isfinite(v) else default
