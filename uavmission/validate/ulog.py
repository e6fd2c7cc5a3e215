"""PX4 ULog (``.ulg``) flight logs, read with pyulog (imported here only, when a ULog is read).

A ULog is one vehicle.  What validation takes from it (topic names and fields
of PX4's ``msg/`` definitions):

* positions: ``vehicle_global_position`` ``lat``/``lon`` (degrees), ``alt``
  (AMSL, m) at ``timestamp`` (µs since boot); samples flagged
  ``lat_lon_valid = false`` (PX4 ≥ 1.14) or at 0, 0 are skipped.  The first
  instance (``multi_id`` 0), which is the estimator's selected output;
* ground speed: ``vel_n``/``vel_e`` of ``vehicle_global_position`` (PX4 up
  to 1.11), else ``vehicle_local_position`` ``vx``/``vy``, else the GPS's
  ``vel_n_m_s``/``vel_e_m_s``, else the differences of the positions;
* true airspeed: ``airspeed_validated.true_airspeed_m_s``, else
  ``airspeed.true_airspeed_m_s`` (kept in ``LogSystem.airspeed_m_s``);
* mission progress: ``mission_result`` ``seq_current`` (the MISSION_CURRENT
  equivalent: PX4's MAVLink module sends it as MISSION_CURRENT) and each new
  ``seq_reached`` ≥ 0 (MISSION_ITEM_REACHED);
* the system id: the ``MAV_SYS_ID`` parameter of the initial parameters,
  else 1 (PX4's default, as the DataFlash reader defaults to 1); the
  position match of :func:`~uavmission.validate.logs.log_timeline` then
  decides whether that system is the plan's UAV;
* the clocks: ``t_boot_s`` is ``timestamp`` (vehicle time since boot);
  ``t_log_s`` is UTC, ``timestamp`` shifted by the median of
  ``time_utc_usec − (timestamp + timestamp_time_relative)`` of
  ``vehicle_gps_position`` (else ``sensor_gps``) samples with a UTC time.
  Without one, ``t_log_s`` is the boot clock (a :class:`LogClockWarning`).

A directory of ``.ulg`` files (one per vehicle) is one fleet log: the
vehicles' UTC clocks make the one log clock.  A damaged or cut-off ULog is
read as far as it goes, with a :class:`LogDamagedWarning`; a ULog without
``vehicle_global_position`` positions is a :class:`FlightLogError` naming
the topics it has.

This module does not import :mod:`~uavmission.validate.logs` (no import
cycle): ``read_flight_log`` passes its ``LogSystem`` and ``FlightLog``.
"""

from __future__ import annotations

import contextlib
import io
import logging
import struct
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ._util import _utc
from ..errors import FlightLogError, LogClockWarning, LogDamagedWarning

log = logging.getLogger(__name__)

__all__ = ["read_ulog", "read_ulog_dir"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
_HEADER_LEN = 16
_MSG_TYPES = frozenset(b"BFIMPQARDLCSO")  # the message types of the ULog file format
POSITION_TOPIC = "vehicle_global_position"
_TOPICS = [POSITION_TOPIC, "vehicle_local_position", "vehicle_gps_position", "sensor_gps", "airspeed_validated",
           "airspeed", "mission_result"]


class _Walk:
    """The message framing of a ULog's bytes (3-byte header: uint16 size, uint8 type):
    ``starts`` (offsets of whole messages), ``topics`` (the names of the 'A'
    add-logged messages), ``cut`` (offset, full length) of a message cut off by
    the end of the file, ``bad`` the offset of the first unknown message type
    (damage: the framing is lost there)."""

    def __init__(self, data: bytes):
        self.size = len(data)
        self.topics: set[str] = set()
        self.cut: tuple[int, int] | None = None
        self.bad: int | None = None
        starts = []
        ofs = _HEADER_LEN
        while ofs < self.size:
            if ofs + 3 > self.size:
                self.cut = (ofs, 3)
                break
            msg_size, typ = struct.unpack_from("<HB", data, ofs)
            if typ not in _MSG_TYPES:
                self.bad = ofs
                break
            end = ofs + 3 + msg_size
            if end > self.size:
                self.cut = (ofs, 3 + msg_size)
                break
            if typ == 0x41 and msg_size > 3:  # 'A': uint8 multi_id, uint16 msg_id, char message_name[]
                self.topics.add(data[ofs + 6:end].decode("ascii", "replace"))
            starts.append(ofs)
            ofs = end
        self.starts = np.asarray(starts, dtype=np.int64)
        self.end = ofs  # where the framing stopped


class _TrackedBytes(io.BytesIO):
    """A file object that remembers how far it was read (``high``)."""

    high = 0

    def read(self, n: int | None = -1) -> bytes:
        b = super().read(n)
        self.high = max(self.high, self.tell())
        return b


def _load(path: Path, data: bytes, walk: _Walk) -> tuple[Any, list[str], int]:
    """pyulog's ULog of ``data`` (only the topics read here), the notes of
    damage, and the damaged byte count.  When pyulog raises part way, the
    file is read again up to the last whole message before where it failed
    (up to 3 times), keeping what comes before."""
    from pyulog import ULog

    notes: list[str] = []
    limit = len(data)
    for _ in range(4):
        fh = _TrackedBytes(data[:limit])
        try:
            with contextlib.redirect_stdout(io.StringIO()) as said:  # pyulog prints its complaints
                ulog = ULog(fh, _TOPICS)
        except Exception as exc:  # pyulog raises ULogException, struct.error, ValueError …
            before = walk.starts[walk.starts < max(fh.high - 3, 0)]
            if fh.high <= _HEADER_LEN or before.size == 0 or int(before[-1]) <= _HEADER_LEN:
                raise FlightLogError(f"{path}: not a readable PX4 ULog: {type(exc).__name__}: {exc}") from None
            notes.append(f"pyulog failed at byte {fh.high} ({type(exc).__name__}: {exc}); read up to the message "
                         f"at byte {int(before[-1])}")
            limit = int(before[-1])
            continue
        break
    else:  # pragma: no cover - four failures in a row
        raise FlightLogError(f"{path}: not a readable PX4 ULog: {'; '.join(notes)}")
    damaged = len(data) - limit
    said_text = " ".join(said.getvalue().split())
    if getattr(ulog, "file_corruption", False):
        at = f" from byte {walk.bad}" if walk.bad is not None else ""
        notes.append(f"damaged data{at} skipped by pyulog (to the next sync marker or message)"
                     + (f": {said_text[:200]}" if said_text else ""))
    if limit == len(data) and fh.high < len(data) and walk.cut is None:
        damaged += len(data) - fh.high
        notes.append(f"reading stopped at a damaged message before byte {fh.high} of {len(data)}; "
                     f"the {len(data) - fh.high} bytes after it are not read")
    if walk.cut is not None and limit == len(data):
        ofs, full = walk.cut
        damaged += len(data) - ofs
        notes.append(f"the log is cut off at byte {len(data)}: the message at byte {ofs} is incomplete "
                     f"({len(data) - ofs} of its {full} bytes are there)")
    return ulog, notes, damaged


def _dataset(ulog, name: str):
    """The topic's data (``{field: (n,) array}``) of its first instance, or None."""
    found = sorted((d for d in ulog.data_list if d.name == name), key=lambda d: d.multi_id)
    return found[0].data if found and found[0].data["timestamp"].size else None


def _utc_offset_s(ulog, path: Path) -> float | None:
    """UTC − boot time (s) from the GPS's ``time_utc_usec``, or None."""
    for name in ("vehicle_gps_position", "sensor_gps"):
        g = _dataset(ulog, name)
        if g is None or "time_utc_usec" not in g:
            continue
        utc = g["time_utc_usec"].astype(np.float64)
        boot = g["timestamp"].astype(np.float64)
        if "timestamp_time_relative" in g:  # timestamp + this = the boot time of the UTC time (SensorGps.msg)
            boot = boot + g["timestamp_time_relative"].astype(np.float64)
        ok = (utc > 0) & (boot > 0)
        if ok.any():
            off = (utc[ok] - boot[ok]) * 1e-6
            spread = float(np.percentile(off, 95) - np.percentile(off, 5))
            if spread > 1.0:
                warnings.warn(f"{path}: {name}.time_utc_usec jumps against the boot clock by {spread:.1f} s; "
                              f"the log clock uses the median offset", LogClockWarning, stacklevel=4)
            return float(np.median(off))
    return None


def _interp_where(t: np.ndarray, src: dict | None, fields: tuple[str, ...], valid: str | None = None):
    """The ``fields`` of topic ``src`` interpolated at boot times ``t`` (µs),
    or None when the topic or a field is missing (or no sample is valid)."""
    if src is None or any(f not in src for f in fields):
        return None
    ts = src["timestamp"].astype(np.float64)
    ok = np.ones(ts.size, dtype=bool) if valid is None or valid not in src else src[valid].astype(bool)
    for f in fields:
        ok &= np.isfinite(src[f].astype(np.float64))
    if not ok.any():
        return None
    order = np.argsort(ts[ok], kind="stable")
    return [np.interp(t, ts[ok][order], src[f][ok].astype(np.float64)[order]) for f in fields]


def _ground_speed(ulog, gp: dict, sel: np.ndarray, t_us: np.ndarray, lat, lon) -> tuple[np.ndarray, str]:
    """Ground speed (m/s) at the positions, and where it came from."""
    if "vel_n" in gp and "vel_e" in gp:
        return np.hypot(gp["vel_n"][sel].astype(float), gp["vel_e"][sel].astype(float)), "vehicle_global_position"
    v = _interp_where(t_us, _dataset(ulog, "vehicle_local_position"), ("vx", "vy"), "v_xy_valid")
    if v is not None:
        return np.hypot(*v), "vehicle_local_position"
    for name in ("vehicle_gps_position", "sensor_gps"):
        v = _interp_where(t_us, _dataset(ulog, name), ("vel_n_m_s", "vel_e_m_s"), "vel_ned_valid")
        if v is not None:
            return np.hypot(*v), name
    if lat.size < 2:
        return np.zeros(lat.size), "none"
    import pyproj

    _, _, d = pyproj.Geod(ellps="WGS84").inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    dt = np.maximum(np.diff(t_us) * 1e-6, 1e-6)
    s = d / dt
    return np.concatenate([s[:1], 0.5 * (s[:-1] + s[1:]), s[-1:]]), "positions"


def _airspeed(ulog, t_us: np.ndarray) -> np.ndarray | None:
    for name in ("airspeed_validated", "airspeed"):
        v = _interp_where(t_us, _dataset(ulog, name), ("true_airspeed_m_s",))
        if v is not None:
            return v[0]
    return None


def _mission(ulog) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """mission_result: (boot time s, seq_current) of every sample and
    (boot time s, seq) of every new ``seq_reached`` ≥ 0."""
    m = _dataset(ulog, "mission_result")
    empty = np.zeros(0)
    if m is None or "seq_current" not in m:
        return empty, empty.astype(np.int64), empty, empty.astype(np.int64)
    t = m["timestamp"].astype(np.float64) * 1e-6
    order = np.argsort(t, kind="stable")
    t, cur = t[order], m["seq_current"].astype(np.int64)[order]
    if "seq_reached" in m:
        r = m["seq_reached"].astype(np.int64)[order]
        new = (r >= 0) & np.concatenate([[True], r[1:] != r[:-1]])
        return t, cur, t[new], r[new]
    return t, cur, empty, empty.astype(np.int64)


def _sysid(ulog) -> tuple[int, bool]:
    v = ulog.initial_parameters.get("MAV_SYS_ID")
    try:
        s = int(v)
    except (TypeError, ValueError):
        return 1, False
    return (s, True) if 1 <= s <= 255 else (1, False)


def _no_positions(path: Path, walk: _Walk, ulog, why: str) -> FlightLogError:
    topics = sorted(walk.topics) or sorted({d.name for d in ulog.data_list})
    shown = ", ".join(topics[:40]) + (f" … ({len(topics)} in all)" if len(topics) > 40 else "")
    return FlightLogError(f"{path}: {why}; validate needs {POSITION_TOPIC} (lat, lon, alt); the log's topics are: "
                          f"{shown or 'none'}")


def _system(path: Path, ulog, walk: _Walk, make_system: Callable[..., Any]):
    """The LogSystem of the ULog, its system id (and whether it came from MAV_SYS_ID)."""
    gp = _dataset(ulog, POSITION_TOPIC)
    if gp is None or not all(k in gp for k in ("lat", "lon", "alt")):
        raise _no_positions(path, walk, ulog, f"no {POSITION_TOPIC} data in the log")
    t_us = gp["timestamp"].astype(np.float64)
    lat, lon, alt = (gp[k].astype(np.float64) for k in ("lat", "lon", "alt"))
    sel = np.isfinite(lat) & np.isfinite(lon) & np.isfinite(alt) & ((lat != 0) | (lon != 0)) & (t_us > 0)
    sel &= (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
    if "lat_lon_valid" in gp:
        sel &= gp["lat_lon_valid"].astype(bool)
    if not sel.any():
        raise _no_positions(path, walk, ulog, f"{POSITION_TOPIC} has {t_us.size} samples, none with a valid position")
    order = np.argsort(t_us[sel], kind="stable")
    idx = np.flatnonzero(sel)[order]
    t_us, lat, lon, alt = t_us[idx], lat[idx], lon[idx], alt[idx]
    speed, speed_from = _ground_speed(ulog, gp, idx, t_us, lat, lon)
    air = _airspeed(ulog, t_us)
    off = _utc_offset_s(ulog, path)
    if off is None:
        warnings.warn(f"{path}: no GPS UTC time (vehicle_gps_position / sensor_gps time_utc_usec) in the ULog: "
                      f"its log clock is the vehicle's boot clock", LogClockWarning, stacklevel=4)
        off = 0.0
    t_boot = t_us * 1e-6
    mc_t, mc_seq, mr_t, mr_seq = _mission(ulog)
    sysid, from_param = _sysid(ulog)
    log.info("%s: %d positions (speed from %s, airspeed %s), mission_result %d, system id %d%s", path, t_boot.size,
             speed_from, "yes" if air is not None else "no", mc_t.size, sysid, "" if from_param else " (default)")
    ls = make_system(sysid, t_boot + off, t_boot, lat, lon, alt, speed, mc_t + off, mc_seq, mr_t + off, mr_seq,
                     airspeed_m_s=air)
    return ls, from_param


def _read_one(path: Path, make_system: Callable[..., Any]):
    """(LogSystem, system id from MAV_SYS_ID?, messages read, damaged bytes, where it stopped or None)."""
    data = path.read_bytes()
    if not data.startswith(ULOG_MAGIC):
        raise FlightLogError(f"{path}: not a PX4 ULog: the file does not begin with the ULog magic bytes "
                             f"(ULog 0x01 0x12 0x35)" + (" (it is empty)" if not data else ""))
    if len(data) < _HEADER_LEN:
        raise FlightLogError(f"{path}: not a readable PX4 ULog: the {_HEADER_LEN}-byte header is cut off "
                             f"({len(data)} bytes)")
    walk = _Walk(data)
    ulog, notes, damaged = _load(path, data, walk)
    stopped = None
    if notes:
        last = ulog.last_timestamp
        upto = f"; read up to vehicle time {last * 1e-6:.1f} s since boot" if last else ""
        if last and ulog.start_timestamp:
            upto += f" ({(last - ulog.start_timestamp) * 1e-6:.1f} s into the log)"
        stopped = "; ".join(notes) + upto
        warnings.warn(f"{path}: {stopped}", LogDamagedWarning, stacklevel=4)
    ls, from_param = _system(path, ulog, walk, make_system)
    n_msg = int(walk.starts.size)
    return ls, from_param, n_msg, damaged, stopped


def read_ulog(path: str | Path, make_system: Callable[..., Any], make_log: Callable[..., Any]):
    """One PX4 ULog as a flight log (``make_log``: logs.FlightLog, kind "ulog") with one system
    (``make_system``: logs.LogSystem)."""
    path = Path(path)
    ls, _, n_msg, damaged, stopped = _read_one(path, make_system)
    return make_log(path, "ulog", {ls.sysid: ls}, {ls.sysid: n_msg}, n_msg, damaged, stopped)


def read_ulog_dir(path: str | Path, make_system: Callable[..., Any], make_log: Callable[..., Any]):
    """A directory of PX4 ULogs (``*.ulg``, one per vehicle) as one flight log: each vehicle its
    own system id (``MAV_SYS_ID``), on one UTC log clock.  Two files with one system id, or a
    directory without ``.ulg`` files, are a :class:`FlightLogError`."""
    path = Path(path)
    files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".ulg" and p.is_file())
    if not files:
        raise FlightLogError(f"{path}: a directory without PX4 ULogs (*.ulg); --log takes a log file (.tlog, .bin, "
                             f".ulg) or a directory of .ulg files, one per vehicle")
    systems: dict[int, Any] = {}
    owner: dict[int, Path] = {}
    seen: dict[int, int] = {}
    n_all = dmg_all = 0
    stops = []
    for f in files:
        ls, from_param, n_msg, damaged, stopped = _read_one(f, make_system)
        if ls.sysid in systems:
            why = "both have MAV_SYS_ID" if from_param else "one has no MAV_SYS_ID parameter (default 1)"
            raise FlightLogError(f"{path}: {owner[ls.sysid].name} and {f.name} are both system id {ls.sysid} ({why}); "
                                 f"a directory of ULogs needs one vehicle (system id) per file")
        systems[ls.sysid], owner[ls.sysid], seen[ls.sysid] = ls, f, n_msg
        n_all += n_msg
        dmg_all += damaged
        if stopped is not None:
            stops.append(f"{f.name}: {stopped}")
    log.info("%s: %d ULogs, systems %s (from %s)", path, len(files), sorted(systems),
             ", ".join(f"{s}: {owner[s].name}" for s in sorted(systems)))
    first = min(float(s.t_log_s[0]) for s in systems.values())
    log.debug("%s: log clock starts at %s", path, _utc(first))
    return make_log(path, "ulog", systems, seen, n_all, dmg_all, "; ".join(stops) or None)
