"""Scenario files: TOML, validated with pydantic, resolved into the ENU frame.

:func:`load_scenario` reads a file and returns a :class:`Scenario` (the
validated document, as written) and :func:`resolve` turns it into a
:class:`ResolvedScenario` whose points are all ENU metres.  Every error is a
:class:`~uavmission.errors.ScenarioError` whose message names the file, the
key, the value and what is allowed.  See README.md for the format.
"""

from __future__ import annotations

import math
try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import (BaseModel, ConfigDict, Field, ValidationError, field_validator,
                      model_validator)

from .errors import ScenarioError
from .frame import EnuFrame, GeoPoint

DEFAULT_SCENARIO = "paper-case1"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _interval(v: tuple[float, float], what: str = "") -> tuple[float, float]:
    lo, hi = v
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError("bounds must be finite numbers")
    if lo > hi:
        raise ValueError(f"empty interval: low {lo} is above high {hi}; write [low, high] with low <= high")
    return (float(lo), float(hi))


Interval = tuple[float, float]


class PointSpec(_Strict):
    """A horizontal point in ENU metres or in WGS 84 degrees (not both)."""

    east_m: float | None = None
    north_m: float | None = None
    lat_deg: float | None = Field(default=None, ge=-90, le=90)
    lon_deg: float | None = Field(default=None, ge=-180, le=180)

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
    lat_deg: float = Field(gt=-90, lt=90)
    lon_deg: float = Field(ge=-180, le=180)
    alt_m: float = 0.0


class FrameSpec(_Strict):
    origin: OriginSpec


class Constants(_Strict):
    a: float
    b: float
    c: float
    d: float
    e: float
    f: float
    g: float


class SyntheticTerrainSpec(_Strict):
    source: Literal["synthetic"]
    side_m: float = Field(gt=0)
    cells: int = Field(ge=8, le=4096)
    domain: Interval = (-6.0, 6.0)
    sea_level: float = 0.0
    height_scale_m: float = Field(default=100.0, gt=0)
    constants: Constants

    @field_validator("domain")
    @classmethod
    def _domain(cls, v):
        lo, hi = _interval(v)
        if lo == hi:
            raise ValueError("empty interval: low equals high")
        return (lo, hi)


class GeoTiffTerrainSpec(_Strict):
    """A GeoTIFF DEM.  ``outside``: what ENU cells off the DEM's footprint are;
    ``nodata``: what nodata/NaN pixels are ("obstacle" or "sea")."""

    source: Literal["geotiff"]
    path: str
    cell_m: float | None = Field(default=None, gt=0)
    extent_m: tuple[float, float, float, float] | None = None
    # Nothing is known off the DEM: an obstacle unless the scenario says sea.
    outside: Literal["obstacle", "sea"] = "obstacle"
    # Real coastal DEMs (REMA, the project's own) store the sea as nodata.
    nodata: Literal["obstacle", "sea"] = "sea"

    @field_validator("extent_m")
    @classmethod
    def _extent(cls, v):
        if v is not None and not (v[2] > v[0] and v[3] > v[1]):
            raise ValueError("extent_m is [west, south, east, north] with east > west and north > south")
        return v


TerrainSpec = Annotated[Union[SyntheticTerrainSpec, GeoTiffTerrainSpec], Field(discriminator="source")]


class FlightSpec(_Strict):
    alt_m: float = Field(description="flight altitude, metres above sea level")
    vertical_clearance_m: float = Field(default=0.0, ge=0)
    margin_m: float = Field(default=0.0, ge=0)


class PathSpec(_Strict):
    free_waypoints: int = Field(default=3, ge=1, le=50)
    seg_length_m: Interval
    seg_angle_deg: Interval = (-30.0, 30.0)

    @field_validator("seg_length_m")
    @classmethod
    def _len(cls, v):
        lo, hi = _interval(v)
        if lo <= 0:
            raise ValueError(f"segment lengths must be positive; low is {lo}")
        return (lo, hi)

    @field_validator("seg_angle_deg")
    @classmethod
    def _ang(cls, v):
        lo, hi = _interval(v)
        if lo < -180 or hi > 180:
            raise ValueError("relative turn angles must lie within [-180, 180] degrees")
        return (lo, hi)


class CoordinationSpec(_Strict):
    d_safe_m: float = Field(gt=0)
    terminal_radius_m: float | None = Field(default=None, ge=0)
    dt_s: float = Field(default=1.0, gt=0, le=60)
    time_on_target: bool = True  # re-time the legs after optimisation (refine.py)
    # The latest minus the earliest arrival a plan may have (else `plan` exits 1).
    arrival_tolerance_s: float = Field(default=1.0, ge=0, le=3600)


class CostSpec(_Strict):
    # Defaults make w2*f2 and w4*f4 dominate: a feasible plan costs about
    # 10 or less, an obstacle hit costs over 1000, a time step under d_safe 100.
    w1: float = Field(default=1.0, ge=0)
    w2: float = Field(default=10.0, ge=0)
    w3: float = Field(default=8.0, ge=0)
    w4: float = Field(default=100.0, ge=0)
    w5: float = Field(default=300.0, ge=0)
    obstacle_sample_penalty: float = Field(default=1.0, ge=0)
    obstacle_path_penalty: float = Field(default=100.0, ge=0)


class DESpec(_Strict):
    population: int = Field(default=50, ge=4, le=100_000)
    F: float = Field(default=1.05, gt=0, le=2)
    Cr: float = Field(default=0.85, ge=0, le=1)
    generations: int = Field(default=200, ge=0, le=1_000_000)
    seed: int = Field(default=0, ge=0)
    # "retime": the paper's DE until an individual is feasible, then every trial
    # vector re-timed so the team arrives together whenever its paths allow (the
    # DE then searches geometry); "paper": the paper's DE as published.
    algorithm: Literal["retime", "paper"] = "retime"
    # The default algorithm runs the DE again (from a seed derived from `seed`) while its
    # plan is not coordinated, at most this many times.
    restarts: int = Field(default=5, ge=0, le=20)


class UavSpec(_Strict):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    sysid: int = Field(ge=1, le=255)
    start: PointSpec
    speed_initial_m_s: float = Field(gt=0)
    speed_final_m_s: float = Field(gt=0)
    speed_min_m_s: float = Field(gt=0)
    speed_max_m_s: float = Field(gt=0)
    first_angle_deg: Interval | None = None
    alt_m: float | None = None

    @field_validator("first_angle_deg")
    @classmethod
    def _first(cls, v):
        if v is None:
            return v
        lo, hi = _interval(v)
        if hi - lo > 360:
            raise ValueError("the interval spans more than 360 degrees")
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
    alt_frame: Literal["rel", "amsl"] = "rel"
    end_action: Literal["loiter", "rtl", "none"] = "loiter"
    takeoff: bool = False
    target_layer_m: float = Field(default=20.0, ge=0, le=500,
                                  description="altitude step between UAVs at the target")
    formats: list[Literal["plan", "waypoints", "geojson"]] = Field(
        default_factory=lambda: ["plan", "waypoints", "geojson"], min_length=1)
    speed_min_m_s: float | None = Field(default=None, gt=0)
    speed_max_m_s: float | None = Field(default=None, gt=0)
    acceptance_radius_m: float | None = Field(default=None, gt=0)
    loiter_radius_m: float | None = Field(default=None, ge=0)


class Scenario(_Strict):
    """A scenario document as written (points not yet resolved to ENU)."""

    name: str | None = Field(default=None, min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    frame: FrameSpec
    terrain: TerrainSpec
    flight: FlightSpec
    target: PointSpec
    path: PathSpec
    coordination: CoordinationSpec
    cost: CostSpec = CostSpec()
    de: DESpec = DESpec()
    mission: MissionSpec = MissionSpec()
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
            update[name] = type(section).model_validate({**section.model_dump(), **changes})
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


def _parse(text: str, path: Path | None, label: str) -> LoadedScenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{label}: TOML syntax error: {exc}") from None
    try:
        doc = Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(_format_errors(label, exc, raw)) from None
    return LoadedScenario(doc, path, label)


def _loc_str(loc: tuple, raw: Any) -> str:
    parts: list[str] = []
    node = raw
    for item in loc:
        if isinstance(item, int):
            name = node[item].get("name") if isinstance(node, list) and item < len(node) and isinstance(node[item], dict) else None
            parts[-1] = parts[-1] + (f"[{item}]" if name is None else f"[{item}] ({name!r})")
            node = node[item] if isinstance(node, list) and item < len(node) else None
        else:
            if isinstance(node, dict) and item not in node and item in ("synthetic", "geotiff"):
                continue  # pydantic's tag of the terrain union, not a key
            parts.append(str(item))
            node = node.get(item) if isinstance(node, dict) else None
    return ".".join(parts) if parts else "(top level)"


def _allowed_keys(loc: tuple, raw: Any) -> list[str]:
    model: Any = Scenario
    node = raw
    for item in loc[:-1]:
        if isinstance(item, int):
            node = node[item] if isinstance(node, list) else None
            continue
        if item in ("synthetic", "geotiff") and model is not None and getattr(model, "__name__", "") == "_Union":
            continue
        if model is None:
            return []
        field = model.model_fields.get(item) if hasattr(model, "model_fields") else None
        node = node.get(item) if isinstance(node, dict) else None
        if field is None:
            return []
        model = _inner_model(field.annotation, node)
    if model is None or not hasattr(model, "model_fields"):
        return []
    return sorted(model.model_fields)


def _inner_model(annotation: Any, node: Any):
    import typing

    args = typing.get_args(annotation)
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for a in args:
        if isinstance(a, type) and issubclass(a, BaseModel):
            if a in (SyntheticTerrainSpec, GeoTiffTerrainSpec):
                src = node.get("source") if isinstance(node, dict) else None
                return SyntheticTerrainSpec if src == "synthetic" else GeoTiffTerrainSpec if src == "geotiff" else None
            return a
        inner = _inner_model(a, node)
        if inner is not None:
            return inner
    return None


def _format_errors(label: str, exc: ValidationError, raw: Any) -> str:
    lines = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        where = _loc_str(loc, raw)
        kind = err["type"]
        msg = err["msg"].removeprefix("Value error, ")
        if kind == "extra_forbidden":
            allowed = _allowed_keys(loc, raw)
            hint = f"; allowed keys here: {', '.join(allowed)}" if allowed else ""
            lines.append(f"{label}: unknown key {where!r}{hint}")
        elif kind == "missing":
            lines.append(f"{label}: missing key {where!r}")
        elif kind == "union_tag_invalid" or kind == "union_tag_not_found":
            lines.append(f"{label}: {where}.source: must be \"synthetic\" or \"geotiff\" (got {err.get('input', {}).get('source') if isinstance(err.get('input'), dict) else None!r})")
        elif err.get("input") is not None and not isinstance(err["input"], dict):
            lines.append(f"{label}: {where} = {err['input']!r}: {msg}")
        elif loc:
            lines.append(f"{label}: {where}: {msg}")
        else:
            lines.append(f"{label}: {msg}")
    return "\n".join(lines)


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
    terminal_radius_m: float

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
    r = doc.coordination.terminal_radius_m
    if r is None:
        r = default_terminal_radius_m(doc.coordination.d_safe_m, len(doc.uav))
    return ResolvedScenario(loaded, frame, target, starts, alts, np.array(first, dtype=float), float(r))
