"""EnuFrame: the local east-north-up frame over WGS 84 (uavmission.frame)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pyproj import Geod

from uavmission.errors import FrameError
from uavmission.frame import EnuFrame, GeoPoint

GEOD = Geod(ellps="WGS84")


@pytest.mark.parametrize("origin", [
    GeoPoint(37.20, 25.60, 0.0),
    GeoPoint(-68.47, 78.26, 120.0),
    GeoPoint(0.0, -179.9, -30.0),
    GeoPoint(79.5, 179.99, 2500.0),
])
def test_origin_maps_to_zero(origin):
    frame = EnuFrame(origin)
    e, n, u = frame.to_enu(origin.lat_deg, origin.lon_deg, origin.alt_m)
    assert abs(float(e)) < 1e-6 and abs(float(n)) < 1e-6 and abs(float(u)) < 1e-6
    # Without a height, points are taken at the origin's height.
    e, n, u = frame.to_enu(origin.lat_deg, origin.lon_deg)
    assert abs(float(e)) < 1e-6 and abs(float(n)) < 1e-6 and abs(float(u)) < 1e-6
    e, n = frame.horizontal_to_enu(origin.lat_deg, origin.lon_deg)
    assert abs(float(e)) < 1e-6 and abs(float(n)) < 1e-6
    lat, lon, alt = frame.to_geodetic(0.0, 0.0, 0.0)
    assert float(lat) == pytest.approx(origin.lat_deg, abs=1e-10)
    assert float(lon) == pytest.approx(origin.lon_deg, abs=1e-10)
    assert float(alt) == pytest.approx(origin.alt_m, abs=1e-6)
    lat, lon = frame.horizontal_to_geodetic(0.0, 0.0)
    assert float(lat) == pytest.approx(origin.lat_deg, abs=1e-10)
    assert float(lon) == pytest.approx(origin.lon_deg, abs=1e-10)


def test_arrays_keep_their_shape():
    frame = EnuFrame(GeoPoint(37.20, 25.60))
    east = np.linspace(-5000.0, 5000.0, 12).reshape(3, 4)
    north = np.full((3, 4), 250.0)
    lat, lon = frame.horizontal_to_geodetic(east, north)
    assert lat.shape == lon.shape == (3, 4)
    e, n = frame.horizontal_to_enu(lat, lon)
    assert e.shape == n.shape == (3, 4)
    np.testing.assert_allclose(e, east, atol=1e-3)
    np.testing.assert_allclose(n, north, atol=1e-3)


_origins = st.builds(
    GeoPoint,
    lat_deg=st.floats(-79.999, 79.999),
    lon_deg=st.floats(-180.0, 180.0),
    alt_m=st.floats(-400.0, 5000.0),
)
_offsets = st.floats(-20_000.0, 20_000.0)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(origin=_origins, east=_offsets, north=_offsets)
def test_horizontal_round_trip_within_1_cm(origin, east, north):
    """ENU -> lat/lon -> ENU returns to the same point (within 1 cm) anywhere
    within +-20 km of any origin with |lat| < 80."""
    frame = EnuFrame(origin)
    lat, lon = frame.horizontal_to_geodetic(east, north)
    assert -90.0 < float(lat) < 90.0
    e, n = frame.horizontal_to_enu(lat, lon)
    assert math.hypot(float(e) - east, float(n) - north) < 0.01


@settings(max_examples=60, deadline=None)
@given(origin=_origins, east=_offsets, north=_offsets)
def test_horizontal_points_are_at_the_origin_height(origin, east, north):
    """horizontal_to_geodetic puts the point on the origin's height surface,
    so its full ENU coordinates have the same (east, north)."""
    frame = EnuFrame(origin)
    lat, lon = frame.horizontal_to_geodetic(east, north)
    e, n, _ = frame.to_enu(lat, lon, origin.alt_m)
    assert math.hypot(float(e) - east, float(n) - north) < 0.01


@pytest.mark.parametrize("lat0, lon0", [(37.20, 25.60), (-68.47, 78.26), (0.0, 0.0), (60.0, -150.0)])
def test_one_km_north_and_east_match_geodesic_distance(lat0, lon0):
    frame = EnuFrame(GeoPoint(lat0, lon0, 0.0))

    lat, lon = frame.horizontal_to_geodetic(0.0, 1000.0)
    lat, lon = float(lat), float(lon)
    # About 0.009 degrees of latitude (1 km over ~111 km per degree), same meridian.
    assert lat - lat0 == pytest.approx(0.009, abs=0.0002)
    assert lon == pytest.approx(lon0, abs=1e-9)
    az, _, dist = GEOD.inv(lon0, lat0, lon, lat)
    assert dist == pytest.approx(1000.0, abs=1e-3)
    assert az == pytest.approx(0.0, abs=1e-6)

    lat, lon = frame.horizontal_to_geodetic(1000.0, 0.0)
    az, _, dist = GEOD.inv(lon0, lat0, float(lon), float(lat))
    assert dist == pytest.approx(1000.0, abs=1e-3)
    assert az == pytest.approx(90.0, abs=0.01)
    assert float(lon) > lon0


def test_geodesic_offset_lands_at_its_enu_position():
    """A point 3 km from the origin at azimuth 30 deg (clockwise from north)
    is at (3000 sin 30, 3000 cos 30) in ENU, up to the tangent-plane drop."""
    lat0, lon0 = 37.20, 25.60
    frame = EnuFrame(GeoPoint(lat0, lon0, 0.0))
    lon, lat, _ = GEOD.fwd(lon0, lat0, 30.0, 3000.0)
    e, n = frame.horizontal_to_enu(lat, lon)
    assert float(e) == pytest.approx(1500.0, abs=0.01)
    assert float(n) == pytest.approx(3000.0 * math.cos(math.radians(30.0)), abs=0.01)


@pytest.mark.parametrize("lat, lon", [
    (90.0, 0.0), (-90.0, 0.0), (91.0, 10.0), (-120.0, 10.0),
    (10.0, 180.5), (10.0, -181.0), (10.0, 360.0),
    (float("nan"), 0.0), (0.0, float("nan")), (float("inf"), 0.0),
])
def test_invalid_origin_raises_frame_error(lat, lon):
    with pytest.raises(FrameError, match="origin"):
        EnuFrame(GeoPoint(lat, lon, 0.0))


def test_frame_error_is_a_value_error():
    with pytest.raises(ValueError):
        EnuFrame(GeoPoint(95.0, 0.0))
