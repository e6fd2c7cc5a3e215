"""Timelines, columnar: where every UAV was (or will be) and when.

A :class:`Timeline` holds the rows of several UAVs, each column an array of
shape ``(n_rows,)`` (like pyulog), in a plan's ENU frame with time 0 at the
coordinated start; the planner's simulation, a re-flight of the mission
files, a recorded ``timeline.csv`` and a flight log all become one.  It is
written and read as ``timeline.csv`` (:meth:`Timeline.csv_text`,
:func:`read_timeline_csv`).  :func:`pair_separations` measures every pair
on a common time grid.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import TimelineFileError, ValidationWarning
from ..frame import EnuFrame

__all__ = ["TIMELINE_COLUMNS", "Timeline", "read_timeline_csv", "PairSeparation", "pair_separations",
           "interp_track"]

TIMELINE_COLUMNS = ("t_s", "uav", "east_m", "north_m", "lat_deg", "lon_deg", "alt_m", "speed_m_s")
_NUM_COLUMNS = ("t_s", "east_m", "north_m", "lat_deg", "lon_deg", "alt_m", "speed_m_s")
_COLUMNS = (*_NUM_COLUMNS, "leg")


@dataclass(frozen=True, eq=False)
class Timeline:
    """Positions of several UAVs over time.

    ``names`` are the UAVs (index = rank); every other attribute is an array
    of shape ``(n_rows,)``: ``t_s`` seconds after the coordinated start,
    ``uav`` index into ``names``, ``east_m``/``north_m`` ENU, ``lat_deg``/
    ``lon_deg`` WGS 84 and ``alt_m`` above sea level (NaN where the source
    has none), ``speed_m_s`` horizontal speed, ``leg`` the leg flown (the
    number of legs at the arrival row, -1 where unknown).  Rows are sorted by
    time, then UAV.  A UAV may have no rows.
    """

    names: tuple[str, ...]
    t_s: np.ndarray
    uav: np.ndarray
    east_m: np.ndarray
    north_m: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    speed_m_s: np.ndarray
    leg: np.ndarray

    def __len__(self) -> int:
        return int(self.t_s.size)

    def of(self, j: int) -> dict[str, np.ndarray]:
        """The rows of UAV ``j``: ``{column: (n_j,) array}`` (no ``uav``)."""
        sel = self.uav == j
        return {k: getattr(self, k)[sel] for k in _COLUMNS}

    @classmethod
    def from_tracks(cls, names: Sequence[str], tracks: Sequence[dict[str, np.ndarray] | None],
                    frame: EnuFrame | None = None) -> "Timeline":
        """Build from one dict of columns per UAV (``t_s``, ``east_m``,
        ``north_m``, ``speed_m_s``, optionally ``alt_m``, ``leg``,
        ``lat_deg``/``lon_deg``; None for a UAV without rows).  Missing
        ``lat_deg``/``lon_deg`` come from ``frame`` if one is given."""
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("uav", *_COLUMNS)}
        for j, tr in enumerate(tracks):
            if tr is None or np.asarray(tr["t_s"]).size == 0:
                continue
            t = np.asarray(tr["t_s"], dtype=float)
            e, n = np.asarray(tr["east_m"], dtype=float), np.asarray(tr["north_m"], dtype=float)
            if "lat_deg" in tr:
                lat, lon = tr["lat_deg"], tr["lon_deg"]
            elif frame is not None:
                lat, lon = frame.horizontal_to_geodetic(e, n)
            else:
                lat = lon = math.nan
            cols["uav"].append(np.full(t.size, j, dtype=np.int64))
            cols["leg"].append(np.broadcast_to(np.asarray(tr.get("leg", -1), dtype=np.int64), t.shape))
            for k, v in (("t_s", t), ("east_m", e), ("north_m", n), ("lat_deg", lat), ("lon_deg", lon),
                         ("alt_m", tr.get("alt_m", math.nan)), ("speed_m_s", tr["speed_m_s"])):
                cols[k].append(np.broadcast_to(np.asarray(v, dtype=float), t.shape))
        arr = {k: (np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k in ("uav", "leg") else float))
               for k, v in cols.items()}
        order = np.lexsort((arr["uav"], arr["t_s"]))
        return cls(tuple(names), **{k: np.ascontiguousarray(v[order]) for k, v in arr.items()})

    def with_geodetic(self, frame: EnuFrame, alt_m_per_uav: np.ndarray | None = None) -> "Timeline":
        """A copy with ``lat_deg``/``lon_deg`` from ``frame`` and (if given)
        ``alt_m`` from one altitude per UAV ``(n_uav,)``."""
        lat, lon = frame.horizontal_to_geodetic(self.east_m, self.north_m)
        alt = self.alt_m if alt_m_per_uav is None else np.asarray(alt_m_per_uav, dtype=float)[self.uav]
        return Timeline(self.names, self.t_s, self.uav, self.east_m, self.north_m, np.asarray(lat, dtype=float),
                        np.asarray(lon, dtype=float), alt, self.speed_m_s, self.leg)

    def csv_text(self) -> str:
        """The rows in ``timeline.csv``'s format (:data:`TIMELINE_COLUMNS`)."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(TIMELINE_COLUMNS)
        for i in range(len(self)):
            w.writerow((f"{self.t_s[i]:.3f}", self.names[self.uav[i]], f"{self.east_m[i]:.3f}",
                        f"{self.north_m[i]:.3f}", f"{self.lat_deg[i]:.9f}", f"{self.lon_deg[i]:.9f}",
                        f"{self.alt_m[i]:.2f}", f"{self.speed_m_s[i]:.4f}"))
        return buf.getvalue()


def _csv_rows(path: Path, names: Sequence[str]) -> dict[int, list[list[float]]]:
    """The numeric rows (:data:`_NUM_COLUMNS`) of every UAV of ``names`` in a timeline CSV."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # a byte-order mark (Excel's "CSV UTF-8") is dropped
    except FileNotFoundError:
        raise TimelineFileError(f"{path}: no such timeline file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TimelineFileError(f"{path}: cannot read: {exc}") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        raise TimelineFileError(f"{path}: empty; a timeline starts with the header {','.join(TIMELINE_COLUMNS)}")
    header = [h.strip() for h in header]
    missing = [c for c in TIMELINE_COLUMNS if c not in header]
    if missing:
        raise TimelineFileError(
            f"{path}: line 1: column(s) {', '.join(missing)} missing (the header is {','.join(header)!r}); "
            f"a timeline has the columns {','.join(TIMELINE_COLUMNS)}")
    col = {c: header.index(c) for c in TIMELINE_COLUMNS}
    index = {n: j for j, n in enumerate(names)}
    rows: dict[int, list[list[float]]] = {j: [] for j in index.values()}
    unknown: dict[str, int] = {}
    for line_no, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < len(header):
            raise TimelineFileError(f"{path}: line {line_no}: {len(row)} values, the header has {len(header)}")
        name = row[col["uav"]].strip()
        if name not in index:
            unknown[name] = unknown.get(name, 0) + 1
            continue
        rows[index[name]].append([_csv_number(path, line_no, c, row[col[c]].strip()) for c in _NUM_COLUMNS])
    for name, count in unknown.items():
        warnings.warn(f"{path}: {count} row(s) of UAV {name!r}, which is not in the plan "
                      f"({', '.join(names)}), left out", ValidationWarning, stacklevel=3)
    if not any(rows.values()):
        raise TimelineFileError(f"{path}: no rows of the plan's UAVs ({', '.join(names)})")
    return rows


def _csv_number(path: Path, line_no: int, column: str, s: str) -> float:
    if s == "" and column in ("east_m", "north_m", "lat_deg", "lon_deg"):
        return math.nan  # computed from the other pair
    try:
        v = float(s)
    except ValueError:
        raise TimelineFileError(f"{path}: line {line_no}: {column} = {s!r} is not a number") from None
    if not math.isfinite(v):
        raise TimelineFileError(f"{path}: line {line_no}: {column} = {s!r} is not a finite number")
    return v


def read_timeline_csv(path: str | Path, names: Sequence[str], frame: EnuFrame) -> Timeline:
    """Read a timeline in ``timeline.csv``'s columns (any order; extra
    columns are ignored).  ``t_s`` is seconds after the coordinated start;
    positions are ``east_m``/``north_m`` in ``frame`` (an empty cell is
    computed from ``lat_deg``/``lon_deg``).  Rows of UAVs not in ``names``
    are left out with a warning; a file without rows of any of them is an
    error (:class:`~uavmission.errors.TimelineFileError`)."""
    path = Path(path)
    rows = _csv_rows(path, names)
    tracks: list[dict[str, np.ndarray] | None] = []
    for j in range(len(names)):
        if not rows[j]:
            tracks.append(None)
            continue
        tr = dict(zip(_NUM_COLUMNS, np.array(rows[j], dtype=float).T))
        e_ll, n_ll = _enu_of(frame, tr["lat_deg"], tr["lon_deg"])
        for k, v in (("east_m", e_ll), ("north_m", n_ll)):
            tr[k] = np.where(np.isnan(tr[k]), v, tr[k])
        if np.any(np.isnan(tr["east_m"]) | np.isnan(tr["north_m"])):
            raise TimelineFileError(f"{path}: UAV {names[j]!r}: a row has neither east_m/north_m nor "
                                    f"lat_deg/lon_deg")
        off = np.hypot(tr["east_m"] - e_ll, tr["north_m"] - n_ll)
        bad = np.nonzero(off > 1.0)[0]
        if bad.size:
            i = int(bad[0])
            warnings.warn(f"{path}: UAV {names[j]!r} at t_s = {tr['t_s'][i]:.3f}: east_m/north_m are "
                          f"{off[i]:.1f} m from lat_deg/lon_deg in the plan's ENU frame ({bad.size} row(s)); "
                          f"east_m/north_m are used", ValidationWarning, stacklevel=2)
        tr["lat_deg"], tr["lon_deg"] = frame.horizontal_to_geodetic(tr["east_m"], tr["north_m"])
        order = np.argsort(tr["t_s"], kind="stable")
        tracks.append({k: v[order] for k, v in tr.items()})
    return Timeline.from_tracks(names, tracks, frame)


def _enu_of(frame: EnuFrame, lat, lon) -> tuple[np.ndarray, np.ndarray]:
    """ENU of lat/lon where both are finite (NaN elsewhere)."""
    lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
    e, n = np.full(lat.shape, np.nan), np.full(lat.shape, np.nan)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if ok.any():
        e[ok], n[ok] = frame.horizontal_to_enu(lat[ok], lon[ok])
    return e, n


# ---------------------------------------------------------------- separation

@dataclass(frozen=True, eq=False)
class PairSeparation:
    """Distance of UAVs ``a`` and ``b`` on the separation grid: ``t_s``,
    ``distance_m``, ``exempt`` (a UAV inside the terminal zone on its final
    approach), each ``(n,)``."""

    a: int
    b: int
    t_s: np.ndarray
    distance_m: np.ndarray
    exempt: np.ndarray

    def min_outside(self) -> tuple[float, int] | None:
        """Smallest distance outside the terminal zone and its index, or None."""
        ok = ~self.exempt & np.isfinite(self.distance_m)
        if not ok.any():
            return None
        i = int(np.argmin(np.where(ok, self.distance_m, np.inf)))
        return float(self.distance_m[i]), i


def interp_track(tr: dict[str, np.ndarray], tq: np.ndarray, max_gap_s: float = math.inf):
    """East/north ``(m,)`` of a track at times ``tq (m,)``, linear between
    rows; NaN outside the track or inside a gap longer than ``max_gap_s``.
    At a row's own time the row's position, exactly."""
    t = tr["t_s"]
    e = np.full(tq.shape, np.nan)
    n = np.full(tq.shape, np.nan)
    if t.size == 0:
        return e, n
    inside = (tq >= t[0]) & (tq <= t[-1])
    if t.size > 1:
        i = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
        inside &= (t[i + 1] - t[i] <= max_gap_s) | (tq == t[i])
    e[inside] = np.interp(tq[inside], t, tr["east_m"])
    n[inside] = np.interp(tq[inside], t, tr["north_m"])
    return e, n


def pair_separations(tracks: Sequence[dict[str, np.ndarray]], ends_s: Sequence[float | None], target_m,
                     terminal_radius_m: float, step_s: float, max_gap_s: float = math.inf, *,
                     final_approach_s: Sequence[float | None]) -> list[PairSeparation]:
    """Distance of every pair of ``tracks`` (one dict of columns per UAV) on
    the grid ``t = k · step_s`` from 0 while both fly: before the earlier of
    their ``ends_s`` (arrival; None: the end of the track).

    A pair is exempt only while a UAV is within ``terminal_radius_m`` of
    ``target_m`` *on its final approach*: from ``final_approach_s`` (the time
    it passes its last free waypoint; None: unknown, never exempt) to its
    arrival.  A UAV crossing the zone earlier in its route is not exempt."""
    ends = [e if e is not None else (float(tr["t_s"][-1]) if tr["t_s"].size else 0.0)
            for tr, e in zip(tracks, ends_s)]
    fa = [math.inf if f is None else float(f) for f in final_approach_s]
    out = []
    for a, b in combinations(range(len(tracks)), 2):
        t_end = min(ends[a], ends[b])
        if t_end <= 0:
            out.append(PairSeparation(a, b, np.zeros(0), np.zeros(0), np.zeros(0, bool)))
            continue
        tq = np.arange(int(math.ceil(t_end / step_s))) * step_s
        tq = tq[tq < t_end]
        ea, na = interp_track(tracks[a], tq, max_gap_s)
        eb, nb = interp_track(tracks[b], tq, max_gap_s)
        d = np.hypot(ea - eb, na - nb)
        ra = np.hypot(ea - target_m[0], na - target_m[1])
        rb = np.hypot(eb - target_m[0], nb - target_m[1])
        exempt = ((ra < terminal_radius_m) & (tq >= fa[a])) | ((rb < terminal_radius_m) & (tq >= fa[b]))
        out.append(PairSeparation(a, b, tq, d, exempt))
    return out
