"""Flight logs: positions and mission progress per system id, aligned to the plan.

:func:`read_flight_log` reads a MAVLink telemetry log (``.tlog``, framed
here so that damaged parts are skipped and a cut-off end is dropped, each
with a :class:`LogDamagedWarning`) or an ArduPilot DataFlash log (``.bin``,
with pymavlink's reader) or PX4 ULogs (``.ulg``: :mod:`.ulog`).  The
result is a :class:`FlightLog` with one :class:`LogSystem` per system id
(position arrays ``(n,)`` on the log and the vehicle clock,
MISSION_CURRENT ``(m,)``, MISSION_ITEM_REACHED ``(r,)``).
:func:`log_timeline` matches the systems to the plan's UAVs (system id and
distance to the planned path) and aligns them at the coordinated start
(:class:`Alignment`), giving a
:class:`~uavmission.flight.Timeline`.
"""

from __future__ import annotations

import logging
import math
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyproj

from .align import recorded_start, target_reached
from ._util import _polyline_distance, _utc, project_to_segments
from ..errors import FlightLogError, LogClockWarning, LogDamagedWarning, LogMatchWarning, ValidationInputError
from .plan import PlannedUav, ValidationPlan
from ..flight import Timeline

log = logging.getLogger(__name__)

__all__ = ["LogSystem", "FlightLog", "read_flight_log", "Alignment", "log_timeline"]


@dataclass(frozen=True, eq=False)
class LogSystem:
    """Positions and mission progress of one system id in a log.

    Position arrays have shape ``(n,)``: ``t_log_s`` on the log's clock
    (tlog: the ground station's receive time, Unix seconds; DataFlash: the
    vehicle's GPS time), ``t_boot_s`` on the vehicle's clock (time since
    boot), WGS 84 ``lat_deg``/``lon_deg``, ``alt_m`` above sea level,
    ``speed_m_s`` ground speed.  ``current_*`` ``(m,)``: MISSION_CURRENT
    (log clock, item number); ``reached_*`` ``(r,)``: MISSION_ITEM_REACHED.
    """

    sysid: int
    t_log_s: np.ndarray
    t_boot_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    speed_m_s: np.ndarray
    current_t_log_s: np.ndarray
    current_seq: np.ndarray
    reached_t_log_s: np.ndarray
    reached_seq: np.ndarray
    airspeed_m_s: np.ndarray | None = None  # (n,) true airspeed at the positions, where the log has it (ULog)

    def boot_time(self, t_log_s) -> np.ndarray:
        """Vehicle clock at log times (interpolated between position messages)."""
        return np.interp(np.asarray(t_log_s, dtype=float), self.t_log_s, self.t_boot_s)


@dataclass(frozen=True, eq=False)
class FlightLog:
    """What a log holds for validation.  ``systems``: the system ids with
    positions; ``seen``: every system id with any message (count);
    ``stopped``: where reading stopped early, or None."""

    path: Path
    kind: str  # "tlog", "dataflash" or "ulog"
    systems: dict[int, LogSystem]
    seen: dict[int, int]
    n_messages: int
    damaged_bytes: int = 0
    stopped: str | None = None


ULOG_MAGIC = b"ULog\x01\x12\x35"
_GEOD = pyproj.Geod(ellps="WGS84")
_DF_MAGIC = b"\xa3\x95"


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a MAVLink telemetry log (``.tlog``: 8-byte big-endian microsecond timestamp before each
    MAVLink 1 or 2 packet), an ArduPilot DataFlash log (``.bin``) or PX4 ULogs (a ``.ulg``, or a directory
    of them, one per vehicle: :mod:`.ulog`).  Damaged parts are skipped and a cut-off end is dropped, each
    with a :class:`LogDamagedWarning` naming the bytes and the log time; a log without positions is a
    :class:`FlightLogError`."""
    path = Path(path)
    if path.is_dir():  # PX4 ULogs, one per vehicle (validate/ulog.py)
        from .ulog import read_ulog_dir
        return read_ulog_dir(path, LogSystem, FlightLog)
    if not path.is_file():
        raise FlightLogError(f"{path}: no such log file" if not path.exists() else f"{path}: not a file")
    with open(path, "rb") as f:
        head = f.read(8)
    if head.startswith(ULOG_MAGIC) or path.suffix.lower() == ".ulg":
        from .ulog import read_ulog  # pyulog, imported there only
        return read_ulog(path, LogSystem, FlightLog)
    if path.suffix.lower() in (".bin", ".px4log") or head.startswith(_DF_MAGIC):
        flog = _read_dataflash(path)
    else:
        flog = _read_tlog(path)
    if not flog.systems:
        seen = ", ".join(f"{s} ({c} messages)" for s, c in sorted(flog.seen.items())) or "none"
        what = "GLOBAL_POSITION_INT" if flog.kind == "tlog" else "POS or GPS"
        raise FlightLogError(f"{path}: no position messages ({what} with a position) in the log; "
                             f"{flog.n_messages} messages read, from system ids {seen}")
    return flog


class _SystemRows:
    def __init__(self):
        self.pos: dict[int, list[tuple[float, float, float, float, float, float]]] = {}
        self.cur: list[tuple[float, int]] = []
        self.reached: list[tuple[float, int]] = []

    def build(self, sysid: int) -> LogSystem | None:
        if not self.pos:
            return None
        # The autopilot's positions (component 1), else the component with the most.
        comp = 1 if 1 in self.pos else max(self.pos, key=lambda c: len(self.pos[c]))
        a = np.array(self.pos[comp], dtype=float)
        order = np.argsort(a[:, 0], kind="stable")
        a = a[order]
        c = np.array(self.cur, dtype=float).reshape(-1, 2)
        r = np.array(self.reached, dtype=float).reshape(-1, 2)
        return LogSystem(sysid, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], c[:, 0],
                         c[:, 1].astype(np.int64), r[:, 0], r[:, 1].astype(np.int64))


class _TlogScan:
    """One pass over a tlog's bytes ``data``: frames each MAVLink 1 or 2
    packet after its 8-byte big-endian microsecond timestamp, decodes the
    wanted ones (GLOBAL_POSITION_INT, MISSION_CURRENT,
    MISSION_ITEM_REACHED) into ``rows`` per system id and skips damaged
    parts (``damaged``: (first byte, end byte, last good log time)) to the
    next packet with a good CRC; ``stopped`` says where a cut-off end
    stopped it."""

    def __init__(self, path: Path, data: bytes):
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        self.path = path
        self.data = data
        self.size = len(data)
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        self.mmap = mavlink.mavlink_map
        self.crc = mavlink.x25crc
        self.sig_len = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
        self.GPI, self.MC, self.MIR = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                       mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
                                       mavlink.MAVLINK_MSG_ID_MISSION_ITEM_REACHED)
        self.wanted = {self.GPI, self.MC, self.MIR}
        self.rows: dict[int, _SystemRows] = {}
        self.seen: dict[int, int] = {}
        self.n_msg = 0
        self.last_t: float | None = None
        self.first_t: float | None = None
        self.damaged: list[tuple[int, int, float | None]] = []
        self.stopped: str | None = None

    def frame_at(self, ofs: int, check_crc: bool):
        """(total length, sysid, compid, msgid, header len, payload len); "short" for a
        packet cut off by the end of the data; None where no packet is framed."""
        data, size = self.data, self.size
        if ofs + 8 + 8 > size:
            return None
        marker = data[ofs + 8]
        if marker == 0xFE:
            plen = data[ofs + 9]
            hdr = 6
            sysid, compid, msgid = data[ofs + 11], data[ofs + 12], data[ofs + 13]
            total = hdr + plen + 2
        elif marker == 0xFD:
            if ofs + 8 + 12 > size:
                return "short"  # a MAVLink 2 header cut off by the end of the data
            plen = data[ofs + 9]
            flags = data[ofs + 10]
            hdr = 10
            sysid, compid = data[ofs + 13], data[ofs + 14]
            msgid = data[ofs + 15] | (data[ofs + 16] << 8) | (data[ofs + 17] << 16)
            total = hdr + plen + 2 + (self.sig_len if flags & 0x01 else 0)
            if flags & ~0x01:
                return None  # unknown incompatibility flags: not a packet
        else:
            return None
        if ofs + 8 + total > size:
            return "short"
        if check_crc or msgid in self.wanted:
            m = self.mmap.get(msgid)
            if m is None:
                if check_crc:
                    return None
            else:
                p0 = ofs + 8
                c = self.crc(data[p0 + 1:p0 + hdr + plen])
                c.accumulate(bytes((m.crc_extra,)))
                if c.crc != (data[p0 + hdr + plen] | (data[p0 + hdr + plen + 1] << 8)):
                    return None
        return total, sysid, compid, msgid, hdr, plen

    def plausible(self, t: float) -> bool:
        return self.last_t is None or abs(t - self.last_t) <= 86400.0

    def run(self) -> None:
        data, size = self.data, self.size
        ofs = 0
        while ofs < size:
            fr = self.frame_at(ofs, check_crc=False)
            t = struct.unpack_from(">Q", data, ofs)[0] * 1e-6 if ofs + 8 <= size else None
            if fr == "short" or (fr is None and ofs + 8 + 8 > size):
                self.stopped = (f"the log is cut off at byte {size}: the message at byte {ofs} is incomplete "
                                f"({size - ofs} of its bytes are there); read up to log time "
                                f"{_utc(self.last_t) if self.last_t is not None else 'start'}")
                return
            if fr is None or t is None or not self.plausible(t):
                # Damaged: skip to the next packet with a good CRC.
                end, found = self.resync(ofs)
                self.damaged.append((ofs, end, self.last_t))
                if not found:
                    return
                ofs = end
                continue
            self.take(ofs, t, fr)
            ofs += 8 + fr[0]

    def resync(self, start: int) -> tuple[int, bool]:
        """Damage at ``start``: the next offset that frames a packet with a
        good CRC and a plausible time, and True; else the end and False."""
        data, size = self.data, self.size
        ofs = start + 1
        while ofs + 16 <= size:
            nxt = [x for x in (data.find(b"\xfe", ofs + 8), data.find(b"\xfd", ofs + 8)) if x >= 0]
            if not nxt:
                break
            ofs = min(nxt) - 8
            fr = self.frame_at(ofs, check_crc=True)
            if isinstance(fr, tuple) and self.plausible(struct.unpack_from(">Q", data, ofs)[0] * 1e-6):
                return ofs, True
            ofs += 1
        return size, False

    def take(self, ofs: int, t: float, fr: tuple) -> None:
        """Count the packet framed at ``ofs`` (``fr``, log time ``t``) and keep it if wanted."""
        total, sysid, compid, msgid, hdr, plen = fr
        self.n_msg += 1
        self.seen[sysid] = self.seen.get(sysid, 0) + 1
        if self.first_t is None:
            self.first_t = t
        self.last_t = t
        if msgid not in self.wanted:
            return
        try:
            msg = self.mav.decode(bytearray(self.data[ofs + 8:ofs + 8 + total]))
        except Exception as exc:  # pymavlink raises MAVError, struct.error …
            self.damaged.append((ofs, ofs + 8 + total, self.last_t))
            log.debug("%s: byte %d: %s", self.path, ofs, exc)
            return
        r = self.rows.setdefault(sysid, _SystemRows())
        if msgid == self.GPI:
            if msg.lat != 0 or msg.lon != 0:  # 0, 0: no position yet
                r.pos.setdefault(compid, []).append(
                    (t, msg.time_boot_ms * 1e-3, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                     math.hypot(msg.vx, msg.vy) * 1e-2))
        elif msgid == self.MC:
            r.cur.append((t, int(msg.seq)))
        else:
            r.reached.append((t, int(msg.seq)))


def _read_tlog(path: Path) -> FlightLog:
    scan = _TlogScan(path, path.read_bytes())
    scan.run()
    damaged, first_t, last_t, stopped = scan.damaged, scan.first_t, scan.last_t, scan.stopped
    bad = sum(b - a for a, b, _ in damaged)
    for a, b, t in damaged[:5]:
        when = "before the first message" if t is None else f"after log time {_utc(t)}" + (
            f" ({t - first_t:.1f} s into the log)" if first_t is not None else "")
        warnings.warn(f"{path}: bytes {a}..{b} ({b - a} bytes) are not MAVLink packets (damaged?), skipped, {when}",
                      LogDamagedWarning, stacklevel=3)
    if len(damaged) > 5:
        warnings.warn(f"{path}: {len(damaged) - 5} more damaged parts skipped ({bad} damaged bytes in all)",
                      LogDamagedWarning, stacklevel=3)
    if stopped is not None:
        if first_t is not None and last_t is not None:
            stopped += f" ({last_t - first_t:.1f} s into the log)"
        warnings.warn(f"{path}: {stopped}", LogDamagedWarning, stacklevel=3)
    systems = {s: ls for s, r in scan.rows.items() if (ls := r.build(s)) is not None}
    log.info("%s: %d MAVLink messages, systems %s, positions of %s", path, scan.n_msg, sorted(scan.seen),
             sorted(systems))
    return FlightLog(path, "tlog", systems, scan.seen, scan.n_msg, bad, stopped)


def _read_dataflash(path: Path) -> FlightLog:
    from pymavlink import mavutil

    try:
        df = mavutil.mavlink_connection(str(path))
    except Exception as exc:  # DFReader raises plain exceptions on a bad header
        raise FlightLogError(f"{path}: not a readable DataFlash log: {exc}") from None
    sysid = 1
    pos: list[tuple] = []
    gps: list[tuple] = []
    n_msg = 0
    stopped = None
    try:
        while True:
            m = df.recv_match(type=["POS", "GPS", "PARM"])
            if m is None:
                break
            n_msg += 1
            typ = m.get_type()
            if typ == "PARM":
                if m.Name in ("SYSID_THISMAV", "MAV_SYSID"):
                    sysid = int(m.Value)
                continue
            lat, lon = float(m.Lat), float(m.Lng)
            if lat == 0 and lon == 0:
                continue
            row = (float(m._timestamp), float(m.TimeUS) * 1e-6, lat, lon, float(m.Alt))
            if typ == "POS":
                pos.append(row)
            elif getattr(m, "Status", 3) >= 3:
                gps.append(row + (float(m.Spd),))
    except Exception as exc:  # a damaged record: keep what was read
        stopped = f"reading stopped at a damaged record after {n_msg} records ({exc})"
        warnings.warn(f"{path}: {stopped}", LogDamagedWarning, stacklevel=3)
    finally:
        try:
            df.close()
        except Exception:  # pragma: no cover - DFReader without a map
            pass
    systems = {}
    rows = pos or [g[:5] for g in gps]
    if rows:
        a = np.array(rows, dtype=float)
        a = a[np.argsort(a[:, 1], kind="stable")]
        if gps:
            g = np.array(gps, dtype=float)
            g = g[np.argsort(g[:, 1], kind="stable")]
            speed = np.interp(a[:, 1], g[:, 1], g[:, 5])
        else:
            speed = np.zeros(a.shape[0])
        empty = np.zeros(0)
        systems[sysid] = LogSystem(sysid, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], speed, empty,
                                   empty.astype(np.int64), empty, empty.astype(np.int64))
    return FlightLog(path, "dataflash", systems, {sysid: n_msg}, n_msg, 0, stopped)


@dataclass(frozen=True)
class Alignment:
    """How a log's clock was mapped to time since the coordinated start.

    ``clock``: "log" (one clock for all UAVs: the coordinated start is the
    earliest start event of any UAV) or "boot" (each vehicle's own clock,
    each UAV aligned at its own start event).  ``events``: per matched UAV
    ``(name, rule, event time on its clock)``, rule "MISSION_CURRENT",
    "MISSION_ITEM_REACHED" (each followed by ", start pass" when the event
    was moved to the closest pass of the start point, see
    :func:`log_timeline`) or "start point".  ``t0_s``: the log-clock time of
    the coordinated start (None with the boot clock).  ``reached``: per UAV
    whose log has it ``(name, time since the start)`` of the vehicle's
    MISSION_ITEM_REACHED of its target, which it sends up to its acceptance
    radius before it is over the target (the arrival validate judges is the
    closest approach to the target point).
    """

    clock: str
    t0_s: float | None
    events: tuple[tuple[str, str, float], ...]
    reached: tuple[tuple[str, float], ...] = ()
    recorded_start: str | None = None  # where time 0 came from when it was recorded (start.json …)

    def to_dict(self) -> dict[str, Any]:
        return {"clock": self.clock, "t0_s": self.t0_s, "t0_utc": None if self.t0_s is None else _utc(self.t0_s),
                "events": [{"uav": n, "rule": r, "t_s": t} for n, r, t in self.events],
                "target_reached": [{"uav": n, "t_s": round(t, 3)} for n, t in self.reached],
                "recorded_start": self.recorded_start}


_REPORT_LAG_S = 2.5  # MISSION_CURRENT comes at ~1 Hz: up to this long after the switch it reports


def _closest_pass(t: np.ndarray, e: np.ndarray, n: np.ndarray, p: np.ndarray, lo: float, hi: float,
                  radius: float) -> float | None:
    """Time of the closest approach to point ``p`` (straight between samples)
    in the time window ``[lo, hi]``, if it is a pass (not at an edge of the
    window or of the track) within ``radius``; else None."""
    sel = np.flatnonzero((t >= lo) & (t <= hi))
    if sel.size < 2:
        return None
    a, b = int(sel[0]), int(sel[-1])
    f, d = project_to_segments(p[0], p[1], e[a:b], n[a:b], e[a + 1:b + 1], n[a + 1:b + 1])
    j = int(np.argmin(d))
    if d[j] > radius:
        return None
    at_edge = (j == 0 and f[j] <= 0.0) or (j == d.size - 1 and f[j] >= 1.0)
    if at_edge and d[j] > 1.0:  # still closing in, or already leaving: not the pass
        return None
    ta, tb = t[a + j], t[a + j + 1]
    return float(ta + f[j] * (tb - ta))


def _start_event(u: PlannedUav, ls: LogSystem, e: np.ndarray, n: np.ndarray, radius: float):
    """(rule, log time) of the UAV's coordinated start, or None (see :func:`log_timeline`)."""
    start_nav = u.start_seq - 1  # the start NAV_WAYPOINT's item number
    last_nav = u.start_seq + 2 * u.n_leg - 1  # the target's item number
    sel = (ls.current_seq >= u.start_seq) & (ls.current_seq <= last_nav)
    reached = ls.reached_t_log_s[ls.reached_seq == start_nav]
    event = None
    if sel.any():
        i = int(np.argmax(sel))
        t_mc = float(ls.current_t_log_s[i])
        if ls.current_seq[i] == u.start_seq:
            # The current item was set to the first leg's DO_CHANGE_SPEED (`uavmission start`): the
            # start is that moment, wherever the vehicle is.
            return "MISSION_CURRENT", t_mc
        # The vehicle flew through its start waypoint: accepted at its acceptance radius, reported
        # by MISSION_ITEM_REACHED at once and by the next MISSION_CURRENT (~1 Hz).
        near = reached[(reached >= t_mc - _REPORT_LAG_S) & (reached <= t_mc + 0.5)]
        event = ("MISSION_ITEM_REACHED", float(near[-1])) if near.size else ("MISSION_CURRENT", t_mc)
    elif reached.size:
        event = ("MISSION_ITEM_REACHED", float(reached[0]))
    if event is not None:
        # Accepted up to the acceptance radius before the point: the start is the closest pass of
        # the start point just after (while crossing the acceptance circle).
        rule, t_ev = event
        acc = max(u.profile.acceptance_radius_m, 1.0)
        lo = t_ev - _REPORT_LAG_S
        hi = t_ev + acc / max(u.profile.speed_min_m_s, 1.0) + _REPORT_LAG_S
        t_pass = _closest_pass(ls.t_log_s, e, n, u.waypoints_m[0], lo, hi, acc)
        return (f"{rule}, start pass", t_pass) if t_pass is not None else event
    # Geometric: the last closest pass of the start point before the first
    # closest pass of waypoint 1.
    d1 = np.hypot(e - u.waypoints_m[1, 0], n - u.waypoints_m[1, 1])
    i1 = int(np.argmin(d1))
    d0 = np.hypot(e[:i1 + 1] - u.waypoints_m[0, 0], n[:i1 + 1] - u.waypoints_m[0, 1])
    if d0.size == 0 or d0.min() > radius:
        return None
    i0 = int(d0.size - 1 - np.argmin(d0[::-1]))
    return "start point", float(ls.t_log_s[i0])


def _match_systems(plan: ValidationPlan, flog: FlightLog, match_radius_m: float):
    """The log's systems that are the plan's UAVs: ``{j: (system, east,
    north)}`` (east/north ``(n,)`` in the plan's frame), and a note for each
    UAV left out (each also a :class:`LogMatchWarning`)."""
    matched: dict[int, tuple[LogSystem, np.ndarray, np.ndarray]] = {}
    notes = []
    for j, u in enumerate(plan.uavs):
        ls = flog.systems.get(u.sysid)
        if ls is None:
            # stacklevel: _match_systems, log_timeline, its caller.
            warnings.warn(f"{flog.path}: {u.name} (system id {u.sysid}) is not in the log"
                          + ("" if u.sysid not in flog.seen else " with a position"), LogMatchWarning, stacklevel=3)
            notes.append(f"{u.name} (sysid {u.sysid}) not in the log")
            continue
        # Far away (another continent): the great-circle distance, not ENU.
        o = plan.frame.origin
        _, _, dist_o = _GEOD.inv(np.full(ls.lat_deg.size, o.lon_deg), np.full(ls.lat_deg.size, o.lat_deg),
                                 ls.lon_deg, ls.lat_deg)
        reach = float(np.hypot(u.waypoints_m[:, 0], u.waypoints_m[:, 1]).max())  # the path's farthest point
        if dist_o.min() > reach + match_radius_m + 10_000.0:
            i = int(np.argmin(dist_o))
            dmin = float(dist_o[i]) - reach  # a lower bound of the distance to the path
            e = n = None
        else:
            e, n = plan.frame.horizontal_to_enu(ls.lat_deg, ls.lon_deg)
            d, _ = _polyline_distance(e, n, u.waypoints_m)
            i = int(np.argmin(d))
            dmin = float(d[i])
        if dmin > match_radius_m:
            far = f"{dmin / 1000:.0f} km" if dmin >= 10_000 else f"{dmin:.0f} m"
            msg = (f"system id {u.sysid} of the log is not {u.name} of this plan: its track comes no closer than "
                   f"{far} to {u.name}'s planned path (nearest at lat {ls.lat_deg[i]:.5f}, lon {ls.lon_deg[i]:.5f}; "
                   f"a match needs {match_radius_m:g} m)")
            warnings.warn(f"{flog.path}: {msg}; left out", LogMatchWarning, stacklevel=3)
            notes.append(msg)
            continue
        matched[j] = (ls, e, n)
    return matched, notes


def _warn_clock_rates(plan: ValidationPlan, flog: FlightLog, matched: dict, clock: str) -> None:
    """A :class:`LogClockWarning` for each UAV whose vehicle clock runs
    more than 10 % off the log clock (SITL speed-up) when times are on the
    log clock."""
    for j, (ls, _, _) in matched.items():
        span_log = ls.t_log_s[-1] - ls.t_log_s[0]
        span_boot = ls.t_boot_s[-1] - ls.t_boot_s[0]
        if clock == "log" and span_log > 10.0 and abs(span_boot / span_log - 1.0) > 0.1:
            warnings.warn(f"{flog.path}: {plan.uavs[j].name}: the vehicle clock runs {span_boot / span_log:.2f}x the "
                          f"log clock (SITL speed-up?); times are on the log clock, use clock 'boot' "
                          f"(--clock boot) to validate on the vehicle's", LogClockWarning, stacklevel=3)


def _aligned_tracks(plan: ValidationPlan, flog: FlightLog, matched: dict, events: dict, clock: str,
                    t0: float | None) -> list[dict[str, np.ndarray] | None]:
    """Per UAV of the plan its track (columns ``(n,)``, time since the
    coordinated start, sorted), None when not matched (or, on the boot
    clock, without a start event: a :class:`LogMatchWarning`)."""
    tracks: list[dict[str, np.ndarray] | None] = [None] * len(plan.uavs)
    for j, (ls, e, n) in matched.items():
        if clock == "log":
            t = ls.t_log_s - t0
        else:
            if j not in events:
                warnings.warn(f"{flog.path}: {plan.uavs[j].name}: no start event on its own clock; left out",
                              LogMatchWarning, stacklevel=3)
                continue
            t = ls.t_boot_s - events[j][1]
        order = np.argsort(t, kind="stable")
        tracks[j] = dict(t_s=t[order], east_m=e[order], north_m=n[order], lat_deg=ls.lat_deg[order],
                         lon_deg=ls.lon_deg[order], alt_m=ls.alt_m[order], speed_m_s=ls.speed_m_s[order])
    return tracks


def log_timeline(plan: ValidationPlan, flog: FlightLog, *, clock: str = "log",
                 match_radius_m: float = 1000.0, reach_radius_m: float = 100.0, start_utc_s: float | None = None,
                 start_source: str = "--started-at") -> tuple[Timeline, Alignment]:
    """Match a log's systems to the plan's UAVs and align them in time.

    A system is UAV ``j`` when it has ``j``'s system id and its track comes
    within ``match_radius_m`` of ``j``'s planned path; otherwise it is left
    out with a :class:`LogMatchWarning`.  No UAV of the plan in the log is a
    :class:`FlightLogError`.

    Alignment, per UAV: the first MISSION_CURRENT whose item is a
    coordinated one (from ``start_seq``, the first leg's DO_CHANGE_SPEED, to
    the target), i.e. the moment the vehicle begins its first leg.  When that
    item is ``start_seq`` (the current item was set there, as ``uavmission
    start`` does) that moment is the start.  Otherwise the vehicle flew
    through its start waypoint, which the autopilot accepts at its
    acceptance radius (ArduPlane's WP_RADIUS, 90 m: ~6 s early) and reports
    at ~1 Hz: the event is the MISSION_ITEM_REACHED of the start waypoint
    just before (if the log has it), moved to the closest pass of the start
    point within the acceptance radius and the time to cross it.  Without a
    MISSION_CURRENT: the MISSION_ITEM_REACHED of the start waypoint (moved
    the same way), else the last time the track passes closest to its start
    point (within ``reach_radius_m``) before it first comes closest to
    waypoint 1.  With
    ``clock="log"`` time 0 is the earliest of these events over the UAVs
    (one coordinated start for all); with ``clock="boot"`` every UAV's own
    event on its own vehicle clock.

    ``start_utc_s``: the coordinated start as recorded (``uavmission start`` writes it to
    ``start.json``, what ``coordinate`` kept the team to); on the log clock of a telemetry log
    (UTC) that covers it, time 0 is that instant, not a start event.
    """
    if clock not in ("log", "boot"):
        raise ValidationInputError(f"clock {clock!r}: allowed are log, boot")
    matched, notes = _match_systems(plan, flog, match_radius_m)
    if not matched:
        plan_ids = ", ".join(f"{u.name} (sysid {u.sysid})" for u in plan.uavs)
        raise FlightLogError(f"{flog.path}: no UAV of this plan in the log; the plan's UAVs are {plan_ids}; "
                             + "; ".join(notes))
    _warn_clock_rates(plan, flog, matched, clock)
    events = {}
    for j, (ls, e, n) in matched.items():
        ev = _start_event(plan.uavs[j], ls, e, n, reach_radius_m)
        if ev is not None:
            rule, t_ev = ev
            events[j] = (rule, t_ev if clock == "log" else float(ls.boot_time(t_ev)))
    if not events:
        names = ", ".join(plan.uavs[j].name for j in matched)
        raise FlightLogError(f"{flog.path}: cannot find the coordinated start of {names}: no MISSION_CURRENT of a "
                             f"coordinated item (from the manifest's start_seq to the target) and no pass within "
                             f"{reach_radius_m:g} m of the start point before waypoint 1")
    t0 = min(t for _, t in events.values()) if clock == "log" else None
    recorded = recorded_start(flog, matched, start_utc_s, start_source) if clock == "log" else None
    if recorded is not None:
        t0 = recorded
        events = {j: (f"{start_source} (vehicle's start event at {t - t0:+.2f} s)", t) for j, (r, t) in events.items()}
    tracks = _aligned_tracks(plan, flog, matched, events, clock, t0)
    align = Alignment(clock, t0, tuple((plan.uavs[j].name, r, t) for j, (r, t) in sorted(events.items())),
                      target_reached(plan, matched, events, clock, t0),
                      start_source if recorded is not None else None)
    return Timeline.from_tracks(plan.names, tracks, plan.frame), align
