#!/usr/bin/env python3
"""Generate scenario TOML files with a certificate: a benchmark nobody can tune to (issue 17, item 4).

Every instance is a scenario ``NAME.toml`` (the project's format) and ``NAME.cert.json`` beside it.

Solvable instances carry a CERTIFICATE, a concrete feasible solution planted before the
scenario is written: per UAV its start, the free waypoints, the speed at every waypoint
and the (common) arrival time.  The construction:

1. terrain: eq. (20) with random constants a..g (sea level set for a random land share), or a
   random crop (``extent_m``) of one of the four DEMs in ``../shared/data/dem`` (referenced by a
   path relative to the scenario file; never copied);
2. a target in open water, often near a coast or in a channel, and a rotation of N approach slots
   2 pi / N apart whose radial final legs (from a gate ring outside the terminal radius
   ``d_safe / (2 sin(pi/N))``) are clear of the terrain;
3. per UAV a path planted BACKWARDS from its gate: K segments within ``seg_length_m``, turns within
   ``seg_angle_deg``, the start where it ends; the first heading must lie within the default
   first-angle bounds (bearing to the target +-90 deg); candidates are drawn until one clears the
   terrain with the margin plus a slack for the planner's grid (so the instance is solvable on it
   too), preferring one whose straight line to the target crosses land for "obstacle" instances;
4. one common arrival time T inside every UAV's window; per UAV the free-waypoint speeds are
   solved (bisection) so that the ramp-law flight arrives at T exactly, within its speed class;
5. the independent checker (``tests/independent_check.py``) verifies the certificate densely;
   separation conflicts redraw the UAVs involved, anything else redraws the instance.

PLANTED-INFEASIBLE instances carry ``"solvable": false`` and a ``cause`` with its proof data:

* ``terminal``: a target in a narrow channel or bay.  Certified by a packing bound: at the moment
  the first UAV begins its exempt final approach every UAV is non-exempt, so all N are pairwise
  >= d_safe apart, and each must still reach the target within the arrival tolerance, so each lies
  within geodesic distance rho = v_max (R_t / v_min + tol) of it.  The water connected to the
  target inside that radius is rasterised (a superset of where a UAV may be), and an exact
  search shows it cannot hold N points pairwise >= d_safe - cell diagonal apart.
* ``arrival_window``: one UAV so far or slow that [D_j / v_max_j, Lmax_j / v_min_j] (D the straight
  distance, Lmax = min(D + 2 K seg_max, K seg_max + farthest map corner)) misses another's window.
* ``enclosed``: one UAV's start in water enclosed by land (its component of the free-water
  superset does not contain the target).

CLI::

    python tools/gen_scenarios.py --out DIR --count N --seed S [--kinds syn,lisbon,...] [--jobs 2]

Kinds: solvable ``syn lisbon ok03 ok24 vestfold team8x5 team24x8 team64x6``; infeasible
``inf-terminal inf-window inf-enclosed``.  The same seed gives the same files.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
import independent_check as ic  # noqa: E402

DEM_DIR = ROOT.parent / "shared" / "data" / "dem"
DEMS = {"lisbon": "LisbonElevation.tif", "ok03": "OK03.tif", "ok24": "OK24.tif", "vestfold": "vestfold.tif"}
SOLVABLE = ("syn", "lisbon", "ok03", "ok24", "vestfold", "team8x5", "team24x8", "team64x6")
INFEASIBLE = ("inf-terminal", "inf-window", "inf-enclosed")
ALL_KINDS = SOLVABLE + INFEASIBLE
#: default mix (fractions of --count); team64x6 is the benchmark's separate scale case
DEFAULT_MIX = {"syn": 0.25, "lisbon": 0.09, "ok03": 0.09, "ok24": 0.08, "vestfold": 0.09, "team8x5": 0.06,
               "team24x8": 0.04, "inf-terminal": 0.10, "inf-window": 0.10, "inf-enclosed": 0.10}
SPEED_CLASSES = ((12.0, 20.0), (18.0, 30.0), (8.0, 14.0), (10.0, 16.0), (15.0, 24.0))
CAUSE_WORDS = {"terminal": ("terminal", "sector"), "arrival_window": ("arrival window", "common arrival"),
               "enclosed": ("enclosed", "no route")}


class Redraw(Exception):
    """This draw failed; draw again."""


# --------------------------------------------------------------------------
# Terrain descriptions and their rasters


@dataclass
class World:
    source: str  # syn or a DEM key
    terrain: dict  # the [terrain] table
    origin: tuple[float, float]  # lat, lon
    extent: tuple[float, float, float, float]  # the map, ENU
    scale: float  # map side, m
    planner_cell: float
    alt: float
    vclear: float
    margin: float
    scn_dir: Path  # where the scenario will be written (for the relative DEM path)


def _syn_world(rng, side=None, land=None, scn_dir=Path(".")) -> World:
    side = float(side or rng.choice([10000.0, 15000.0, 20000.0, 25000.0, 30000.0, 40000.0]))
    k = {"a": rng.uniform(0, 2 * math.pi), "b": rng.uniform(0, 1.5), "c": rng.uniform(0.3, 2.0), "d": rng.uniform(0.8, 3.0),
         "e": rng.uniform(0, 1.2), "f": rng.uniform(0, 1.0), "g": rng.uniform(-1.5, 0.5)}
    k = {a: round(float(b), 4) for a, b in k.items()}
    lo = -round(float(rng.uniform(4.0, 7.0)), 3)
    dom = (lo, -lo)
    alt = float(rng.choice([60.0, 80.0, 100.0]))
    vclear = float(rng.choice([40.0, 50.0]))
    hs = 100.0
    g = np.linspace(dom[0], dom[1], 240)
    X, Y = np.meshgrid(g, g)
    z = ic.eq20(X, Y, k)
    land = float(land if land is not None else rng.uniform(0.12, 0.35))
    # obstacle where hs (z - sea) >= alt - vclear
    sea = float(np.quantile(z, 1.0 - land) - (alt - vclear) / hs)
    cells = int(min(400, side / 100.0))
    terrain = {"source": "synthetic", "side_m": side, "cells": cells, "domain": list(dom), "sea_level": round(sea, 5),
               "height_scale_m": hs, "constants": k}
    h = side / 2
    return World("syn", terrain, (round(float(rng.uniform(-50, 60)), 4), round(float(rng.uniform(-170, 170)), 4)),
                 (-h, -h, h, h), side, side / cells, alt, vclear, float(rng.choice([50.0, 100.0, 150.0])), scn_dir)


_DEM_PARAMS = {  # crop side range (m), planner cell (m), margin choices
    "lisbon": ((7000.0, 11000.0), 50.0, (50.0, 80.0, 100.0)),
    "ok03": ((14000.0, 22000.0), 100.0, (80.0, 120.0, 150.0)),
    "ok24": ((90000.0, 180000.0), 1000.0, (300.0, 500.0, 800.0)),
    "vestfold": ((10000.0, 18000.0), 50.0, (50.0, 80.0, 100.0)),
}


def _dem_world(rng, key, scn_dir: Path, side=None) -> World:
    path = (DEM_DIR / DEMS[key]).resolve()
    z, crs, inv, bounds, res = ic._read_dem(str(path))
    from pyproj import Transformer

    to_geo = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    (slo, shi), cell, margins = _DEM_PARAMS[key]
    side = float(side or round(rng.uniform(slo, shi), -2))
    l, b, r, t = bounds
    # the crop centre: well inside the DEM (in its own CRS, a fraction of its span)
    for _ in range(200):
        fx, fy = rng.uniform(0.25, 0.75, size=2)
        x, y = l + (r - l) * fx, b + (t - b) * fy
        lon, lat = to_geo.transform(x, y)
        frame = ic.Frame(lat, lon)
        # the crop's corners must be on the DEM (a few may be off for the rotated polar grid)
        h = side / 2
        ce, cn = np.meshgrid(np.linspace(-h, h, 5), np.linspace(-h, h, 5))
        la, lo_ = frame.to_geo(ce.ravel(), cn.ravel())
        to_dem = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        xx, yy = to_dem.transform(lo_, la)
        inside = (xx > l) & (xx < r) & (yy > b) & (yy < t)
        if inside.mean() >= (0.84 if key == "vestfold" else 1.0):
            break
    else:
        raise Redraw("no crop inside the DEM")
    alt = float(rng.choice([60.0, 80.0, 100.0]))
    vclear = float(rng.choice([40.0, 50.0])) if key != "vestfold" else float(alt - rng.choice([15.0, 30.0]))
    rel = os.path.relpath(path, scn_dir.resolve())
    terrain = {"source": "geotiff", "path": rel, "cell_m": cell, "extent_m": [-h, -h, h, h]}
    return World(key, terrain, (round(float(lat), 7), round(float(lon), 7)), (-h, -h, h, h), side, cell, alt, vclear,
                 float(rng.choice(margins)), scn_dir)


class Raster:
    """The raw terrain on a fine ENU grid: solid where it reaches the threshold (off the map is
    solid), and each cell's clearance (distance to the nearest solid cell centre, less half a cell)."""

    def __init__(self, world: World, f: float | None = None):
        self.world = world
        w, s, e, n = world.extent
        side = max(e - w, n - s)
        self.f = f = float(f or max(10.0, min(side / 1200.0, world.planner_cell / 2.0)))
        self.w, self.s = w, s
        self.nx = int(math.ceil((e - w) / f))
        self.ny = int(math.ceil((n - s) / f))
        ce = w + (np.arange(self.nx) + 0.5) * f
        cn = s + (np.arange(self.ny) + 0.5) * f
        E, N = np.meshgrid(ce, cn)
        scn = _pseudo_scn(world)
        raw = ic.raw_terrain(scn)
        self.raw = raw
        zz = np.empty(E.size)
        step = 400_000
        Ef, Nf = E.ravel(), N.ravel()
        for i in range(0, E.size, step):
            zz[i:i + step] = raw.elevation(Ef[i:i + step], Nf[i:i + step])
        self.z = zz.reshape(E.shape)
        self.threshold = world.alt - world.vclear
        self.solid = self.z >= self.threshold
        pad = np.pad(self.solid, 1, constant_values=True)
        d = ndimage.distance_transform_edt(~pad, sampling=f)[1:-1, 1:-1]
        self.clear = np.maximum(d - 0.5 * f, 0.0)
        self.pixel = float(getattr(raw, "pixel_m", 0.0))

    def idx(self, pts):
        pts = np.atleast_2d(pts)
        j = np.floor((pts[:, 0] - self.w) / self.f).astype(np.int64)
        i = np.floor((pts[:, 1] - self.s) / self.f).astype(np.int64)
        ok = (i >= 0) & (i < self.ny) & (j >= 0) & (j < self.nx)
        return np.clip(i, 0, self.ny - 1), np.clip(j, 0, self.nx - 1), ok

    def clear_at(self, pts):
        i, j, ok = self.idx(pts)
        return np.where(ok, self.clear[i, j], 0.0)

    def solid_at(self, pts):
        i, j, ok = self.idx(pts)
        return np.where(ok, self.solid[i, j], True)

    def line(self, a, b, spacing=None):
        a, b = np.asarray(a, float), np.asarray(b, float)
        m = max(1, int(math.ceil(np.hypot(*(b - a)) / (spacing or self.f / 2))))
        t = np.linspace(0, 1, m + 1)
        return a + (b - a) * t[:, None]

    def path_clear(self, pts) -> float:
        return float(min(self.clear_at(self.line(pts[k], pts[k + 1])).min() for k in range(len(pts) - 1)))

    def crosses(self, a, b) -> bool:
        return bool(self.solid_at(self.line(a, b)).any())


def _pseudo_scn(world: World) -> ic.Scn:
    raw = {"terrain": world.terrain}
    return ic.Scn(world.scn_dir.resolve() / "x.toml", raw, ic.Frame(*world.origin), np.zeros(2), [], 3, (1, 2), (-30, 30),
                  1.0, 1.0, 1.0, world.alt, world.vclear, world.margin, None)


def planner_slack(r: Raster) -> float:
    """Clearance a certificate keeps beyond margin_m, so that it is also a path on the planner's
    grid (obstacles grown by the margin plus half a cell's diagonal, terrain known at cell centres)."""
    return 1.45 * r.world.planner_cell + 1.5 * r.f + r.pixel + 10.0


# --------------------------------------------------------------------------
# Targets and approach slots


def slot_rotations(r: Raster, target, n, radius, need, count=72) -> np.ndarray:
    """Rotations phi in [0, 2 pi / n) whose n radial rays (length ``radius``) keep clearance ``need``."""
    phis = np.linspace(0, 2 * math.pi / n, count, endpoint=False)
    th = phis[:, None] + 2 * math.pi * np.arange(n)[None, :] / n  # (p, n)
    rr = np.linspace(0, radius, int(min(80, max(8, radius / r.f))))
    P = target[None, None, None, :] + rr[None, None, :, None] * np.stack([np.cos(th), np.sin(th)], -1)[:, :, None, :]
    c = r.clear_at(P.reshape(-1, 2)).reshape(P.shape[:3])
    ok = (c >= need).all(axis=(1, 2))
    return phis[ok]


def land_behind(r: Raster, target, n, phi, r0, r1) -> np.ndarray:
    """Per ray: is there land on the ray between r0 and r1 (behind the gate)?"""
    th = phi + 2 * math.pi * np.arange(n) / n
    rr = np.linspace(r0, r1, 60)
    P = target[None, None, :] + rr[None, :, None] * np.stack([np.cos(th), np.sin(th)], -1)[:, None, :]
    return r.solid_at(P.reshape(-1, 2)).reshape(n, -1).any(axis=1)


def pick_target(rng, r: Raster, need: float, ring: float, n: int, coastal: bool, tries=60, behind=None):
    """A target with clearance >= need whose n approach rays to ``ring`` are clear; coastal: land
    within the ring.  behind=(r0, r1): prefer the rotation with the most rays that meet land behind
    their gates (their paths must bend around it)."""
    ok = r.clear >= max(need, 0.0)
    if coastal:
        ok &= r.clear <= need + 0.6 * ring
    if n >= 8:  # large teams need open water all around
        ok &= r.clear >= need + 0.3 * ring
    cand = np.argwhere(ok)
    if len(cand) == 0:
        cand = np.argwhere(r.clear >= need)
    if len(cand) == 0:
        raise Redraw("no open water")
    for _ in range(tries):
        i, j = cand[rng.integers(len(cand))]
        t = np.array([r.w + (j + 0.5) * r.f, r.s + (i + 0.5) * r.f])
        phis = slot_rotations(r, t, n, ring, need)
        if len(phis):
            if behind is not None:
                sc = np.array([land_behind(r, t, n, p_, *behind).sum() for p_ in phis])
                top = phis[sc == sc.max()]
                return t, float(top[rng.integers(len(top))])
            return t, float(phis[rng.integers(len(phis))])
    raise Redraw("no target with clear approach slots")


# --------------------------------------------------------------------------
# Paths planted backwards from the gates


def _lengths(rng, total, K, lo, hi):
    if not (K * lo <= total <= K * hi):
        return None
    w = rng.dirichlet(np.full(K, 2.0))
    L = lo + (total - K * lo) * w
    for _ in range(50):
        over = L > hi
        if not over.any():
            break
        ex = (L[over] - hi).sum()
        L[over] = hi
        room = hi - L
        L += ex * room / room.sum()
    return L if (L <= hi + 1e-9).all() and (L >= lo - 1e-9).all() else None


def plant_walk(rng, gate, theta, K, total, seg_len, seg_ang, amp, mode):
    """Waypoints (K + 1, 2): start, W_1..W_K (= gate), planted backwards; headings of travel."""
    lens = _lengths(rng, total, K, *seg_len)
    if lens is None:
        return None
    lo, hi = seg_ang
    h_final = theta + math.pi
    gate_turn = math.radians(rng.uniform(-1, 1) * min(0.5 * min(-lo, hi), 60.0 / max(K, 1)) * amp)
    h = np.empty(K)
    h[K - 1] = h_final - gate_turn
    if mode == "curve":
        sgn = rng.choice([-1.0, 1.0])
        turns = sgn * rng.uniform(0.4, 0.95, K - 1) * (hi if sgn > 0 else -lo)
    elif mode == "zigzag":
        turns = rng.uniform(0.5, 0.95, K - 1) * np.where(np.arange(K - 1) % 2 == 0, hi, lo)
    else:
        turns = rng.uniform(lo, hi, K - 1) * 0.9
    turns = np.clip(turns * amp, lo * 0.97, hi * 0.97)
    for k in range(K - 1, 0, -1):  # turn at W_k between segment k and k+1: h[k] - h[k-1]
        h[k - 1] = h[k] - math.radians(turns[k - 1])
    pts = [np.asarray(gate, float)]
    for k in range(K - 1, -1, -1):
        pts.append(pts[-1] - lens[k] * np.array([math.cos(h[k]), math.sin(h[k])]))
    return np.array(pts[::-1])


def first_heading_ok(pts, target, slack_deg=3.0):
    d0 = pts[1] - pts[0]
    dt = target - pts[0]
    a = math.degrees(math.atan2(d0[1], d0[0]) - math.atan2(dt[1], dt[0]))
    return abs((a + 180) % 360 - 180) <= 90.0 - slack_deg


# --------------------------------------------------------------------------
# Timing


def arrival(pts, speeds, wind):
    return float(ic.model_times(ic.Flight("", pts, speeds, np.zeros(len(pts))), wind)[0][-1])


def solve_speeds(rng, pts, v0, vf, vmin, vmax, T, wind):
    """Free-waypoint speeds in [vmin, vmax] so that the flight arrives at T (None if it cannot)."""
    K = len(pts) - 2
    z = rng.normal(0, 0.7, K)

    def sp(alpha):
        v = vmin + (vmax - vmin) / (1 + np.exp(-(alpha + z)))
        return np.concatenate([[v0], v, [vf]])

    lo, hi = -30.0, 30.0  # arrival decreases with alpha
    if not (arrival(pts, sp(hi), wind) <= T <= arrival(pts, sp(lo), wind)):
        return None
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if arrival(pts, sp(mid), wind) > T:
            lo = mid
        else:
            hi = mid
    s = sp(0.5 * (lo + hi))
    return s if abs(arrival(pts, s, wind) - T) < 1e-4 else None


def window(pts, v0, vf, vmin, vmax, wind):
    K = len(pts) - 2
    return (arrival(pts, np.array([v0, *[vmax] * K, vf]), wind), arrival(pts, np.array([v0, *[vmin] * K, vf]), wind))


# --------------------------------------------------------------------------
# Writing


def _fmt(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(round(float(v), 6))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_fmt(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def point(world: World, xy, geo: bool) -> tuple[dict, np.ndarray]:
    """The TOML point and the ENU the planner will resolve it to."""
    if not geo:
        p = {"east_m": round(float(xy[0]), 3), "north_m": round(float(xy[1]), 3)}
        return p, np.array([p["east_m"], p["north_m"]])
    fr = ic.Frame(*world.origin)
    lat, lon = fr.to_geo(xy[0], xy[1])
    p = {"lat_deg": round(float(lat), 9), "lon_deg": round(float(lon), 9)}
    e, n = fr.to_enu(p["lat_deg"], p["lon_deg"])
    return p, np.array([float(e), float(n)])


def scenario_text(name, desc, world: World, target_pt, path_tbl, coord, uavs, wind=None, mission=None) -> str:
    L = [f"# generated by tools/gen_scenarios.py: {desc}", f"name = {_fmt(name)}", f"description = {_fmt(desc)}", "",
         "[frame]", f"origin = {_fmt({'lat_deg': world.origin[0], 'lon_deg': world.origin[1], 'alt_m': 0.0})}", "",
         "[terrain]"]
    for k, v in world.terrain.items():
        L.append(f"{k} = {_fmt(v)}")
    L += ["", "[flight]", f"alt_m = {_fmt(world.alt)}", f"vertical_clearance_m = {_fmt(world.vclear)}",
          f"margin_m = {_fmt(world.margin)}", "", "[target]"]
    L += [f"{k} = {_fmt(v)}" for k, v in target_pt.items()]
    L += ["", "[path]"] + [f"{k} = {_fmt(v)}" for k, v in path_tbl.items()]
    L += ["", "[coordination]"] + [f"{k} = {_fmt(v)}" for k, v in coord.items()]
    if wind:
        L += ["", "[wind]"] + [f"{k} = {_fmt(v)}" for k, v in wind.items()]
    if mission:
        L += ["", "[mission]"] + [f"{k} = {_fmt(v)}" for k, v in mission.items()]
    for u in uavs:
        L += ["", "[[uav]]"] + [f"{k} = {_fmt(v)}" for k, v in u.items()]
    return "\n".join(L) + "\n"


def _mission_tbl(vmins, vmaxs):
    # the default arduplane profile allows 9..22 m/s: give the team's real limits
    return {"speed_min_m_s": float(min(min(vmins), 9.0)), "speed_max_m_s": float(max(max(vmaxs), 22.0))}


# --------------------------------------------------------------------------
# Solvable instances


@dataclass
class Team:
    world: World
    raster: Raster
    N: int
    K: int
    d_safe: float
    r_term: float
    gate_r: float
    seg_len: tuple[float, float]
    seg_ang: tuple[float, float]
    target: np.ndarray
    phi: float
    classes: list
    v0: np.ndarray
    vf: np.ndarray
    paths: list
    speeds: list
    T: float
    wind: np.ndarray | None
    wind_tbl: dict | None
    crossing: list


def _draw_team(rng, world: World, raster: Raster, N: int, K: int, want_cross: bool, coastal: bool,
               wind_ok: bool = True, classes_pool=SPEED_CLASSES, inner: int = 6) -> Team:
    last = None
    for it in range(inner):
        try:
            return _draw_team_once(rng, world, raster, N, K, want_cross and it < inner - 1, coastal and it < inner - 1,
                                   wind_ok, classes_pool, mixed=it < inner - 2)
        except Redraw as exc:
            last = exc
    raise last


def _draw_team_once(rng, world: World, raster: Raster, N: int, K: int, want_cross: bool, coastal: bool,
                    wind_ok: bool, classes_pool, mixed: bool) -> Team:
    S = world.scale
    need = world.margin + planner_slack(raster)
    two_s = 2 * math.sin(math.pi / N) if N > 1 else 2.0
    d_safe = float(round(min(rng.uniform(0.035, 0.08) * S, two_s * rng.uniform(0.05, 0.11) * S), -1))
    d_safe = max(d_safe, 2.5 * world.margin, 20.0)
    r_term = d_safe / two_s
    gate_r = r_term * rng.uniform(1.12, 1.35) + need * 0.2
    seg_lo = float(round(rng.uniform(0.004, 0.012) * S, -1)) or 10.0
    seg_hi = float(round(rng.uniform(0.05, 0.10) * S, -1))
    a = float(rng.choice([25.0, 30.0, 35.0, 45.0]))
    seg_ang = (-a, a) if rng.random() < 0.7 else (-a, float(rng.choice([20.0, 30.0, 40.0])))
    behind = (gate_r * 1.2, gate_r + 0.6 * K * seg_hi * 0.5) if want_cross else None
    target, phi = pick_target(rng, raster, need, gate_r * 1.15, N, coastal or want_cross, behind=behind)
    # speed classes: mixed for about half the teams
    ncls = 1 if (rng.random() < 0.45 or not mixed) else int(rng.integers(2, 4))
    pool = [classes_pool[i] for i in rng.choice(len(classes_pool), size=min(ncls, len(classes_pool)), replace=False)]
    cls = [pool[int(rng.integers(len(pool)))] for _ in range(N)]
    vnom = np.array([c[0] + (c[1] - c[0]) * rng.uniform(0.3, 0.7) for c in cls])
    # per UAV: how far its walk may go (to the map edge along its ray)
    w, s, e, n = world.extent
    th = phi + 2 * math.pi * np.arange(N) / N
    edge = []
    for t_ in th:
        u = np.array([math.cos(t_), math.sin(t_)])
        ds = [((e if u[0] > 0 else w) - target[0]) / u[0] if abs(u[0]) > 1e-9 else np.inf,
              ((n if u[1] > 0 else s) - target[1]) / u[1] if abs(u[1]) > 1e-9 else np.inf]
        edge.append(min(ds))
    edge = np.array(edge)
    A = K * seg_lo * 1.05
    B = np.minimum(K * seg_hi * 0.95, np.maximum(0.0, (edge - gate_r - need) * 1.1))
    lo_T = np.max((A + gate_r) / vnom)
    hi_T = np.min((B + gate_r) / vnom)
    if not hi_T > lo_T * 1.02:
        raise Redraw("no common arrival time for these classes and this map")
    T = float(rng.uniform(lo_T, lo_T + (hi_T - lo_T) * 0.85))
    # wind in a few instances (airspeeds stay well above it)
    wind = wind_tbl = None
    if wind_ok and rng.random() < 0.15:
        ws = round(float(rng.uniform(0.2, 0.4) * min(c[0] for c in cls)), 1)
        fd = round(float(rng.uniform(0, 360)), 1)
        wind_tbl = {"speed_m_s": ws, "from_deg": fd}
        b = math.radians(fd)
        wind = np.array([-ws * math.sin(b), -ws * math.cos(b)])
    v0 = np.array([round(float(rng.uniform(c[0] + 0.1 * (c[1] - c[0]), c[1] - 0.1 * (c[1] - c[0]))), 1) for c in cls])
    vf = np.array([round(float(rng.uniform(c[0] + 0.1 * (c[1] - c[0]), c[1] - 0.1 * (c[1] - c[0]))), 1) for c in cls])
    team = Team(world, raster, N, K, d_safe, r_term, gate_r, (seg_lo, seg_hi), seg_ang, target, phi, cls, v0, vf,
                [None] * N, [None] * N, T, wind, wind_tbl, [False] * N)
    amp = min(1.0, 8.0 / N)
    for j in range(N):
        _plant(rng, team, j, amp, False, need, tries=60)
    if want_cross and not any(team.crossing):
        lb = land_behind(raster, target, N, phi, *behind)
        order = sorted(range(N), key=lambda j: (not lb[j], rng.random()))[:6]
        got_n = 0
        for j in order:
            got = plant_around(rng, team, j, need)
            if got is not None:
                team.paths[j], team.speeds[j], team.crossing[j] = got[0], got[1], True
                got_n += 1
                if got_n >= max(1, N // 4):
                    break
        if not any(team.crossing):
            raise Redraw("no straight line across land")
    return team


def _plant(rng, team: Team, j: int, amp: float, want_cross: bool, need: float, tries: int = 80):
    th = team.phi + 2 * math.pi * j / team.N
    gate = team.target + team.gate_r * np.array([math.cos(th), math.sin(th)])
    c = team.classes[j]
    r = team.raster
    best = None
    if want_cross:
        for _ in range(3):
            got = plant_around(rng, team, j, need)
            if got is not None:
                team.paths[j], team.speeds[j], team.crossing[j] = got[0], got[1], True
                return
    for t in range(tries):
        # the length that arrives at T at a speed inside the class (middle part)
        v = c[0] + (c[1] - c[0]) * rng.uniform(0.25, 0.75)
        pts_ = None
        for _ in range(5):
            total = team.T * v - team.gate_r
            mode = rng.choice(["curve", "random", "zigzag"], p=[0.45, 0.4, 0.15]) if (want_cross or amp >= 1) else "random"
            pts_ = plant_walk(rng, gate, th, team.K, total, team.seg_len, team.seg_ang, amp if mode == "random" else
                              min(1.0, amp * 1.5), mode)
            if pts_ is not None:
                break
            v = c[0] + (c[1] - c[0]) * rng.uniform(0.1, 0.9)
        if pts_ is None:
            continue
        full = np.vstack([pts_, team.target])
        if not first_heading_ok(full, team.target):
            continue
        if r.path_clear(full) < need:
            continue
        sp = solve_speeds(rng, full, team.v0[j], team.vf[j], c[0], c[1], team.T, team.wind)
        if sp is None:
            continue
        cross = r.crosses(full[0], team.target)
        if not want_cross or cross:
            team.paths[j], team.speeds[j], team.crossing[j] = full, sp, cross
            return
        if best is None:
            best = (full, sp, cross)
        if t > (3 * tries) // 4 and best is not None:
            break
    if best is None:
        raise Redraw(f"no path for UAV {j}")
    team.paths[j], team.speeds[j], team.crossing[j] = best


def plant_around(rng, team: "Team", j: int, need: float, beam: int = 16, expand: int = 12):
    """A path whose start lies behind land as seen from the target: a beam search backwards from the
    gate that keeps the clearance and sweeps around the target; None if none is found."""
    r = team.raster
    th = team.phi + 2 * math.pi * j / team.N
    gate = team.target + team.gate_r * np.array([math.cos(th), math.sin(th)])
    lo_a, hi_a = team.seg_ang
    lo_l, hi_l = team.seg_len
    c = team.classes[j]
    Lmin, Lmax = team.T * c[0] * 1.03 - team.gate_r, team.T * c[1] * 0.97 - team.gate_r
    K = team.K
    states = []
    for _ in range(beam):
        h = th + math.pi - math.radians(rng.uniform(-0.5, 0.5) * min(-lo_a, hi_a))
        states.append(([gate], h, 0.0))
    for k in range(K, 0, -1):
        nxt = []
        for pts, h, tot in states:
            e_lo = max(lo_l, Lmin - tot - (k - 1) * hi_l)
            e_hi = min(hi_l, Lmax - tot - (k - 1) * lo_l)
            if e_hi < e_lo:
                continue
            for _ in range(expand):
                ell = rng.uniform(e_lo, e_hi)
                p = pts[-1] - ell * np.array([math.cos(h), math.sin(h)])
                if r.path_clear(np.array([p, pts[-1]])) < need:
                    continue
                ang = math.atan2(p[1] - team.target[1], p[0] - team.target[0])
                sweep = abs((ang - th + math.pi) % (2 * math.pi) - math.pi)
                chord = float(r.clear_at(r.line(p, team.target, spacing=r.f * 2)).min())
                h2 = h - math.radians(rng.uniform(lo_a, hi_a) * 0.95)
                score = (3.0 if chord <= 0 else -chord / (need + team.gate_r)) + 0.3 * sweep + 0.3 * rng.random()
                nxt.append((pts + [p], h2, tot + ell, score))
        if not nxt:
            return None
        nxt.sort(key=lambda x: -x[3])
        states = [x[:3] for x in nxt[:beam]]
    for pts, h, tot in states:
        full = np.vstack([np.array(pts[::-1]), team.target])
        if not r.crosses(full[0], team.target) or not first_heading_ok(full, team.target):
            continue
        if r.path_clear(full) < need:
            continue
        sp = solve_speeds(rng, full, team.v0[j], team.vf[j], c[0], c[1], team.T, team.wind)
        if sp is not None:
            return full, sp
    return None


def _team_scenario(team: Team, name: str, desc: str, geo: bool):
    world = team.world
    tpt, tgt = point(world, team.target, geo)
    if np.hypot(*(tgt - team.target)) > 0.01:
        raise Redraw("target rounding")
    uavs, cert_uavs = [], []
    for j in range(team.N):
        p = team.paths[j]
        spt, st = point(world, p[0], geo)
        pts = p.copy()
        pts[0] = st
        pts[-1] = tgt
        uavs.append({"name": f"uav{j + 1}", "sysid": j + 1, "start": spt, "speed_initial_m_s": float(team.v0[j]),
                     "speed_final_m_s": float(team.vf[j]), "speed_min_m_s": team.classes[j][0],
                     "speed_max_m_s": team.classes[j][1]})
        team.paths[j] = pts
    for j in range(team.N):  # re-solve the timing on the written points (sub-mm rounding)
        c = team.classes[j]
        t = arrival(team.paths[j], team.speeds[j], team.wind)
        if abs(t - team.T) > 1e-3:
            rng = np.random.default_rng(j)
            sp = solve_speeds(rng, team.paths[j], team.v0[j], team.vf[j], c[0], c[1], team.T, team.wind)
            if sp is None:
                raise Redraw("timing after rounding")
            team.speeds[j] = sp
    for j in range(team.N):
        pts = team.paths[j]
        times = ic.model_times(ic.Flight("", pts, team.speeds[j], np.zeros(len(pts))), team.wind)[0]
        cert_uavs.append({"name": f"uav{j + 1}", "start": pts[0].tolist(), "waypoints": pts[1:-1].tolist(),
                          "target": pts[-1].tolist(), "speeds_m_s": team.speeds[j].tolist(), "times_s": times.tolist(),
                          "arrival_s": float(times[-1]), "straight_line_crosses_land": bool(team.crossing[j])})
    path_tbl = {"free_waypoints": team.K, "seg_length_m": [team.seg_len[0], team.seg_len[1]],
                "seg_angle_deg": [team.seg_ang[0], team.seg_ang[1]]}
    coord = {"d_safe_m": team.d_safe, "dt_s": 1.0, "time_on_target": True}
    text = scenario_text(name, desc, world, tpt, path_tbl, coord, uavs, team.wind_tbl,
                         _mission_tbl([c[0] for c in team.classes], [c[1] for c in team.classes]))
    cert = {"name": name, "solvable": True, "kind": None, "n_uav": team.N, "free_waypoints": team.K,
            "terrain": world.source, "d_safe_m": team.d_safe, "terminal_radius_m": team.r_term,
            "gate_radius_m": team.gate_r, "arrival_s": team.T, "crosses_land": bool(any(team.crossing)),
            "wind": team.wind_tbl, "uavs": cert_uavs}
    return text, cert


def _verify_and_repair(rng, team: Team, text: str, path: Path, cert: dict, name: str, desc: str, geo: bool):
    """Write, check; on separation conflicts redraw UAVs of the pairs; returns the final (text, cert, result)."""
    need = team.world.margin + planner_slack(team.raster)
    amp = min(1.0, 8.0 / team.N)
    for rnd in range(12):
        path.write_text(text, encoding="utf-8")
        res = ic.check_certificate(path, cert)
        if res.ok:
            return text, cert, res
        other = [v for v in res.violations if v.kind != "separation"]
        if other:
            raise Redraw("certificate: " + "; ".join(str(v) for v in other[:3]))
        redo = set()
        for v in res.violations:
            a, b = int(v.uav[3:]) - 1, int(v.other[3:]) - 1
            if team.crossing[a] != team.crossing[b]:
                redo.add(b if team.crossing[a] else a)  # keep the path around land
            else:
                redo.add(a if rng.random() < 0.5 else b)
        amp *= 0.8
        for j in sorted(redo):
            _plant(rng, team, j, amp, False, need)
        text, cert = _team_scenario(team, name, desc, geo)
    raise Redraw("separation not repaired")


def make_world(rng, source: str, scn_dir: Path, **kw) -> tuple[World, Raster]:
    world = _syn_world(rng, scn_dir=scn_dir, **kw) if source == "syn" else _dem_world(rng, source, scn_dir, **kw)
    return world, Raster(world)


def gen_solvable(rng, kind: str, name: str, out: Path, small: bool = False):
    t0 = time.time()
    cross_flag = bool(rng.random() < (0.75 if kind not in ("team24x8", "team64x6") else 0.4))
    for attempt in range(60):
        try:
            if kind == "team8x5":
                N, K, src = 8, 5, "syn"
            elif kind == "team24x8":
                N, K, src = 24, 8, "syn"
            elif kind == "team64x6":
                N, K, src = 64, 6, "syn"
            else:
                src = kind
                N = int(rng.choice([2, 3, 3, 4, 4, 5, 5, 6, 8, 10, 12, 16, 24] if src != "ok24" else [2, 3, 4, 5, 6, 8, 12]))
                K = int(rng.integers(3, 9))
                if small:
                    N, K = int(rng.integers(2, 6)), int(rng.integers(3, 7))
            kw = {}
            if src == "syn" and N >= 16:
                kw = {"side": 40000.0 if N < 64 else 60000.0, "land": rng.uniform(0.06, 0.15)}
            world, raster = make_world(rng, src, out, **kw)
            want_cross = cross_flag
            coastal = rng.random() < 0.5
            team = _draw_team(rng, world, raster, N, K, want_cross, coastal)
            if want_cross and attempt < 6 and not any(team.crossing):
                continue
            geo = bool(rng.random() < 0.4)
            desc = (f"{kind}: {N} UAVs x {K} free waypoints on {'eq. (20)' if src == 'syn' else DEMS[src]}"
                    f"{', mixed speed classes' if len(set(team.classes)) > 1 else ''}"
                    f"{', a straight line crosses land' if any(team.crossing) else ''}{', wind' if team.wind_tbl else ''}")
            text, cert = _team_scenario(team, name, desc, geo)
            path = out / f"{name}.toml"
            text, cert, res = _verify_and_repair(rng, team, text, path, cert, name, desc, geo)
            cert["kind"] = kind
            cert["min_separation_m"] = res.min_separation_m
            cert["generator_attempts"] = attempt + 1
            cert["generator_s"] = round(time.time() - t0, 2)
            (out / f"{name}.cert.json").write_text(json.dumps(cert, indent=1) + "\n", encoding="utf-8")
            return cert
        except Redraw:
            continue
    raise RuntimeError(f"{name}: no {kind} instance after 60 draws")


# --------------------------------------------------------------------------
# Planted-infeasible instances


def _max_packing_at_least(points: np.ndarray, dmin: float, k: int, budget: int = 20_000) -> bool | None:
    """Is there a subset of k points pairwise >= dmin apart?  Exact search (None: budget of
    search nodes exhausted, nothing proved)."""
    n = len(points)
    if k <= 1:
        return n >= k
    D = np.hypot(points[:, None, 0] - points[None, :, 0], points[:, None, 1] - points[None, :, 1])
    ok = D >= dmin
    order = np.argsort(points[:, 0] * 1e-3 + points[:, 1] * 1e-9)  # any fixed order
    ok = ok[np.ix_(order, order)]
    calls = [0]

    def cover_bound(cand: np.ndarray) -> int:
        # greedy clique cover of the conflict graph (pairs < dmin): each clique takes at most one point
        rem = list(cand)
        cnt = 0
        while rem:
            c = [rem[0]]
            rest = []
            for v in rem[1:]:
                if all(not ok[v, u] for u in c):
                    c.append(v)
                else:
                    rest.append(v)
            rem = rest
            cnt += 1
        return cnt

    def rec(cand: np.ndarray, need: int) -> bool | None:
        calls[0] += 1
        if calls[0] > budget:
            return None
        if need == 0:
            return True
        if len(cand) < need:
            return False
        if need >= 2 and len(cand) <= 400 and cover_bound(cand) < need:
            return False
        for idx in range(len(cand) - need + 1):
            v = cand[idx]
            nxt = cand[idx + 1:][ok[v, cand[idx + 1:]]]
            r = rec(nxt, need - 1)
            if r is None or r:
                return r
        return False

    return rec(np.arange(n), k)


def terminal_certificate(r: Raster, target, N, d_safe, r_term, vmin, vmax, tol_s, margin):
    """The packing proof that no plan can keep d_safe: returns dict (proved, rho_m, cells, ...).

    At the moment tau the first UAV becomes exempt (inside the terminal zone on its final leg) no
    UAV is exempt, so all N are pairwise >= d_safe apart; that UAV arrives by tau + R_t / v_min and
    every other one within tol_s of it, so each lies within geodesic rho = v_max (R_t / v_min + tol)
    of the target, in water it may fly (clearance > margin_m).  Where it may be is over-approximated
    on the fine raster (clearance > margin - 2 cells - a DEM pixel), restricted to the part connected
    to the target inside the disc of radius rho (a path that leaves the disc is longer than rho), and
    snapped to cells of d_safe / 24; an exact search then finds no N of those cells pairwise
    >= d_safe - one cell diagonal apart."""
    rho = vmax * (r_term / vmin + tol_s)
    tol = 2.0 * r.f + r.pixel
    i0, j0, _ = r.idx(np.asarray(target)[None])
    k = int(math.ceil((rho + r.f) / r.f)) + 1
    ia, ib = max(0, i0[0] - k), min(r.ny, i0[0] + k + 1)
    ja, jb = max(0, j0[0] - k), min(r.nx, j0[0] + k + 1)
    sub = r.clear[ia:ib, ja:jb]
    E = r.w + (np.arange(ja, jb) + 0.5) * r.f
    Nn = r.s + (np.arange(ia, ib) + 0.5) * r.f
    EE, NN = np.meshgrid(E, Nn)
    inside = np.hypot(EE - target[0], NN - target[1]) <= rho + r.f
    free = (sub > margin - tol) & inside
    lab, _ = ndimage.label(free, structure=np.ones((3, 3)))
    tl = lab[i0[0] - ia, j0[0] - ja]
    if tl == 0:
        return {"proved": False}
    sel = lab == tl
    c = d_safe / 24.0
    q = np.unique(np.column_stack([np.floor((EE[sel] - target[0]) / c), np.floor((NN[sel] - target[1]) / c)]), axis=0)
    region = target + (q + 0.5) * c
    if len(region) > 2500:
        return {"proved": False, "cells": int(len(region))}
    found = _max_packing_at_least(region, d_safe - c * math.sqrt(2), N)
    return {"proved": found is False, "rho_m": rho, "cell_m": c, "cells": int(len(region)),
            "packing_threshold_m": d_safe - c * math.sqrt(2), "speed_class": [vmin, vmax]}


def gen_inf_terminal(rng, name: str, out: Path):
    for attempt in range(300):
        try:
            src = ["syn", "vestfold", "lisbon", "syn", "vestfold"][attempt % 5]
            world, r = make_world(rng, src, out)
            need = world.margin + planner_slack(r)
            # narrow water (ridge cells of the clearance: a channel's centre line) or a coast
            ridge = r.clear >= ndimage.maximum_filter(r.clear, size=7) - 1e-9
            near = (r.clear >= need) & (r.clear <= need + max(3 * r.f, 0.8 * world.margin))
            cand = np.argwhere(near & ridge) if rng.random() < 0.5 else np.argwhere(near)
            if len(cand) == 0:
                continue
            cls = [(14.0, 16.0), (15.0, 17.0), (12.0, 14.0), (18.0, 21.0), (13.0, 15.0)][int(rng.integers(5))]
            for _ in range(40):
                i, j = cand[rng.integers(len(cand))]
                t = np.array([r.w + (j + 0.5) * r.f, r.s + (i + 0.5) * r.f])
                N = int(rng.choice([3, 4, 4, 5, 5, 6]))
                width = 2 * r.clear[i, j]
                d_safe = float(round(max(rng.uniform(0.04, 0.12) * world.scale, 3 * world.margin, 2 * width), -1))
                two_s = 2 * math.sin(math.pi / N)
                r_term = d_safe / two_s
                if r_term > 0.3 * world.scale:
                    continue
                proof = terminal_certificate(r, t, N, d_safe, r_term, cls[0], cls[1], 1.0, world.margin)
                if not proof.get("proved"):
                    continue
                # the rest is ordinary: starts in the water connected to the target, far out, windows overlap
                good = r.clear >= need
                lab, _ = ndimage.label(good, structure=np.ones((3, 3)))
                ti, tj, _ = r.idx(t[None])
                comp = lab == lab[ti[0], tj[0]]
                cells = np.argwhere(comp)
                pts = np.column_stack([r.w + (cells[:, 1] + 0.5) * r.f, r.s + (cells[:, 0] + 0.5) * r.f])
                dist = np.hypot(pts[:, 0] - t[0], pts[:, 1] - t[1])
                far = pts[(dist > proof["rho_m"] + 2 * d_safe) & (dist < 0.45 * world.scale)]
                if len(far) < N:
                    continue
                starts = []
                for _ in range(2000):
                    p = far[rng.integers(len(far))]
                    if all(np.hypot(*(p - q)) >= 1.3 * d_safe for q in starts):
                        starts.append(p)
                    if len(starts) == N:
                        break
                if len(starts) < N:
                    continue
                D = np.array([np.hypot(*(p - t)) for p in starts])
                K = int(rng.integers(3, 7))
                seg_hi = float(round(max(D) / K * rng.uniform(1.0, 1.6), -1))
                seg_lo = float(round(min(seg_hi * 0.1, 0.01 * world.scale), -1)) or 10.0
                lo_w = D / cls[1]
                hi_w = (D + 2 * K * seg_hi) / cls[0]
                if lo_w.max() > hi_w.min():
                    continue
                return _write_infeasible(rng, world, name, out, "terminal", t, starts, [cls] * N, K, (seg_lo, seg_hi),
                                         d_safe, {**proof, "n_uav": N, "d_safe_m": d_safe, "terminal_radius_m": r_term,
                                                  "speed_class": cls, "free_width_m": float(width),
                                                  "why": (f"target in water about {width:.0f} m wide: within {proof['rho_m']:.0f} m of "
                                                          f"it (how far a UAV can be when the first one starts its final approach "
                                                          f"and still arrive within the tolerance) the water holds fewer than {N} "
                                                          f"points {d_safe:g} m apart, so {N} approaches 2pi/{N} apart do not fit")})
        except Redraw:
            continue
    raise RuntimeError(f"{name}: no terminal-infeasible instance")


def _write_infeasible(rng, world, name, out, cause, target, starts, classes, K, seg_len, d_safe, detail):
    geo = bool(rng.random() < 0.4)
    tpt, _ = point(world, target, geo)
    uavs = []
    for j, (p, c) in enumerate(zip(starts, classes)):
        spt, _ = point(world, p, geo)
        v0 = round(float(rng.uniform(c[0], c[1])), 2)
        vf = round(float(rng.uniform(c[0], c[1])), 2)
        uavs.append({"name": f"uav{j + 1}", "sysid": j + 1, "start": spt, "speed_initial_m_s": v0, "speed_final_m_s": vf,
                     "speed_min_m_s": float(c[0]), "speed_max_m_s": float(c[1])})
    a = float(rng.choice([30.0, 35.0, 45.0]))
    path_tbl = {"free_waypoints": K, "seg_length_m": [float(seg_len[0]), float(seg_len[1])], "seg_angle_deg": [-a, a]}
    coord = {"d_safe_m": float(d_safe), "dt_s": 1.0, "time_on_target": True}
    desc = f"planted infeasible ({cause}) on {'eq. (20)' if world.source == 'syn' else DEMS[world.source]}: {detail.get('why', '')}"
    text = scenario_text(name, desc, world, tpt, path_tbl, coord, uavs, None,
                         _mission_tbl([c[0] for c in classes], [c[1] for c in classes]))
    (out / f"{name}.toml").write_text(text, encoding="utf-8")
    cert = {"name": name, "solvable": False, "kind": f"inf-{cause.replace('_window', '-window').split('_')[0]}",
            "cause": cause, "cause_words": list(CAUSE_WORDS[cause]), "terrain": world.source, "n_uav": len(starts),
            "free_waypoints": K, "detail": detail}
    cert["kind"] = {"terminal": "inf-terminal", "arrival_window": "inf-window", "enclosed": "inf-enclosed"}[cause]
    (out / f"{name}.cert.json").write_text(json.dumps(cert, indent=1, default=float) + "\n", encoding="utf-8")
    return cert


def gen_inf_window(rng, name: str, out: Path):
    """A solvable team whose one UAV gets a speed class too slow for any common arrival."""
    for attempt in range(60):
        try:
            src = ["syn", "lisbon", "ok03", "vestfold", "syn", "ok24"][attempt % 6]
            world, r = make_world(rng, src, out)
            N = int(rng.choice([2, 3, 4, 5, 6, 8]))
            K = int(rng.integers(3, 7))
            team = _draw_team(rng, world, r, N, K, rng.random() < 0.4, rng.random() < 0.4, wind_ok=False)
            starts = [p[0] for p in team.paths]
            D = np.array([np.hypot(*(s - team.target)) for s in starts])
            w, s, e, n = world.extent
            corners = np.array([[w, s], [w, n], [e, s], [e, n]])
            far_corner = np.hypot(*(corners - team.target).T).max()
            seg_hi = team.seg_len[1]
            Lmax = np.minimum(D + 2 * K * seg_hi, K * seg_hi + far_corner)
            classes = list(team.classes)
            j = int(np.argmax(D))
            hi_w = Lmax / np.array([c[0] for c in classes])
            others = min(hi_w[k] for k in range(N) if k != j)
            vmax_j = D[j] / ((others + 1.0) * rng.uniform(1.15, 1.5))
            vmax_j = float(math.floor(vmax_j * 10) / 10)
            if vmax_j < 0.5:
                continue
            vmin_j = float(max(0.1, round(vmax_j * rng.uniform(0.5, 0.8), 1)))
            classes[j] = (vmin_j, vmax_j)
            lo_j = D[j] / vmax_j
            detail = {"uav": f"uav{j + 1}", "windows_s": {f"uav{k + 1}": [float(D[k] / classes[k][1]), float(Lmax[k] / classes[k][0])]
                                                        for k in range(N)},
                      "why": (f"uav{j + 1} needs at least {lo_j:.0f} s ({D[j]:.0f} m at most {vmax_j:g} m/s) while another "
                              f"UAV arrives by {others:.0f} s at the latest")}
            return _write_infeasible(rng, world, name, out, "arrival_window", team.target, starts, classes, K,
                                     team.seg_len, team.d_safe, detail)
        except Redraw:
            continue
    raise RuntimeError(f"{name}: no window-infeasible instance")


def gen_inf_enclosed(rng, name: str, out: Path):
    """A solvable team whose one UAV starts in water enclosed by land."""
    for attempt in range(200):
        try:
            src = ["syn", "vestfold", "syn", "lisbon", "ok03", "syn"][attempt % 6]
            world, r = make_world(rng, src, out)
            need = world.margin + planner_slack(r)
            tol = r.f * 1.5 + r.pixel
            possible = r.clear > world.margin - tol
            lab, nl = ndimage.label(possible, structure=np.ones((3, 3)))
            if nl < 2:
                continue
            N = int(rng.choice([2, 3, 4, 5, 6]))
            K = int(rng.integers(3, 7))
            team = _draw_team(rng, world, r, N, K, False, rng.random() < 0.4, wind_ok=False)
            ti, tj, _ = r.idx(team.target[None])
            tl = lab[ti[0], tj[0]]
            # candidate starts: certainly valid points in another component; lakes (not on the map edge) first
            border = set(np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])).tolist())
            good = (r.clear >= need) & (lab != tl) & (lab > 0)
            cells = np.argwhere(good)
            if len(cells) == 0:
                continue
            inner = np.array([lab[i, j] not in border for i, j in cells])
            pick = cells[inner] if inner.any() and rng.random() < 0.85 else cells
            starts = [p[0] for p in team.paths]
            j = int(rng.integers(N))
            for _ in range(200):
                i2, j2 = pick[rng.integers(len(pick))]
                p = np.array([r.w + (j2 + 0.5) * r.f, r.s + (i2 + 0.5) * r.f])
                if all(np.hypot(*(p - q)) >= 1.2 * team.d_safe for k, q in enumerate(starts) if k != j) and \
                        np.hypot(*(p - team.target)) > team.r_term * 1.5:
                    break
            else:
                continue
            starts[j] = p
            comp = lab[i2, j2]
            detail = {"uav": f"uav{j + 1}", "lake_cells": int((lab == comp).sum()), "lake_on_map_edge": bool(comp in border),
                      "why": (f"uav{j + 1} starts in water enclosed by land (a {(lab == comp).sum() * r.f ** 2 / 1e6:.2f} km2 "
                              f"basin{' bounded by the map edge' if comp in border else ''}); no route reaches the target")}
            return _write_infeasible(rng, world, name, out, "enclosed", team.target, starts, team.classes, K, team.seg_len,
                                     team.d_safe, detail)
        except Redraw:
            continue
    raise RuntimeError(f"{name}: no enclosed-start instance")


# --------------------------------------------------------------------------
# Driver


def plan_kinds(count: int, kinds: list[str] | None) -> list[str]:
    """The kinds of instances 0..count-1 (deterministic)."""
    if kinds:
        return [kinds[i % len(kinds)] for i in range(count)]
    mix = DEFAULT_MIX
    tot = sum(mix.values())
    n = {k: int(math.floor(count * v / tot)) for k, v in mix.items()}
    keys = list(mix)
    i = 0
    while sum(n.values()) < count:
        n[keys[i % len(keys)]] += 1
        i += 1
    seq = []
    for k in keys:
        seq += [k] * n[k]
    return seq


def generate_one(args) -> dict:
    out, seed, index, kind, small = args
    out = Path(out)
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    name = f"g{seed}-{index:03d}-{kind}"
    if os.environ.get("GEN_RESUME") and (out / f"{name}.toml").is_file() and (out / f"{name}.cert.json").is_file():
        cert = json.loads((out / f"{name}.cert.json").read_text())
        return _index_row(out, name, kind, cert)
    if kind in SOLVABLE:
        cert = gen_solvable(rng, kind, name, out, small)
    elif kind == "inf-terminal":
        cert = gen_inf_terminal(rng, name, out)
    elif kind == "inf-window":
        cert = gen_inf_window(rng, name, out)
    elif kind == "inf-enclosed":
        cert = gen_inf_enclosed(rng, name, out)
    else:
        raise ValueError(kind)
    return _index_row(out, name, kind, cert)


def _index_row(out: Path, name: str, kind: str, cert: dict) -> dict:
    return {"name": name, "kind": kind, "scenario": str(out / f"{name}.toml"), "cert": str(out / f"{name}.cert.json"),
            "solvable": cert["solvable"], "n_uav": cert["n_uav"], "free_waypoints": cert["free_waypoints"],
            "crosses_land": cert.get("crosses_land", False), "cause": cert.get("cause")}


def generate(out: str | Path, count: int, seed: int = 0, kinds: list[str] | None = None, jobs: int = 1,
             start: int = 0, log=None, small: bool = False) -> list[dict]:
    """Instances ``start .. start + count - 1`` of ``seed`` into ``out`` (small: N 2..5, K 3..6)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seq = plan_kinds(count, kinds)
    tasks = [(str(out), seed, start + i, k, small) for i, k in enumerate(seq)]
    res = []
    if jobs <= 1:
        for t in tasks:
            res.append(generate_one(t))
            if log:
                log(res[-1])
    else:
        with ProcessPoolExecutor(jobs) as ex:
            for r in ex.map(generate_one, tasks):
                res.append(r)
                if log:
                    log(r)
    (out / "index.json").write_text(json.dumps(res, indent=1) + "\n", encoding="utf-8")
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--kinds", default="", help=f"comma-separated, cycled (default: a fixed mix); of {', '.join(ALL_KINDS)}")
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args(argv)
    kinds = [k for k in a.kinds.split(",") if k] or None
    for k in kinds or []:
        if k not in ALL_KINDS:
            ap.error(f"unknown kind {k!r}")
    t0 = time.time()
    res = generate(a.out, a.count, a.seed, kinds, a.jobs,
                   log=lambda r: print(f"{r['name']}: N={r['n_uav']} K={r['free_waypoints']} "
                                       f"{'solvable' if r['solvable'] else 'infeasible: ' + r['cause']}"
                                       f"{' crosses land' if r['crosses_land'] else ''}", flush=True))
    sol = [r for r in res if r["solvable"]]
    print(f"{len(res)} instances ({len(sol)} certified solvable, {sum(r['crosses_land'] for r in sol)} of them with a "
          f"straight line across land) in {time.time() - t0:.0f} s -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
