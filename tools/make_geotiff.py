#!/usr/bin/env python3
"""Generate the project's sample GeoTIFF DEM, ``geo/islands-utm35n.tif``.

The DEM is the paper's synthetic island height-field, eq. (20) (the same
constants as ``paper-case1``), rendered in a *projected* CRS, UTM zone 35N
(EPSG:32635), over a 10 km x 10 km UTM square centred on lat 37.20,
lon 25.60, at 50 m pixels.  Each pixel centre is taken from UTM to WGS 84
lat/lon and then to the ENU frame at that same centre, where eq. (20) is
evaluated over the ENU square ``[-5000, 5000]²``.  So the file shows the same
islands as the synthetic terrain, in another CRS: the UTM grid is rotated by
the meridian convergence (about -0.85 degrees here) and scaled by the UTM
scale factor with respect to ENU.

Sea (elevation 0 in the synthetic terrain) is written as nodata (-9999).  The
output is float32, deflate-compressed, tiled, without timestamps, so running
the script twice gives the same bytes.  It is written atomically.

Usage::

    PYTHONPATH=. python3 tools/make_geotiff.py [-o geo/islands-utm35n.tif]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavmission.frame import EnuFrame, GeoPoint  # noqa: E402
from uavmission.terrain import SyntheticConstants, synthetic_elevation_m  # noqa: E402

CENTRE_LAT_DEG = 37.20
CENTRE_LON_DEG = 25.60
CRS = "EPSG:32635"  # WGS 84 / UTM zone 35N
SIDE_M = 10_000.0  # UTM square side
PIXEL_M = 50.0
NODATA = -9999.0
CONSTANTS = SyntheticConstants(a=1.9, b=0.7, c=1.3, d=2.4, e=0.7, f=0.4, g=-0.8)
DOMAIN = (-6.0, 6.0)
SEA_LEVEL = 1.5
HEIGHT_SCALE_M = 100.0
ENU_SIDE_M = 10_000.0
ENU_WEST_M = ENU_SOUTH_M = -ENU_SIDE_M / 2.0
DEFAULT_OUTPUT = ROOT / "geo" / "islands-utm35n.tif"


def render() -> tuple[np.ndarray, "object"]:
    """The DEM array (float32, shape (ny, nx), row 0 north) and its affine transform."""
    from pyproj import Transformer
    from rasterio.transform import from_origin

    to_utm = Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    to_geo = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    cx, cy = to_utm.transform(CENTRE_LON_DEG, CENTRE_LAT_DEG)
    n = int(round(SIDE_M / PIXEL_M))
    west, north = cx - SIDE_M / 2.0, cy + SIDE_M / 2.0
    transform = from_origin(west, north, PIXEL_M, PIXEL_M)

    # Pixel centres in UTM (row 0 is the northern edge, as in any GeoTIFF).
    xs = west + (np.arange(n) + 0.5) * PIXEL_M
    ys = north - (np.arange(n) + 0.5) * PIXEL_M
    X, Y = np.meshgrid(xs, ys)
    lon, lat = to_geo.transform(X.ravel(), Y.ravel())
    frame = EnuFrame(GeoPoint(CENTRE_LAT_DEG, CENTRE_LON_DEG, 0.0))
    e, nn = frame.horizontal_to_enu(np.asarray(lat), np.asarray(lon))
    elev = synthetic_elevation_m(
        e, nn, constants=CONSTANTS, side_m=ENU_SIDE_M, domain=DOMAIN, sea_level=SEA_LEVEL,
        height_scale_m=HEIGHT_SCALE_M, east0_m=ENU_WEST_M, north0_m=ENU_SOUTH_M,
    ).reshape(n, n)
    out = np.where(elev > 0.0, elev, NODATA).astype(np.float32)
    return out, transform


def write(path: Path, data: np.ndarray, transform) -> None:
    """Write the DEM atomically: a temporary file beside ``path``, then os.replace."""
    import rasterio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        profile = dict(
            driver="GTiff", width=data.shape[1], height=data.shape[0], count=1,
            dtype="float32", crs=CRS, transform=transform, nodata=NODATA,
            compress="deflate", predictor=3, tiled=True, blockxsize=256, blockysize=256,
        )
        with rasterio.open(tmp, "w", **profile) as ds:
            ds.write(data, 1)
            ds.update_tags(
                SOURCE="uavmission tools/make_geotiff.py: paper eq. (20), constants of paper-case1",
                ENU_ORIGIN=f"lat_deg={CENTRE_LAT_DEG} lon_deg={CENTRE_LON_DEG}",
                UNITS="metres above sea level; sea is nodata",
            )
            ds.set_band_description(1, "elevation_m")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT,
                    help=f"output GeoTIFF (default: {DEFAULT_OUTPUT.relative_to(ROOT)})")
    args = ap.parse_args(argv)
    data, transform = render()
    write(args.output, data, transform)
    land = data != NODATA
    print(f"{args.output}: {data.shape[1]}x{data.shape[0]} px of {PIXEL_M:g} m, {CRS}, "
          f"land {100.0 * land.mean():.1f}%, max {data[land].max():.1f} m, "
          f"{args.output.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
