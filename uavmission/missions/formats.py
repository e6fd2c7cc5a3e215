"""Mission files: QGroundControl ``.plan``, ``.waypoints`` (QGC WPL 110) and GeoJSON.

Writers render a :class:`~uavmission.mission.Mission`; readers parse a file
from disk back into the items an autopilot would receive (``MissionFile``),
so ``upload`` and ``validate`` work from the files that will be flown.

Conventions kept:

* ``.plan``: the items never include home; ``plannedHomePosition`` holds it
  ``[lat, lon, alt AMSL]``, and for ArduPilot (``firmwareType`` 3) it
  becomes item 0 on upload, as QGroundControl does.  NaN params are
  written as ``null``, as QGroundControl writes them.
* ``.waypoints``: row 0 is home (Mission Planner, MAVProxy); for PX4 it is
  not part of the mission and is dropped on reading.
* GeoJSON (RFC 7946): WGS 84 longitude before latitude, no ``crs`` member.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import MissionFileError
from .profiles import AUTOPILOT_ARDUPILOTMEGA, AUTOPILOT_PX4
from .fence import fence_items_of, polygons_from_items
from .items import FRAME_MISSION, Mission, MissionItem

WPL_HEADER = "QGC WPL 110"


@dataclass(frozen=True)
class MissionFile:
    """Items of a mission file as they would be uploaded (``items[i].seq == i``)."""

    path: Path
    items: tuple[MissionItem, ...]
    autopilot: str | None  # "ardupilot", "px4" or None if the file does not say
    home: tuple[float, float, float] | None  # lat_deg, lon_deg, alt_m AMSL
    vehicle_type: int | None = None
    fence: tuple[MissionItem, ...] = ()  # the .plan's geoFence polygons as MAV_MISSION_TYPE_FENCE items


# --------------------------------------------------------------------- .plan

def _param(v: float) -> float | None:
    return None if math.isnan(v) else v


def plan_document(m: Mission, ground_station: str = "uavmission") -> dict[str, Any]:
    """The QGroundControl ``.plan`` JSON of a mission."""
    items = []
    for i, it in enumerate(m.item_after_home()):
        items.append({
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": i + 1,
            "frame": it.frame,
            "params": [_param(it.param1), _param(it.param2), _param(it.param3), _param(it.param4),
                       it.lat_deg, it.lon_deg, it.alt_m],
            "type": "SimpleItem",
        })
    p = m.profile
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [
            {"inclusion": p.inclusion, "polygon": [[lat, lon] for lat, lon in p.vertices], "version": 1}
            for p in polygons_from_items(m.fence)], "version": 2},
        "groundStation": ground_station,
        "mission": {
            "cruiseSpeed": int(round(p.cruise_speed_m_s)),  # QGC writes 15, and Mission Planner reads an int
            "firmwareType": p.mav_autopilot,
            "hoverSpeed": int(round(p.hover_speed_m_s)),
            "items": items,
            "plannedHomePosition": [m.home_lat_deg, m.home_lon_deg, m.home_alt_m],
            "vehicleType": p.mav_type,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def plan_text(m: Mission) -> str:
    return json.dumps(plan_document(m), indent=4) + "\n"


def _autopilot_name(firmware: int | None) -> str | None:
    return {AUTOPILOT_ARDUPILOTMEGA: "ardupilot", AUTOPILOT_PX4: "px4"}.get(firmware)  # type: ignore[arg-type]


def _fnum(v: Any, where: str, allow_null: bool = False) -> float:
    if v is None and allow_null:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MissionFileError(f"{where}: {v!r} is not a number")
    v = float(v)
    if math.isinf(v) or (math.isnan(v) and not allow_null):
        raise MissionFileError(f"{where}: {v!r} is not a finite number")
    return v


def _check_position(path: Path, where: str, frame: int, lat: float, lon: float, alt: float) -> None:
    """Latitude and longitude must be finite numbers in range on items with
    a position (NaN there would send a vehicle to 0°, 0°); the altitude may
    be NaN (QGroundControl writes null: keep the current altitude), not
    infinite."""
    if frame == FRAME_MISSION:
        return
    for name, v, lim in (("latitude", lat, 90.0), ("longitude", lon, 180.0)):
        if not math.isfinite(v) or abs(v) > lim:
            raise MissionFileError(f"{path}: {where}: {name} {v!r} is not valid; allowed is a finite number "
                                   f"within ±{lim:g}")
    if math.isinf(alt):
        raise MissionFileError(f"{path}: {where}: altitude {alt!r} is not valid; allowed is a finite number "
                               f"(or null/NaN: keep the current altitude)")


FLOAT32_MAX = 3.4028234663852886e38


def _check_wire(path: Path, where: str, command: int, frame: int, params: list[float]) -> None:
    """What MAVLink can carry (MISSION_ITEM_INT: command uint16, frame uint8,
    param1-4 and z float32), checked when the file is read, so an upload never
    fails after MISSION_COUNT has gone out."""
    if not 0 <= command <= 65535:
        raise MissionFileError(f"{path}: {where}: command {command} is not valid; allowed is 0..65535 "
                               "(MAV_CMD, uint16)")
    if not 0 <= frame <= 255:
        raise MissionFileError(f"{path}: {where}: frame {frame} is not valid; allowed is 0..255 (MAV_FRAME, uint8)")
    for k in (0, 1, 2, 3, 6):
        if abs(params[k]) > FLOAT32_MAX:  # NaN compares False: it is allowed (QGC writes null)
            raise MissionFileError(f"{path}: {where}: param{k + 1 if k < 4 else ' z (altitude)'} = {params[k]!r} "
                                   "is beyond float32 (±3.4e38), what MAVLink carries")


def read_plan(path: str | Path) -> MissionFile:
    """Parse a QGroundControl ``.plan`` file (simple items only)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MissionFileError(f"{path}: no such mission file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:
        raise MissionFileError(f"{path}: nested too deeply to be a QGroundControl plan") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{path}: not a QGroundControl plan (fileType must be \"Plan\")")
    mission = doc.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise MissionFileError(f"{path}: 'mission.items' must be a list of mission items")
    firmware = mission.get("firmwareType")
    autopilot = _autopilot_name(firmware)
    home_raw = mission.get("plannedHomePosition")
    home = None
    if home_raw is not None:
        if not (isinstance(home_raw, list) and len(home_raw) == 3):
            raise MissionFileError(f"{path}: mission.plannedHomePosition must be [lat, lon, alt]")
        home = tuple(_fnum(v, f"{path}: mission.plannedHomePosition") for v in home_raw)
    items: list[MissionItem] = []
    if autopilot == "ardupilot":
        if home is None:
            raise MissionFileError(f"{path}: an ArduPilot plan needs mission.plannedHomePosition (it becomes item 0)")
        items.append(MissionItem(seq=0, command=16, frame=0, lat_deg=home[0], lon_deg=home[1], alt_m=home[2],
                                 current=1, kind="home"))
    for i, raw in enumerate(mission["items"]):
        where = f"{path}: mission.items[{i}]"
        if not isinstance(raw, dict):
            raise MissionFileError(f"{where}: must be an object")
        if raw.get("type") != "SimpleItem":
            raise MissionFileError(f"{where}: type {raw.get('type')!r} is not supported (only SimpleItem)")
        params = raw.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}: 'params' must be a list of 7 values")
        p = [_fnum(v, f"{where}.params[{k}]", allow_null=True) for k, v in enumerate(params)]
        cmd, frame = raw.get("command"), raw.get("frame")
        if not isinstance(cmd, int) or isinstance(cmd, bool) or not isinstance(frame, int) or isinstance(frame, bool):
            raise MissionFileError(f"{where}: 'command' and 'frame' must be integers")
        if frame == FRAME_MISSION:  # no position: QGroundControl may write nulls there
            for k in (4, 5, 6):
                if math.isnan(p[k]):
                    p[k] = 0.0
        _check_position(path, f"mission.items[{i}]", frame, p[4], p[5], p[6])
        _check_wire(path, f"mission.items[{i}]", cmd, frame, p)
        items.append(MissionItem(seq=len(items), command=cmd, frame=frame, param1=p[0], param2=p[1],
                                 param3=p[2], param4=p[3], lat_deg=p[4], lon_deg=p[5], alt_m=p[6],
                                 autocontinue=1 if raw.get("autoContinue", True) else 0))
    vt = mission.get("vehicleType")
    fence = fence_items_of(doc.get("geoFence"), str(path))
    return MissionFile(path, tuple(items), autopilot, home, vt if isinstance(vt, int) else None, fence)


# ---------------------------------------------------------------- .waypoints

def _wpl_num(v: float, digits: int) -> str:
    if math.isnan(v):
        return "NaN"
    return f"{v:.{digits}f}"


def _wpl_row(it: MissionItem, seq: int) -> str:
    cols = [str(seq), str(it.current), str(it.frame), str(it.command),
            *(_wpl_num(v, 8) for v in it.params),
            _wpl_num(it.lat_deg, 8), _wpl_num(it.lon_deg, 8), _wpl_num(it.alt_m, 6), str(it.autocontinue)]
    return "\t".join(cols)


HOME_COMMENT = "# uavmission home"


def waypoints_text(m: Mission) -> str:
    """``QGC WPL 110`` text; row 0 is home (ArduPilot), then the mission items.

    For PX4, MAVProxy and Mission Planner upload row 0 as a real item, so a
    home row (at ground level) would send the vehicle there first: row 0
    repeats the mission's first item instead (flying it twice is harmless),
    and the home goes into a ``#`` comment line (mavwp keeps such lines as
    comments) that :func:`read_waypoints` reads."""
    rows = [WPL_HEADER]
    if m.profile.home_at_seq0:
        items = list(m.items)
    else:
        rows.append(f"{HOME_COMMENT} {m.home_lat_deg:.8f} {m.home_lon_deg:.8f} {m.home_alt_m:.6f} (AMSL); PX4 has "
                    f"no home item: row 0 repeats item 1, as MAVProxy and Mission Planner upload row 0 too")
        items = [m.items[0], *m.items]
    rows += [_wpl_row(it, i) for i, it in enumerate(items)]
    return "\n".join(rows) + "\n"


def _home_comment(path: Path, line: str) -> tuple[float, float, float] | None:
    if not line.startswith(HOME_COMMENT):
        return None
    try:
        lat, lon, alt = (float(v) for v in line[len(HOME_COMMENT):].split()[:3])
    except ValueError:
        raise MissionFileError(f"{path}: {line!r}: expected '{HOME_COMMENT} LAT LON ALT'") from None
    return lat, lon, alt


def read_waypoints(path: str | Path, *, home_item: bool = True) -> MissionFile:
    """Parse a ``QGC WPL 110`` file.  ``home_item``: row 0 is part of the
    mission (ArduPilot); with False it is only the home position (PX4)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionFileError(f"{path}: no such mission file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionFileError(f"{path}: cannot read: {exc}") from None
    # Blank lines and the "#" comment lines mavwp writes are not rows; line numbers stay the file's.
    numbered = [(k, ln) for k, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not numbered or not numbered[0][1].startswith("QGC WPL 110"):
        raise MissionFileError(f"{path}: line 1 must be {WPL_HEADER!r} (a Mission Planner waypoint file)")
    comments = [ln.strip() for _, ln in numbered[1:] if ln.lstrip().startswith("#")]
    rows = [(k, ln) for k, ln in numbered[1:] if not ln.lstrip().startswith("#")]
    items: list[MissionItem] = []
    home = None
    for row, (ln_no, line) in enumerate(rows):
        cols = line.split("\t") if "\t" in line else line.split()
        if len(cols) != 12:
            raise MissionFileError(f"{path}: line {ln_no}: {len(cols)} columns; a QGC WPL 110 row has 12")
        try:
            seq, cur, frame, cmd = (int(c) for c in cols[:4])
            vals = [float(c) for c in cols[4:11]]
            auto = int(cols[11])
        except ValueError:
            raise MissionFileError(f"{path}: line {ln_no}: not a number in {line!r}") from None
        if any(math.isinf(v) for v in vals[:4]):
            raise MissionFileError(f"{path}: line {ln_no}: a param is infinite")
        _check_position(path, f"line {ln_no}", frame, vals[4], vals[5], vals[6])
        _check_wire(path, f"line {ln_no}", cmd, frame, vals)
        if seq != row:
            raise MissionFileError(f"{path}: line {ln_no}: sequence {seq}, expected {row}")
        it = MissionItem(seq=seq, command=cmd, frame=frame, param1=vals[0], param2=vals[1], param3=vals[2],
                         param4=vals[3], lat_deg=vals[4], lon_deg=vals[5], alt_m=vals[6], current=cur,
                         autocontinue=auto)
        if seq == 0:
            home = (it.lat_deg, it.lon_deg, it.alt_m)
            if not home_item:
                continue
        items.append(MissionItem(**{**it.__dict__, "seq": len(items)}))
    if home is None:
        raise MissionFileError(f"{path}: no rows after the header (row 0 must be the home position)")
    if not home_item:
        home = next((h for h in (_home_comment(path, c) for c in comments) if h is not None), home)
    return MissionFile(path, tuple(items), "ardupilot" if home_item else "px4", home)


def read_mission_file(path: str | Path, *, autopilot: str | None = None) -> MissionFile:
    """Read a ``.plan`` or ``.waypoints`` file by its suffix.  ``autopilot``
    tells a ``.waypoints`` reader whether row 0 is a mission item."""
    path = Path(path)
    if path.suffix == ".plan":
        return read_plan(path)
    if path.suffix in (".waypoints", ".txt"):
        return read_waypoints(path, home_item=(autopilot != "px4"))
    raise MissionFileError(f"{path}: unknown mission file type {path.suffix!r}; allowed are .plan, .waypoints")


# ------------------------------------------------------------------ GeoJSON

def geojson_document(missions: list[Mission], target: tuple[float, float] | None = None) -> dict[str, Any]:
    """A FeatureCollection: per UAV its path (LineString), its waypoints (Points with uav,
    sysid, seq, kind, planned time, speed) and its run-out beyond the target (LineString,
    kind ``run_out``), and the target."""
    feats: list[dict[str, Any]] = []
    for m in missions:
        nav = [it for it in m.items if it.kind in ("start", "waypoint", "target")]
        speed_by_leg = {it.leg: it.param2 for it in m.items if it.kind == "speed"}
        feats.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": [[it.lon_deg, it.lat_deg] for it in nav]},
            "properties": {"uav": m.uav, "sysid": m.sysid, "kind": "path", "profile": m.profile.name,
                           "arrival_s": round(m.arrival_s, 3)},
        })
        for it in nav:
            # The speed of the leg that leaves this point (the last: that reaching it).
            leg = 0 if it.kind == "start" else it.leg
            speed = speed_by_leg.get(leg + 1 if it.kind == "waypoint" else leg)
            feats.append({
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": [it.lon_deg, it.lat_deg]},
                "properties": {"uav": m.uav, "sysid": m.sysid, "seq": it.seq, "kind": it.kind,
                               "t_s": None if it.t_s is None else round(it.t_s, 3),
                               "speed_m_s": None if speed is None else round(speed, 4),
                               "alt_m": round(it.alt_m, 2), "alt_frame": m.alt_frame},
            })
        run_out = [it for it in m.items if it.kind == "run_out"]
        if run_out and nav:
            # Flown on over the target at the last leg's speed (missions.items).
            feats.append({
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": [[nav[-1].lon_deg, nav[-1].lat_deg],
                                                                   [run_out[0].lon_deg, run_out[0].lat_deg]]},
                "properties": {"uav": m.uav, "sysid": m.sysid, "kind": "run_out", "seq": run_out[0].seq,
                               "length_m": round(m.run_out_m, 1)},
            })
    if target is not None:
        feats.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [target[1], target[0]]},
                      "properties": {"kind": "target"}})
    return {"type": "FeatureCollection", "features": feats}


def geojson_text(missions: list[Mission], target: tuple[float, float] | None = None) -> str:
    return json.dumps(geojson_document(missions, target), indent=1) + "\n"


def is_position_item(it: MissionItem) -> bool:
    return it.frame != FRAME_MISSION
