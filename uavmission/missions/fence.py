"""The geofence: the planner's grown obstacles as exclusion polygons, so the autopilot itself refuses them.

:func:`fence_polygons` rebuilds the plan's terrain, takes each UAV's obstacle
mask at its flight altitude — terrain within the vertical clearance, grown by
``margin_m`` (:meth:`uavmission.terrain.Terrain.obstacles`, what the planner
kept the paths out of) — and traces the outline of every obstacle region
(``contourpy``, matplotlib's contour engine).  Holes are left out (the outer
outline excludes them too: the safe side), and each outline is simplified
(Douglas–Peucker, at most half a cell) until the team's fence stays within
``MAX_FENCE_ITEMS`` vertices, so that it fits ArduPilot's and PX4's fence
storage.  Obstacles touching the map's edge are closed along the edge.

:func:`fence_items` turns the polygons into the MAV_MISSION_TYPE_FENCE items
ArduPilot and PX4 take: one MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
(5002) per vertex, frame MAV_FRAME_GLOBAL, param1 the polygon's vertex
count (as QGroundControl sends them).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import MissionFileError
from .items import FRAME_GLOBAL, MissionItem, deg_to_e7, e7_to_deg

if TYPE_CHECKING:
    from ..plandir import PlanDocument
    from ..terrain import Terrain

log = logging.getLogger(__name__)

FENCE_POLYGON_VERTEX_EXCLUSION = 5002
FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAX_FENCE_ITEMS = 200  # per vehicle: within ArduPilot's fence storage and PX4's dataman on common boards


@dataclass(frozen=True)
class FencePolygon:
    """One exclusion polygon: its vertices (lat_deg, lon_deg) on the 1e-7° grid, not closed."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool = False


#: Below this many points a polyline is simplified on Python floats (the same IEEE arithmetic as
#: numpy's, without its per-call cost, which is most of a small outline's time).
_SMALL = 48


def _simplify(points: np.ndarray, tol: float) -> np.ndarray:
    """Douglas–Peucker on an open polyline ``(n, 2)``."""
    if len(points) < 3:
        return points
    if len(points) <= _SMALL:
        xy = points.tolist()
        return np.array([xy[i] for i in _keep_small(xy, 0, len(xy) - 1, tol)], dtype=float).reshape(-1, 2)
    a, b = points[0], points[-1]
    ab = b - a
    norm = math.hypot(*ab)
    rel = points - a
    d = (np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / norm if norm > 0 else np.hypot(*rel.T))
    k = int(np.argmax(d))
    if d[k] <= tol:
        return np.array([a, b])
    left, right = _simplify(points[:k + 1], tol), _simplify(points[k:], tol)
    return np.vstack([left[:-1], right])


def _keep_small(xy: list, i: int, j: int, tol: float) -> list[int]:
    """The indices :func:`_simplify` keeps of ``xy[i..j]`` (lists of two floats), ``i`` and
    ``j`` included: the same products, differences and quotients as its numpy branch, so the
    same points (a zero-length chord, as there, by the distance from its end, ``np.hypot``)."""
    if j - i < 2:
        return list(range(i, j + 1))
    (ax, ay), (bx, by) = xy[i], xy[j]
    abx, aby = bx - ax, by - ay
    norm = math.hypot(abx, aby)
    if norm > 0:
        d = [abs(abx * (y - ay) - aby * (x - ax)) / norm for x, y in xy[i:j + 1]]
    else:
        d = np.hypot(*(np.asarray(xy[i:j + 1]) - (ax, ay)).T).tolist()
    k = max(range(len(d)), key=d.__getitem__)  # the first of the largest, as np.argmax
    if d[k] <= tol:
        return [i, j]
    k += i
    return _keep_small(xy, i, k, tol)[:-1] + _keep_small(xy, k, j, tol)


def _ring(loop: np.ndarray, tol: float) -> np.ndarray:
    """A closed loop ``(n, 2)`` (first == last) simplified; returned open (no repeated vertex)."""
    loop = loop[:-1] if np.allclose(loop[0], loop[-1]) else loop
    far = int(np.argmax(np.hypot(*(loop - loop[0]).T)))
    first = _simplify(loop[:far + 1], tol)
    second = _simplify(np.vstack([loop[far:], loop[:1]]), tol)
    return np.vstack([first[:-1], second[:-1]])


def outlines_m(mask: np.ndarray, east0_m: float, north0_m: float, cell_m: float) -> list[np.ndarray]:
    """The outer outline of every True region of ``mask`` ``(ny, nx)`` (row 0 south), as closed
    loops ``(n, 2)`` of (east_m, north_m) around the cells' edges."""
    from contourpy import FillType, contour_generator

    ny, nx = mask.shape
    z = np.zeros((ny + 2, nx + 2))
    z[1:-1, 1:-1] = mask
    east = east0_m + (np.arange(nx + 2) - 0.5) * cell_m
    north = north0_m + (np.arange(ny + 2) - 0.5) * cell_m
    gen = contour_generator(x=east, y=north, z=z, fill_type=FillType.OuterOffset)
    points, offsets = gen.filled(0.5, 2.0)
    loops = []
    for pts, offs in zip(points, offsets):
        loops.append(pts[offs[0]:offs[1]])  # the outer boundary; holes (offs[1:]) left out
    return loops


def _inside(ring: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Which of ``pts`` ``(m, 2)`` lie inside the polygon ``ring`` ``(n, 2)`` (even-odd rule)."""
    x, y = pts[:, 0][:, None], pts[:, 1][:, None]
    x0, y0 = ring[:, 0][None, :], ring[:, 1][None, :]
    x1, y1 = np.roll(ring[:, 0], -1)[None, :], np.roll(ring[:, 1], -1)[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        crosses = ((y0 > y) != (y1 > y)) & (x < (x1 - x0) * (y - y0) / (y1 - y0) + x0)
    return np.count_nonzero(crosses, axis=1) % 2 == 1


def _near_box(ring: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """The points of ``pts`` ``(m, 2)`` within the bounding box of ``ring`` (a micrometre wider
    east and west, for the rounding of the crossing abscissa): no other can be inside it by
    :func:`_inside` (beyond the box north or south no edge is crossed; east, none to its right;
    west, every crossing is, an even number)."""
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    x, y = pts[:, 0], pts[:, 1]
    return pts[(y >= lo[1]) & (y <= hi[1]) & (x >= lo[0] - 1e-6) & (x <= hi[0] + 1e-6)]


def _path_samples(points_m, step_m: float) -> np.ndarray:
    pts = np.asarray(points_m, dtype=float)
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(2, int(math.ceil(math.hypot(*(b - a)) / step_m)) + 1)
        out.append(a + (b - a) * np.linspace(0, 1, n)[1:, None])
    return np.vstack(out)


def _rings_clear_of(loops, path: np.ndarray, tol: float, memo: dict | None = None) -> list[np.ndarray]:
    """The simplified outlines; one that a simplification moved over the planned path is kept exact.
    ``memo``: simplified rings by (loop, tolerance), shared by the UAVs of one altitude."""
    memo = {} if memo is None else memo

    def ring(i: int, lp: np.ndarray, t: float) -> np.ndarray:
        key = (id(loops), i, t)
        if key not in memo:
            memo[key] = _ring(lp, t)
        return memo[key]

    rings = []
    for i, lp in enumerate(loops):
        r = ring(i, lp, tol)
        if len(r) >= 3 and _inside(r, _near_box(r, path)).any():
            r = ring(i, lp, 1e-6)  # the cell-edge outline itself, which the path stays out of
        rings.append(r)
    return rings


def fence_polygons(doc: "PlanDocument", scenario_file: str | Path | None = None,
                   terrain: "Terrain | None" = None) -> list[list[FencePolygon]]:
    """Per UAV (in the plan's order) the exclusion polygons of its grown obstacles; ``terrain``:
    the plan's own, when the caller has it (else rebuilt from the plan's scenario)."""
    if terrain is None:
        from ..scenario import LoadedScenario, resolve
        from ..terrain import build_terrain

        path = Path(scenario_file) if scenario_file else (Path(doc.scenario.file) if doc.scenario.file else None)
        sc = resolve(LoadedScenario(doc.scenario.resolved, path, "plan.json scenario.resolved"))
        terrain = build_terrain(sc)
    flight = doc.scenario.resolved.flight
    frame = doc.frame.enu()
    out = []
    by_alt: dict[float, list[np.ndarray]] = {}  # the outlines of one altitude, for all its UAVs
    memo: dict = {}
    for u in doc.uavs:
        if float(u.alt_m) not in by_alt:
            mask = terrain.obstacles(u.alt_m, flight.vertical_clearance_m, flight.margin_m)
            by_alt[float(u.alt_m)] = outlines_m(mask, terrain.east0_m, terrain.north0_m, terrain.cell_m)
        loops = by_alt[float(u.alt_m)]
        path = _path_samples(u.points_m, terrain.cell_m / 4)
        tol = terrain.cell_m / 2
        rings = _rings_clear_of(loops, path, tol, memo)
        while sum(len(r) for r in rings) > MAX_FENCE_ITEMS and tol < 50 * terrain.cell_m:
            tol *= 1.5  # a coarser outline, vertices off the grown edge by at most tol
            rings = _rings_clear_of(loops, path, tol, memo)
        polys = []
        for r in rings:
            if len(r) < 3:
                continue
            lat, lon = frame.horizontal_to_geodetic(r[:, 0], r[:, 1])
            polys.append(FencePolygon(tuple((e7_to_deg(deg_to_e7(a)), e7_to_deg(deg_to_e7(b)))
                                            for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon)))))
        n = sum(len(p.vertices) for p in polys)
        if n > MAX_FENCE_ITEMS:
            log.warning("%s: the geofence has %d vertices, more than the %d most autopilots store", u.name, n,
                        MAX_FENCE_ITEMS)
        out.append(polys)
    return out


def fence_items(polygons: list[FencePolygon]) -> tuple[MissionItem, ...]:
    """The MAV_MISSION_TYPE_FENCE items of ``polygons``."""
    items = []
    for p in polygons:
        cmd = FENCE_POLYGON_VERTEX_INCLUSION if p.inclusion else FENCE_POLYGON_VERTEX_EXCLUSION
        for lat, lon in p.vertices:
            items.append(MissionItem(seq=len(items), command=cmd, frame=FRAME_GLOBAL, param1=float(len(p.vertices)),
                                     lat_deg=lat, lon_deg=lon, kind="fence"))
    return tuple(items)


def polygons_from_items(items) -> list[FencePolygon]:
    """Fence items back into polygons (param1 is each polygon's vertex count)."""
    out, i = [], 0
    items = list(items)
    while i < len(items):
        n = max(1, int(items[i].param1))
        chunk = items[i:i + n]
        out.append(FencePolygon(tuple((it.lat_deg, it.lon_deg) for it in chunk),
                                inclusion=chunk[0].command == FENCE_POLYGON_VERTEX_INCLUSION))
        i += n
    return out


def fence_items_of(geo: Any, where: str) -> tuple[MissionItem, ...]:
    """The polygons of a ``.plan``'s ``geoFence`` (QGroundControl's format:
    ``{"polygons": [{"inclusion": bool, "polygon": [[lat, lon], ...]}], "circles": [...]}``)
    as fence items; circles are not supported."""
    if geo is None:
        return ()
    if not isinstance(geo, dict) or not isinstance(geo.get("polygons", []), list):
        raise MissionFileError(f"{where}: geoFence must be an object with a list 'polygons'")
    if geo.get("circles"):
        raise MissionFileError(f"{where}: geoFence.circles are not supported (only polygons)")
    polys = []
    for k, raw in enumerate(geo.get("polygons", [])):
        at = f"{where}: geoFence.polygons[{k}]"
        pts = raw.get("polygon") if isinstance(raw, dict) else None
        if not isinstance(pts, list) or len(pts) < 3:
            raise MissionFileError(f"{at}: 'polygon' must be a list of at least 3 [lat, lon] points")
        verts = []
        for v in pts:
            ok = isinstance(v, list) and len(v) == 2 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in v)
            if not ok or abs(v[0]) > 90 or abs(v[1]) > 180:
                raise MissionFileError(f"{at}: {v!r} is not a [lat, lon] point")
            verts.append((float(v[0]), float(v[1])))
        polys.append(FencePolygon(tuple(verts), inclusion=bool(raw.get("inclusion", False))))
    return fence_items(polys)
