"""The plan directory's contract: ``plan.json`` and its missions manifest.

``uavmission plan`` writes a plan directory; every later stage (export,
validate, upload, download, start) reads it through this module and nothing
else.  :class:`PlanDocument` is ``plan.json`` as pydantic models (schema
``uavmission.plan/1``), its ``missions`` entry the :class:`Manifest`
(``uavmission.missions/1``) that ``export`` writes.  :func:`load_plan_doc`
reads and validates it: a missing directory, a missing or damaged file, a
wrong schema or a bad value is a :class:`~uavmission.errors.PlanDirError`
(exit code 2) that names the file and the key.  :func:`plan_json_text` is
the file's text and :func:`save_plan_doc` writes it atomically.

The directory::

    plan.json         this document
    timeline.csv      the planned timeline (uavmission.flight.Timeline)
    map.png, convergence.png
    <uav>.plan, <uav>.waypoints, mission.geojson    the missions (manifest)

This module sits at the bottom of the import graph: it imports the scenario
model (the resolved scenario is recorded) and the flight model (to check
the recorded times), nothing of the planner.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .atomic import write_files_atomically
from .errors import PlanDirError
from .flight import UniformWind, ramp_times_s
from .frame import EnuFrame, GeoPoint
from .scenario import Scenario

__all__ = ["PLAN_SCHEMA", "MANIFEST_SCHEMA", "PlanDocument", "Manifest", "ManifestUav", "UavRecord", "Waypoint", "WindRecord",
           "load_plan_doc", "plan_json_text", "save_plan_doc", "UAV_NAME"]

PLAN_SCHEMA = "uavmission.plan/1"
MANIFEST_SCHEMA = "uavmission.missions/1"
# UAV names become file names: letters, digits, '_', '.' and '-'.
UAV_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}")  # never "." or ".."

# Strict: a number in the file is a JSON number ("20" or true is damage, not 20 or 1).
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
# Positions a ground station and MAVLink can carry (float32 altitudes, int32 1e-7 degrees).
Lat = Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False, strict=True)]
Lon = Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False, strict=True)]
Alt = Annotated[float, Field(ge=-1000, le=100_000, allow_inf_nan=False, strict=True)]
Enu = Annotated[float, Field(ge=-1e7, le=1e7, allow_inf_nan=False, strict=True)]
Speed = Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False, strict=True)]
Radius = Annotated[float, Field(ge=0, le=1e5, allow_inf_nan=False, strict=True)]
Time = Annotated[float, Field(ge=0, le=1e7, allow_inf_nan=False, strict=True)]  # s since the common start
Int = Annotated[int, Field(strict=True)]
SysId = Annotated[int, Field(ge=1, le=255, strict=True)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Origin(_Model):
    lat_deg: Lat
    lon_deg: Lon
    alt_m: Alt


class FrameRecord(_Model):
    type: Literal["ENU"] = "ENU"
    origin: Origin
    pipeline: str = "+proj=cart +ellps=WGS84, +proj=topocentric"

    def enu(self) -> EnuFrame:
        o = self.origin
        return EnuFrame(GeoPoint(o.lat_deg, o.lon_deg, o.alt_m))


class TerrainRecord(_Model):
    source: str
    extent_m: tuple[Finite, Finite, Finite, Finite]
    cell_m: Finite
    shape: tuple[Int, Int]


class Target(_Model):
    east_m: Enu
    north_m: Enu
    lat_deg: Lat
    lon_deg: Lon


class ScenarioRecord(_Model):
    name: str
    file: str | None = None  # absolute: later stages rebuild the terrain from anywhere
    resolved: Scenario


class Waypoint(_Model):
    """One planned waypoint: start, free waypoint or target."""

    seq: Int
    kind: Literal["start", "waypoint", "target"]
    east_m: Enu
    north_m: Enu
    lat_deg: Lat
    lon_deg: Lon
    alt_m: Alt
    speed_m_s: Speed
    t_s: Time


class UavRecord(_Model):
    """One UAV of the plan: its planned path, speeds and times."""

    name: str
    sysid: SysId
    alt_m: Alt
    home_alt_m: Alt = 0.0  # the ground (sea: 0) under the start point, AMSL
    speed_min_m_s: Speed
    speed_max_m_s: Speed
    arrival_s: Time
    length_m: Annotated[float, Field(ge=0, le=1e8, allow_inf_nan=False, strict=True)]
    approach_deg: Finite
    waypoints: Annotated[list[Waypoint], Field(min_length=2)]
    # How far beyond the target the final approach line stays clear of terrain (with the plan's
    # margin) and inside the map, up to 1 km (planner.clearance.RUN_OUT_CLEAR_MAX_M): room for the run-out
    # waypoint (missions.build).  None: not recorded (a plan made before it was).
    run_out_clear_m: Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False, strict=True)] | None = None

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        if not UAV_NAME.fullmatch(v):
            raise ValueError("expected 1 to 64 letters, digits, '_', '.' and '-' (it names the mission files)")
        return v

    @field_validator("home_alt_m", mode="before")
    @classmethod
    def _null_home(cls, v):
        return 0.0 if v is None else v

    @model_validator(mode="after")
    def _times_increase(self):
        t = [p.t_s for p in self.waypoints]
        if any(b <= a for a, b in zip(t, t[1:])):
            raise ValueError("waypoints: the times t_s must increase along the path")
        return self

    @property
    def points_m(self) -> np.ndarray:
        """East/north of the waypoints, ``(n_wp, 2)``."""
        return np.array([[p.east_m, p.north_m] for p in self.waypoints])

    @property
    def t_s(self) -> np.ndarray:
        """Planned time at each waypoint, ``(n_wp,)``."""
        return np.array([p.t_s for p in self.waypoints])

    @property
    def speeds_m_s(self) -> np.ndarray:
        """Planned speed at each waypoint, ``(n_wp,)``."""
        return np.array([p.speed_m_s for p in self.waypoints])


def _check_unique(where: str, uavs: list) -> None:
    """Each UAV its own name and system id (the one check of it)."""
    for key in ("name", "sysid"):
        seen: dict[Any, int] = {}
        for j, u in enumerate(uavs):
            v = getattr(u, key)
            if v in seen:
                raise ValueError(f"{where}[{j}]: {key} {v!r} repeats {where}[{seen[v]}]; each UAV needs its own "
                                 f"{'name' if key == 'name' else 'system id'}")
            seen[v] = j


class Convergence(_Model):
    best: list[float]
    worst: list[float]
    first_feasible_generation: int | None = None


class ProfileRecord(_Model):
    """The vehicle profile the missions were built with (overrides included)."""

    name: str
    autopilot: Literal["ardupilot", "px4"]
    speed_type: Int
    speed_min_m_s: Speed
    speed_max_m_s: Speed
    acceptance_radius_m: Radius
    loiter_radius_m: Radius
    # The turn model the leg speeds allow for (Manifest.turn_timing): LIM_ROLL_CD, NAVL1_PERIOD.
    roll_limit_deg: Annotated[float, Field(ge=5, le=80, allow_inf_nan=False, strict=True)] | None = None
    l1_period_s: Annotated[float, Field(ge=1, le=100, allow_inf_nan=False, strict=True)] | None = None


class Home(_Model):
    lat_deg: Lat
    lon_deg: Lon
    alt_m: Alt | None = None


class ManifestUav(_Model):
    """One UAV's mission files and what upload, start and validate need of them."""

    name: str
    sysid: SysId
    profile: str
    autopilot: Literal["ardupilot", "px4"]
    alt_frame: Literal["rel", "amsl"]
    files: dict[Literal["plan", "waypoints"], str]
    items: Annotated[int, Field(ge=1, strict=True)]
    start_seq: Annotated[int, Field(ge=0, strict=True)]
    planned_start_s: Time
    planned_arrival_s: Time
    home: Home
    leg_speeds_m_s: list[Speed]
    # The run-out waypoint this far beyond the target on the final approach line (0: none): the
    # vehicle flies on over the target instead of turning away inside its acceptance radius.
    run_out_m: Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False, strict=True)] = 0.0

    @field_validator("files")
    @classmethod
    def _plain_file_names(cls, v: dict) -> dict:
        for fmt, name in v.items():
            if not name or "/" in name or "\\" in name or name in (".", ".."):
                raise ValueError(f"files.{fmt} = {name!r}: expected a file name in the plan directory")
        return v


class Manifest(_Model):
    """The ``missions`` entry of ``plan.json``, written by ``export``."""

    schema_: Literal["uavmission.missions/1"] = Field(MANIFEST_SCHEMA, alias="schema")
    profile: ProfileRecord
    alt_frame: Literal["rel", "amsl"]
    end_action: Literal["loiter", "rtl", "none"]
    takeoff: Annotated[bool, Field(strict=True)]
    run_out: Annotated[bool, Field(strict=True)] = True  # MissionOptions.run_out
    # MissionOptions.turn_timing: the fixed wings' leg speeds allow for their turns (flight.l1);
    # files without the key were written before, with straight-leg speeds.
    turn_timing: Annotated[bool, Field(strict=True)] = False
    target_layer_m: Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)] = 20.0
    formats: list[Literal["plan", "waypoints", "geojson"]]
    geojson: str | None = None
    uavs: Annotated[list[ManifestUav], Field(min_length=1)]
    # `uavmission start --on-board-at`: the UTC instant of the NAV_DELAY after each start waypoint
    # (missions.items); absent from the file when there is none.
    start_delay_utc: Annotated[str, Field(pattern=r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ$")] | None = None

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _unique_uavs(self):
        _check_unique("uavs", self.uavs)
        return self

    def file_names(self) -> list[str]:
        """Every mission file the manifest lists."""
        names = [] if self.geojson is None else [self.geojson]
        for u in self.uavs:
            names += list(u.files.values())
        return names


class WindRecord(_Model):
    """The wind a plan was made for (``wind`` of plan.json): one constant
    vector over the area (``model`` "uniform"; a field may follow).
    ``from_deg`` clockwise from true north, where it blows from (METAR);
    ``east_m_s``/``north_m_s`` where it blows to (ENU)."""

    model: Literal["uniform"] = "uniform"
    speed_m_s: Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]
    from_deg: Annotated[float, Field(ge=0, le=360, allow_inf_nan=False, strict=True)]
    east_m_s: Finite
    north_m_s: Finite

    @classmethod
    def of(cls, speed_m_s: float, from_deg: float) -> "WindRecord":
        w = UniformWind.from_metar(speed_m_s, from_deg)
        return cls(speed_m_s=float(speed_m_s), from_deg=float(from_deg), east_m_s=round(w.east_m_s, 9),
                   north_m_s=round(w.north_m_s, 9))

    def uniform(self) -> UniformWind:
        return UniformWind.from_metar(self.speed_m_s, self.from_deg)


class PlanDocument(_Model):
    """``plan.json``: what the planner decided, for every later stage.

    ``wind``: the wind the plan was made for (absent: calm air, as every
    plan.json before it); filled from the resolved scenario's ``[wind]``
    when not given.  With a wind the waypoints' ``speed_m_s`` are airspeeds
    and ``t_s`` the times of the ground tracks in that wind."""

    schema_: Literal["uavmission.plan/1"] = Field(PLAN_SCHEMA, alias="schema")
    generator: str
    scenario: ScenarioRecord
    frame: FrameRecord
    terrain: TerrainRecord
    target: Target
    # The scenario schema's ranges (scenario.CoordinationSpec).
    d_safe_m: Annotated[float, Field(ge=1, le=1e5, allow_inf_nan=False, strict=True)]
    terminal_radius_m: Annotated[float, Field(ge=0, le=1e5, allow_inf_nan=False, strict=True)]
    dt_s: Annotated[float, Field(ge=0.001, le=60, allow_inf_nan=False, strict=True)] = 1.0
    design_vector: list[float]
    summary: dict[str, Any]  # informational (`uavmission plan --json`); no stage reads it
    uavs: Annotated[list[UavRecord], Field(min_length=1)]
    convergence: Convergence
    missions: Manifest | None = None
    wind: WindRecord | None = None

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="before")
    @classmethod
    def _wind_of_the_scenario(cls, raw: Any) -> Any:
        if isinstance(raw, dict) and "wind" not in raw:
            sc = raw.get("scenario")
            res = sc.get("resolved") if isinstance(sc, dict) else None
            w = res.get("wind") if isinstance(res, dict) else None
            if isinstance(w, dict) and isinstance(w.get("speed_m_s"), (int, float)) and \
                    isinstance(w.get("from_deg"), (int, float)):
                try:
                    raw = {**raw, "wind": WindRecord.of(float(w["speed_m_s"]), float(w["from_deg"])).model_dump()}
                except ValueError:
                    pass  # the scenario's own validation names the bad value
        return raw

    @property
    def planned_wind(self) -> UniformWind | None:
        """The wind the plan was made for, or None (calm air)."""
        if self.wind is None or self.wind.speed_m_s == 0.0:
            return None
        return self.wind.uniform()

    @model_validator(mode="after")
    def _wind_agrees(self):
        sw = self.scenario.resolved.wind
        w = self.wind
        # Recorded twice (the scenario's [wind] and the plan's): the copies must agree.
        if w is not None and sw is not None and (w.speed_m_s, w.from_deg) != (sw.speed_m_s, sw.from_deg):
            raise ValueError(f"wind = {w.speed_m_s:g} m/s from {w.from_deg:g} deg differs from scenario.resolved.wind "
                             f"= {sw.speed_m_s:g} m/s from {sw.from_deg:g} deg")
        if w is not None:
            ref = UniformWind.from_metar(w.speed_m_s, w.from_deg)
            if abs(ref.east_m_s - w.east_m_s) > 1e-6 or abs(ref.north_m_s - w.north_m_s) > 1e-6:
                raise ValueError(f"wind: east_m_s = {w.east_m_s!r}, north_m_s = {w.north_m_s!r} are not "
                                 f"{w.speed_m_s:g} m/s from {w.from_deg:g} deg ({ref.east_m_s:.6f}, {ref.north_m_s:.6f})")
        return self

    @model_validator(mode="after")
    def _unique_uavs(self):
        _check_unique("uavs", self.uavs)
        co = self.scenario.resolved.coordination
        for key in ("d_safe_m", "dt_s"):  # recorded twice: the copies must agree
            if getattr(self, key) != getattr(co, key):
                raise ValueError(f"{key} = {getattr(self, key)!r} differs from scenario.resolved.coordination."
                                 f"{key} = {getattr(co, key)!r}")
        if self.missions is not None:
            names = {u.name for u in self.uavs}
            for j, m in enumerate(self.missions.uavs):
                if m.name not in names:
                    raise ValueError(f"missions.uavs[{j}]: UAV {m.name!r} is not in 'uavs' ({', '.join(names)})")
        return self

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(u.name for u in self.uavs)

    def uav(self, name: str) -> UavRecord:
        return next(u for u in self.uavs if u.name == name)

    @property
    def target_m(self) -> np.ndarray:
        """The target, east/north ``(2,)``."""
        return np.array([self.target.east_m, self.target.north_m])

    def enu_frame(self) -> EnuFrame:
        return self.frame.enu()

    def check_times(self, where: str = "plan.json", tol_s: float = 1e-3) -> None:
        """Re-time every UAV's waypoints with the flight model's ramp law and
        compare with the recorded ``t_s``: a hand-edited or damaged plan whose
        times no longer follow from its points and speeds is refused (in
        the plan's wind: the speeds are airspeeds)."""
        wind = self.planned_wind
        for j, u in enumerate(self.uavs):
            _, _, sim = ramp_times_s(u.points_m, u.speeds_m_s, wind)
            t = u.t_s
            k = int(np.argmax(np.abs(sim - t)))
            if abs(sim[k] - t[k]) > tol_s:
                raise PlanDirError(
                    f"{where}: uavs[{j}] ({u.name!r}) waypoint {k}: t_s = {t[k]:.3f} s but the flight model "
                    f"reaches it at {sim[k]:.3f} s from the points and speeds; the plan was edited or damaged "
                    f"(re-run `uavmission plan`)")

    def with_missions(self, manifest: Manifest | None) -> "PlanDocument":
        return self.model_copy(update={"missions": manifest})

    def require_missions(self, plan_dir: Path) -> Manifest:
        """The manifest, or a :class:`PlanDirError` saying how to make one."""
        if self.missions is None:
            raise PlanDirError(f"{Path(plan_dir) / 'plan.json'}: the plan has no missions (no 'missions' manifest); "
                               f"make them with `uavmission export {plan_dir}`")
        return self.missions


# ---------------------------------------------------------------- load / save

_PHRASES = {
    "float_parsing": "expected a finite number", "float_type": "expected a finite number",
    "finite_number": "expected a finite number", "int_parsing": "expected an integer",
    "int_type": "expected an integer", "int_from_float": "expected an integer", "bool_type": "expected true or false",
    "bool_parsing": "expected true or false", "string_type": "expected a string", "missing": "missing",
    "list_type": "expected a list", "dict_type": "expected an object", "model_type": "expected an object",
    "tuple_type": "expected a list",
}


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in ("function-after", "function-before", "function-wrap") or "[" in str(part):
            continue
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _phrase(e: dict) -> str:
    t, ctx = e["type"], e.get("ctx") or {}
    if t in _PHRASES:
        return _PHRASES[t]
    if t in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[t]
        bound = next(iter(ctx.values()), "")
        return f"expected a number {op} {bound}"
    if t == "literal_error":
        return f"expected {ctx.get('expected', 'another value')}"
    if t == "extra_forbidden":
        return "unknown key (a plan.json of another uavmission version?)"
    if t in ("too_short", "too_long"):
        return f"expected at least {ctx.get('min_length')} entries" if t == "too_short" else \
            f"expected at most {ctx.get('max_length')} entries"
    msg = str(e["msg"])
    return msg[len("Value error, "):] if msg.startswith("Value error, ") else f"expected: {msg}"


def describe_error(where: str, exc: ValidationError) -> str:
    """One line per problem: ``<file>: <key> = <value>: <what is expected>``."""
    lines = []
    for e in exc.errors()[:5]:
        loc = _loc(tuple(e["loc"]))
        if e["type"] == "missing":
            lines.append(f"{where}: {loc}: missing")
        elif isinstance(e.get("input"), dict) and e["type"] == "value_error":
            # A check of a whole object: its message starts with the key inside it.
            lines.append(f"{where}: {'' if loc == '(top level)' else loc + '.'}{_phrase(e)}")
        else:
            lines.append(f"{where}: {loc} = {e.get('input')!r}: {_phrase(e)}")
    more = len(exc.errors()) - len(lines)
    return "; ".join(lines) + (f"; and {more} more" if more > 0 else "")


def load_plan_doc(plan_dir: str | Path) -> PlanDocument:
    """``plan_dir/plan.json``, validated (:class:`PlanDirError` naming the file and key)."""
    plan_dir = Path(plan_dir)
    path = plan_dir / "plan.json"
    if not plan_dir.is_dir():
        raise PlanDirError(f"{plan_dir}: no such plan directory (make one with `uavmission plan -o {plan_dir}`)")
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except RecursionError:
        raise PlanDirError(f"{path}: damaged, nested too deeply to be a plan.json") from None
    except FileNotFoundError:
        raise PlanDirError(f"{path}: missing; {plan_dir} is not a plan directory "
                           f"(make one with `uavmission plan -o {plan_dir}`)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanDirError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise PlanDirError(f"{path}: damaged, not valid JSON (line {exc.lineno}, column {exc.colno}: "
                           f"{exc.msg})") from None
    if not isinstance(raw, dict) or raw.get("schema") != PLAN_SCHEMA:
        got = raw.get("schema") if isinstance(raw, dict) else type(raw).__name__
        raise PlanDirError(f"{path}: schema is {got!r}, expected {PLAN_SCHEMA!r} (a plan.json of uavmission plan)")
    try:
        return PlanDocument.model_validate(raw)
    except ValidationError as exc:
        raise PlanDirError(describe_error(str(path), exc)) from None
    except RecursionError:
        raise PlanDirError(f"{path}: damaged, nested too deeply to be a plan.json") from None


def _finite_or_none(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _finite_or_none(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite_or_none(x) for x in v]
    return v


def plan_json_text(doc: PlanDocument) -> str:
    """The text of ``plan.json`` (JSON has no inf/NaN: they are written as null)."""
    data = doc.model_dump(mode="python", by_alias=True)
    data["scenario"]["resolved"] = doc.scenario.resolved.model_dump(mode="json")
    # Calm air writes no wind at all: a calm plan's file is the one it was before winds.
    for d in (data, data["scenario"]["resolved"]):
        if d.get("wind", 0) is None:
            del d["wind"]
    if data.get("missions") and data["missions"].get("start_delay_utc", 0) is None:
        del data["missions"]["start_delay_utc"]
    return json.dumps(_finite_or_none(data), indent=2) + "\n"


def save_plan_doc(plan_dir: str | Path, doc: PlanDocument) -> Path:
    """Write ``plan_dir/plan.json`` atomically."""
    write_files_atomically(Path(plan_dir), {"plan.json": lambda p: p.write_text(plan_json_text(doc),
                                                                                 encoding="utf-8")})
    return Path(plan_dir) / "plan.json"
