"""Terrain on the ENU grid: synthetic eq. (20), obstacles, GeoTIFF DEMs (uavmission.terrain)."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import rasterio
from pyproj import Transformer
from rasterio.transform import from_origin
from scipy import ndimage

from uavmission.errors import TerrainError, TerrainWarning
from uavmission.frame import EnuFrame, GeoPoint
from uavmission.terrain import (SyntheticConstants, Terrain, eq20, geotiff_terrain,
                                synthetic_elevation_m, synthetic_terrain)

ROOT = Path(__file__).resolve().parents[1]
PROJECT_TIF = ROOT / "geo" / "islands-utm35n.tif"
MISSION = ROOT / "missions" / "islands-geotiff.toml"

# paper-case1's island terrain
K = SyntheticConstants(a=1.9, b=0.7, c=1.3, d=2.4, e=0.7, f=0.4, g=-0.8)
PAPER = dict(constants=K, side_m=10_000.0, domain=(-6.0, 6.0), sea_level=1.5, height_scale_m=100.0)
ORIGIN = GeoPoint(37.20, 25.60, 0.0)


def paper_elevation(east_m, north_m):
    return synthetic_elevation_m(east_m, north_m, east0_m=-5000.0, north0_m=-5000.0, **PAPER)


# --------------------------------------------------------------------------
# Synthetic terrain


def test_synthetic_shape_extent_and_cell_centres():
    t = synthetic_terrain(cells=100, **PAPER)
    assert t.shape == (100, 100)
    assert t.elevation_m.dtype == np.float64
    assert t.cell_m == 100.0
    assert t.extent_m == (-5000.0, -5000.0, 5000.0, 5000.0)
    east, north = t.cell_centres()
    assert east.shape == north.shape == (100, 100)
    # Row i / column j is the cell centred at (east0 + (j + .5) cell, north0 + (i + .5) cell);
    # row 0 is the southern edge.
    assert (east[0, 0], north[0, 0]) == (-4950.0, -4950.0)
    assert (east[0, -1], north[0, -1]) == (4950.0, -4950.0)
    assert (east[-1, 0], north[-1, 0]) == (-4950.0, 4950.0)
    assert east[7, 3] == -5000.0 + 3.5 * 100.0 and north[7, 3] == -5000.0 + 7.5 * 100.0
    row, col = t.cell_index(east, north)
    np.testing.assert_array_equal(row, np.arange(100)[:, None].repeat(100, 1))
    np.testing.assert_array_equal(col, np.arange(100)[None, :].repeat(100, 0))


def test_synthetic_values_follow_eq20_with_north_up():
    t = synthetic_terrain(cells=60, **PAPER)
    east, north = t.cell_centres()
    # Function coordinates: x from east, y from north, both over [-6, 6].
    x = -6.0 + (east + 5000.0) * 12.0 / 10_000.0
    y = -6.0 + (north + 5000.0) * 12.0 / 10_000.0
    expected = np.maximum(100.0 * (eq20(x, y, K) - 1.5), 0.0)
    np.testing.assert_allclose(t.elevation_m, expected, rtol=0, atol=1e-9)
    # eq. (20) is not symmetric in x and y, so this also pins rows = north.
    assert not np.allclose(t.elevation_m, t.elevation_m.T)


def test_synthetic_islands_sea_is_zero_and_paper_points_are_at_sea():
    t = synthetic_terrain(cells=100, **PAPER)
    z = t.elevation_m
    assert z.min() == 0.0
    assert 150.0 < z.max() < 180.0
    assert 0.10 < (z > 0).mean() < 0.30  # islands in a sea
    # paper-case1's target and starts are in open water.
    from uavmission.scenario import load_scenario, resolve

    sc = resolve(load_scenario(None))
    assert sc.name == "paper-case1"
    for e, n in [sc.target_m, *sc.starts_m]:
        r, c = t.cell_index(e, n)
        assert z[r, c] == 0.0


def test_synthetic_sea_level_and_height_scale():
    low = synthetic_terrain(cells=50, **{**PAPER, "sea_level": 1.0})
    high = synthetic_terrain(cells=50, **{**PAPER, "sea_level": 2.0})
    assert (low.elevation_m > 0).sum() > (high.elevation_m > 0).sum()
    double = synthetic_terrain(cells=50, **{**PAPER, "height_scale_m": 200.0})
    base = synthetic_terrain(cells=50, **PAPER)
    np.testing.assert_allclose(double.elevation_m, 2.0 * base.elevation_m)


def test_contains_is_half_open():
    t = synthetic_terrain(cells=10, **PAPER)
    assert t.contains(-5000.0, -5000.0)
    assert t.contains(4999.999, 4999.999)
    assert not t.contains(5000.0, 0.0)
    assert not t.contains(0.0, 5000.0)
    assert not t.contains(-5000.001, 0.0)


# --------------------------------------------------------------------------
# Obstacles


def _flat(ny=41, nx=41, cell=10.0, east0=-205.0, north0=-205.0):
    return np.zeros((ny, nx)), dict(east0_m=east0, north0_m=north0, cell_m=cell, source="test")


def test_obstacle_threshold_is_alt_minus_clearance_inclusive():
    z = np.array([[0.0, 9.99, 10.0, 10.01, 500.0]])
    t = Terrain(0.0, 0.0, 100.0, z, "test")
    mask = t.obstacles(alt_m=60.0, clearance_m=50.0, margin_m=0.0)
    assert mask.dtype == bool and mask.shape == z.shape
    np.testing.assert_array_equal(mask, [[False, False, True, True, True]])
    # No clearance: only terrain reaching the flight altitude.
    np.testing.assert_array_equal(t.obstacles(60.0, 0.0, 0.0), [[False, False, False, False, True]])
    # Flying higher clears more.
    np.testing.assert_array_equal(t.obstacles(600.0, 50.0, 0.0), [[False] * 5])


def test_no_obstacles_stays_empty_with_margin():
    z, kw = _flat()
    t = Terrain(elevation_m=z, **kw)
    assert not t.obstacles(60.0, 50.0, 1000.0).any()


@pytest.mark.parametrize("margin_m", [5.0, 10.0, 14.2, 25.0, 50.0, 55.0, 99.0, 140.0])
def test_single_raised_cell_grows_into_a_disc(margin_m):
    z, kw = _flat()
    z[20, 20] = 100.0
    t = Terrain(elevation_m=z, **kw)
    mask = t.obstacles(alt_m=60.0, clearance_m=50.0, margin_m=margin_m)
    east, north = t.cell_centres()
    ce, cn = east[20, 20], north[20, 20]
    assert (ce, cn) == (0.0, 0.0)
    dist = np.hypot(east - ce, north - cn)
    # Exactly the cells whose centre is within margin_m (inclusive) of the raised cell's.
    np.testing.assert_array_equal(mask, dist <= margin_m + 1e-9)
    assert mask[20, 20]
    # The disc's radius in cells along each axis.
    k = int(np.floor(margin_m / 10.0 + 1e-9))
    assert mask[20, 20 + k] and mask[20 - k, 20] and not mask[20, 20 + k + 1]


def test_disc_radius_matches_distances_exactly_on_the_circle():
    # 50 m = 5 cells along the axes and the (3, 4) cells on the diagonal: both included.
    z, kw = _flat()
    z[20, 20] = 100.0
    t = Terrain(elevation_m=z, **kw)
    mask = t.obstacles(60.0, 50.0, 50.0)
    assert mask[20, 25] and mask[25, 20] and mask[23, 24] and mask[24, 23]
    assert not mask[20, 26] and not mask[24, 24]  # sqrt(32) * 10 > 50
    # Number of lattice points with i^2 + j^2 <= 25.
    assert mask.sum() == 81


def test_growth_is_a_union_of_discs_and_clipped_at_the_edge():
    z, kw = _flat(ny=30, nx=50, cell=20.0, east0=1000.0, north0=-300.0)
    z[0, 0] = 80.0  # corner
    z[15, 30] = 10.0
    z[16, 31] = 10.0
    t = Terrain(elevation_m=z, **kw)
    mask = t.obstacles(alt_m=30.0, clearance_m=20.0, margin_m=70.0)
    east, north = t.cell_centres()
    d = np.full(z.shape, np.inf)
    for r, c in [(0, 0), (15, 30), (16, 31)]:
        d = np.minimum(d, np.hypot(east - east[r, c], north - north[r, c]))
    np.testing.assert_array_equal(mask, d <= 70.0 + 1e-9)
    # The corner cell grows into a quarter disc only (no wrap-around).
    assert not mask[-1, -1] and not mask[0, -1] and not mask[-1, 0]


def test_paper_obstacles_cover_the_islands():
    t = synthetic_terrain(cells=100, **PAPER)
    solid = t.obstacles(60.0, 50.0, 0.0)
    grown = t.obstacles(60.0, 50.0, 150.0)
    assert solid.any() and (grown & ~solid).any()
    assert not (solid & ~grown).any()
    # Grown cells are within 150 m of a solid cell; free cells are farther.
    dist = ndimage.distance_transform_edt(~solid, sampling=100.0)
    assert (dist[grown] <= 150.0).all() and (dist[~grown] > 150.0).all()


# --------------------------------------------------------------------------
# The project's GeoTIFF (geo/islands-utm35n.tif, made by tools/make_geotiff.py)


def test_project_geotiff_is_a_small_utm_dem():
    assert PROJECT_TIF.is_file(), "run: python3 tools/make_geotiff.py"
    assert PROJECT_TIF.stat().st_size < 1_000_000
    with rasterio.open(PROJECT_TIF) as ds:
        assert ds.crs.to_epsg() == 32635
        assert ds.res == (50.0, 50.0)
        assert (ds.width, ds.height) == (200, 200)
        assert ds.dtypes[0] == "float32"
        assert ds.nodata == -9999.0
        band = ds.read(1, masked=True)
        centre = Transformer.from_crs(ds.crs, "EPSG:4326", always_xy=True).transform(
            (ds.bounds.left + ds.bounds.right) / 2, (ds.bounds.bottom + ds.bounds.top) / 2)
    assert centre[0] == pytest.approx(25.60, abs=1e-7) and centre[1] == pytest.approx(37.20, abs=1e-7)
    assert 0.10 < (~band.mask).mean() < 0.30
    assert band.min() > 0.0  # sea is nodata, not 0


def test_make_geotiff_is_deterministic_and_matches_the_shipped_file(tmp_path):
    outs = []
    for name in ("a.tif", "b.tif"):
        out = tmp_path / name
        subprocess.run([sys.executable, str(ROOT / "tools" / "make_geotiff.py"), "-o", str(out)],
                       check=True, capture_output=True, cwd=tmp_path)
        outs.append(out)
    assert outs[0].read_bytes() == outs[1].read_bytes()
    assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
    with rasterio.open(outs[0]) as new, rasterio.open(PROJECT_TIF) as shipped:
        assert new.crs == shipped.crs and new.transform.almost_equals(shipped.transform)
        np.testing.assert_allclose(new.read(1), shipped.read(1), atol=1e-3)


def _project_terrain(cell_m=100.0, extent_m=(-4900.0, -4900.0, 4900.0, 4900.0)):
    return geotiff_terrain(PROJECT_TIF, EnuFrame(ORIGIN), cell_m=cell_m, extent_m=extent_m)


@pytest.mark.parametrize("cell_m", [100.0, 50.0])
def test_project_geotiff_shows_the_synthetic_islands(cell_m):
    t = _project_terrain(cell_m)
    n = int(9800 // cell_m)
    assert t.shape == (n, n)
    assert t.extent_m == pytest.approx((-4900.0, -4900.0, -4900.0 + n * cell_m, -4900.0 + n * cell_m))
    east, north = t.cell_centres()
    ref = paper_elevation(east, north)
    land, ref_land = t.elevation_m > 0, ref > 0
    assert t.elevation_m.min() == 0.0
    assert (land == ref_land).mean() >= 0.97
    # Disagreements are only on coasts (cells next to the other kind).
    ring = np.ones((3, 3), bool)
    coast = ndimage.binary_dilation(ref_land, ring) & ~ndimage.binary_erosion(ref_land, ring)
    assert not ((land != ref_land) & ~coast).any()
    # Away from coasts, elevations agree to bilinear-interpolation accuracy.
    inland = ndimage.binary_erosion(land & ref_land, ring, border_value=0)
    assert inland.sum() > 500
    np.testing.assert_allclose(t.elevation_m[inland], ref[inland], atol=1.5)
    assert t.elevation_m.max() == pytest.approx(ref.max(), abs=3.0)


def test_project_geotiff_default_grid_covers_its_footprint():
    t = geotiff_terrain(PROJECT_TIF, EnuFrame(ORIGIN))
    # Native resolution (~50 m) and a footprint slightly larger than 10 km
    # (the UTM square is rotated by the meridian convergence).
    assert t.cell_m == pytest.approx(50.0, abs=0.1)
    w, s, e, n = t.extent_m
    assert -5100.0 < w < -5000.0 and -5100.0 < s < -5000.0
    assert 4950.0 < e < 5100.0 and 4950.0 < n < 5100.0
    east, north = t.cell_centres()
    ref = paper_elevation(east, north)
    assert ((t.elevation_m > 0) == (ref > 0)).mean() >= 0.97


def test_mission_islands_geotiff_builds_the_same_terrain():
    from uavmission.terrain import build_terrain
    from uavmission.scenario import load_scenario, resolve

    sc = resolve(load_scenario(MISSION))
    assert sc.geotiff_path().resolve() == PROJECT_TIF.resolve()
    # Same frame, target and UAVs as paper-case1.
    ref = resolve(load_scenario(None))
    assert sc.doc.frame == ref.doc.frame and sc.doc.target == ref.doc.target
    assert sc.doc.uav == ref.doc.uav and sc.doc.flight == ref.doc.flight
    t = build_terrain(sc)
    np.testing.assert_array_equal(t.elevation_m, _project_terrain().elevation_m)
    assert not t.blocked.any()  # its extent lies inside the DEM
    # Its target and starts are in open water, off the grown obstacles.
    f = sc.doc.flight
    mask = t.obstacles(f.alt_m, f.vertical_clearance_m, f.margin_m)
    for p in [sc.target_m, *sc.starts_m]:
        r, c = t.cell_index(p[0], p[1])
        assert t.contains(p[0], p[1]) and not mask[r, c]


def test_extent_without_land_warns():
    with pytest.warns(TerrainWarning, match="no land"):
        _project_terrain(extent_m=(20_000.0, 20_000.0, 25_000.0, 25_000.0))


# --------------------------------------------------------------------------
# Edge of a DEM


@pytest.fixture
def flat_utm_dem(tmp_path):
    """A 20 x 20 px, 100 m, all-land (50 m) DEM in UTM 35N centred on an ENU origin."""
    cx, cy = Transformer.from_crs("EPSG:4326", "EPSG:32635", always_xy=True).transform(25.6, 37.2)
    cx, cy = round(cx), round(cy)
    path = tmp_path / "flat.tif"
    with rasterio.open(path, "w", driver="GTiff", width=20, height=20, count=1, dtype="float32",
                       crs="EPSG:32635", transform=from_origin(cx - 1000, cy + 1000, 100, 100)) as ds:
        ds.write(np.full((20, 20), 50.0, np.float32), 1)
    lon, lat = Transformer.from_crs("EPSG:32635", "EPSG:4326", always_xy=True).transform(cx, cy)
    return path, EnuFrame(GeoPoint(lat, lon))


def _write_utm_dem(path, values, nodata=None):
    """``values`` (rows, cols; row 0 north) as a 100 m UTM 35N DEM centred on
    the point the fixtures use; returns the ENU frame at its centre."""
    cx, cy = Transformer.from_crs("EPSG:4326", "EPSG:32635", always_xy=True).transform(25.6, 37.2)
    cx, cy = round(cx), round(cy)
    rows, cols = values.shape
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
                       crs="EPSG:32635", nodata=nodata,
                       transform=from_origin(cx - 50 * cols, cy + 50 * rows, 100, 100)) as ds:
        ds.write(values.astype(np.float32), 1)
    lon, lat = Transformer.from_crs("EPSG:32635", "EPSG:4326", always_xy=True).transform(cx, cy)
    return EnuFrame(GeoPoint(lat, lon))


def test_outside_the_dem_is_an_obstacle_by_default(flat_utm_dem):
    path, frame = flat_utm_dem
    t = geotiff_terrain(path, frame, cell_m=100.0, extent_m=(-1500.0, -1500.0, 1500.0, 1500.0))
    east, north = t.cell_centres()
    far = (np.abs(east) > 1100.0) | (np.abs(north) > 1100.0)
    inner = (np.abs(east) < 900.0) & (np.abs(north) < 900.0)
    assert t.blocked.shape == t.shape and t.blocked.dtype == bool
    assert t.blocked[far].all() and not t.blocked[inner].any()
    # Elevation 0 there (for the plots); solid at any altitude, whatever the clearance.
    assert (t.elevation_m[far] == 0.0).all()
    np.testing.assert_allclose(t.elevation_m[inner], 50.0, atol=1e-3)
    for alt in (60.0, 5000.0):
        solid = t.solid(alt, 0.0)
        assert solid[far].all() and solid[inner].sum() == (alt <= 50.0) * inner.sum()
        np.testing.assert_array_equal(t.obstacles(alt, 0.0, 0.0), solid)
        assert (t.clear_distance_m(alt, 0.0)[far] == 0.0).all()
    # Grown obstacles reach into the DEM from its edge.
    grown = t.obstacles(5000.0, 0.0, 250.0)
    assert grown[far].all() and grown[~t.blocked].any() and not grown[inner & (np.hypot(east, north) < 500)].any()


def test_outside_the_dem_is_sea_when_the_scenario_says_so(flat_utm_dem):
    path, frame = flat_utm_dem
    t = geotiff_terrain(path, frame, cell_m=100.0, extent_m=(-1500.0, -1500.0, 1500.0, 1500.0),
                        outside="sea")
    east, north = t.cell_centres()
    far = (np.abs(east) > 1100.0) | (np.abs(north) > 1100.0)
    assert not t.blocked.any()
    assert (t.elevation_m[far] == 0.0).all()
    assert not t.obstacles(5000.0, 0.0, 250.0).any()
    with pytest.raises(ValueError, match="'obstacle' or 'sea'"):
        geotiff_terrain(path, frame, cell_m=100.0, outside="land")


@pytest.mark.parametrize("nodata_value", [-9999.0, None])  # a nodata value, or bare NaN pixels
def test_nodata_pixels_follow_the_nodata_setting(tmp_path, nodata_value):
    values = np.full((20, 20), 50.0)
    values[0:6, 14:20] = np.nan if nodata_value is None else nodata_value  # north-east corner
    frame = _write_utm_dem(tmp_path / "hole.tif", values, nodata=nodata_value)
    kw = dict(cell_m=100.0, extent_m=(-1000.0, -1000.0, 1000.0, 1000.0))
    sea = geotiff_terrain(tmp_path / "hole.tif", frame, **kw)  # default: nodata is sea
    obst = geotiff_terrain(tmp_path / "hole.tif", frame, nodata="obstacle", **kw)
    east, north = sea.cell_centres()
    in_hole = (east > 450.0) & (north > 450.0)
    clear = (east < 300.0) | (north < 300.0)
    for t in (sea, obst):
        assert (t.elevation_m[in_hole] == 0.0).all()
        np.testing.assert_allclose(t.elevation_m[clear & (np.abs(east) < 900) & (np.abs(north) < 900)],
                                   50.0, atol=1e-3)
    assert not sea.blocked.any()
    assert obst.blocked[in_hole].all() and not obst.blocked[clear].any()
    assert obst.solid(5000.0, 0.0)[in_hole].all()


def test_terrain_blocked_defaults_to_nothing_and_is_checked():
    z = np.zeros((3, 4))
    t = Terrain(0.0, 0.0, 10.0, z, "test")
    assert t.blocked.shape == (3, 4) and t.blocked.dtype == bool and not t.blocked.any()
    b = np.zeros((3, 4), bool)
    b[1, 2] = True
    t = Terrain(0.0, 0.0, 10.0, z, "test", b)
    np.testing.assert_array_equal(t.solid(1e6, 0.0), b)
    d = t.clear_distance_m(1e6, 0.0)
    assert d[1, 2] == 0.0 and d[1, 3] == 10.0 and d[0, 0] == pytest.approx(np.hypot(20.0, 10.0))
    with pytest.raises(ValueError, match="shape"):
        Terrain(0.0, 0.0, 10.0, z, "test", np.zeros((4, 3), bool))


def test_rotated_footprint_corners_are_obstacles():
    # The UTM square is rotated ~0.85 deg in ENU: its bounding box has slivers
    # off the DEM along every edge.
    t = geotiff_terrain(PROJECT_TIF, EnuFrame(ORIGIN))
    assert 0.0 < t.blocked.mean() < 0.05
    ny, nx = t.shape
    assert t.blocked[0, 0] and t.blocked[0, -1] and t.blocked[-1, 0] and t.blocked[-1, -1]
    assert not t.blocked[ny // 4: 3 * ny // 4, nx // 4: 3 * nx // 4].any()
    assert not geotiff_terrain(PROJECT_TIF, EnuFrame(ORIGIN), outside="sea").blocked.any()


_SCENARIO = """
[frame]
origin = {{ lat_deg = {lat!r}, lon_deg = {lon!r} }}
[terrain]
source = "geotiff"
path = "{path}"
cell_m = 100.0
extent_m = [-3000.0, -3000.0, 3000.0, 3000.0]
{extra}
[flight]
alt_m = 200.0
vertical_clearance_m = 50.0
margin_m = 100.0
[target]
east_m = 500.0
north_m = 0.0
[path]
free_waypoints = 1
seg_length_m = [100.0, 3000.0]
[coordination]
d_safe_m = 100.0
[[uav]]
name = "u1"
sysid = 1
start = {{ east_m = -500.0, north_m = 0.0 }}
speed_initial_m_s = 15.0
speed_final_m_s = 15.0
speed_min_m_s = 12.0
speed_max_m_s = 20.0
"""


def _dem_scenario(tmp_path, frame, dem, extra=""):
    from uavmission.scenario import load_scenario, resolve

    o = frame.origin
    path = tmp_path / "s.toml"
    path.write_text(_SCENARIO.format(lat=float(o.lat_deg), lon=float(o.lon_deg), path=dem.name, extra=extra))
    return resolve(load_scenario(path))


def test_scenario_outside_and_nodata_settings(tmp_path, flat_utm_dem):
    from uavmission.errors import ScenarioError
    from uavmission.scenario import load_scenario

    dem, frame = flat_utm_dem
    spec = _dem_scenario(tmp_path, frame, dem).doc.terrain
    assert (spec.outside, spec.nodata) == ("obstacle", "sea")
    spec = _dem_scenario(tmp_path, frame, dem, 'outside = "sea"\nnodata = "obstacle"').doc.terrain
    assert (spec.outside, spec.nodata) == ("sea", "obstacle")
    for line, key in (('outside = "land"', "outside"), ('nodata = "zero"', "nodata")):
        with pytest.raises(ScenarioError) as info:
            _dem_scenario(tmp_path, frame, dem, line)
        msg = str(info.value)
        assert "s.toml" in msg and f"terrain.{key}" in msg and "'obstacle' or 'sea'" in msg
    # The synthetic terrain has no outside: the key is unknown there.
    text = (Path(__file__).parents[1] / "uavmission" / "scenarios" / "paper-case1.toml").read_text()
    bad = tmp_path / "syn.toml"
    bad.write_text(text.replace('source = "synthetic"', 'source = "synthetic"\noutside = "sea"', 1))
    with pytest.raises(ScenarioError, match="unknown key 'terrain.outside'"):
        load_scenario(bad)


@pytest.mark.parametrize("outside", ["obstacle", "sea"])
def test_a_path_leaving_the_dem_is_infeasible_unless_outside_is_sea(tmp_path, flat_utm_dem, outside):
    from uavmission.planner.cost import CoordinationProblem
    from uavmission.terrain import build_terrain

    dem, frame = flat_utm_dem  # all land at 50 m, ENU about [-1000, 1000]^2, under a 6 km grid
    extra = "" if outside == "obstacle" else 'outside = "sea"'
    sc = _dem_scenario(tmp_path, frame, dem, extra)
    t = build_terrain(sc)
    assert t.extent_m == pytest.approx((-3000.0, -3000.0, 3000.0, 3000.0))
    assert t.blocked.any() == (outside == "obstacle")
    problem = CoordinationProblem(sc, t)
    # One free waypoint: (length, absolute angle from east, speed).  North to
    # (-500, 2000) is off the DEM but on the grid; east to (0, 0) stays on it.
    X = np.array([[2000.0, 90.0, 15.0], [500.0, 0.0, 15.0]])
    wp = problem.decode(X[0]).waypoints_m[0]
    assert t.contains(*wp[1]) and wp[1] == pytest.approx([-500.0, 2000.0])
    terms = problem.terms(X)
    if outside == "obstacle":
        assert terms[0, 1] > 0.0 and not problem.feasible(terms)[0]
    else:
        assert terms[0, 1] == 0.0
    assert terms[1, 1] == 0.0 and problem.feasible(terms)[1]


def test_cells_inside_the_dem_edge_pixels_keep_their_elevation(flat_utm_dem):
    path, frame = flat_utm_dem
    # Every cell centre is at least ~35 m inside the DEM footprint (rotation < 1 deg).
    t = geotiff_terrain(path, frame, cell_m=100.0, extent_m=(-1000.0, -1000.0, 1000.0, 1000.0))
    assert t.shape == (20, 20)
    np.testing.assert_allclose(t.elevation_m, 50.0, atol=1e-3)


# --------------------------------------------------------------------------
# Errors


def test_geotiff_without_crs_raises_terrain_error(tmp_path):
    path = tmp_path / "no-crs.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(path, "w", driver="GTiff", width=8, height=8, count=1, dtype="float32",
                           transform=from_origin(0.0, 800.0, 100.0, 100.0)) as ds:
            ds.write(np.full((8, 8), 20.0, np.float32), 1)
    with rasterio.open(path) as ds:
        assert ds.crs is None
    with pytest.raises(TerrainError) as info:
        geotiff_terrain(path, EnuFrame(ORIGIN), cell_m=100.0, extent_m=(-400.0, -400.0, 400.0, 400.0))
    msg = str(info.value)
    assert str(path) in msg
    assert "no CRS" in msg
    assert isinstance(info.value, ValueError)


def test_unreadable_geotiff_raises_terrain_error(tmp_path):
    path = tmp_path / "not-a-dem.tif"
    path.write_text("this is not a GeoTIFF\n")
    with pytest.raises(TerrainError, match="not-a-dem.tif"):
        geotiff_terrain(path, EnuFrame(ORIGIN))


# --------------------------------------------------------------------------
# Real DEMs (../shared/data/dem)

REAL = {
    # file: (ENU origin, land point, sea point), points (lat, lon)
    "LisbonElevation.tif": ((38.74, -9.16), (38.7336, -9.1894), (38.69, -9.10)),  # Monsanto; the Tagus
    "OK03.tif": ((42.13, 139.52), (42.15, 139.47), (42.05, 139.62)),  # Okushiri; Sea of Japan
    "vestfold.tif": ((-68.47, 78.26), (-68.59, 78.46), (-68.35, 78.06)),  # Vestfold Hills; Prydz Bay
}


@pytest.fixture(scope="module")
def real_terrains(shared_data):
    dem = shared_data("dem")
    out = {}
    for name, (origin, _, _) in REAL.items():
        path = dem / name
        if not path.is_file():
            continue  # _real() skips (or fails under CI) the tests of this one
        frame = EnuFrame(GeoPoint(*origin))
        with rasterio.open(path) as ds:
            band = ds.read(1, masked=True)
            info = dict(crs=ds.crs.to_epsg(), nodata=ds.nodata, max=float(band.max()),
                        min=float(band.min()), masked=int(np.ma.getmaskarray(band).sum()),
                        masked_fraction=float(np.ma.getmaskarray(band).mean()))
        with warnings.catch_warnings():
            warnings.simplefilter("error", TerrainWarning)
            out[name] = (geotiff_terrain(path, frame), frame, info)
    return out


def _real(real_terrains, shared_data, name):
    shared_data("dem", name)  # skips, or fails under CI=true, if it is missing
    return real_terrains[name]


def test_real_dem_sources_are_what_the_tests_assume(real_terrains):
    crs = {"LisbonElevation.tif": 4326, "OK03.tif": 4326, "vestfold.tif": 3031}
    for name, (_, _, info) in real_terrains.items():
        assert info["crs"] == crs[name]
    if "LisbonElevation.tif" in real_terrains:
        assert real_terrains["LisbonElevation.tif"][2]["nodata"] is None  # water is 0, not nodata
    if "OK03.tif" in real_terrains:
        info = real_terrains["OK03.tif"][2]
        assert info["nodata"] is not None and info["min"] < -1000.0  # sea is negative
    if "vestfold.tif" in real_terrains:
        info = real_terrains["vestfold.tif"][2]
        assert info["masked"] > 100_000 and info["min"] > 0.0  # sea is nodata
        # More than half of it: why `nodata` defaults to "sea" (the README's [terrain] row).
        assert 0.5 < info["masked_fraction"] < 0.6
    for name in ("LisbonElevation.tif", "OK03.tif"):
        if name in real_terrains:
            assert real_terrains[name][2]["masked_fraction"] == 0.0


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_dem_loads_with_sea_as_zero(real_terrains, shared_data, name):
    t, frame, info = _real(real_terrains, shared_data, name)
    z = t.elevation_m
    assert z.ndim == 2 and min(z.shape) > 100
    assert np.isfinite(z).all()
    assert z.min() == 0.0  # nodata, negative sea and water are all 0
    assert 0.05 < (z > 0).mean() < 0.95
    assert 20.0 < t.cell_m < 100.0  # the DEM's own resolution, in metres
    assert t.contains(0.0, 0.0)  # the origin is inside
    r0, c0 = t.cell_index(0.0, 0.0)
    assert not t.blocked[r0, c0]
    # Bilinear resampling cannot exceed the DEM's maximum, and keeps the peak.
    assert z.max() <= info["max"] + 1e-6
    assert z.max() == pytest.approx(info["max"], rel=0.02)


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_dem_known_land_and_sea_points(real_terrains, shared_data, name):
    t, frame, _ = _real(real_terrains, shared_data, name)
    _, land, sea = REAL[name]
    with rasterio.open(shared_data("dem", name)) as ds:
        to_dem = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True)
        band = ds.read(1, masked=True)
        values = []
        for lat, lon in (land, sea):
            r, c = ds.index(*to_dem.transform(lon, lat))
            values.append(band[r, c])
    dem_land, dem_sea = values
    assert dem_land is not np.ma.masked and dem_land > 20.0
    assert dem_sea is np.ma.masked or dem_sea <= 0.0
    for (lat, lon), is_land in ((land, True), (sea, False)):
        e, n = frame.horizontal_to_enu(lat, lon)
        assert t.contains(e, n)
        r, c = t.cell_index(e, n)
        assert not t.blocked[r, c]  # the default nodata = "sea" keeps vestfold's sea open
        if is_land:
            assert t.elevation_m[r, c] > 20.0
            assert t.elevation_m[r, c] == pytest.approx(float(dem_land), rel=0.25)
        else:
            assert t.elevation_m[r, c] == 0.0


def test_vestfold_rotated_footprint_and_nodata_sea(real_terrains, shared_data):
    # EPSG:3031 at 78 deg E: the DEM is rotated ~78 deg in ENU, so much of its
    # ENU bounding box is off the DEM (obstacle); its sea is nodata.
    t, frame, _ = _real(real_terrains, shared_data, "vestfold.tif")
    assert 0.2 < t.blocked.mean() < 0.4
    assert t.blocked[0, 0] or t.blocked[0, -1] or t.blocked[-1, 0] or t.blocked[-1, -1]
    path = shared_data("dem", "vestfold.tif")
    closed = geotiff_terrain(path, frame, nodata="obstacle")
    _, _, (lat, lon) = REAL["vestfold.tif"]
    r, c = closed.cell_index(*frame.horizontal_to_enu(lat, lon))
    assert closed.blocked[r, c]  # the sea point, now an obstacle
    assert closed.blocked.mean() > t.blocked.mean() + 0.3


def test_a_dem_finer_than_the_grid_limit_is_read_on_coarser_cells(tmp_path):
    # 2100 x 2100 pixels of 5 m (like an SRTM tile at its own resolution, too many cells
    # for the grid): without a cell_m the grid coarsens to fit, and says so.
    from uavmission.terrain import MAX_GRID_CELLS

    to_utm = Transformer.from_crs("EPSG:4326", "EPSG:32635", always_xy=True)
    x0, y0 = to_utm.transform(ORIGIN.lon_deg, ORIGIN.lat_deg)
    path = tmp_path / "fine.tif"
    n = 2100
    with rasterio.open(path, "w", driver="GTiff", width=n, height=n, count=1, dtype="float32", crs="EPSG:32635",
                       transform=from_origin(x0 - n * 2.5, y0 + n * 2.5, 5.0, 5.0)) as ds:
        ds.write(np.full((1, n, n), 3.0, dtype=np.float32))
    with pytest.warns(TerrainWarning, match="above the limit"):
        t = geotiff_terrain(path, EnuFrame(ORIGIN))
    assert t.shape[0] * t.shape[1] <= MAX_GRID_CELLS
    assert 5.0 < t.cell_m <= 6.0
    # Asked for explicitly, the fine grid is refused before it is allocated.
    with pytest.raises(TerrainError, match="grid cells; the limit"):
        geotiff_terrain(path, EnuFrame(ORIGIN), cell_m=5.0)


def test_an_extent_that_is_not_whole_cells_is_trimmed_with_a_warning():
    with pytest.warns(TerrainWarning, match=r"not a whole number of 100 m cells.*50 m less to the east"):
        t = geotiff_terrain(PROJECT_TIF, EnuFrame(ORIGIN), cell_m=100.0, extent_m=(-2000.0, -2000.0, 1950.0, 2000.0))
    assert t.extent_m == (-2000.0, -2000.0, 1900.0, 2000.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TerrainWarning)
        geotiff_terrain(PROJECT_TIF, EnuFrame(ORIGIN), cell_m=100.0, extent_m=(-2000.0, -2000.0, 2000.0, 2000.0))


def test_a_dem_without_a_single_valid_pixel_is_bad_input(tmp_path):
    path = tmp_path / "empty.tif"
    frame = _write_utm_dem(path, np.full((10, 10), -9999.0), nodata=-9999.0)
    with pytest.raises(TerrainError, match=r"empty\.tif: every pixel of band 1 is nodata"):
        geotiff_terrain(path, frame, cell_m=100.0)
