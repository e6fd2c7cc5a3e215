#!/usr/bin/env python3
"""An independent dense terrain check of a plan directory against the RAW terrain.

The planner's f2 samples each leg at half a cell on its resampled ENU grid,
with obstacles grown cell-centre to cell-centre.  This check does not use any
of that (it never imports ``uavmission.planner``, nor the terrain grid of
``uavmission.terrain``):

* the path is each UAV's ``waypoints[].lat_deg/lon_deg`` of ``plan.json``,
  put into the plan's ENU frame (``uavmission.frame.EnuFrame`` at
  ``frame.origin``), and sampled every ``<= spacing_m`` (10 m) along each leg
  by interpolating east/north (and the waypoints' ``alt_m``);
* the terrain is, for a GeoTIFF, the DEM itself read with rasterio (the value
  of the pixel holding a point, the points taken to the DEM's CRS with
  pyproj; negative heights are sea, nodata is sea unless the scenario says
  ``nodata = "obstacle"``), and for the synthetic terrain eq. (20) evaluated
  analytically (``uavmission.terrain.synthetic_elevation_m``) at every point;
* a sample violates the plan's clearance when terrain reaches
  ``alt_m - vertical_clearance_m`` anywhere within ``margin_m`` of it
  horizontally — the disc is checked at the sample and on rings around it
  ``<= ring_step_m`` (10 m) apart, with points ``<= ring_step_m`` apart on each
  ring — or when the sample is off the terrain (outside the DEM, or outside
  the synthetic square).  For a GeoTIFF, a disc point off the DEM is unknown
  ground and counts too (unless the scenario says ``outside = "sea"``); the
  synthetic world ends at its square, so there only the sample itself must be
  inside.

Library: :func:`check_plan_dir` returns the list of :class:`Violation`
(``uav``, ``leg``, ``east_m``, ``north_m``, ``lat_deg``, ``lon_deg``,
``terrain_m`` — plus ``distance_m``, how far from the sample that terrain
is, and ``reason``).  CLI::

    python tools/terrain_check.py PLAN_DIR [--margin-m M] [--spacing-m S] [--ring-step-m R] [--dem FILE]

prints one line per violation and exits 1 if there is any, 0 if none, 2 on
bad input (no plan directory, no DEM).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavmission.errors import UavMissionError  # noqa: E402
from uavmission.frame import EnuFrame  # noqa: E402
from uavmission.plandir import PlanDocument, load_plan_doc  # noqa: E402
from uavmission.scenario import GeoTiffTerrainSpec, SyntheticTerrainSpec  # noqa: E402
from uavmission.terrain import SyntheticConstants, synthetic_elevation_m  # noqa: E402

SPACING_M = 10.0
RING_STEP_M = 10.0
CHUNK = 1_000_000  # terrain lookups per batch (memory bound)


@dataclass(frozen=True)
class Violation:
    """One path sample too close to terrain (or off it).

    ``leg`` counts from 0 (the leg from waypoint ``leg`` to ``leg + 1``);
    ``terrain_m`` is the terrain found nearest the sample within the margin
    (NaN when that point is off the terrain), ``distance_m`` its horizontal
    distance from the sample (0: right under it); ``reason`` is ``"terrain"``
    or ``"outside"``.
    """

    uav: str
    leg: int
    east_m: float
    north_m: float
    lat_deg: float
    lon_deg: float
    terrain_m: float
    distance_m: float = 0.0
    reason: str = "terrain"

    def line(self, threshold_m: float | None = None, margin_m: float | None = None) -> str:
        where = (f"{self.uav} leg {self.leg}: east {self.east_m:.1f} m, north {self.north_m:.1f} m "
                 f"(lat {self.lat_deg:.6f}, lon {self.lon_deg:.6f})")
        if self.reason == "outside" and self.distance_m == 0.0:
            return f"{where}: off the terrain"
        if self.reason == "outside":
            return f"{where}: off the terrain {self.distance_m:.0f} m away (within the margin)"
        lim = "" if threshold_m is None else f" >= {threshold_m:.0f} m"
        within = "" if margin_m is None else f" (margin {margin_m:.0f} m)"
        return f"{where}: terrain {self.terrain_m:.1f} m{lim} at {self.distance_m:.0f} m{within}"


# --------------------------------------------------------------------------
# Raw terrain sources: (east, north, lat, lon) -> (elevation, inside)

ElevationFn = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


class SyntheticSource:
    """Eq. (20) evaluated at the points themselves (ENU metres)."""

    needs_geodetic = False
    disc_outside_counts = False  # the synthetic world ends at its square

    def __init__(self, spec: SyntheticTerrainSpec):
        self.spec = spec
        self.constants = SyntheticConstants(**spec.constants.model_dump())
        self.half = spec.side_m / 2.0

    def __call__(self, east, north, lat=None, lon=None):
        s = self.spec
        z = synthetic_elevation_m(east, north, constants=self.constants, side_m=s.side_m, domain=s.domain,
                                  sea_level=s.sea_level, height_scale_m=s.height_scale_m,
                                  east0_m=-self.half, north0_m=-self.half)
        inside = (np.abs(east) <= self.half) & (np.abs(north) <= self.half)
        return np.asarray(z, dtype=float), inside


class GeoTiffSource:
    """The DEM's own pixels: the value of the pixel that holds each point."""

    needs_geodetic = True

    def __init__(self, path: Path, *, nodata: str = "sea", outside: str = "obstacle"):
        import rasterio
        from pyproj import Transformer

        with rasterio.open(path) as ds:
            if ds.crs is None:
                raise ValueError(f"{path}: the GeoTIFF has no CRS")
            band = ds.read(1, masked=True).astype(np.float64)
            self.z = band.filled(np.nan)
            inv = ~ds.transform
            self.inv = (inv.a, inv.b, inv.c, inv.d, inv.e, inv.f)
            self.to_dem = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True)
        self.path = path
        # nodata pixels: sea (0) or solid everywhere (+inf).
        self.nodata_value = np.inf if nodata == "obstacle" else 0.0
        self.disc_outside_counts = outside != "sea"

    def __call__(self, east, north, lat, lon):
        x, y = self.to_dem.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
        a, b, c, d, e, f = self.inv
        col = np.floor(a * x + b * y + c)
        row = np.floor(d * x + e * y + f)
        ny, nx = self.z.shape
        inside = np.isfinite(col) & np.isfinite(row) & (row >= 0) & (row < ny) & (col >= 0) & (col < nx)
        r = np.where(inside, row, 0).astype(np.int64)
        k = np.where(inside, col, 0).astype(np.int64)
        z = self.z[r, k]
        z = np.where(np.isnan(z), self.nodata_value, np.maximum(z, 0.0))  # below sea level: sea
        return np.where(inside, z, np.nan), inside


def terrain_source(doc: PlanDocument, dem: str | Path | None = None):
    """The raw terrain of the plan's scenario."""
    spec = doc.scenario.resolved.terrain
    if isinstance(spec, SyntheticTerrainSpec):
        return SyntheticSource(spec)
    assert isinstance(spec, GeoTiffTerrainSpec)
    if dem is not None:
        path = Path(dem)
    else:
        path = Path(spec.path).expanduser()
        if not path.is_absolute() and doc.scenario.file:
            path = Path(doc.scenario.file).parent / path
        if not path.is_file() and Path(doc.terrain.source).is_file():
            path = Path(doc.terrain.source)
    if not path.is_file():
        raise FileNotFoundError(f"the plan's DEM {spec.path!r} is not at {path} (give it with --dem)")
    return GeoTiffSource(path.resolve(), nodata=getattr(spec, "nodata", "sea"), outside=getattr(spec, "outside", "obstacle"))


# --------------------------------------------------------------------------
# Sampling


def sample_legs(points_m: np.ndarray, alts_m: np.ndarray, spacing_m: float = SPACING_M):
    """Points every ``<= spacing_m`` along each leg of ``points_m (n_wp, 2)``,
    both ends included: ``(east, north, alt, leg)``, each ``(n_samples,)``."""
    out = []
    for k in range(len(points_m) - 1):
        a, b = points_m[k], points_m[k + 1]
        n = max(1, int(math.ceil(float(np.hypot(*(b - a))) / spacing_m)))
        t = np.linspace(0.0, 1.0, n + 1)
        p = a + (b - a) * t[:, None]
        alt = alts_m[k] + (alts_m[k + 1] - alts_m[k]) * t
        out.append((p[:, 0], p[:, 1], alt, np.full(n + 1, k)))
    return tuple(np.concatenate(c) for c in zip(*out))


def disc_offsets(margin_m: float, ring_step_m: float = RING_STEP_M) -> np.ndarray:
    """Offsets ``(m, 2)`` covering the disc of radius ``margin_m``: the centre,
    then rings ``<= ring_step_m`` apart (the last at ``margin_m``) with points
    ``<= ring_step_m`` apart on each; sorted by distance from the centre."""
    pts = [np.zeros((1, 2))]
    if margin_m > 0:
        n_ring = max(1, int(math.ceil(margin_m / ring_step_m)))
        for r in np.linspace(margin_m / n_ring, margin_m, n_ring):
            m = max(6, int(math.ceil(2 * math.pi * r / ring_step_m)))
            a = np.linspace(0.0, 2 * math.pi, m, endpoint=False)
            pts.append(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    return np.concatenate(pts)


def _first_hits(source, frame: EnuFrame, east, north, threshold, offsets):
    """For every sample: the index of the nearest disc offset whose point is
    solid (or off the terrain where that counts), ``-1`` if none; and that
    point's elevation and inside flag."""
    n, m = east.size, len(offsets)
    hit = np.full(n, -1, dtype=np.int64)
    z_hit = np.full(n, np.nan)
    in_hit = np.ones(n, dtype=bool)
    per = max(1, CHUNK // m)
    for s in range(0, n, per):
        sl = slice(s, min(n, s + per))
        E = east[sl, None] + offsets[None, :, 0]
        N = north[sl, None] + offsets[None, :, 1]
        if source.needs_geodetic:
            lat, lon = frame.horizontal_to_geodetic(E.ravel(), N.ravel())
        else:
            lat = lon = None
        z, inside = source(E.ravel(), N.ravel(), lat, lon)
        z, inside = z.reshape(E.shape), inside.reshape(E.shape)
        bad = inside & (z >= threshold[sl, None])
        off = ~inside
        if not source.disc_outside_counts:
            off[:, 1:] = False  # only the sample itself must be on the terrain
        bad |= off
        any_bad = bad.any(axis=1)
        first = np.argmax(bad, axis=1)  # offsets are sorted by distance
        rows = np.arange(first.size)
        hit[sl] = np.where(any_bad, first, -1)
        z_hit[sl] = z[rows, first]
        in_hit[sl] = inside[rows, first]
    return hit, z_hit, in_hit


# --------------------------------------------------------------------------
# The check


def check_doc(doc: PlanDocument, source, *, margin_m: float | None = None, spacing_m: float = SPACING_M,
              ring_step_m: float = RING_STEP_M) -> list[Violation]:
    """Every violation of every UAV's path in ``doc`` against ``source``."""
    flight = doc.scenario.resolved.flight
    margin = flight.margin_m if margin_m is None else margin_m
    frame = doc.enu_frame()
    offsets = disc_offsets(margin, ring_step_m)
    dist = np.hypot(offsets[:, 0], offsets[:, 1])
    out: list[Violation] = []
    for u in doc.uavs:
        lat = np.array([p.lat_deg for p in u.waypoints])
        lon = np.array([p.lon_deg for p in u.waypoints])
        alt = np.array([p.alt_m for p in u.waypoints])
        e, n = frame.horizontal_to_enu(lat, lon)
        east, north, alt_s, leg = sample_legs(np.column_stack([e, n]), alt, spacing_m)
        threshold = alt_s - flight.vertical_clearance_m
        hit, z_hit, in_hit = _first_hits(source, frame, east, north, threshold, offsets)
        idx = np.flatnonzero(hit >= 0)
        if idx.size == 0:
            continue
        la, lo = frame.horizontal_to_geodetic(east[idx], north[idx])
        for q, i in enumerate(idx):
            out.append(Violation(u.name, int(leg[i]), float(east[i]), float(north[i]), float(la[q]), float(lo[q]),
                                 float(z_hit[i]), float(dist[hit[i]]), "terrain" if in_hit[i] else "outside"))
    return out


def check_plan_dir(plan_dir: str | Path, *, margin_m: float | None = None, spacing_m: float = SPACING_M,
                   ring_step_m: float = RING_STEP_M, dem: str | Path | None = None) -> list[Violation]:
    """Load ``plan_dir/plan.json`` and check it against its raw terrain."""
    doc = load_plan_doc(plan_dir)
    return check_doc(doc, terrain_source(doc, dem), margin_m=margin_m, spacing_m=spacing_m,
                     ring_step_m=ring_step_m)


def summary(violations: list[Violation]) -> dict[tuple[str, int], int]:
    """Number of violating samples per ``(uav, leg)``."""
    out: dict[tuple[str, int], int] = {}
    for v in violations:
        out[(v.uav, v.leg)] = out.get((v.uav, v.leg), 0) + 1
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan_dir", type=Path)
    ap.add_argument("--margin-m", type=float, default=None, help="horizontal margin (default: the scenario's)")
    ap.add_argument("--spacing-m", type=float, default=SPACING_M, help="sample spacing along each leg")
    ap.add_argument("--ring-step-m", type=float, default=RING_STEP_M, help="ring spacing within the margin")
    ap.add_argument("--dem", type=Path, default=None, help="the GeoTIFF (default: the scenario's terrain.path)")
    args = ap.parse_args(argv)
    if args.spacing_m <= 0 or args.ring_step_m <= 0 or (args.margin_m is not None and args.margin_m < 0):
        print("terrain_check: --spacing-m and --ring-step-m must be > 0, --margin-m >= 0", file=sys.stderr)
        return 2
    try:
        doc = load_plan_doc(args.plan_dir)
        source = terrain_source(doc, args.dem)
    except (UavMissionError, OSError, ValueError) as exc:
        print(f"terrain_check: {exc}", file=sys.stderr)
        return 2
    flight = doc.scenario.resolved.flight
    margin = flight.margin_m if args.margin_m is None else args.margin_m
    found = check_doc(doc, source, margin_m=margin, spacing_m=args.spacing_m, ring_step_m=args.ring_step_m)
    alts = {u.name: u.alt_m for u in doc.uavs}
    for v in found:
        print(v.line(alts[v.uav] - flight.vertical_clearance_m, margin))
    what = "the DEM " + str(getattr(source, "path", "")) if isinstance(source, GeoTiffSource) else "eq. (20)"
    if found:
        legs = summary(found)
        print(f"{len(found)} violating samples on {len(legs)} legs ({what}, margin {margin:g} m)", file=sys.stderr)
        return 1
    print(f"no violations ({len(doc.uavs)} UAVs, {what}, margin {margin:g} m, samples <= {args.spacing_m:g} m apart)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
