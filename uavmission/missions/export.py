"""Export: a plan directory's ``plan.json`` → per-UAV mission files and a manifest.

:func:`export_plan_dir` reads ``plan.json`` (written by ``uavmission plan``),
checks it against the simulator, builds one :class:`~uavmission.mission.Mission`
per UAV and writes, atomically (staging directory + rename):

* ``<uav>.plan`` (QGroundControl), ``<uav>.waypoints`` (Mission Planner,
  MAVProxy), ``mission.geojson`` — as the ``formats`` ask;
* ``plan.json`` again, with its ``missions`` manifest: per UAV its files,
  system id, vehicle profile, planned start and arrival times and the
  sequence number of its first coordinated item.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
from pydantic import ValidationError

from ..planner.cost import paths_from_waypoints
from ..errors import InputError, PlanDirError
from .formats import geojson_text, plan_text, waypoints_text
from .items import Mission, MissionOptions, build_missions, profile
from ..errors import MissionError
from ..atomic import write_files_atomically
from ..planner.output import PLAN_SCHEMA
from ..scenario import MissionSpec

log = logging.getLogger(__name__)

FORMATS = ("plan", "waypoints", "geojson")
MANIFEST_SCHEMA = "uavmission.missions/1"


def read_plan_json(plan_dir: str | Path) -> dict[str, Any]:
    """``plan_dir/plan.json`` as a dict, with a clear error if it is not one."""
    plan_dir = Path(plan_dir)
    path = plan_dir / "plan.json"
    if not plan_dir.is_dir():
        raise PlanDirError(f"{plan_dir}: no such plan directory (make one with `uavmission plan -o {plan_dir}`)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise PlanDirError(f"{path}: missing; {plan_dir} is not a plan directory "
                           f"(make one with `uavmission plan -o {plan_dir}`)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanDirError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise PlanDirError(f"{path}: damaged, not valid JSON (line {exc.lineno}, column {exc.colno}: "
                           f"{exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("schema") != PLAN_SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise PlanDirError(f"{path}: schema is {got!r}, expected {PLAN_SCHEMA!r} (a plan.json of uavmission plan)")
    for key in ("uavs", "target", "frame", "scenario"):
        if key not in doc:
            raise PlanDirError(f"{path}: damaged, key {key!r} is missing")
    return doc


def check_against_simulator(doc: dict[str, Any], where: str = "plan.json", tol_s: float = 1e-3) -> None:
    """Re-time every UAV's waypoints with the simulator's leg model and
    compare with the recorded ``t_s``: a hand-edited or damaged plan whose
    times no longer follow from its points and speeds is refused."""
    for j, u in enumerate(doc["uavs"]):
        try:
            pts = u["waypoints"]
            wp = np.array([[[float(p["east_m"]), float(p["north_m"])] for p in pts]])
            v = np.array([[float(p["speed_m_s"]) for p in pts]])
            t = np.array([float(p["t_s"]) for p in pts])
        except (KeyError, TypeError, ValueError):
            raise PlanDirError(f"{where}: uavs[{j}]: every waypoint needs numeric east_m, north_m, speed_m_s "
                               f"and t_s") from None
        if wp.shape[1] < 2 or np.any(v <= 0) or not np.all(np.isfinite(wp)) or not np.all(np.isfinite(t)):
            raise PlanDirError(f"{where}: uavs[{j}] ({u.get('name')!r}): needs at least 2 waypoints with finite "
                               f"positions and positive speeds")
        sim = paths_from_waypoints(wp, v).t_s[0]
        k = int(np.argmax(np.abs(sim - t)))
        if abs(sim[k] - t[k]) > tol_s:
            raise PlanDirError(
                f"{where}: uavs[{j}] ({u.get('name')!r}) waypoint {k}: t_s = {t[k]:.3f} s but the simulator "
                f"reaches it at {sim[k]:.3f} s from the points and speeds; the plan was edited or damaged "
                f"(re-run `uavmission plan`)")


def options_from(doc: dict[str, Any], *, vehicle: str | None = None, alt_frame: str | None = None,
                 end_action: str | None = None, takeoff: bool | None = None, target_layer_m: float | None = None,
                 speed_min_m_s: float | None = None, speed_max_m_s: float | None = None,
                 acceptance_radius_m: float | None = None, loiter_radius_m: float | None = None) -> MissionOptions:
    """Mission options: the scenario's ``[mission]`` section (as resolved in
    ``plan.json``), with each given keyword replacing its value."""
    m = _scenario_mission(doc)
    # The scenario's limits and radii describe the scenario's vehicle; with
    # another --vehicle its firmware defaults apply unless given again.
    same_vehicle = vehicle is None or vehicle == m.profile

    def pick(given, key):
        if given is not None:
            return given
        if key in ("speed_min_m_s", "speed_max_m_s", "acceptance_radius_m", "loiter_radius_m") and not same_vehicle:
            if getattr(m, key) is not None:
                log.info("[mission] %s = %s is for %s; %s uses its own default", key, getattr(m, key),
                         m.profile, vehicle)
            return None
        return getattr(m, key)

    prof = profile(vehicle or m.profile).with_overrides(
        speed_min_m_s=pick(speed_min_m_s, "speed_min_m_s"), speed_max_m_s=pick(speed_max_m_s, "speed_max_m_s"),
        acceptance_radius_m=pick(acceptance_radius_m, "acceptance_radius_m"),
        loiter_radius_m=pick(loiter_radius_m, "loiter_radius_m"))
    return MissionOptions(profile=prof, alt_frame=pick(alt_frame, "alt_frame"),
                          end_action=pick(end_action, "end_action"), takeoff=bool(pick(takeoff, "takeoff")),
                          target_layer_m=float(pick(target_layer_m, "target_layer_m")))


def _scenario_mission(doc: dict[str, Any]) -> MissionSpec:
    """The ``[mission]`` section recorded in ``plan.json`` (defaults if absent), validated."""
    raw = ((doc.get("scenario") or {}).get("resolved") or {}).get("mission")
    try:
        return MissionSpec.model_validate(raw or {})
    except ValidationError as exc:
        e = exc.errors()[0]
        key = ".".join(str(x) for x in e["loc"])
        raise PlanDirError(f"plan.json: scenario.resolved.mission.{key}: {e['msg']} "
                           f"(got {e.get('input')!r})") from None


def formats_from(doc: dict[str, Any], formats: Iterable[str] | None = None) -> list[str]:
    if formats is None:
        formats = _scenario_mission(doc).formats
    out = []
    for f in formats:
        f = f.strip()
        if f not in FORMATS:
            raise MissionError(f"unknown format {f!r}; allowed are {', '.join(FORMATS)}")
        if f not in out:
            out.append(f)
    if not out:
        raise MissionError(f"no format given; allowed are {', '.join(FORMATS)}")
    return out


def manifest(doc: dict[str, Any], missions: list[Mission], options: MissionOptions,
             formats: list[str]) -> dict[str, Any]:
    """The ``missions`` entry of ``plan.json``."""
    uavs = []
    for m in missions:
        files = {}
        if "plan" in formats:
            files["plan"] = f"{m.uav}.plan"
        if "waypoints" in formats:
            files["waypoints"] = f"{m.uav}.waypoints"
        uavs.append({
            "name": m.uav, "sysid": m.sysid, "profile": m.profile.name, "autopilot": m.profile.autopilot,
            "alt_frame": m.alt_frame,
            "files": files, "items": len(m.items), "start_seq": m.start_seq,
            "planned_start_s": m.start_s, "planned_arrival_s": round(m.arrival_s, 6),
            "home": {"lat_deg": m.home_lat_deg, "lon_deg": m.home_lon_deg, "alt_m": m.home_alt_m},
            "leg_speeds_m_s": [round(v, 6) for v in m.leg_speeds_m_s],
        })
    p = options.profile
    return {
        "schema": MANIFEST_SCHEMA,
        "profile": {"name": p.name, "autopilot": p.autopilot, "speed_type": p.speed_type,
                    "speed_min_m_s": p.speed_min_m_s, "speed_max_m_s": p.speed_max_m_s,
                    "acceptance_radius_m": p.acceptance_radius_m, "loiter_radius_m": p.loiter_radius_m},
        "alt_frame": options.alt_frame, "end_action": options.end_action, "takeoff": options.takeoff,
        "target_layer_m": options.target_layer_m, "formats": formats,
        "geojson": "mission.geojson" if "geojson" in formats else None,
        "uavs": uavs,
    }


def mission_writers(doc: dict[str, Any], options: MissionOptions,
                    formats: list[str]) -> tuple[list[Mission], dict[str, Callable[[Path], None]], dict]:
    """Build the missions and the writers of their files (nothing written yet)."""
    missions = build_missions(doc, options)
    writers: dict[str, Callable[[Path], None]] = {}

    def text_writer(text: str) -> Callable[[Path], None]:
        return lambda p: p.write_text(text, encoding="utf-8")

    for m in missions:
        if "plan" in formats:
            writers[f"{m.uav}.plan"] = text_writer(plan_text(m))
        if "waypoints" in formats:
            writers[f"{m.uav}.waypoints"] = text_writer(waypoints_text(m))
    if "geojson" in formats:
        t = doc.get("target")
        try:
            target = (float(t["lat_deg"]), float(t["lon_deg"]))
        except (KeyError, TypeError, ValueError):
            raise PlanDirError("plan.json: target needs numeric lat_deg and lon_deg") from None
        writers["mission.geojson"] = text_writer(geojson_text(missions, target))
    return missions, writers, manifest(doc, missions, options, formats)


def export_plan_dir(plan_dir: str | Path, out_dir: str | Path | None = None, *,
                    formats: Iterable[str] | None = None, **option_overrides) -> tuple[list[Mission], list[Path]]:
    """Regenerate the missions of ``plan_dir`` into ``out_dir`` (default:
    ``plan_dir``) and update the manifest in ``out_dir/plan.json``."""
    plan_dir = Path(plan_dir)
    out_dir = plan_dir if out_dir is None else Path(out_dir)
    doc = read_plan_json(plan_dir)
    check_against_simulator(doc, str(plan_dir / "plan.json"))
    options = options_from(doc, **option_overrides)
    fmts = formats_from(doc, formats)
    missions, writers, man = mission_writers(doc, options, fmts)
    old = doc.get("missions") if out_dir.resolve() == plan_dir.resolve() else None
    doc["missions"] = man
    writers["plan.json"] = lambda p: p.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    written = write_files_atomically(out_dir, writers)
    remove_stale(out_dir, old, set(writers))
    for m in missions:
        log.info("%s: %d items for %s (first coordinated item %d)", m.uav, len(m.items), m.profile.name,
                 m.start_seq)
    return missions, written


def remove_stale(out_dir: Path, old_manifest: Any, keep: set[str]) -> None:
    """Mission files of a previous export that this one did not rewrite."""
    if not isinstance(old_manifest, dict):
        return
    names = [old_manifest.get("geojson")]
    for u in old_manifest.get("uavs") or []:
        names += list(((u or {}).get("files") or {}).values())
    for n in names:
        if isinstance(n, str) and n not in keep and "/" not in n and n.endswith((".plan", ".waypoints", ".geojson")):
            try:
                (out_dir / n).unlink()
            except FileNotFoundError:
                pass
