"""Export: a plan directory's ``plan.json`` → per-UAV mission files and a manifest.

:func:`export_plan_dir` reads the plan through :mod:`uavmission.plandir`,
checks its times against the flight model, builds one
:class:`~uavmission.missions.items.Mission` per UAV and writes, atomically
(staging directory + rename):

* ``<uav>.plan`` (QGroundControl), ``<uav>.waypoints`` (Mission Planner,
  MAVProxy), ``mission.geojson`` — as the ``formats`` ask;
* ``plan.json`` again, with its ``missions`` manifest
  (:class:`~uavmission.plandir.Manifest`): per UAV its files, system id,
  vehicle profile, planned start and arrival times and the sequence number
  of its first coordinated item.

:func:`write_plan_dir` is the same for a new plan: ``plan.json``, the
planner's own files and the missions in one atomic write.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable

from ..atomic import write_files_atomically
from ..errors import MissionError, MissionTimingError, PlanDirError, UavMissionError
from ..plandir import Manifest, ManifestUav, PlanDocument, load_plan_doc, plan_json_text
from ..scenario import MissionSpec
from .fence import fence_items, fence_polygons
from .formats import geojson_text, plan_text, waypoints_text
from .items import Mission
from .profiles import MissionOptions, profile
from .build import build_missions, turn_timing_miss

log = logging.getLogger(__name__)

FORMATS = ("plan", "waypoints", "geojson")
Writer = Callable[[Path], None]


def options_from(doc: PlanDocument, *, vehicle: str | None = None, alt_frame: str | None = None,
                 end_action: str | None = None, takeoff: bool | None = None, target_layer_m: float | None = None,
                 speed_min_m_s: float | None = None, speed_max_m_s: float | None = None,
                 acceptance_radius_m: float | None = None, loiter_radius_m: float | None = None,
                 geofence: bool | None = None, run_out: bool | None = None, turn_timing: bool | None = None,
                 roll_limit_deg: float | None = None, l1_period_s: float | None = None) -> MissionOptions:
    """Mission options: the scenario's ``[mission]`` section (as resolved in
    ``plan.json``), with each given keyword replacing its value."""
    m: MissionSpec = doc.scenario.resolved.mission
    # The scenario's limits and radii describe the scenario's vehicle; with
    # another --vehicle its firmware defaults apply unless given again.
    same_vehicle = vehicle is None or vehicle == m.profile

    def pick(given, key):
        if given is not None:
            return given
        if key in ("speed_min_m_s", "speed_max_m_s", "acceptance_radius_m", "loiter_radius_m", "roll_limit_deg",
                   "l1_period_s") and not same_vehicle:
            if getattr(m, key) is not None:
                log.info("[mission] %s = %s is for %s; %s uses its own default", key, getattr(m, key),
                         m.profile, vehicle)
            return None
        return getattr(m, key)

    prof = profile(vehicle or m.profile).with_overrides(
        speed_min_m_s=pick(speed_min_m_s, "speed_min_m_s"), speed_max_m_s=pick(speed_max_m_s, "speed_max_m_s"),
        acceptance_radius_m=pick(acceptance_radius_m, "acceptance_radius_m"),
        loiter_radius_m=pick(loiter_radius_m, "loiter_radius_m"), roll_limit_deg=pick(roll_limit_deg, "roll_limit_deg"),
        l1_period_s=pick(l1_period_s, "l1_period_s"))
    return MissionOptions(profile=prof, alt_frame=pick(alt_frame, "alt_frame"),
                          end_action=pick(end_action, "end_action"), takeoff=bool(pick(takeoff, "takeoff")),
                          target_layer_m=float(pick(target_layer_m, "target_layer_m")),
                          geofence=True if geofence is None else bool(geofence),
                          run_out=bool(pick(run_out, "run_out")), turn_timing=bool(pick(turn_timing, "turn_timing")))


def formats_from(doc: PlanDocument, formats: Iterable[str] | None = None) -> list[str]:
    """The formats to write: ``formats``, else the scenario's, each once."""
    if formats is None:
        formats = doc.scenario.resolved.mission.formats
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


def manifest(missions: list[Mission], options: MissionOptions, formats: list[str]) -> Manifest:
    """The ``missions`` entry of ``plan.json``."""
    uavs = []
    for m in missions:
        files = {fmt: f"{m.uav}.{fmt}" for fmt in ("plan", "waypoints") if fmt in formats}
        uavs.append(ManifestUav(
            name=m.uav, sysid=m.sysid, profile=m.profile.name, autopilot=m.profile.autopilot, alt_frame=m.alt_frame,
            files=files, items=len(m.items), start_seq=m.start_seq, planned_start_s=m.start_s,
            planned_arrival_s=round(m.arrival_s, 6),
            home={"lat_deg": m.home_lat_deg, "lon_deg": m.home_lon_deg, "alt_m": m.home_alt_m},
            leg_speeds_m_s=[round(v, 6) for v in m.leg_speeds_m_s], run_out_m=round(m.run_out_m, 3)))
    p = options.profile
    return Manifest(
        profile={"name": p.name, "autopilot": p.autopilot, "speed_type": p.speed_type,
                 "speed_min_m_s": p.speed_min_m_s, "speed_max_m_s": p.speed_max_m_s,
                 "acceptance_radius_m": p.acceptance_radius_m, "loiter_radius_m": p.loiter_radius_m,
                 **({"roll_limit_deg": p.roll_limit_deg, "l1_period_s": p.l1_period_s} if p.turns else {})},
        alt_frame=options.alt_frame, end_action=options.end_action, takeoff=options.takeoff,
        run_out=options.run_out, turn_timing=options.turn_timing and p.turns is not None, target_layer_m=options.target_layer_m, formats=formats,
        geojson="mission.geojson" if "geojson" in formats else None, uavs=uavs,
        start_delay_utc=_instant_text(options.start_delay_at_s))


def _instant_text(t_s: float | None) -> str | None:
    if t_s is None:
        return None
    return datetime.fromtimestamp(t_s, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def options_from_manifest(doc: PlanDocument, man: Manifest) -> MissionOptions:
    """The options the manifest's missions were built with (vehicle profile with its overrides,
    altitude frame, end action, takeoff, layers; a geofence if a UAV's ``.plan`` had one is
    decided by the caller), without any on-board start delay."""
    p = man.profile
    return options_from(doc, vehicle=p.name, alt_frame=man.alt_frame, end_action=man.end_action, takeoff=man.takeoff,
                        run_out=man.run_out, target_layer_m=man.target_layer_m, speed_min_m_s=p.speed_min_m_s,
                        speed_max_m_s=p.speed_max_m_s, acceptance_radius_m=p.acceptance_radius_m,
                        loiter_radius_m=p.loiter_radius_m, turn_timing=man.turn_timing,
                        roll_limit_deg=p.roll_limit_deg, l1_period_s=p.l1_period_s)


def export_on_board_start(plan_dir: str | Path, go_wall_time_s: float | None, *,
                          geofence: bool = True) -> list[Mission]:
    """Rebuild the missions of ``plan_dir`` as its manifest describes them, with the on-board start's
    NAV_DELAY until the UTC instant ``go_wall_time_s`` (a whole second; None: without one), and
    rewrite the files and the manifest atomically, in the formats the manifest lists."""
    plan_dir = Path(plan_dir)
    doc = load_plan_doc(plan_dir)
    man = doc.require_missions(plan_dir)
    base = options_from_manifest(doc, man)
    hms = None
    if go_wall_time_s is not None:
        if go_wall_time_s != int(go_wall_time_s):
            raise MissionError(f"on-board start at {go_wall_time_s!r}: ArduPilot stores whole UTC seconds; "
                               f"allowed is an instant on a whole second")
        u = datetime.fromtimestamp(go_wall_time_s, tz=timezone.utc)
        hms = (u.hour, u.minute, u.second)
    options = replace(base, geofence=geofence, start_delay_utc=hms, start_delay_at_s=go_wall_time_s)
    missions, writers, new = mission_writers(doc, options, list(man.formats))
    _write(plan_dir, doc.with_missions(new), writers, man)
    for m in missions:
        log.info("%s: %d items, on-board start %s, first coordinated item %d", m.uav, len(m.items),
                 new.start_delay_utc or "none", m.start_seq)
    return missions


def mission_writers(doc: PlanDocument, options: MissionOptions, formats: list[str],
                    terrain=None) -> tuple[list[Mission], dict[str, Writer], Manifest]:
    """Build the missions and the writers of their files (nothing written yet); ``terrain``: the
    plan's own, for the geofences (else rebuilt)."""
    missions = build_missions(doc, options)
    if options.geofence:
        missions = with_fences(doc, missions, terrain)
    writers: dict[str, Writer] = {}

    def text_writer(text: str) -> Writer:
        return lambda p: p.write_text(text, encoding="utf-8")

    for m in missions:
        if "plan" in formats:
            writers[f"{m.uav}.plan"] = text_writer(plan_text(m))
        if "waypoints" in formats:
            writers[f"{m.uav}.waypoints"] = text_writer(waypoints_text(m))
    if "geojson" in formats:
        writers["mission.geojson"] = text_writer(geojson_text(missions, (doc.target.lat_deg, doc.target.lon_deg)))
    return missions, writers, manifest(missions, options, formats)


def with_fences(doc: PlanDocument, missions: list[Mission], terrain=None) -> list[Mission]:
    """Each mission with its UAV's geofence (the grown obstacles at its altitude, :mod:`.fence`);
    without one, with a warning, if the terrain cannot be rebuilt."""
    try:
        polygons = fence_polygons(doc, terrain=terrain)
    except UavMissionError as exc:
        log.warning("no geofence: the terrain could not be rebuilt (%s)", exc)
        return missions
    return [replace(m, fence=fence_items(p)) for m, p in zip(missions, polygons)]


def _old_manifest(out_dir: Path) -> Manifest | None:
    """The manifest already in ``out_dir`` (None if there is no readable one)."""
    try:
        return load_plan_doc(out_dir).missions
    except PlanDirError:
        return None


def remove_stale(out_dir: Path, old: Manifest | None, keep: set[str]) -> None:
    """Mission files of a previous export that this one did not rewrite."""
    for n in [] if old is None else old.file_names():
        if n not in keep and n.endswith((".plan", ".waypoints", ".geojson")):
            try:
                (out_dir / n).unlink()
            except FileNotFoundError:
                pass


def _write(out_dir: Path, doc: PlanDocument, writers: dict[str, Writer], old: Manifest | None) -> list[Path]:
    text = plan_json_text(doc)
    writers = {**writers, "plan.json": lambda p: p.write_text(text, encoding="utf-8")}
    written = write_files_atomically(out_dir, writers)
    remove_stale(out_dir, old, set(writers))
    return written


def export_plan_dir(plan_dir: str | Path, out_dir: str | Path | None = None, *,
                    formats: Iterable[str] | None = None, **option_overrides) -> tuple[list[Mission], list[Path]]:
    """Regenerate the missions of ``plan_dir`` into ``out_dir`` (default:
    ``plan_dir``) and update the manifest in ``out_dir/plan.json``."""
    plan_dir = Path(plan_dir)
    out_dir = plan_dir if out_dir is None else Path(out_dir)
    doc = load_plan_doc(plan_dir)
    doc.check_times(str(plan_dir / "plan.json"))
    options = options_from(doc, **option_overrides)
    fmts = formats_from(doc, formats)
    missions, writers, man = mission_writers(doc, options, fmts)
    old = doc.missions if out_dir.resolve() == plan_dir.resolve() else None
    written = _write(out_dir, doc.with_missions(man), writers, old)
    for m in missions:
        log.info("%s: %d items for %s (first coordinated item %d)", m.uav, len(m.items), m.profile.name,
                 m.start_seq)
    _check_timing(doc, missions, out_dir)
    return missions, written


def _check_timing(doc: PlanDocument, missions: list[Mission], out_dir: Path) -> None:
    """Written, but flown with their turns the missions miss the arrival tolerance: exit 1."""
    why = turn_timing_miss(missions, doc.scenario.resolved.coordination.arrival_tolerance_s)
    if why is not None:
        raise MissionTimingError(f"the missions in {out_dir} are not coordinated: {why}")


def write_plan_dir(doc: PlanDocument, out_dir: str | Path, files: dict[str, Writer], *,
                   missions: bool = True, terrain=None) -> list[Path]:
    """Write a new plan: ``plan.json``, the planner's ``files`` (name →
    writer) and, with ``missions``, the missions of the scenario's
    ``[mission]`` section, in one atomic write into ``out_dir``.  If the
    missions cannot be built (a speed outside the vehicle's limits) the rest
    is written and :class:`~uavmission.errors.MissionError` raised.  ``terrain``: the plan's
    own, for the geofences (else rebuilt from the plan's scenario)."""
    out_dir = Path(out_dir)
    writers = dict(files)
    mission_error = None
    man = None
    built: list[Mission] = []
    if missions:
        try:
            built, mission_files, man = mission_writers(doc, options_from(doc), formats_from(doc), terrain)
            writers.update(mission_files)
        except MissionError as exc:
            mission_error = exc
    # Mission files of an earlier run that this one does not rewrite are stale.
    written = _write(out_dir, doc.with_missions(man), writers, _old_manifest(out_dir))
    if mission_error is not None:
        raise MissionError(f"the plan was written to {out_dir}, its missions were not: {mission_error}; "
                           f"fix that and run `uavmission export {out_dir}`")
    _check_timing(doc, built, out_dir)
    return written
