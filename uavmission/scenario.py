"""Scenario files: TOML, validated with pydantic, resolved into the ENU frame.

:func:`load_scenario` reads a file and returns a :class:`Scenario` (the
validated document, as written) and :func:`resolve` turns it into a
:class:`ResolvedScenario` whose points are all ENU metres.  Every error is a
:class:`~uavmission.errors.ScenarioError` whose message names the file, the
key, the value and what is allowed.  See README.md for the format.
"""

from __future__ import annotations

import math
import re
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (AllowInfNan, BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator,
                      model_validator)

from .errors import ScenarioError
from .frame import EnuFrame, GeoPoint
from .schema_messages import format_errors

DEFAULT_SCENARIO = "paper-case1"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# Strict, finite scalars: "60" is not 60, true is not 1, and NaN or infinity is
# never a number (NaN would pass every comparison-based check by failing it).
Real = Annotated[float, Strict(), AllowInfNan(False)]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Text = Annotated[str, Strict()]
#: Largest horizontal distance (m) any key may give: a 2,000 km square.
MAX_DISTANCE_M = 1.0e6
DEFAULT_MARGIN_FRACTION = 0.05  # default separation_margin_m, as a share of d_safe_m
#: The free waypoints a scenario with ``free_waypoints = "auto"`` is assumed to need
#: until the planner has chosen (the work estimate, and the problem the start and
#: target are checked on).
AUTO_FREE_WAYPOINTS_ESTIMATE = 8
#: The firmware's default waypoint acceptance radius of each ``[mission] profile`` (WP_RADIUS,
#: NAV_ACC_RAD; the same values as ``missions.profiles``): the planner keeps the gates that far
#: and more outside the terminal zone, since a vehicle turns for its final leg that early.
ACCEPTANCE_RADIUS_M = {"arduplane": 90.0, "arducopter": 2.0, "px4-fixedwing": 10.0, "px4-multicopter": 10.0}
#: Highest and lowest altitude (m above sea level) a UAV may fly at.
ALT_RANGE_M = (-500.0, 20_000.0)
#: Highest speed (m/s) a UAV may be given.
MAX_SPEED_M_S = 300.0
#: A name that is one safe file-name component: letters, digits, ``_ . -``, not
#: starting with a dot (so never ``.`` or ``..``).
SAFE_NAME = r"^[A-Za-z0-9_-][A-Za-z0-9_.-]*$"


def _interval(v: tuple[float, float], what: str = "") -> tuple[float, float]:
    lo, hi = v
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError("bounds must be finite numbers")
    if lo > hi:
        raise ValueError(f"empty interval: low {lo} is above high {hi}; write [low, high] with low <= high")
    return (float(lo), float(hi))


Interval = tuple[Real, Real]


class PointSpec(_Strict):
    """A horizontal point in ENU metres or in WGS 84 degrees (not both)."""

    east_m: Real | None = Field(default=None, ge=-MAX_DISTANCE_M, le=MAX_DISTANCE_M)
    north_m: Real | None = Field(default=None, ge=-MAX_DISTANCE_M, le=MAX_DISTANCE_M)
    lat_deg: Real | None = Field(default=None, ge=-90, le=90)
    lon_deg: Real | None = Field(default=None, ge=-180, le=180)

    @model_validator(mode="after")
    def _one_form(self):
        enu = (self.east_m is not None, self.north_m is not None)
        geo = (self.lat_deg is not None, self.lon_deg is not None)
        if all(enu) and not any(geo):
            return self
        if all(geo) and not any(enu):
            return self
        raise ValueError("give either east_m and north_m, or lat_deg and lon_deg (exactly one pair)")


class OriginSpec(_Strict):
    lat_deg: Real = Field(gt=-90, lt=90)
    lon_deg: Real = Field(ge=-180, le=180)
    alt_m: Real = Field(default=0.0, ge=ALT_RANGE_M[0], le=ALT_RANGE_M[1])


class FrameSpec(_Strict):
    origin: OriginSpec


class Constants(_Strict):
    a: Real = Field(ge=-1e6, le=1e6)
    b: Real = Field(ge=-1e6, le=1e6)
    c: Real = Field(ge=-1e6, le=1e6)
    d: Real = Field(ge=-1e6, le=1e6)
    e: Real = Field(ge=-1e6, le=1e6)
    f: Real = Field(ge=-1e6, le=1e6)
    g: Real = Field(ge=-1e6, le=1e6)


class SyntheticTerrainSpec(_Strict):
    source: Literal["synthetic"]
    side_m: Real = Field(gt=0, le=2 * MAX_DISTANCE_M)
    cells: Int = Field(ge=8, le=4096)  # planning allows 2048 (check_work, terrain.MAX_GRID_CELLS)
    domain: Interval = (-6.0, 6.0)
    sea_level: Real = Field(default=0.0, ge=-1e3, le=1e3, description="level of eq. (20)'s surface that is the sea")
    height_scale_m: Real = Field(default=100.0, gt=0, le=10_000)
    constants: Constants

    @field_validator("domain")
    @classmethod
    def _domain(cls, v):
        lo, hi = _interval(v)
        if lo == hi:
            raise ValueError("empty interval: low equals high")
        if max(abs(lo), abs(hi)) > 1e3:
            raise ValueError("the domain of eq. (20) must lie within [-1000, 1000]")
        return (lo, hi)


class GeoTiffTerrainSpec(_Strict):
    """A GeoTIFF DEM.  ``outside``: what ENU cells off the DEM's footprint are;
    ``nodata``: what nodata/NaN pixels are ("obstacle" or "sea")."""

    source: Literal["geotiff"]
    path: Text = Field(min_length=1, max_length=4096)
    cell_m: Real | None = Field(default=None, ge=0.1, le=1e5)
    extent_m: tuple[Real, Real, Real, Real] | None = None
    # Nothing is known off the DEM: an obstacle unless the scenario says sea.
    outside: Literal["obstacle", "sea"] = "obstacle"
    # Real coastal DEMs (REMA, the project's own) store the sea as nodata.
    nodata: Literal["obstacle", "sea"] = "sea"

    @field_validator("extent_m")
    @classmethod
    def _extent(cls, v):
        if v is not None and not (v[2] > v[0] and v[3] > v[1]):
            raise ValueError("extent_m is [west, south, east, north] with east > west and north > south")
        if v is not None and max(abs(x) for x in v) > MAX_DISTANCE_M:
            raise ValueError(f"extent_m must lie within +-{MAX_DISTANCE_M:.0f} m of the origin")
        return v


TerrainSpec = Annotated[Union[SyntheticTerrainSpec, GeoTiffTerrainSpec], Field(discriminator="source")]


class FlightSpec(_Strict):
    alt_m: Real = Field(ge=ALT_RANGE_M[0], le=ALT_RANGE_M[1], description="flight altitude, metres above sea level")
    vertical_clearance_m: Real = Field(default=0.0, ge=0, le=10_000)
    margin_m: Real = Field(default=0.0, ge=0, le=1e5)


class PathSpec(_Strict):
    # "auto": the constructive planner chooses the fewest that hold every UAV's route.
    free_waypoints: Union[Annotated[Int, Field(ge=1, le=50)], Literal["auto"]] = 3
    seg_length_m: Interval
    seg_angle_deg: Interval = (-30.0, 30.0)

    @field_validator("seg_length_m")
    @classmethod
    def _len(cls, v):
        lo, hi = _interval(v)
        if lo <= 0.0 or hi > MAX_DISTANCE_M:  # planning needs at least 1 m (check_work)
            raise ValueError(f"segment lengths must lie within (0, {MAX_DISTANCE_M:.0f}] m; got [{lo}, {hi}]")
        return (lo, hi)

    @field_validator("seg_angle_deg")
    @classmethod
    def _ang(cls, v):
        lo, hi = _interval(v)
        if lo < -180 or hi > 180:
            raise ValueError("relative turn angles must lie within [-180, 180] degrees")
        return (lo, hi)


class CoordinationSpec(_Strict):
    d_safe_m: Real = Field(ge=1.0, le=1e5)
    terminal_radius_m: Real | None = Field(default=None, ge=0, le=1e5)
    dt_s: Real = Field(default=1.0, ge=0.001, le=60)
    time_on_target: Bool = True  # re-time the legs after optimisation (refine.py)
    # The latest minus the earliest arrival a plan may have (else `plan` exits 1).
    arrival_tolerance_s: Real = Field(default=1.0, ge=0, le=3600)
    # Planned clearance above d_safe on the routes (the constructive planner); None: 5 % of d_safe.
    separation_margin_m: Real | None = Field(default=None, ge=0, le=1e5)

    @property
    def margin_m(self) -> float:
        """The planned clearance above d_safe: ``separation_margin_m``, default 5 % of ``d_safe_m``."""
        return DEFAULT_MARGIN_FRACTION * self.d_safe_m if self.separation_margin_m is None else self.separation_margin_m


class CostSpec(_Strict):
    # Defaults make w2*f2 and w4*f4 dominate: a feasible plan costs about
    # 10 or less, an obstacle hit costs over 1000, a time step under d_safe 100.
    # Bounded so that the weighted sum of the terms never overflows a float.
    w1: Real = Field(default=1.0, ge=0, le=1e6)
    w2: Real = Field(default=10.0, ge=0, le=1e6)
    w3: Real = Field(default=8.0, ge=0, le=1e6)
    w4: Real = Field(default=100.0, ge=0, le=1e6)
    w5: Real = Field(default=300.0, ge=0, le=1e6)
    obstacle_sample_penalty: Real = Field(default=1.0, ge=0, le=1e6)
    obstacle_path_penalty: Real = Field(default=100.0, ge=0, le=1e6)


class DESpec(_Strict):
    # Planning allows at most 2000 (check_work): the mutation draws its donors from an
    # (NP, NP) array of random keys.  The wider bounds here are what a recorded plan may hold.
    population: Int = Field(default=50, ge=4, le=100_000)
    F: Real = Field(default=1.05, gt=0, le=2)
    Cr: Real = Field(default=0.85, ge=0, le=1)
    generations: Int = Field(default=200, ge=0, le=1_000_000)
    seed: Int = Field(default=0, ge=0)
    # "constructive" (default): a plan feasible by construction (planner/construct.py),
    # refined by the DE below; "retime": the paper's DE until an individual is feasible, then every trial
    # vector re-timed so the team arrives together whenever its paths allow (the
    # DE then searches geometry); "paper": the paper's DE as published.
    algorithm: Literal["constructive", "retime", "paper"] = "constructive"
    # The default algorithm runs the DE again (from a seed derived from `seed`) while its
    # plan is not coordinated, at most this many times.
    restarts: Int = Field(default=5, ge=0, le=20)


class UavSpec(_Strict):
    name: Text = Field(min_length=1, max_length=64, pattern=SAFE_NAME)
    sysid: Int = Field(ge=1, le=255)
    start: PointSpec
    speed_initial_m_s: Real = Field(gt=0, le=MAX_SPEED_M_S)
    speed_final_m_s: Real = Field(gt=0, le=MAX_SPEED_M_S)
    speed_min_m_s: Real = Field(ge=0.1, le=MAX_SPEED_M_S)
    speed_max_m_s: Real = Field(ge=0.1, le=MAX_SPEED_M_S)
    first_angle_deg: Interval | None = None
    alt_m: Real | None = Field(default=None, ge=ALT_RANGE_M[0], le=ALT_RANGE_M[1])

    @field_validator("first_angle_deg")
    @classmethod
    def _first(cls, v):
        if v is None:
            return v
        lo, hi = _interval(v)
        if hi - lo > 360 or max(abs(lo), abs(hi)) > 720:
            raise ValueError("the interval must span at most 360 degrees, within [-720, 720]")
        return (lo, hi)

    @model_validator(mode="after")
    def _speeds(self):
        if self.speed_min_m_s > self.speed_max_m_s:
            raise ValueError(
                f"speed_min_m_s = {self.speed_min_m_s} is above speed_max_m_s = {self.speed_max_m_s}; "
                "need speed_min_m_s <= speed_max_m_s"
            )
        for key in ("speed_initial_m_s", "speed_final_m_s"):
            val = getattr(self, key)
            if not (self.speed_min_m_s <= val <= self.speed_max_m_s):
                raise ValueError(
                    f"{key} = {val} is outside [speed_min_m_s, speed_max_m_s] = "
                    f"[{self.speed_min_m_s}, {self.speed_max_m_s}]"
                )
        return self


class MissionSpec(_Strict):
    """How ``plan`` writes the missions (``export`` options override these)."""

    profile: Literal["arduplane", "arducopter", "px4-fixedwing", "px4-multicopter"] = "arduplane"
    # AMSL: every plan has a terrain model behind it (eq. (20) or a DEM), whose heights
    # are AMSL; "rel" (above home) is right only where home is at the planned height.
    alt_frame: Literal["rel", "amsl"] = "amsl"
    end_action: Literal["loiter", "rtl", "none"] = "loiter"
    takeoff: Bool = False
    run_out: Bool = True  # a waypoint beyond the target on the final approach line (missions.build)
    turn_timing: Bool = True  # fixed-wing leg speeds allow for the turns (missions.build, flight.l1)
    roll_limit_deg: Real | None = Field(default=None, ge=5, le=80)  # ArduPlane LIM_ROLL_CD, NAVL1_PERIOD
    l1_period_s: Real | None = Field(default=None, ge=1, le=100)
    target_layer_m: Real = Field(default=20.0, ge=0, le=500)  # altitude step between UAVs at the target
    formats: list[Literal["plan", "waypoints", "geojson"]] = Field(
        default_factory=lambda: ["plan", "waypoints", "geojson"], min_length=1)
    speed_min_m_s: Real | None = Field(default=None, gt=0, le=MAX_SPEED_M_S)
    speed_max_m_s: Real | None = Field(default=None, gt=0, le=MAX_SPEED_M_S)
    acceptance_radius_m: Real | None = Field(default=None, gt=0, le=10_000)
    loiter_radius_m: Real | None = Field(default=None, ge=0, le=100_000)


class WindSection(_Strict):
    """``[wind]``: a constant wind over the area (a field may follow).

    ``from_deg`` is the direction the wind blows *from*, degrees clockwise from
    true north, as in METAR (270: a west wind, blowing towards +east).  Use
    :meth:`uavmission.flight.UniformWind.from_metar` for the ENU vector."""

    speed_m_s: Real = Field(ge=0, le=60, description="wind speed over the ground, m/s")
    from_deg: Real = Field(ge=0, le=360, description="direction it blows from, deg clockwise from true north")


class Scenario(_Strict):
    """A scenario document as written (points not yet resolved to ENU)."""

    name: Text | None = Field(default=None, min_length=1, max_length=64, pattern=SAFE_NAME)
    description: Text = Field(default="", max_length=10_000)
    frame: FrameSpec
    terrain: TerrainSpec
    flight: FlightSpec
    target: PointSpec
    path: PathSpec
    coordination: CoordinationSpec
    cost: CostSpec = CostSpec()
    de: DESpec = DESpec()
    mission: MissionSpec = MissionSpec()
    wind: WindSection | None = None  # None: calm air
    uav: list[UavSpec] = Field(min_length=1, max_length=64)

    @model_validator(mode="after")
    def _unique(self):
        for key in ("name", "sysid"):
            seen: dict[Any, int] = {}
            for i, u in enumerate(self.uav):
                val = getattr(u, key)
                if val in seen:
                    raise ValueError(f"uav[{i}].{key} = {val!r} repeats uav[{seen[val]}].{key}; each UAV needs its own {key}")
                seen[val] = i
        return self

    @model_validator(mode="after")
    def _wind_below_airspeeds(self):
        # An airspeed above the wind speed holds any track and makes headway on it.
        if self.wind is not None:
            for i, u in enumerate(self.uav):
                if u.speed_min_m_s <= self.wind.speed_m_s:
                    raise ValueError(
                        f"wind.speed_m_s = {self.wind.speed_m_s:g} is not below uav[{i}] ({u.name!r}).speed_min_m_s = "
                        f"{u.speed_min_m_s:g}: a UAV at its bottom airspeed could not hold a track into the wind; "
                        f"allowed is wind.speed_m_s < {min(v.speed_min_m_s for v in self.uav):g} m/s")
        return self


@dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario with the file it came from."""

    doc: Scenario
    path: Path | None  # None for a built-in scenario read from the package
    label: str  # how error messages name the file

    @property
    def name(self) -> str:
        return self.doc.name or (self.path.stem if self.path else DEFAULT_SCENARIO)

    def error(self, key: str, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.label}: {key}: {msg}")

    def with_settings(self, **sections: dict[str, Any]) -> "LoadedScenario":
        """The same scenario with some keys of its sections replaced, e.g.
        ``with_settings(de={"algorithm": "paper"})`` (the values are validated)."""
        update = {}
        for name, changes in sections.items():
            section = getattr(self.doc, name)
            raw = {**section.model_dump(), **changes}
            try:
                update[name] = type(section).model_validate(raw)
            except ValidationError as exc:  # e.g. an option that overrides a key
                raise ScenarioError(format_errors(self.label, exc, raw, root=type(section), prefix=name)) from None
        return replace(self, doc=self.doc.model_copy(update=update))


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped in the package (the paper's cases)."""
    root = resources.files("uavmission") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_scenario(path: str | Path | None = None) -> LoadedScenario:
    """Read and validate a scenario file; ``None`` reads the built-in default."""
    if path is None:
        res = resources.files("uavmission") / "scenarios" / f"{DEFAULT_SCENARIO}.toml"
        return _parse(res.read_text(encoding="utf-8"), None, f"<built-in {DEFAULT_SCENARIO}>")
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{p}: no such scenario file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{p}: is a directory, not a scenario file (.toml)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{p}: cannot read scenario file: {exc}") from None
    return _parse(text, p, str(p))


def parse_scenario(text: str, label: str = "<string>") -> LoadedScenario:
    """Validate scenario TOML text (relative paths resolve against the cwd)."""
    return _parse(text, None, label)


#: Most dots a key or table header of a scenario may hold (its tables nest three deep).
MAX_KEY_DOTS = 32
_KEY_CHARS = r"[A-Za-z0-9_\-.\"' \t]+"
_HEADER = re.compile(rf"^\s*\[\[?({_KEY_CHARS})\]\]?\s*(?:#.*)?$")
_KEY = re.compile(rf"^\s*({_KEY_CHARS})=")


def check_key_depth(text: str, label: str, allowed: str = "a scenario's keys are at most a few levels deep "
                    "(e.g. terrain.constants.a)", error: type[Exception] = ScenarioError) -> None:
    """Refuse a key or ``[table]`` header dotted absurdly deep before TOML reads it (minutes, or no memory left)."""
    for i, line in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line) or _KEY.match(line)  # not a value's continuation line (an array of floats)
        key = m.group(1) if m else ""
        if key.count(".") > MAX_KEY_DOTS:
            raise error(f"{label}: line {i}: a key dotted {key.count('.') + 1} levels deep; {allowed}")


def read_toml(text: str, label: str, *, error: type[Exception] = ScenarioError,
              deep: str = "a scenario has tables of tables at most", **depth) -> dict:
    """``text`` as TOML, its keys' depth checked first (:func:`check_key_depth`); an ``error`` naming ``label``."""
    check_key_depth(text, label, error=error, **depth)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{label}: TOML syntax error: {exc}") from None
    except RecursionError:
        raise error(f"{label}: TOML nested too deeply; {deep}") from None


def _parse(text: str, path: Path | None, label: str) -> LoadedScenario:
    raw = read_toml(text, label)
    try:
        doc = Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(format_errors(label, exc, raw, root=Scenario)) from None
    return LoadedScenario(doc, path, label)


# --------------------------------------------------------------------------
# Resolution into the ENU frame


@dataclass(frozen=True, eq=False)
class ResolvedScenario:
    """A scenario whose points are ENU metres, with the derived defaults.

    Array attributes have shape ``(n_uav,)`` or ``(n_uav, 2)`` (east, north).
    """

    loaded: LoadedScenario
    frame: EnuFrame
    target_m: np.ndarray  # (2,)
    starts_m: np.ndarray  # (n_uav, 2)
    alt_m: np.ndarray  # (n_uav,) flight altitude AMSL per UAV
    first_angle_deg: np.ndarray  # (n_uav, 2) bounds
    #: The final-approach zone: pairs with a UAV inside it on its final leg are exempt from d_safe
    #: (the scenario's ``terminal_radius_m``, default d_safe / (2 sin(pi / N)), the paper's).
    terminal_radius_m: float
    #: Where the constructive planner lays its N approach slots: the scenario's ``terminal_radius_m``,
    #: default (d_safe + planned margin) / (2 sin(pi / N)), so N final approaches at the zone's edge
    #: are the margin more than d_safe apart whatever their timing (the paper's DE: the zone itself).
    approach_radius_m: float = math.nan

    def __post_init__(self):
        if math.isnan(self.approach_radius_m):
            object.__setattr__(self, "approach_radius_m", self.terminal_radius_m)

    @property
    def doc(self) -> Scenario:
        return self.loaded.doc

    @property
    def name(self) -> str:
        return self.loaded.name

    @property
    def n_uav(self) -> int:
        return len(self.doc.uav)

    def geotiff_path(self) -> Path:
        spec = self.doc.terrain
        assert isinstance(spec, GeoTiffTerrainSpec)
        p = Path(spec.path).expanduser()
        if not p.is_absolute() and self.loaded.path is not None:
            p = self.loaded.path.parent / p
        return p


def default_terminal_radius_m(d_safe_m: float, n_uav: int) -> float:
    """Radius at which ``n_uav`` UAVs spread uniformly around the target are
    exactly ``d_safe_m`` apart: the chord ``2 R sin(pi / N) = d_safe``."""
    if n_uav < 2:
        return 0.0
    return d_safe_m / (2.0 * math.sin(math.pi / n_uav))


def resolve(loaded: LoadedScenario) -> ResolvedScenario:
    """Resolve lat/lon points into the ENU frame and fill derived defaults."""
    doc = loaded.doc
    o = doc.frame.origin
    frame = EnuFrame(GeoPoint(o.lat_deg, o.lon_deg, o.alt_m))

    def enu(p: PointSpec) -> tuple[float, float]:
        if p.east_m is not None:
            return (float(p.east_m), float(p.north_m))
        e, n = frame.horizontal_to_enu(p.lat_deg, p.lon_deg)
        return (float(e), float(n))

    target = np.array(enu(doc.target))
    starts = np.array([enu(u.start) for u in doc.uav], dtype=float).reshape(-1, 2)
    alts = np.array([doc.flight.alt_m if u.alt_m is None else u.alt_m for u in doc.uav], dtype=float)
    first = []
    for i, u in enumerate(doc.uav):
        if u.first_angle_deg is not None:
            first.append(u.first_angle_deg)
        else:
            # Default: within 90 degrees either side of the bearing to the target.
            d = target - starts[i]
            b = math.degrees(math.atan2(d[1], d[0]))
            first.append((b - 90.0, b + 90.0))
        dist = float(np.hypot(*(target - starts[i])))
        if dist <= 0.0:
            raise loaded.error(f"uav[{i}] ({u.name!r}).start", "the start point is the target; a UAV needs a distance to fly")
    r = r_slots = doc.coordination.terminal_radius_m
    if r is None:
        r = default_terminal_radius_m(doc.coordination.d_safe_m, len(doc.uav))
        # The slots' ring holds N approaches d_safe plus the planned margin apart (the paper's DE:
        # d_safe alone, as published), so the margin holds outside it, final approaches included.
        margin = 0.0 if doc.de.algorithm == "paper" else doc.coordination.margin_m
        r_slots = default_terminal_radius_m(doc.coordination.d_safe_m + margin, len(doc.uav))
    check_work(loaded, target, starts)
    return ResolvedScenario(loaded, frame, target, starts, alts, np.array(first, dtype=float), float(r),
                            float(r_slots))


#: Most time steps the simulated flights may take, summed over the UAVs (the
#: timeline holds one row per UAV and step; about 70 bytes a row).
MAX_TIMELINE_ROWS = 5_000_000
#: Most numbers a DE population may hold (population x design variables).
MAX_POPULATION_VALUES = 5_000_000
#: Largest DE population (the mutation's donor keys are an (NP, NP) array).
MAX_POPULATION = 2000
#: Most cells a side of the synthetic terrain (the grid limit, ``terrain.MAX_GRID_CELLS``).
MAX_CELLS_A_SIDE = 2048


def free_waypoints_of(doc: Scenario) -> int:
    """``path.free_waypoints``, or the estimate while it is ``"auto"``."""
    k = doc.path.free_waypoints
    return AUTO_FREE_WAYPOINTS_ESTIMATE if k == "auto" else int(k)


def longest_flight_s(doc: Scenario, target_m: np.ndarray, starts_m: np.ndarray) -> np.ndarray:
    """An upper bound on each UAV's flight time (shape ``(n_uav,)``): its longest
    possible path (every free segment at its longest, and a last leg back past
    the start) at its lowest ground speed (in a headwind, if there is wind)."""
    n_free = free_waypoints_of(doc)
    seg_hi = doc.path.seg_length_m[1]
    dist = np.hypot(*(target_m[None, :] - starts_m).T)
    longest_m = dist + 2.0 * n_free * seg_hi
    vmin = np.array([u.speed_min_m_s for u in doc.uav], dtype=float)
    if doc.wind is not None:  # into the wind the ground speed is the airspeed less the wind
        vmin = np.maximum(vmin - doc.wind.speed_m_s, 0.1)
    return longest_m / vmin


def check_work(loaded: LoadedScenario, target_m: np.ndarray, starts_m: np.ndarray) -> None:
    """Refuse, before anything is allocated, a scenario whose simulation or
    population would not fit: the estimate and the limit are in the message.
    These are limits of planning, not of the format: a plan.json recorded by an
    earlier version with wider ones still loads."""
    doc = loaded.doc
    for key, value, ok, allowed in (
            ("de.population", doc.de.population, doc.de.population <= MAX_POPULATION, f"4..{MAX_POPULATION}"),
            ("de.seed", doc.de.seed, doc.de.seed <= 2**63 - 1, "0..2**63-1"),
            ("path.seg_length_m", list(doc.path.seg_length_m), doc.path.seg_length_m[0] >= 1.0,
             "[low, high] with low >= 1 m"),
            ("terrain.cells", getattr(doc.terrain, "cells", 0), getattr(doc.terrain, "cells", 0) <= MAX_CELLS_A_SIDE,
             f"8..{MAX_CELLS_A_SIDE}")):
        if not ok:
            raise loaded.error(key, f"{value!r}: allowed for planning is {allowed}")
    t_max = longest_flight_s(doc, target_m, starts_m)
    rows = float(np.sum(np.ceil(t_max / doc.coordination.dt_s) + 2.0))
    if rows > MAX_TIMELINE_ROWS:
        j = int(np.argmax(t_max))
        raise loaded.error("coordination.dt_s", f"{doc.coordination.dt_s:g} s: the flights could take {rows:.3g} time steps in all (uav[{j}] "
            f"{doc.uav[j].name!r} up to {t_max[j]:.4g} s: {2 * free_waypoints_of(doc)} segments of up to "
            f"{doc.path.seg_length_m[1]:g} m and the last leg at speed_min_m_s = {doc.uav[j].speed_min_m_s:g} m/s); "
            f"the limit is {MAX_TIMELINE_ROWS:,} steps: raise dt_s or the minimum speeds, or shorten "
            "path.seg_length_m")
    n_var = len(doc.uav) * (3 * free_waypoints_of(doc) + 2)
    values = doc.de.population * n_var
    if values > MAX_POPULATION_VALUES:
        raise loaded.error("de.population", f"{doc.de.population}: {doc.de.population} x {n_var} design variables "
                           f"= {values:,} numbers per population; the limit is {MAX_POPULATION_VALUES:,}")
