"""The unseen scenarios (missions/unseen-*.toml) and the independent terrain check
(tools/terrain_check.py).

Each scenario loads, its terrain builds and its starts and target are valid
(``check_points``); the planner settings are the paper's, not tuned per
scenario; the GeoTIFF ones keep their points well inside the raster.  The
terrain check is tested on hand-made plan directories: a straight path over
land is reported, one over sea is not, one off the DEM is reported.  Full
planning runs live in tools/bench_scale.py; the one here (``slow``) is short.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from affine import Affine

from uavmission.frame import EnuFrame, GeoPoint
from uavmission.plandir import (FrameRecord, Origin, PlanDocument, ScenarioRecord, Target, TerrainRecord,
                                UavRecord, Waypoint, save_plan_doc)
from uavmission.planner.cost import CoordinationProblem
from uavmission.planner.run import check_points
from uavmission.scenario import CostSpec, GeoTiffTerrainSpec, load_scenario, resolve
from uavmission.terrain import build_terrain

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "missions"


def _load_tool(name: str):
    path = ROOT / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_tools_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


terrain_check = _load_tool("terrain_check")

# file stem: (number of UAVs, free waypoints, DEM file or None)
SCENARIOS = {
    "unseen-5uav-islands": (5, 3, None),
    "unseen-8uav-5wp": (8, 5, None),
    "unseen-24uav-8wp": (24, 8, None),
    "unseen-strait": (2, 3, None),
    "unseen-okushiri": (4, 4, "OK03.tif"),
    "unseen-vestfold": (3, 4, "vestfold.tif"),
    "unseen-lisbon": (2, 3, "LisbonElevation.tif"),
}
# How far inside the raster the target and the starts are, at least (default 1.5 km).
INSIDE_M = {"unseen-lisbon": 800.0}


def test_every_unseen_scenario_file_is_listed():
    assert sorted(p.stem for p in MISSIONS.glob("unseen-*.toml")) == sorted(SCENARIOS)


def _resolved(stem: str, shared_data):
    dem = SCENARIOS[stem][2]
    if dem is not None:
        shared_data("dem", dem)  # skips, or fails under CI=true, when ../shared/data is missing
    return resolve(load_scenario(MISSIONS / f"{stem}.toml"))


@pytest.mark.parametrize("stem", sorted(SCENARIOS))
def test_unseen_scenario_loads_and_its_points_are_valid(stem, shared_data):
    sc = _resolved(stem, shared_data)
    n_uav, n_free, dem = SCENARIOS[stem]
    assert sc.name == stem
    assert sc.n_uav == n_uav and sc.doc.path.free_waypoints == n_free
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. TerrainWarning: no land in the extent
        terrain = build_terrain(sc)
    problem = CoordinationProblem(sc, terrain)
    check_points(sc, terrain, problem)  # raises ScenarioError if a point is off the map or in an obstacle
    assert problem.n_var == n_uav * n_free * 3
    # Everything is in open water with room: at least margin + 200 m from land (raw terrain grid).
    fl = sc.doc.flight
    clear = terrain.clear_distance_m(fl.alt_m, fl.vertical_clearance_m)
    pts = np.vstack([sc.target_m[None], sc.starts_m])
    r, c = terrain.cell_index(pts[:, 0], pts[:, 1])
    assert clear[r, c].min() >= fl.margin_m + 200.0
    # Starts are far enough apart for d_safe (f4 counts from t = 0).
    d = np.hypot(*(sc.starts_m[:, None] - sc.starts_m[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() > sc.doc.coordination.d_safe_m
    if dem is not None:
        assert Path(sc.geotiff_path()).resolve() == (ROOT.parent / "shared" / "data" / "dem" / dem).resolve()


@pytest.mark.parametrize("stem", sorted(SCENARIOS))
def test_unseen_scenarios_use_the_paper_planner_settings(stem):
    doc = load_scenario(MISSIONS / f"{stem}.toml").doc
    de = doc.de
    assert (de.population, de.F, de.Cr, de.generations) == (50, 1.05, 0.85, 200)
    defaults = CostSpec()
    for key in ("w1", "w2", "w3", "w4", "w5", "obstacle_sample_penalty", "obstacle_path_penalty"):
        assert getattr(doc.cost, key) == getattr(defaults, key), key
    for u in doc.uav:
        assert (u.speed_min_m_s, u.speed_max_m_s) == (12.0, 20.0)


@pytest.mark.parametrize("stem", [s for s, v in SCENARIOS.items() if v[2] is not None])
def test_geotiff_points_are_well_inside_the_raster(stem, shared_data):
    """Target and starts: a disc of 1.5 km around each (Lisbon: 0.8 km, the
    DEM's river is only 1.7 km wide off Belem) is on the DEM, read with
    rasterio: the terrain treats what is off it as an obstacle."""
    sc = _resolved(stem, shared_data)
    src = terrain_check.GeoTiffSource(sc.geotiff_path())
    inside_m = INSIDE_M.get(stem, 1500.0)
    disc = terrain_check.disc_offsets(inside_m, 50.0)
    for p in np.vstack([sc.target_m[None], sc.starts_m]):
        e, n = p[0] + disc[:, 0], p[1] + disc[:, 1]
        lat, lon = sc.frame.horizontal_to_geodetic(e, n)
        z, inside = src(e, n, lat, lon)
        assert inside.all(), f"{stem}: {p} is within {inside_m:g} m of the DEM's edge"
        assert z[0] < sc.doc.flight.alt_m - sc.doc.flight.vertical_clearance_m  # open water at the point


# --------------------------------------------------------------------------
# A feasible plan exists: built by hand, checked with the planner's cost and the raw terrain

# Where each UAV's last free waypoint goes: (radius from the target, per UAV an azimuth in degrees
# CCW from east, or its free waypoints given outright); the free waypoints before it are evenly
# spaced on the straight line from the start.  Not listed: straight in, the last free waypoint
# 250 m outside the terminal radius (or at an even share of the distance, whichever is farther).
HAND_SLOTS = {
    # Five slots 72 deg apart 1.5 km out; uav5 passes east of the islet through the channel.
    "unseen-5uav-islands": (1500.0, [180.0, 108.0, 36.0, 252.0, [(822.0, -311.0), (641.0, 365.0), (255.0, 825.0)]]),
    "unseen-okushiri": (2000.0, [135.0, 45.0, 315.0, 225.0]),  # uav1 comes down the coast to the NW slot
    "unseen-vestfold": (1500.0, [240.0, 120.0, 0.0]),  # two of the slots toward the coast
}


def hand_free_waypoints(sc, n_free: int) -> np.ndarray:
    """``(n_uav, n_free, 2)``: the free waypoints of the plan by hand."""
    spec = HAND_SLOTS.get(sc.name)
    t = sc.target_m
    out = []
    for j, s in enumerate(sc.starts_m):
        if spec is None:
            d = float(np.hypot(*(t - s)))
            slot = t + (s - t) * max(sc.terminal_radius_m + 250.0, d / (n_free + 1)) / d
        elif np.isscalar(spec[1][j]):
            a = math.radians(spec[1][j])
            slot = t + spec[0] * np.array([math.cos(a), math.sin(a)])
        else:
            out.append(np.array(spec[1][j], dtype=float))
            continue
        out.append(s + (slot - s) * (np.arange(1, n_free + 1)[:, None] / n_free))
    return np.array(out)


def design_vector(sc, problem, free_wp: np.ndarray) -> np.ndarray:
    """The design vector of given free waypoints, each UAV at one speed
    (its path length over a common flight time, within its limits)."""
    n_uav, n_free = free_wp.shape[:2]
    full = np.concatenate([sc.starts_m[:, None], free_wp, np.repeat(sc.target_m[None, None], n_uav, 0)], axis=1)
    length = np.hypot(*np.diff(full, axis=1).transpose(2, 0, 1)).sum(axis=1)
    t_common = float(np.median(length)) / 16.0
    x = np.empty((n_uav, n_free, 3))
    for j in range(n_uav):
        d = np.diff(full[j, :n_free + 1], axis=0)
        heading = np.degrees(np.arctan2(d[:, 1], d[:, 0]))
        x[j, :, 0] = np.hypot(d[:, 0], d[:, 1])
        x[j, :, 1] = np.concatenate([[heading[0]], (np.diff(heading) + 180.0) % 360.0 - 180.0])
        x[j, :, 2] = np.clip(length[j] / t_common, 12.0, 20.0)
    return x.ravel()


@pytest.mark.parametrize("stem", sorted(SCENARIOS))
def test_unseen_scenario_has_a_feasible_plan_by_hand(stem, shared_data, tmp_path):
    sc = _resolved(stem, shared_data)
    problem = CoordinationProblem(sc, build_terrain(sc))
    x = design_vector(sc, problem, hand_free_waypoints(sc, problem.n_free))
    assert np.all(x >= problem.lower - 1e-9) and np.all(x <= problem.upper + 1e-9)
    terms = problem.terms(x[None])[0]
    assert terms[1] == 0.0 and terms[3] == 0.0, f"f2 = {terms[1]}, f4 = {terms[3]}"
    # The independent check agrees: nowhere within the margin of raw terrain, nowhere off it.
    paths = problem.decode(x)
    d = _plan_dir(tmp_path, sc.doc, {u.name: paths.waypoints_m[j].tolist() for j, u in enumerate(sc.doc.uav)},
                  file=str(MISSIONS / f"{stem}.toml"))
    assert terrain_check.check_plan_dir(d, spacing_m=20.0, ring_step_m=20.0) == []


# --------------------------------------------------------------------------
# tools/terrain_check.py on hand-made plan directories


def _plan_dir(tmp_path: Path, scenario, paths_m: dict[str, list[tuple[float, float]]], *,
              file: str | None = None) -> Path:
    """A plan directory whose UAVs fly the given ENU polylines at the
    scenario's altitude and 15 m/s (times from the lengths)."""
    o = scenario.frame.origin
    frame = EnuFrame(GeoPoint(o.lat_deg, o.lon_deg, o.alt_m))
    uavs = []
    for j, (name, pts) in enumerate(paths_m.items()):
        pts = np.asarray(pts, dtype=float)
        lat, lon = frame.horizontal_to_geodetic(pts[:, 0], pts[:, 1])
        t = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T)) / 15.0])
        kinds = ["start"] + ["waypoint"] * (len(pts) - 2) + ["target"]
        wps = [Waypoint(seq=k, kind=kinds[k], east_m=float(pts[k, 0]), north_m=float(pts[k, 1]),
                        lat_deg=float(lat[k]), lon_deg=float(lon[k]), alt_m=float(scenario.flight.alt_m),
                        speed_m_s=15.0, t_s=float(t[k])) for k in range(len(pts))]
        uavs.append(UavRecord(name=name, sysid=j + 1, alt_m=float(scenario.flight.alt_m), speed_min_m_s=12.0,
                              speed_max_m_s=20.0, arrival_s=float(t[-1]), length_m=float(t[-1] * 15.0),
                              approach_deg=0.0, waypoints=wps))
    end = np.asarray(next(iter(paths_m.values()))[-1], dtype=float)
    tlat, tlon = frame.horizontal_to_geodetic(end[0], end[1])
    doc = PlanDocument(
        generator="tests/test_unseen_scenarios.py (by hand)",
        scenario=ScenarioRecord(name="hand-made", file=file, resolved=scenario),
        frame=FrameRecord(origin=Origin(lat_deg=o.lat_deg, lon_deg=o.lon_deg, alt_m=o.alt_m)),
        terrain=TerrainRecord(source="by hand", extent_m=(-5000.0, -5000.0, 5000.0, 5000.0), cell_m=100.0,
                              shape=(100, 100)),
        target=Target(east_m=float(end[0]), north_m=float(end[1]), lat_deg=float(tlat), lon_deg=float(tlon)),
        d_safe_m=scenario.coordination.d_safe_m, dt_s=scenario.coordination.dt_s, terminal_radius_m=0.0, design_vector=[], summary={}, uavs=uavs,
        convergence={"best": [], "worst": []},
    )
    d = tmp_path / "plan"
    save_plan_doc(d, doc)
    return d


def test_terrain_check_synthetic_land_path_reported_sea_path_not(tmp_path):
    case1 = load_scenario(None).doc  # the paper's islands: big western island at east -4500..-3600
    d = _plan_dir(tmp_path, case1, {
        "over_land": [(-4900.0, 0.0), (-4200.0, 100.0), (-3000.0, 0.0)],
        "over_sea": [(-1500.0, 2600.0), (-500.0, 2700.0), (500.0, 2600.0)],
    })
    found = terrain_check.check_plan_dir(d)
    assert {v.uav for v in found} == {"over_land"}
    land = [v for v in found if v.distance_m == 0.0]
    assert land and all(v.reason == "terrain" and v.terrain_m >= 10.0 for v in land)
    assert {v.leg for v in found} <= {0, 1}
    # Samples are at most 10 m apart: 700 m of leg 0 over the island and its margin gives > 70.
    assert sum(v.leg == 0 for v in found) > 70
    # The reported point is on the path, its lat/lon the plan frame's.
    frame = EnuFrame(GeoPoint(37.20, 25.60, 0.0))
    v = land[0]
    e, n = frame.horizontal_to_enu(v.lat_deg, v.lon_deg)
    assert (float(e), float(n)) == pytest.approx((v.east_m, v.north_m), abs=1e-3)
    # The margin counts: the sea path keeps 1.1 km from land; with a 1.3 km margin it is reported.
    wide = terrain_check.check_plan_dir(d, margin_m=1300.0, spacing_m=25.0, ring_step_m=25.0)
    assert {v.uav for v in wide} == {"over_land", "over_sea"}
    assert min(v.distance_m for v in wide if v.uav == "over_sea") > 1000.0
    # The CLI: exit 1 and one line per violation; 0 when clean.
    assert terrain_check.main([str(d)]) == 1


def test_terrain_check_cli_clean_plan_exits_0(tmp_path, capsys):
    case1 = load_scenario(None).doc
    d = _plan_dir(tmp_path, case1, {"over_sea": [(-1500.0, 2600.0), (500.0, 2600.0)]})
    assert terrain_check.main([str(d)]) == 0
    assert "no violations" in capsys.readouterr().out
    assert terrain_check.main([str(tmp_path / "missing")]) == 2


def test_terrain_check_geotiff_land_sea_and_off_the_dem(tmp_path):
    """A hand-made EPSG:4326 DEM: sea (-5 m) with a 100 m island block in the
    middle; a path across the block, one beside it, one leaving the DEM."""
    tif = tmp_path / "dem.tif"
    res = 0.0005  # about 44 m E-W x 56 m N-S at 37.2 N
    z = np.full((200, 200), -5.0, np.float32)
    z[90:110, 90:110] = 100.0  # about 0.9 km x 1.1 km, centred on the origin
    west, north = 25.60 - 100 * res, 37.20 + 100 * res
    with rasterio.open(tif, "w", driver="GTiff", width=200, height=200, count=1, dtype="float32",
                       crs="EPSG:4326", transform=Affine(res, 0.0, west, 0.0, -res, north)) as ds:
        ds.write(z, 1)
    case1 = load_scenario(None).doc
    sc = case1.model_copy(update={"terrain": GeoTiffTerrainSpec(source="geotiff", path=str(tif))})
    d = _plan_dir(tmp_path, sc, {
        "over_land": [(-2000.0, 0.0), (2000.0, 0.0)],
        "over_sea": [(-2000.0, 2000.0), (2000.0, 2000.0)],
        "off_dem": [(0.0, 3000.0), (0.0, 7000.0)],  # the DEM ends near north 5.6 km
    })
    found = terrain_check.check_plan_dir(d)
    by = {name: [v for v in found if v.uav == name] for name in ("over_land", "over_sea", "off_dem")}
    assert not by["over_sea"]
    land = [v for v in by["over_land"] if v.distance_m == 0.0]
    assert land and all(v.terrain_m == 100.0 and v.reason == "terrain" for v in land)
    # The block is about 0.9 km wide; with the 150 m margin on both sides the path is hit over about 1.2 km.
    xs = np.array([v.east_m for v in by["over_land"]])
    assert 1000.0 < xs.max() - xs.min() < 1400.0
    assert by["off_dem"] and all(v.reason == "outside" for v in by["off_dem"])
    assert min(v.north_m for v in by["off_dem"]) == pytest.approx(5560.0 - 150.0, abs=60.0)


def test_sample_legs_spacing_and_disc_cover():
    pts = np.array([[0.0, 0.0], [95.0, 0.0], [95.0, 33.0]])
    east, north, alt, leg = terrain_check.sample_legs(pts, np.array([60.0, 60.0, 80.0]), 10.0)
    for k in (0, 1):
        p = np.column_stack([east[leg == k], north[leg == k]])
        assert np.hypot(*np.diff(p, axis=0).T).max() <= 10.0 + 1e-9
        assert p[0] == pytest.approx(pts[k]) and p[-1] == pytest.approx(pts[k + 1])
    assert alt[leg == 1][-1] == 80.0
    disc = terrain_check.disc_offsets(150.0, 10.0)
    r = np.hypot(disc[:, 0], disc[:, 1])
    assert r[0] == 0.0 and r.max() == pytest.approx(150.0) and np.all(np.diff(r) >= -1e-9)
    # Every point of the disc is within about a ring step of an offset.
    rng = np.random.default_rng(0)
    q = rng.uniform(-150, 150, (2000, 2))
    q = q[np.hypot(q[:, 0], q[:, 1]) <= 150]
    nearest = np.sqrt(((q[:, None] - disc[None]) ** 2).sum(-1)).min(axis=1)
    assert nearest.max() <= 10.0 * math.sqrt(2) / 2 + 1.0


@pytest.mark.slow
@pytest.mark.parametrize("stem", ["unseen-strait", "unseen-5uav-islands"])
def test_unseen_plan_checked_against_the_raw_terrain(stem, tmp_path):
    """Plan a small unseen scenario (about a second), write it and check it:
    a feasible plan (f2 = 0) never flies over raw terrain at or above the
    clearance altitude (intrusions into the margin are the grid's)."""
    from uavmission.pipeline import write_plan_dir
    from uavmission.planner.run import plan

    sc = resolve(load_scenario(MISSIONS / f"{stem}.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = plan(sc)
        write_plan_dir(p, tmp_path / "plan", images=False, missions=False)
    found = terrain_check.check_plan_dir(tmp_path / "plan")
    if p.feasible:
        assert all(v.distance_m > 0.0 and v.reason == "terrain" for v in found), found[:3]
