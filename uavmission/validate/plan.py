"""The plan under validation, and the parameters of validation.

:func:`load_plan` reads ``plan_dir/plan.json`` and its ``missions``
manifest into a :class:`ValidationPlan`: the ENU frame, the target
``(2,)``, ``d_safe``, the terminal radius, and one :class:`PlannedUav` per
UAV (system id, vehicle profile, mission file, planned ``waypoints_m``
``(n_wp, 2)`` and times ``t_s`` ``(n_wp,)``).  :class:`Thresholds` are the
limits of the checks (``None``: the plan's value); :class:`ReflyModel` is
the point-mass model that re-flies the mission files.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from ..errors import PlanDirError, TerrainError, ValidationInputError, ValidationWarning
from ..flight import UniformWind, as_wind
from ..frame import EnuFrame
from ..missions.profiles import PROFILES, VehicleProfile
from ..plandir import Manifest, ManifestUav, PlanDocument, load_plan_doc

__all__ = ["Thresholds", "ReflyModel", "PlannedUav", "ValidationPlan", "load_plan", "parse_wind"]


def _check_number(owner: str, name: str, v: float | None, *, positive: bool = False, allow_none: bool = True):
    if v is None:
        if allow_none:
            return
        raise ValidationInputError(f"{owner}: {name} is required")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or (positive and v == 0):
        allowed = "a number > 0" if positive else "a number >= 0"
        raise ValidationInputError(f"{owner}: {name} = {v!r}; allowed is {allowed}")


def parse_wind(text: str, key: str = "--wind") -> UniformWind:
    """``SPEED@FROM`` (m/s @ degrees clockwise from true north where it blows
    from, METAR-style: ``5@270`` is 5 m/s from the west, blowing towards
    +east) or ``calm`` → a :class:`~uavmission.flight.UniformWind`; a
    :class:`~uavmission.errors.ValidationInputError` naming the value and
    the allowed forms."""
    t = str(text).strip()
    if t.lower() == "calm":
        return UniformWind()
    speed_s, sep, from_s = t.partition("@")
    try:
        speed, frm = float(speed_s), float(from_s)
        if not sep:
            raise ValueError
    except ValueError:
        raise ValidationInputError(f"{key} {text!r}: expected SPEED@FROM, e.g. 5@270 (5 m/s from 270 degrees, "
                                   f"clockwise from true north, where it blows from), or calm") from None
    if not (math.isfinite(speed) and 0.0 <= speed <= 60.0):
        raise ValidationInputError(f"{key} {text!r}: speed {speed_s!r} m/s; allowed is 0 to 60")
    if not (math.isfinite(frm) and 0.0 <= frm <= 360.0):
        raise ValidationInputError(f"{key} {text!r}: direction {from_s!r}; allowed is 0 to 360 degrees (clockwise "
                                   f"from true north, where the wind blows from)")
    return UniformWind.from_metar(speed, frm)


@dataclass(frozen=True)
class Thresholds:
    """Limits of the checks.  ``None`` takes the value from the plan.

    Attributes
    ----------
    max_time_error_s : per-waypoint |flown − planned| time, seconds.
    max_cross_track_m : distance of the flown track from the planned path.
    max_arrival_spread_s : latest − earliest arrival at the target; default
        the scenario's ``arrival_tolerance_s`` (the plan's own spread if that
        is larger: a plan that was not coordinated is held to itself).
    min_separation_m : pair distance outside the terminal zone; default the
        plan's ``d_safe_m``.
    terminal_radius_m : pairs with a UAV this close to the target on its
        final approach are exempt; default the plan's ``terminal_radius_m``.
    min_obstacle_distance_m : horizontal distance (cell centre to cell
        centre) from the flown track to terrain at or above the flight
        altitude − vertical clearance; must be greater.  Default the
        scenario's ``margin_m``, so the check is "outside the grown
        obstacles", the planner's definition.
    max_alt_error_m : the altitude of every coordinated waypoint (of the
        mission file when re-flying, else flown at its pass) may be this much
        below the plan's ``alt_m``, or above it (above the target's layered
        altitude ``alt_m + target_layer_m × rank`` at the target).
    speed_tolerance_m_s : allowed excursion beyond the profile's speed limits.
    max_gap_s : longest time without a position in a recorded track.
    step_s : time step of the separation check; default the plan's ``dt_s``
        (the planner's own sampling of d_safe).
    match_radius_m : a log's system counts as the plan's UAV of that system
        id only when its track comes this close to the UAV's planned path.
    """

    max_time_error_s: float = 2.0
    max_cross_track_m: float = 50.0
    max_arrival_spread_s: float | None = None
    min_separation_m: float | None = None
    terminal_radius_m: float | None = None
    min_obstacle_distance_m: float | None = None
    max_alt_error_m: float = 5.0
    speed_tolerance_m_s: float = 0.5
    max_gap_s: float = 5.0
    step_s: float | None = None
    match_radius_m: float = 1000.0

    def __post_init__(self):
        for f in fields(self):
            _check_number("thresholds", f.name, getattr(self, f.name),
                          positive=f.name in ("step_s", "max_gap_s", "match_radius_m"),
                          allow_none=f.default is None)

    def resolved(self, plan: "ValidationPlan") -> "Thresholds":
        """A copy with every ``None`` replaced by the plan's value."""
        planned = [u.t_s[-1] for u in plan.uavs]
        spread = float(max(planned) - min(planned)) if planned else 0.0
        tolerance = plan.doc.scenario.resolved.coordination.arrival_tolerance_s
        return replace(
            self,
            max_arrival_spread_s=(max(spread, tolerance) if self.max_arrival_spread_s is None
                                  else self.max_arrival_spread_s),
            min_separation_m=plan.d_safe_m if self.min_separation_m is None else self.min_separation_m,
            terminal_radius_m=plan.terminal_radius_m if self.terminal_radius_m is None else self.terminal_radius_m,
            min_obstacle_distance_m=(plan.margin_m if self.min_obstacle_distance_m is None
                                     else self.min_obstacle_distance_m),
            step_s=plan.dt_s if self.step_s is None else self.step_s,
        )


@dataclass(frozen=True)
class ReflyModel:
    """The point-mass model that flies the mission files.

    Each leg is flown at the speed of the DO_CHANGE_SPEED in force (set when
    the leg begins).  ``accel_limit_m_s2``: the speed changes at most this
    fast (default: at once).  ``turn_radius_m`` (fixed-wing profiles only):
    the heading turns at most ``v / r``; the vehicle switches to the next leg
    at the waypoint's acceptance radius (item param 2) or where a turn of
    that radius joins the next leg, whichever is farther, and tracks the leg
    line with a look-ahead of one radius.  Without it the track has sharp
    corners at the waypoints.  ``dt_s``: time step of the timeline (default
    the plan's ``dt_s``); the turn model integrates at ``substep_s``.
    """

    accel_limit_m_s2: float | None = None
    turn_radius_m: float | None = None
    dt_s: float | None = None
    substep_s: float = 0.05

    def __post_init__(self):
        for name in ("accel_limit_m_s2", "turn_radius_m", "dt_s", "substep_s"):
            _check_number("re-fly model", name, getattr(self, name), positive=True)


@dataclass(frozen=True, eq=False)
class PlannedUav:
    """One UAV of the plan, with its mission file.

    ``waypoints_m`` ``(n_wp, 2)`` and ``t_s`` ``(n_wp,)`` are the planned
    east/north and times of start, free waypoints and target (plan.json).
    """

    rank: int
    name: str
    sysid: int
    profile: VehicleProfile
    mission_path: Path | None
    start_seq: int
    alt_m: float
    home_alt_m: float
    waypoints_m: np.ndarray
    t_s: np.ndarray
    run_out_m: float = 0.0  # the manifest's: its missions' run-out beyond the target (0: none)

    @property
    def n_leg(self) -> int:
        return int(self.t_s.size - 1)

    @property
    def arrival_s(self) -> float:
        return float(self.t_s[-1])


@dataclass(frozen=True, eq=False)
class ValidationPlan:
    """What validation needs of a plan directory (see :func:`load_plan`)."""

    plan_dir: Path
    doc: PlanDocument
    name: str
    frame: EnuFrame
    uavs: tuple[PlannedUav, ...]
    target_m: np.ndarray  # (2,)
    d_safe_m: float
    terminal_radius_m: float
    dt_s: float
    margin_m: float
    vertical_clearance_m: float
    scenario_file: Path | None = None
    target_layer_m: float = 0.0  # the manifest's: the target of UAV rank r is r × this above alt_m
    # The wind the re-fly flies in (None: calm air); default the plan's own (plan.json wind).
    wind: UniformWind | None = None

    @property
    def planned_wind(self) -> UniformWind | None:
        """The wind the plan was made for (plan.json ``wind``; None: calm)."""
        return self.doc.planned_wind

    def target_alt_m(self, u: PlannedUav) -> float:
        """The altitude (AMSL) the exporter gives UAV ``u``'s target: layered
        upwards by ``target_layer_m × rank`` from the team's highest flight
        altitude (``uavmission.mission.build_missions``)."""
        if self.target_layer_m <= 0:
            return u.alt_m
        return max(v.alt_m for v in self.uavs) + self.target_layer_m * u.rank

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.uavs)

    def scenario(self):
        """The resolved scenario recorded in ``plan.json`` (``scenario.resolved``)."""
        from ..scenario import LoadedScenario, resolve

        where = f"{self.plan_dir / 'plan.json'}: scenario.resolved"
        path = self.scenario_file
        if path is None and self.doc.scenario.file is not None:
            path = Path(self.doc.scenario.file)
        return resolve(LoadedScenario(self.doc.scenario.resolved, path,
                                      where if path is None else f"{where} (from {path})"))

    def terrain(self):
        """The scenario's terrain, rebuilt (:func:`uavmission.terrain.build_terrain`)."""
        from ..terrain import build_terrain

        sc = self.scenario()
        try:
            terrain = build_terrain(sc)
        except TerrainError as exc:
            raise TerrainError(f"{exc}; a relative GeoTIFF path is read against the scenario file "
                               f"(plan.json scenario.file); give it with --scenario FILE") from None
        shape = self.doc.terrain.shape
        if tuple(shape) != tuple(terrain.shape):
            warnings.warn(f"{self.plan_dir / 'plan.json'}: the terrain was planned on a {shape[0]}x{shape[1]} grid, "
                          f"rebuilt it is {terrain.shape[0]}x{terrain.shape[1]}: the DEM changed?",
                          ValidationWarning, stacklevel=2)
        return terrain


def _profile(mu: ManifestUav, manifest: Manifest, where: str) -> VehicleProfile:
    if mu.profile not in PROFILES:
        raise PlanDirError(f"{where}: profile = {mu.profile!r}; known profiles: {', '.join(PROFILES)}")
    prof = PROFILES[mu.profile]
    p = manifest.profile
    if p.name == mu.profile:
        # The manifest records the limits the missions were built with (overrides included).
        changed = {k: getattr(p, k) for k in ("speed_min_m_s", "speed_max_m_s", "acceptance_radius_m",
                                              "loiter_radius_m", "roll_limit_deg", "l1_period_s")
                   if getattr(p, k) is not None and getattr(p, k) != getattr(prof, k)}
        if changed:
            prof = prof.with_overrides(**changed)
    if not manifest.turn_timing:  # straight-leg speeds: re-flown without the turn allowance
        prof = replace(prof, roll_limit_deg=None, l1_period_s=None)
    return prof


def load_plan(plan_dir: str | Path, *, mission_format: str | None = None,
              scenario_file: str | Path | None = None, wind: UniformWind | None = None) -> ValidationPlan:
    """Read ``plan_dir/plan.json`` and its ``missions`` manifest (through
    :mod:`uavmission.plandir`).

    ``mission_format`` ("plan" or "waypoints") picks the mission file of
    each UAV; default its ``.plan`` when the manifest lists one, else its
    ``.waypoints``.  ``scenario_file`` replaces ``scenario.file`` (where a
    relative GeoTIFF path is read from).  ``wind``: the wind to re-fly in
    (default, None: the plan's; ``UniformWind()`` for calm air).
    """
    plan_dir = Path(plan_dir)
    if mission_format not in (None, "plan", "waypoints"):
        raise ValidationInputError(f"mission format {mission_format!r}: allowed are plan, waypoints")
    doc = load_plan_doc(plan_dir)
    pj = plan_dir / "plan.json"
    man = doc.require_missions(plan_dir)
    uavs = []
    for rank, mu in enumerate(man.uavs):
        where = f"{pj}: missions.uavs[{rank}]"
        if mu.start_seq < 1:
            raise PlanDirError(f"{where}: start_seq = {mu.start_seq!r}; expected the item number (>= 1) of the "
                               f"first leg's DO_CHANGE_SPEED")
        fmt = mission_format or ("plan" if mu.files.get("plan") else "waypoints")
        fname = mu.files.get(fmt)
        if not fname:
            raise PlanDirError(f"{where}: files.{fmt} is not listed (listed: {', '.join(mu.files) or 'none'}); "
                               f"export that format with `uavmission export {plan_dir}`")
        pu = doc.uav(mu.name)
        home_alt = mu.home.alt_m if mu.home.alt_m is not None else pu.home_alt_m
        uavs.append(PlannedUav(rank, mu.name, mu.sysid, _profile(mu, man, where), plan_dir / fname, mu.start_seq,
                               pu.alt_m, home_alt, pu.points_m, pu.t_s, float(mu.run_out_m)))
    flight = doc.scenario.resolved.flight
    return ValidationPlan(
        plan_dir=plan_dir, doc=doc, name=doc.scenario.name or plan_dir.name, frame=doc.enu_frame(),
        uavs=tuple(uavs), target_m=doc.target_m, d_safe_m=doc.d_safe_m, terminal_radius_m=doc.terminal_radius_m,
        dt_s=doc.dt_s, margin_m=flight.margin_m, vertical_clearance_m=flight.vertical_clearance_m,
        scenario_file=None if scenario_file is None else Path(scenario_file), target_layer_m=man.target_layer_m,
        wind=doc.planned_wind if wind is None else as_wind(wind))
