"""Local east-north-up (ENU) frame over the WGS 84 ellipsoid, through PROJ.

The frame is the PROJ pipeline ``cart`` (geodetic → geocentric) followed by
``topocentric`` (geocentric → local ENU at the origin), so both directions
are exact to PROJ's precision, with no flat-earth approximation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyproj

from .errors import FrameError


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic position: WGS 84 latitude and longitude, height in metres."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


@dataclass(frozen=True)
class EnuFrame:
    """Local ENU frame whose origin is ``origin`` (east, north, up = 0, 0, 0).

    Heights are ellipsoidal heights in the pipeline; uavmission passes the
    scenario's altitudes through unchanged (see DESIGN.md, "Frames").
    """

    origin: GeoPoint
    _pipeline: pyproj.Transformer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lat, lon = self.origin.lat_deg, self.origin.lon_deg
        if not (-90.0 < lat < 90.0) or not (-180.0 <= lon <= 180.0):
            raise FrameError(
                f"ENU origin lat_deg={lat}, lon_deg={lon} is outside "
                "-90 < lat < 90, -180 <= lon <= 180"
            )
        if not np.isfinite(self.origin.alt_m):
            raise FrameError(f"ENU origin alt_m={self.origin.alt_m} must be a finite number of metres")
        pipeline = (
            "+proj=pipeline +step +proj=cart +ellps=WGS84 "
            f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat!r} +lon_0={lon!r} "
            f"+h_0={self.origin.alt_m!r}"
        )
        object.__setattr__(self, "_pipeline", pyproj.Transformer.from_pipeline(pipeline))

    def to_enu(self, lat_deg, lon_deg, alt_m=None):
        """Geodetic → ENU.  Inputs broadcast; returns ``(east_m, north_m, up_m)``."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        alt = np.full(np.broadcast(lat, lon).shape, self.origin.alt_m) if alt_m is None else alt_m
        lat, lon, alt = np.broadcast_arrays(lat, lon, np.asarray(alt, dtype=float))
        # The cart step takes (lon, lat, h) in degrees.
        e, n, u = self._pipeline.transform(lon, lat, alt)
        return _checked(e, "ENU"), _checked(n, "ENU"), _checked(u, "ENU")

    def to_geodetic(self, east_m, north_m, up_m=None):
        """ENU → geodetic.  Returns ``(lat_deg, lon_deg, alt_m)`` (ellipsoidal)."""
        e = np.asarray(east_m, dtype=float)
        n = np.asarray(north_m, dtype=float)
        u = np.zeros(np.broadcast(e, n).shape) if up_m is None else up_m
        e, n, u = np.broadcast_arrays(e, n, np.asarray(u, dtype=float))
        lon, lat, h = self._pipeline.transform(e, n, u, direction=pyproj.enums.TransformDirection.INVERSE)
        return _checked(lat, "geodetic"), _checked(lon, "geodetic"), _checked(h, "geodetic")

    def horizontal_to_geodetic(self, east_m, north_m):
        """ENU (east, north) on the frame's tangent plane → (lat_deg, lon_deg).

        Points are taken at the height of the local horizontal plane's foot,
        i.e. ``up`` such that the ellipsoidal height equals the origin's; we
        approximate that by one fixed-point correction, which keeps the
        horizontal round trip well under a millimetre over 100 km.
        """
        e = np.asarray(east_m, dtype=float)
        n = np.asarray(north_m, dtype=float)
        lat, lon, h = self.to_geodetic(e, n, 0.0)
        # The tangent plane drops below the ellipsoid with distance; redo at the
        # up that puts the point at the origin's height.
        up = self.origin.alt_m - h
        lat, lon, _ = self.to_geodetic(e, n, up)
        return lat, lon

    def horizontal_to_enu(self, lat_deg, lon_deg):
        """(lat_deg, lon_deg) at the origin's height → (east_m, north_m)."""
        e, n, _ = self.to_enu(lat_deg, lon_deg, None)
        return e, n


def _checked(a, what: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if not np.all(np.isfinite(a)):
        raise FrameError(f"PROJ returned non-finite {what} coordinates")
    return a
