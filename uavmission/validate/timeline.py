"""Flown (or planned) timelines, columnar.

A :class:`FlightTimeline` holds the rows of several UAVs in the columns of
``timeline.csv``, each an array of shape ``(n_rows,)`` (like pyulog), in
the plan's ENU frame with time 0 at the coordinated start.
:func:`read_timeline_csv` reads a recorded timeline in those columns.
"""

from __future__ import annotations

import csv
import io
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..frame import EnuFrame
from ..planner.output import TIMELINE_COLUMNS
from ..errors import TimelineFileError, ValidationWarning
from .plan import ValidationPlan

__all__ = ["FlightTimeline", "read_timeline_csv"]


_NUM_COLUMNS = ("t_s", "east_m", "north_m", "lat_deg", "lon_deg", "alt_m", "speed_m_s")


@dataclass(frozen=True, eq=False)
class FlightTimeline:
    """Positions of several UAVs over time, columnar (the columns of
    ``timeline.csv``).

    ``names`` are the plan's UAVs (index = rank); every other attribute is an
    array of shape ``(n_rows,)``: ``t_s`` seconds after the coordinated
    start, ``uav`` index into ``names``, ``east_m``/``north_m`` in the
    plan's ENU frame, ``lat_deg``/``lon_deg`` WGS 84, ``alt_m`` above sea
    level, ``speed_m_s`` horizontal speed.  Rows are sorted by time, then
    UAV.  A UAV may have no rows (not in the source).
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

    def __len__(self) -> int:
        return int(self.t_s.size)

    def of(self, j: int) -> dict[str, np.ndarray]:
        """The rows of UAV ``j``: ``{column: (n_j,) array}`` (no ``uav``)."""
        sel = self.uav == j
        return {k: getattr(self, k)[sel] for k in _NUM_COLUMNS}

    @classmethod
    def from_tracks(cls, names: Sequence[str], tracks: Sequence[dict[str, np.ndarray] | None],
                    frame: EnuFrame) -> "FlightTimeline":
        """Build from one dict per UAV (``t_s``, ``east_m``, ``north_m``,
        ``alt_m``, ``speed_m_s`` and optionally ``lat_deg``/``lon_deg``;
        None for a UAV without rows)."""
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("uav", *_NUM_COLUMNS)}
        for j, tr in enumerate(tracks):
            if tr is None or np.asarray(tr["t_s"]).size == 0:
                continue
            t = np.asarray(tr["t_s"], dtype=float)
            e, n = np.asarray(tr["east_m"], dtype=float), np.asarray(tr["north_m"], dtype=float)
            if "lat_deg" in tr:
                lat, lon = np.asarray(tr["lat_deg"], dtype=float), np.asarray(tr["lon_deg"], dtype=float)
            else:
                lat, lon = frame.horizontal_to_geodetic(e, n)
            cols["uav"].append(np.full(t.size, j, dtype=np.int64))
            for k, v in (("t_s", t), ("east_m", e), ("north_m", n), ("lat_deg", lat), ("lon_deg", lon),
                         ("alt_m", tr["alt_m"]), ("speed_m_s", tr["speed_m_s"])):
                cols[k].append(np.broadcast_to(np.asarray(v, dtype=float), t.shape))
        arr = {k: (np.concatenate(v) if v else np.zeros(0, dtype=np.int64 if k == "uav" else float))
               for k, v in cols.items()}
        order = np.lexsort((arr["uav"], arr["t_s"]))
        return cls(tuple(names), **{k: np.ascontiguousarray(v[order]) for k, v in arr.items()})

    def csv_text(self) -> str:
        """The rows in ``timeline.csv``'s format."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(TIMELINE_COLUMNS)
        for i in range(len(self)):
            w.writerow((f"{self.t_s[i]:.3f}", self.names[self.uav[i]], f"{self.east_m[i]:.3f}",
                        f"{self.north_m[i]:.3f}", f"{self.lat_deg[i]:.9f}", f"{self.lon_deg[i]:.9f}",
                        f"{self.alt_m[i]:.2f}", f"{self.speed_m_s[i]:.4f}"))
        return buf.getvalue()


def read_timeline_csv(path: str | Path, plan: ValidationPlan) -> FlightTimeline:
    """Read a timeline in ``timeline.csv``'s columns (any order; extra
    columns are ignored).  ``t_s`` is seconds after the coordinated start;
    positions are ``east_m``/``north_m`` in the plan's frame (an empty cell
    is computed from ``lat_deg``/``lon_deg``).  Rows of UAVs not in the plan
    are left out with a warning; a file without rows of any plan UAV is an
    error."""
    path = Path(path)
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
    index = {n: j for j, n in enumerate(plan.names)}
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
        vals = []
        for c in _NUM_COLUMNS:
            s = row[col[c]].strip()
            if s == "" and c in ("east_m", "north_m", "lat_deg", "lon_deg"):
                vals.append(math.nan)
                continue
            try:
                v = float(s)
            except ValueError:
                raise TimelineFileError(f"{path}: line {line_no}: {c} = {s!r} is not a number") from None
            if not math.isfinite(v):
                raise TimelineFileError(f"{path}: line {line_no}: {c} = {s!r} is not a finite number")
            vals.append(v)
        rows[index[name]].append(vals)
    for name, count in unknown.items():
        warnings.warn(f"{path}: {count} row(s) of UAV {name!r}, which is not in the plan "
                      f"({', '.join(plan.names)}), left out", ValidationWarning, stacklevel=2)
    if not any(rows.values()):
        raise TimelineFileError(f"{path}: no rows of the plan's UAVs ({', '.join(plan.names)})")
    tracks: list[dict[str, np.ndarray] | None] = []
    for j in range(len(plan.uavs)):
        if not rows[j]:
            tracks.append(None)
            continue
        a = np.array(rows[j], dtype=float)
        tr = dict(zip(_NUM_COLUMNS, a.T))
        e_ll, n_ll = _enu_of(plan.frame, tr["lat_deg"], tr["lon_deg"])
        for k, v in (("east_m", e_ll), ("north_m", n_ll)):
            tr[k] = np.where(np.isnan(tr[k]), v, tr[k])
        if np.any(np.isnan(tr["east_m"]) | np.isnan(tr["north_m"])):
            raise TimelineFileError(f"{path}: UAV {plan.names[j]!r}: a row has neither east_m/north_m nor "
                                    f"lat_deg/lon_deg")
        off = np.hypot(tr["east_m"] - e_ll, tr["north_m"] - n_ll)
        bad = np.nonzero(off > 1.0)[0]
        if bad.size:
            i = int(bad[0])
            warnings.warn(f"{path}: UAV {plan.names[j]!r} at t_s = {tr['t_s'][i]:.3f}: east_m/north_m are "
                          f"{off[i]:.1f} m from lat_deg/lon_deg in the plan's ENU frame ({bad.size} row(s)); "
                          f"east_m/north_m are used", ValidationWarning, stacklevel=2)
        lat, lon = plan.frame.horizontal_to_geodetic(tr["east_m"], tr["north_m"])
        tr["lat_deg"], tr["lon_deg"] = lat, lon
        order = np.argsort(tr["t_s"], kind="stable")
        tracks.append({k: v[order] for k, v in tr.items()})
    return FlightTimeline.from_tracks(plan.names, tracks, plan.frame)


def _enu_of(frame: EnuFrame, lat, lon) -> tuple[np.ndarray, np.ndarray]:
    """ENU of lat/lon where both are finite (NaN elsewhere)."""
    lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
    e, n = np.full(lat.shape, np.nan), np.full(lat.shape, np.nan)
    ok = np.isfinite(lat) & np.isfinite(lon)
    if ok.any():
        e[ok], n[ok] = frame.horizontal_to_enu(lat[ok], lon[ok])
    return e, n
