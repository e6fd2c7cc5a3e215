"""An independent dense checker of coordinated plans (issue 17, item 4).

Written without the planner's code: it never imports ``uavmission`` at all.
It reads the scenario TOML itself (``tomllib``), resolves lat/lon points with
its own PROJ pipeline (``cart`` + ``topocentric``, the frame the README
documents), reads the raw terrain itself (eq. (20) evaluated analytically, or
the DEM's pixels with rasterio/pyproj), and flies the paths with its own copy
of the documented flight model (DESIGN.md "One flight model").

What is checked (each failure is one :class:`Violation`):

* **terrain**: every leg sampled every <= 10 m; a sample violates when the raw
  terrain reaches ``alt_m - vertical_clearance_m`` anywhere within
  ``margin_m`` horizontally (the disc is probed at the sample and on rings
  <= 10 m apart), or when that disc leaves the map (off the map is an
  obstacle: the synthetic square, the GeoTIFF's ``extent_m`` or footprint);
  DEM pixels off the DEM follow ``outside``, nodata follows ``nodata``,
  negative heights are sea;
* **geometry**: ``free_waypoints`` free waypoints; each free segment's
  length within ``seg_length_m``, each turn at a free waypoint (between two
  free segments) within ``seg_angle_deg``, the first segment's absolute
  direction within ``first_angle_deg`` (default: the bearing to the target
  +-90 deg); the path starts at the UAV's start and ends at the target;
* **speeds**: every waypoint speed within ``[speed_min, speed_max]``, the
  start at ``speed_initial_m_s`` and the target at ``speed_final_m_s``;
* **timing**: the waypoint times of a plan are those of the flight model
  (speed linear in time along each leg, ``T = 2 L / (v_a + v_b)``; in a wind
  the ground speed ramps between the ground speeds of the end airspeeds on
  the leg's track, ``gs = w_along + sqrt(va^2 - w_cross^2)``); the rows of a
  plan's ``timeline.csv`` lie on that flight;
* **separation**: ``d_safe`` between every pair every 0.1 s (both with the
  ramp law and with the missions' constant leg speeds), except while one UAV
  of the pair is inside the terminal zone (``terminal_radius_m`` around the
  target, default ``d_safe / (2 sin(pi/N))``) on its final leg (after its last
  free waypoint);
* **arrival**: latest minus earliest arrival <= ``arrival_tolerance_s`` and
  <= 0.1 % of the flight time (the latest arrival).

Use::

    from independent_check import check_certificate, check_plan_dir
    res = check_plan_dir("scenario.toml", "out/plan")      # or check_certificate(scn, "x.cert.json")
    res.ok, res.violations, res.min_separation_m

CLI: ``python tests/independent_check.py SCENARIO (--cert FILE | --plan DIR)``
prints the violations and exits 1 if there are any.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

SAMPLE_M = 10.0  # along-leg terrain sample spacing
RING_M = 10.0  # ring spacing (and point spacing on a ring) inside the margin disc
DT_S = 0.1  # separation time step
SPREAD_FRACTION = 0.001  # 0.1 % of the flight time
LEN_TOL_M = 0.01
ANG_TOL_DEG = 0.01
SPEED_TOL = 1e-3
SEP_TOL_M = 1e-3  # a pair exactly at d_safe (uniform approaches at the terminal radius) passes
TIME_TOL_S = 0.01
CHUNK = 2_000_000


# --------------------------------------------------------------------------
# Results


@dataclass(frozen=True)
class Violation:
    kind: str  # terrain | geometry | speed | timing | separation | arrival | input
    message: str
    uav: str | None = None
    other: str | None = None
    leg: int | None = None
    t_s: float | None = None

    def __str__(self) -> str:
        return f"[{self.kind}] {self.message}"


@dataclass
class CheckResult:
    violations: list[Violation] = field(default_factory=list)
    min_separation_m: float = math.inf  # outside the exemption, ramp law
    min_separation_constant_m: float = math.inf  # the same at the constant leg speeds
    d_safe_m: float = math.nan
    terminal_radius_m: float = math.nan
    arrival_spread_s: float = math.nan
    flight_time_s: float = math.nan
    min_terrain_clearance_m: float = math.inf  # smallest horizontal distance to solid terrain (capped at the margin probe)

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def arrival_spread_pct(self) -> float:
        return 100.0 * self.arrival_spread_s / self.flight_time_s if self.flight_time_s > 0 else math.nan

    def summary(self, limit: int = 8) -> str:
        head = (f"{len(self.violations)} violations; min separation {self.min_separation_m:.1f} m "
                f"(constant law {self.min_separation_constant_m:.1f} m) vs d_safe {self.d_safe_m:g} m; "
                f"spread {self.arrival_spread_s:.3f} s of {self.flight_time_s:.1f} s")
        kinds: dict[str, int] = {}
        for v in self.violations:
            kinds[v.kind] = kinds.get(v.kind, 0) + 1
        lines = [head + ("" if not kinds else " (" + ", ".join(f"{k}: {n}" for k, n in kinds.items()) + ")")]
        lines += [f"  {v}" for v in self.violations[:limit]]
        if len(self.violations) > limit:
            lines.append(f"  ... {len(self.violations) - limit} more")
        return "\n".join(lines)


# --------------------------------------------------------------------------
# Frame: the README's ENU (PROJ cart + topocentric at frame.origin)


class Frame:
    def __init__(self, lat0: float, lon0: float, h0: float = 0.0):
        import pyproj

        self.lat0, self.lon0, self.h0 = float(lat0), float(lon0), float(h0)
        self._p = pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat0!r} +lon_0={self.lon0!r} +h_0={self.h0!r}")
        self._inv = pyproj.enums.TransformDirection.INVERSE

    def to_enu(self, lat, lon):
        lat = np.asarray(lat, dtype=float)
        lon = np.asarray(lon, dtype=float)
        e, n, _ = self._p.transform(lon, lat, np.full(np.broadcast(lat, lon).shape, self.h0))
        return np.asarray(e, dtype=float), np.asarray(n, dtype=float)

    def to_geo(self, east, north):
        e = np.asarray(east, dtype=float)
        n = np.asarray(north, dtype=float)
        lon, lat, h = self._p.transform(e, n, np.zeros(e.shape), direction=self._inv)
        # the horizontal plane at the origin's height: correct the up once
        lon, lat, _ = self._p.transform(e, n, self.h0 - np.asarray(h), direction=self._inv)
        return np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)


# --------------------------------------------------------------------------
# Scenario (read directly from the TOML)


@dataclass
class UavSpec:
    name: str
    start: np.ndarray  # (2,) ENU
    v0: float
    vf: float
    vmin: float
    vmax: float
    alt_m: float
    first_angle: tuple[float, float]


@dataclass
class Scn:
    path: Path
    raw: dict
    frame: Frame
    target: np.ndarray
    uavs: list[UavSpec]
    K: int
    seg_len: tuple[float, float]
    seg_ang: tuple[float, float]
    d_safe: float
    r_term: float
    tol_s: float
    alt_m: float
    vclear: float
    margin: float
    wind: np.ndarray | None  # (2,) m/s towards, ENU

    @property
    def n(self) -> int:
        return len(self.uavs)


def _point(p: dict, frame: Frame) -> np.ndarray:
    if "east_m" in p:
        return np.array([float(p["east_m"]), float(p["north_m"])])
    e, n = frame.to_enu(p["lat_deg"], p["lon_deg"])
    return np.array([float(e), float(n)])


def load_scenario(path: str | Path) -> Scn:
    path = Path(path).resolve()
    raw = tomllib.loads(path.read_text(encoding="utf-8"))
    o = raw["frame"]["origin"]
    frame = Frame(o["lat_deg"], o["lon_deg"], o.get("alt_m", 0.0))
    target = _point(raw["target"], frame)
    fl = raw["flight"]
    alt = float(fl["alt_m"])
    pth = raw.get("path", {})
    co = raw["coordination"]
    uavs = []
    for u in raw["uav"]:
        s = _point(u["start"], frame)
        if u.get("first_angle_deg") is not None:
            fa = tuple(float(x) for x in u["first_angle_deg"])
        else:
            d = target - s
            b = math.degrees(math.atan2(d[1], d[0]))
            fa = (b - 90.0, b + 90.0)
        uavs.append(UavSpec(u["name"], s, float(u["speed_initial_m_s"]), float(u["speed_final_m_s"]),
                            float(u["speed_min_m_s"]), float(u["speed_max_m_s"]),
                            float(u.get("alt_m", alt)), fa))
    n = len(uavs)
    d_safe = float(co["d_safe_m"])
    r = co.get("terminal_radius_m")
    if r is None:
        r = 0.0 if n < 2 else d_safe / (2.0 * math.sin(math.pi / n))
    wind = None
    if raw.get("wind") is not None and float(raw["wind"]["speed_m_s"]) > 0:
        w = raw["wind"]
        b = math.radians(float(w["from_deg"]))
        wind = np.array([-float(w["speed_m_s"]) * math.sin(b), -float(w["speed_m_s"]) * math.cos(b)])
    return Scn(path, raw, frame, target, uavs, int(pth.get("free_waypoints", 3)),
               tuple(float(x) for x in pth["seg_length_m"]), tuple(float(x) for x in pth.get("seg_angle_deg", (-30, 30))),
               d_safe, float(r), float(co.get("arrival_tolerance_s", 1.0)), alt,
               float(fl.get("vertical_clearance_m", 0.0)), float(fl.get("margin_m", 0.0)), wind)


# --------------------------------------------------------------------------
# Raw terrain


def eq20(x, y, k: dict):
    r = np.sqrt(x * x + y * y)
    return (np.sin(y + k["a"]) + k["b"] * np.sin(x) + k["c"] * np.cos(k["d"] * r) + k["e"] * np.cos(y)
            + k["f"] * np.sin(k["f"] * r) + k["g"] * np.cos(y))


class SyntheticRaw:
    """Eq. (20) at the points themselves; the map is the square [-side/2, side/2]^2."""

    def __init__(self, spec: dict):
        self.k = {c: float(spec["constants"][c]) for c in "abcdefg"}
        self.side = float(spec["side_m"])
        self.domain = tuple(float(x) for x in spec.get("domain", (-6.0, 6.0)))
        self.sea = float(spec.get("sea_level", 0.0))
        self.hs = float(spec.get("height_scale_m", 100.0))
        h = self.side / 2.0
        self.extent = (-h, -h, h, h)
        self.pixel_m = 0.0

    def elevation(self, e, n):
        lo, hi = self.domain
        s = (hi - lo) / self.side
        x = lo + (np.asarray(e) + self.side / 2) * s
        y = lo + (np.asarray(n) + self.side / 2) * s
        return np.maximum(self.hs * (eq20(x, y, self.k) - self.sea), 0.0)

    def solid_near(self, pts: np.ndarray, offsets: np.ndarray, threshold: np.ndarray) -> np.ndarray:
        """(n_pts, n_off) bool: terrain >= threshold or off the map at pts + offsets."""
        E = pts[:, None, 0] + offsets[None, :, 0]
        N = pts[:, None, 1] + offsets[None, :, 1]
        w, s, ea, no = self.extent
        off = (E < w) | (E > ea) | (N < s) | (N > no)
        return off | (self.elevation(E, N) >= threshold[:, None])


class GeoTiffRaw:
    """The DEM's pixels (the pixel holding a point); the map is ``extent_m``
    (default: the ENU bounding box of the DEM's footprint)."""

    def __init__(self, spec: dict, scenario_path: Path, frame: Frame):
        p = Path(spec["path"]).expanduser()
        if not p.is_absolute():
            p = scenario_path.parent / p
        self.path = p.resolve()
        self.z, crs, inv, self.bounds, self.res = _read_dem(str(self.path))
        self.inv = inv
        self.frame = frame
        from pyproj import Transformer

        self.to_dem = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self.to_geo = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
        self.nodata_solid = spec.get("nodata", "sea") == "obstacle"
        self.outside_solid = spec.get("outside", "obstacle") != "sea"
        if spec.get("extent_m") is not None:
            self.extent = tuple(float(x) for x in spec["extent_m"])
        else:
            self.extent = self._footprint_extent()
        # pixel size in metres (rough, for slack computations)
        c = self._pix_of(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
        j = np.abs(np.array([c[1] - c[0], c[2] - c[0]]))  # pixels per metre
        self.pixel_m = float(1.0 / max(1e-12, min(j[:, 0].max(), j[:, 1].max())))

    def _footprint_extent(self):
        l, b, r, t = self.bounds
        s = np.linspace(0, 1, 101)
        xs = np.concatenate([l + (r - l) * s, np.full_like(s, r), r - (r - l) * s, np.full_like(s, l)])
        ys = np.concatenate([np.full_like(s, b), b + (t - b) * s, np.full_like(s, t), t - (t - b) * s])
        lon, lat = self.to_geo.transform(xs, ys)
        e, n = self.frame.to_enu(lat, lon)
        return (float(e.min()), float(n.min()), float(e.max()), float(n.max()))

    def _pix_of(self, pts: np.ndarray) -> np.ndarray:
        """ENU (n, 2) -> fractional (col, row) (n, 2)."""
        lat, lon = self.frame.to_geo(pts[:, 0], pts[:, 1])
        x, y = self.to_dem.transform(lon, lat)
        a, b, c, d, e, f = self.inv
        x, y = np.asarray(x), np.asarray(y)
        return np.column_stack([a * x + b * y + c, d * x + e * y + f])

    def _values(self, col, row):
        ny, nx = self.z.shape
        c = np.floor(col)
        r = np.floor(row)
        inside = np.isfinite(c) & np.isfinite(r) & (r >= 0) & (r < ny) & (c >= 0) & (c < nx)
        z = self.z[np.where(inside, r, 0).astype(np.int64), np.where(inside, c, 0).astype(np.int64)]
        nod = np.isnan(z)
        z = np.where(nod, np.inf if self.nodata_solid else 0.0, np.maximum(z, 0.0))
        return np.where(inside, z, np.inf if self.outside_solid else 0.0)

    def elevation(self, e, n):
        e = np.asarray(e, dtype=float)
        n = np.asarray(n, dtype=float)
        pix = self._pix_of(np.column_stack([e.ravel(), n.ravel()]))
        return self._values(pix[:, 0], pix[:, 1]).reshape(e.shape)

    def solid_near(self, pts: np.ndarray, offsets: np.ndarray, threshold: np.ndarray) -> np.ndarray:
        base = self._pix_of(pts)
        jx = self._pix_of(pts + [1.0, 0.0]) - base
        jy = self._pix_of(pts + [0.0, 1.0]) - base
        col = base[:, None, 0] + offsets[None, :, 0] * jx[:, None, 0] + offsets[None, :, 1] * jy[:, None, 0]
        row = base[:, None, 1] + offsets[None, :, 0] * jx[:, None, 1] + offsets[None, :, 1] * jy[:, None, 1]
        z = self._values(col, row)
        E = pts[:, None, 0] + offsets[None, :, 0]
        N = pts[:, None, 1] + offsets[None, :, 1]
        w, s, ea, no = self.extent
        off = (E < w) | (E > ea) | (N < s) | (N > no)
        return off | (z >= threshold[:, None])


@lru_cache(maxsize=8)
def _read_dem(path: str):
    import rasterio

    with rasterio.open(path) as ds:
        band = ds.read(1, masked=True).astype(np.float64)
        inv = ~ds.transform
        return (band.filled(np.nan), ds.crs, (inv.a, inv.b, inv.c, inv.d, inv.e, inv.f), tuple(ds.bounds),
                ds.res)


_RAW_CACHE: dict = {}


def raw_terrain(scn: Scn):
    t = scn.raw["terrain"]
    key = (json.dumps(t, sort_keys=True), str(scn.path.parent), scn.frame.lat0, scn.frame.lon0)
    if key not in _RAW_CACHE:
        if len(_RAW_CACHE) > 16:
            _RAW_CACHE.clear()
        _RAW_CACHE[key] = SyntheticRaw(t) if t["source"] == "synthetic" else GeoTiffRaw(t, scn.path, scn.frame)
    return _RAW_CACHE[key]


def disc_offsets(margin_m: float, ring_m: float = RING_M) -> np.ndarray:
    pts = [np.zeros((1, 2))]
    if margin_m > 0:
        k = max(1, int(math.ceil(margin_m / ring_m)))
        for r in np.linspace(margin_m / k, margin_m, k):
            m = max(6, int(math.ceil(2 * math.pi * r / ring_m)))
            a = np.linspace(0, 2 * math.pi, m, endpoint=False)
            pts.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    return np.concatenate(pts)


def sample_path(pts: np.ndarray, spacing: float = SAMPLE_M):
    """Samples every <= spacing along each leg, both ends: (xy (m,2), leg (m,), frac (m,))."""
    out, legs, fr = [], [], []
    for k in range(len(pts) - 1):
        a, b = pts[k], pts[k + 1]
        m = max(1, int(math.ceil(float(np.hypot(*(b - a))) / spacing)))
        t = np.linspace(0.0, 1.0, m + 1)
        out.append(a + (b - a) * t[:, None])
        legs.append(np.full(m + 1, k))
        fr.append(t)
    return np.concatenate(out), np.concatenate(legs), np.concatenate(fr)


def terrain_hits(scn: Scn, pts: np.ndarray, alts: np.ndarray, margin: float | None = None):
    """For a path: (bad (m,) bool, xy samples, leg index, nearest solid distance (m,) (inf if none within margin))."""
    raw = raw_terrain(scn)
    margin = scn.margin if margin is None else margin
    xy, leg, frac = sample_path(pts)
    alt = alts[leg] + (alts[np.minimum(leg + 1, len(alts) - 1)] - alts[leg]) * frac
    thr = alt - scn.vclear
    off = disc_offsets(margin)
    dist = np.hypot(off[:, 0], off[:, 1])
    order = np.argsort(dist, kind="stable")
    off, dist = off[order], dist[order]
    near = np.full(len(xy), np.inf)
    per = max(1, CHUNK // len(off))
    for s in range(0, len(xy), per):
        sl = slice(s, min(len(xy), s + per))
        hit = raw.solid_near(xy[sl], off, thr[sl])
        anyh = hit.any(axis=1)
        first = np.argmax(hit, axis=1)
        near[sl] = np.where(anyh, dist[first], np.inf)
    return np.isfinite(near), xy, leg, near


# --------------------------------------------------------------------------
# Flight model


@dataclass
class Flight:
    name: str
    pts: np.ndarray  # (n_wp, 2) ENU
    speeds: np.ndarray  # (n_wp,) airspeeds at the waypoints
    alts: np.ndarray  # (n_wp,)
    times: np.ndarray | None = None  # as recorded (plan) or claimed (certificate)


def leg_ground_speeds(pts: np.ndarray, speeds: np.ndarray, wind: np.ndarray | None):
    """(gs_a, gs_b) per leg, each (n_leg,); NaN where the wind cannot be held."""
    va, vb = speeds[:-1], speeds[1:]
    if wind is None:
        return va.astype(float), vb.astype(float)
    d = np.diff(pts, axis=0)
    L = np.hypot(d[:, 0], d[:, 1])
    u = d / np.where(L > 0, L, 1.0)[:, None]
    along = u @ wind
    cross = np.abs(u[:, 0] * wind[1] - u[:, 1] * wind[0])

    def gs(v):
        q = v * v - cross * cross
        return np.where(q > 0, along + np.sqrt(np.maximum(q, 0.0)), np.nan)

    return gs(va), gs(vb)


def model_times(f: Flight, wind: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Waypoint times (n_wp,) of the ramp law, and the legs' end ground speeds."""
    L = np.hypot(*np.diff(f.pts, axis=0).T)
    ga, gb = leg_ground_speeds(f.pts, f.speeds, wind)
    dur = 2.0 * L / (ga + gb)
    return np.concatenate([[0.0], np.cumsum(dur)]), ga, gb


def positions(f: Flight, t: np.ndarray, times: np.ndarray, ga: np.ndarray, gb: np.ndarray, law: str) -> np.ndarray:
    """Positions (len(t), 2) at times t; at the target after arrival, at the start before 0."""
    t = np.clip(t, 0.0, times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    T = times[k + 1] - times[k]
    tau = t - times[k]
    L = np.hypot(*(f.pts[k + 1] - f.pts[k]).T)
    safeT = np.where(T > 0, T, 1.0)
    if law == "ramp":
        s = ga[k] * tau + (gb[k] - ga[k]) * tau * tau / (2.0 * safeT)
        frac = np.where(L > 0, s / np.where(L > 0, L, 1.0), 1.0)
    else:  # constant: each leg at its mean speed, reaching every waypoint at the same time
        frac = tau / safeT
    frac = np.clip(frac, 0.0, 1.0)
    return f.pts[k] + (f.pts[k + 1] - f.pts[k]) * frac[:, None]


# --------------------------------------------------------------------------
# The checks


def _ang_in(a: float, lo: float, hi: float, tol: float = ANG_TOL_DEG) -> bool:
    """Direction a (deg) within [lo, hi] modulo 360."""
    if hi - lo >= 360.0 - tol:
        return True
    x = (a - lo) % 360.0
    return x <= (hi - lo) + tol or x >= 360.0 - tol


def _wrap180(a):
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def check_flights(scn: Scn, flights: list[Flight], *, dt_s: float = DT_S, terrain: bool = True,
                  laws: tuple[str, ...] = ("ramp", "constant"), time_tol_s: float = TIME_TOL_S,
                  max_terrain_msgs: int = 3) -> CheckResult:
    res = CheckResult(d_safe_m=scn.d_safe, terminal_radius_m=scn.r_term)
    V = res.violations
    if len(flights) != scn.n:
        V.append(Violation("input", f"{len(flights)} flights for {scn.n} UAVs"))
        return res
    lo_len, hi_len = scn.seg_len
    lo_ang, hi_ang = scn.seg_ang
    timing = []
    for u, f in zip(scn.uavs, flights):
        nm = u.name
        if f.name != nm:
            V.append(Violation("input", f"flight {f.name!r} in the place of UAV {nm!r}", nm))
        nwp = len(f.pts)
        if nwp != scn.K + 2:
            V.append(Violation("geometry", f"{nm}: {nwp - 2} free waypoints, the scenario has {scn.K}", nm))
        if np.hypot(*(f.pts[0] - u.start)) > 1.0:
            V.append(Violation("geometry", f"{nm}: path begins {np.hypot(*(f.pts[0] - u.start)):.1f} m from its start", nm))
        if np.hypot(*(f.pts[-1] - scn.target)) > 1.0:
            V.append(Violation("geometry", f"{nm}: path ends {np.hypot(*(f.pts[-1] - scn.target)):.1f} m from the target", nm))
        d = np.diff(f.pts, axis=0)
        L = np.hypot(d[:, 0], d[:, 1])
        head = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        nfree = max(0, nwp - 2)
        for k in range(nfree):  # free segment k+1 ends at free waypoint k+1
            if not (lo_len - LEN_TOL_M <= L[k] <= hi_len + LEN_TOL_M):
                V.append(Violation("geometry", f"{nm}: segment {k + 1} is {L[k]:.2f} m, allowed [{lo_len:g}, {hi_len:g}]", nm, leg=k))
        for k in range(1, nfree):  # turn at free waypoint k between segments k and k+1
            turn = float(_wrap180(head[k] - head[k - 1]))
            if not (lo_ang - ANG_TOL_DEG <= turn <= hi_ang + ANG_TOL_DEG):
                V.append(Violation("geometry", f"{nm}: turn {turn:.2f} deg at waypoint {k}, allowed [{lo_ang:g}, {hi_ang:g}]", nm, leg=k))
        if nfree >= 1 and not _ang_in(float(head[0]), *u.first_angle):
            V.append(Violation("geometry", f"{nm}: first heading {head[0]:.2f} deg outside [{u.first_angle[0]:.2f}, {u.first_angle[1]:.2f}]", nm, leg=0))
        # speeds
        sp = f.speeds
        if np.any(~np.isfinite(sp)) or np.any(sp < u.vmin - SPEED_TOL) or np.any(sp > u.vmax + SPEED_TOL):
            V.append(Violation("speed", f"{nm}: speeds {np.round(sp, 3).tolist()} outside [{u.vmin:g}, {u.vmax:g}]", nm))
        if abs(sp[0] - u.v0) > SPEED_TOL:
            V.append(Violation("speed", f"{nm}: start speed {sp[0]:.3f}, speed_initial_m_s = {u.v0:g}", nm))
        if abs(sp[-1] - u.vf) > SPEED_TOL:
            V.append(Violation("speed", f"{nm}: target speed {sp[-1]:.3f}, speed_final_m_s = {u.vf:g}", nm))
        # timing
        times, ga, gb = model_times(f, scn.wind)
        if not np.all(np.isfinite(times)) or np.any(ga <= 0) or np.any(gb <= 0):
            V.append(Violation("timing", f"{nm}: the wind cannot be held or no headway on some leg", nm))
        elif f.times is not None:
            dev = np.abs(np.asarray(f.times) - times)
            if dev.max() > time_tol_s + 1e-6 * times[-1]:
                k = int(np.argmax(dev))
                V.append(Violation("timing", f"{nm}: waypoint {k} at {f.times[k]:.3f} s, the flight model gives {times[k]:.3f} s", nm, t_s=float(f.times[k])))
        timing.append((times, ga, gb))
        # terrain
        if terrain:
            bad, xy, leg, near = terrain_hits(scn, f.pts, f.alts)
            if np.isfinite(near).any():
                res.min_terrain_clearance_m = min(res.min_terrain_clearance_m, float(near.min()))
            if bad.any():
                idx = np.flatnonzero(bad)
                legs = sorted(set(leg[idx].tolist()))
                for lg in legs[:max_terrain_msgs]:
                    i = idx[leg[idx] == lg]
                    j = i[np.argmin(near[i])]
                    V.append(Violation("terrain", f"{nm} leg {lg}: {len(i)} samples within the margin of terrain "
                                       f"(e.g. east {xy[j, 0]:.0f}, north {xy[j, 1]:.0f}: solid at {near[j]:.0f} m)", nm, leg=int(lg)))
                if len(legs) > max_terrain_msgs:
                    V.append(Violation("terrain", f"{nm}: {len(legs) - max_terrain_msgs} more legs near terrain", nm))
    if any(not np.all(np.isfinite(t[0])) for t in timing):
        return res
    arr = np.array([t[0][-1] for t in timing])
    res.flight_time_s = float(arr.max())
    res.arrival_spread_s = float(arr.max() - arr.min())
    lim = min(scn.tol_s, SPREAD_FRACTION * res.flight_time_s)
    if res.arrival_spread_s > lim + 1e-6:
        i, j = int(np.argmin(arr)), int(np.argmax(arr))
        V.append(Violation("arrival", f"arrivals spread {res.arrival_spread_s:.3f} s ({scn.uavs[i].name} {arr[i]:.2f} s, "
                           f"{scn.uavs[j].name} {arr[j]:.2f} s), allowed {lim:.3f} s "
                           f"(min of {scn.tol_s:g} s and 0.1 % of {res.flight_time_s:.1f} s)"))
    # separation
    t = np.arange(0.0, res.flight_time_s + dt_s, dt_s)
    t = np.unique(np.concatenate([t, arr]))
    for law in laws:
        P = np.stack([positions(f, t, *tm, law) for f, tm in zip(flights, timing)], axis=1)  # (nt, n, 2)
        rr = np.hypot(P[..., 0] - scn.target[0], P[..., 1] - scn.target[1])
        t_last_free = np.array([tm[0][-2] for tm in timing])
        exempt = (rr <= scn.r_term) & (t[:, None] >= t_last_free[None, :] - 1e-9)
        mins = math.inf
        for i in range(scn.n - 1):
            dd = np.hypot(P[:, i + 1:, 0] - P[:, i, None, 0], P[:, i + 1:, 1] - P[:, i, None, 1])
            ex = exempt[:, i, None] | exempt[:, i + 1:]
            dd = np.where(ex, np.inf, dd)
            if dd.size:
                mins = min(mins, float(dd.min()))
            bad = dd < scn.d_safe - SEP_TOL_M
            if bad.any():
                for jj in np.flatnonzero(bad.any(axis=0)):
                    col = dd[:, jj]
                    k = int(np.argmin(col))
                    j = i + 1 + int(jj)
                    n_bad = int(bad[:, jj].sum())
                    V.append(Violation("separation", f"{scn.uavs[i].name}-{scn.uavs[j].name}: {col[k]:.1f} m at "
                                       f"t = {t[k]:.1f} s ({n_bad * dt_s:.1f} s below d_safe {scn.d_safe:g} m, {law} law)",
                                       scn.uavs[i].name, scn.uavs[j].name, t_s=float(t[k])))
        if law == "ramp":
            res.min_separation_m = mins
        else:
            res.min_separation_constant_m = mins
    return res


# --------------------------------------------------------------------------
# Inputs: a certificate, a plan directory


def flights_from_certificate(scn: Scn, cert: dict) -> list[Flight]:
    out = []
    for cu in cert["uavs"]:
        pts = np.array([cu["start"], *cu["waypoints"], cu.get("target", scn.target.tolist())], dtype=float)
        u = next((x for x in scn.uavs if x.name == cu["name"]), None)
        alt = u.alt_m if u is not None else scn.alt_m
        times = cu.get("times_s")
        out.append(Flight(cu["name"], pts, np.array(cu["speeds_m_s"], dtype=float), np.full(len(pts), alt),
                          None if times is None else np.array(times, dtype=float)))
    return out


def check_certificate(scenario: str | Path, cert: str | Path | dict, **kw) -> CheckResult:
    scn = load_scenario(scenario)
    if not isinstance(cert, dict):
        cert = json.loads(Path(cert).read_text(encoding="utf-8"))
    flights = flights_from_certificate(scn, cert)
    res = check_flights(scn, flights, **kw)
    # the claimed arrival time
    for cu, f in zip(cert["uavs"], flights):
        if "arrival_s" in cu:
            t = model_times(f, scn.wind)[0][-1]
            if abs(t - float(cu["arrival_s"])) > TIME_TOL_S:
                res.violations.append(Violation("timing", f"{cu['name']}: certificate claims arrival {cu['arrival_s']:.3f} s, "
                                                f"the flight model gives {t:.3f} s", cu["name"]))
    return res


def flights_from_plan(scn: Scn, plan: dict) -> list[Flight]:
    out = []
    for u in plan["uavs"]:
        wps = u["waypoints"]
        lat = np.array([w["lat_deg"] for w in wps], dtype=float)
        lon = np.array([w["lon_deg"] for w in wps], dtype=float)
        e, n = scn.frame.to_enu(lat, lon)
        out.append(Flight(u["name"], np.column_stack([e, n]), np.array([w["speed_m_s"] for w in wps], dtype=float),
                          np.array([w["alt_m"] for w in wps], dtype=float), np.array([w["t_s"] for w in wps], dtype=float)))
    return out


def check_plan_dir(scenario: str | Path, plan_dir: str | Path, *, timeline: bool = True, **kw) -> CheckResult:
    """Check ``plan_dir/plan.json`` (and ``timeline.csv``) against ``scenario``."""
    scn = load_scenario(scenario)
    plan_dir = Path(plan_dir)
    try:
        plan = json.loads((plan_dir / "plan.json").read_text(encoding="utf-8"))
        flights = flights_from_plan(scn, plan)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return CheckResult([Violation("input", f"{plan_dir}: no readable plan.json ({exc})")], d_safe_m=scn.d_safe)
    # the ENU the plan states against our own resolution of its lat/lon
    for u, f in zip(plan["uavs"], flights):
        en = np.array([[w["east_m"], w["north_m"]] for w in u["waypoints"]], dtype=float)
        dev = float(np.hypot(*(en - f.pts).T).max())
        if dev > 0.5:
            flights_dev = f"{u['name']}: plan.json east/north differ from its lat/lon by {dev:.2f} m"
            return CheckResult([Violation("input", flights_dev, u["name"])], d_safe_m=scn.d_safe)
    res = check_flights(scn, flights, **kw)
    if timeline and (plan_dir / "timeline.csv").is_file():
        res.violations += check_timeline(scn, flights, plan_dir / "timeline.csv")
    return res


def check_timeline(scn: Scn, flights: list[Flight], path: Path, tol_m: float = 1.0) -> list[Violation]:
    """Every row of timeline.csv on the ramp-law flight of its UAV (within tol_m)."""
    rows: dict[str, list[tuple[float, float, float]]] = {}
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(r["uav"], []).append((float(r["t_s"]), float(r["lat_deg"]), float(r["lon_deg"])))
    out = []
    for f in flights:
        rr = rows.get(f.name)
        if not rr:
            out.append(Violation("timing", f"{f.name}: no rows in timeline.csv", f.name))
            continue
        a = np.array(rr)
        e, n = scn.frame.to_enu(a[:, 1], a[:, 2])
        times, ga, gb = model_times(f, scn.wind)
        if not np.all(np.isfinite(times)):
            continue
        p = positions(f, a[:, 0], times, ga, gb, "ramp")
        dev = np.hypot(p[:, 0] - e, p[:, 1] - n)
        if dev.max() > tol_m:
            k = int(np.argmax(dev))
            out.append(Violation("timing", f"{f.name}: timeline.csv at t = {a[k, 0]:.1f} s is {dev[k]:.1f} m off the flight "
                                 "its waypoints and speeds give", f.name, t_s=float(a[k, 0])))
        if abs(a[:, 0].max() - times[-1]) > max(1.0, 2 * TIME_TOL_S):
            out.append(Violation("timing", f"{f.name}: timeline.csv ends at {a[:, 0].max():.2f} s, arrival {times[-1]:.2f} s", f.name))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--cert", type=Path)
    g.add_argument("--plan", type=Path)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = check_certificate(a.scenario, a.cert) if a.cert else check_plan_dir(a.scenario, a.plan)
    if a.json:
        print(json.dumps({"ok": res.ok, "violations": [str(v) for v in res.violations],
                          "min_separation_m": res.min_separation_m, "d_safe_m": res.d_safe_m,
                          "arrival_spread_s": res.arrival_spread_s, "flight_time_s": res.flight_time_s}))
    else:
        print(res.summary(limit=50))
    return 0 if res.ok else 1


if __name__ == "__main__":
    sys.exit(main())
