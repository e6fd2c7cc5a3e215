"""Terrain on the planner's ENU grid, and the obstacles derived from it.

A :class:`Terrain` is a regular grid of square cells in the local ENU frame:
``elevation_m`` has shape ``(ny, nx)``, row ``i`` / column ``j`` is the cell
whose centre is at ``east = east0_m + (j + 0.5) * cell_m`` and
``north = north0_m + (i + 0.5) * cell_m`` (row 0 is the southern edge).
Elevations are metres above sea level; sea is ``0``.  ``blocked`` marks the
cells where nothing is known and that count as obstacles at every altitude
(off a GeoTIFF's footprint, or its nodata, as the scenario says).

Two sources fill it: :func:`synthetic_terrain` (the paper's eq. (20)) and
:func:`geotiff_terrain` (any GeoTIFF DEM, resampled onto the ENU grid).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._rasterio import import_rasterio
from ._system import usable_cpus
from .dem_peaks import cell_peaks
from .errors import TerrainError, TerrainWarning
from .frame import EnuFrame
from .scenario import GeoTiffTerrainSpec, ResolvedScenario, SyntheticTerrainSpec


@dataclass(frozen=True, eq=False)
class Terrain:
    """Elevation on a square-cell ENU grid.

    Attributes
    ----------
    east0_m, north0_m : float
        ENU coordinates of the grid's south-west corner (cell edge).
    cell_m : float
        Side of one square cell in metres.
    elevation_m : ndarray, shape (ny, nx)
        Elevation above sea level of each cell centre; sea is 0, and so are
        blocked cells (what the plots draw there).
    source : str
        Human-readable origin ("synthetic eq. (20)" or the GeoTIFF path).
    blocked : ndarray, shape (ny, nx), bool
        True where the terrain is unknown and counts as an obstacle whatever
        the altitude: GeoTIFF cells off the DEM's footprint (``outside =
        "obstacle"``, the default) or on nodata (``nodata = "obstacle"``).
        :meth:`solid` ORs it in, so :meth:`obstacles`, :meth:`clear_distance_m`
        and everything built on them (the planner's masks, ``validate``'s
        clearance) treat it as solid.  Default (``None``): nothing blocked.
    """

    east0_m: float
    north0_m: float
    cell_m: float
    elevation_m: np.ndarray
    source: str
    blocked: np.ndarray | None = None
    #: ``(ny, nx)`` the highest terrain within each cell (a GeoTIFF's pixels between cell centres),
    #: what :meth:`solid` judges obstacles by; None: the cell-centre elevation.
    peak_m: np.ndarray | None = None
    #: ``(ny * fine_div, nx * fine_div)`` the highest terrain within each sub-cell of a finer
    #: grid (each cell cut ``fine_div`` times a side), what the planner's exact checks judge by;
    #: None: :attr:`peak_m` (or the elevation) cell by cell.
    fine_peak_m: np.ndarray | None = None
    fine_div: int = 1

    def fine_solid(self, alt_m: float, clearance_m: float) -> tuple[np.ndarray, float]:
        """``(solid, sub_cell_m)``: the sub-cells whose highest terrain reaches ``alt_m -
        clearance_m`` or that lie in a :attr:`blocked` cell, shape ``(ny * d, nx * d)`` bool
        (``d``: :attr:`fine_div`), and the sub-cell's side."""
        if self.fine_peak_m is None:
            return self.solid(alt_m, clearance_m), self.cell_m
        d = self.fine_div
        blocked = np.repeat(np.repeat(self.blocked, d, axis=0), d, axis=1)
        return (self.fine_peak_m >= (alt_m - clearance_m)) | blocked, self.cell_m / d

    def __post_init__(self):
        shape = np.shape(self.elevation_m)
        if self.blocked is None:
            blocked = np.zeros(shape, dtype=bool)
        else:
            blocked = np.ascontiguousarray(self.blocked, dtype=bool)
            if blocked.shape != shape:
                raise ValueError(f"blocked has shape {blocked.shape}; the elevation has {shape}")
        object.__setattr__(self, "blocked", blocked)

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation_m.shape  # type: ignore[return-value]

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(west, south, east, north)`` edges in ENU metres."""
        ny, nx = self.shape
        return (
            self.east0_m,
            self.north0_m,
            self.east0_m + nx * self.cell_m,
            self.north0_m + ny * self.cell_m,
        )

    def contains(self, east_m, north_m) -> np.ndarray:
        w, s, e, n = self.extent_m
        east_m, north_m = np.asarray(east_m), np.asarray(north_m)
        return (east_m >= w) & (east_m < e) & (north_m >= s) & (north_m < n)

    def cell_index(self, east_m, north_m) -> tuple[np.ndarray, np.ndarray]:
        """Row and column of the cells holding the points (may be out of range)."""
        col = np.floor((np.asarray(east_m) - self.east0_m) / self.cell_m).astype(np.int64)
        row = np.floor((np.asarray(north_m) - self.north0_m) / self.cell_m).astype(np.int64)
        return row, col

    def elevation_at(self, east_m, north_m) -> np.ndarray:
        """Elevation (m AMSL) of the cells holding the points; points off the
        terrain get NaN.  Shapes follow the inputs."""
        row, col = self.cell_index(east_m, north_m)
        inside = self.contains(east_m, north_m)
        ny, nx = self.shape
        z = self.elevation_m[np.clip(row, 0, ny - 1), np.clip(col, 0, nx - 1)]
        return np.where(inside, z, np.nan)

    def peak_at(self, east_m, north_m) -> np.ndarray:
        """The highest terrain (m AMSL) within the cells holding the points (:attr:`peak_m`, else
        their elevation); NaN off the terrain.  Shapes follow the inputs."""
        row, col = self.cell_index(east_m, north_m)
        z = (self.elevation_m if self.peak_m is None else self.peak_m)[np.clip(row, 0, self.shape[0] - 1),
                                                                        np.clip(col, 0, self.shape[1] - 1)]
        return np.where(self.contains(east_m, north_m), z, np.nan)

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """ENU centres, each of shape ``(ny, nx)``: ``(east_m, north_m)``."""
        ny, nx = self.shape
        east = self.east0_m + (np.arange(nx) + 0.5) * self.cell_m
        north = self.north0_m + (np.arange(ny) + 0.5) * self.cell_m
        return np.meshgrid(east, north)

    def obstacles(self, alt_m: float, clearance_m: float, margin_m: float, *, peak: bool = True) -> np.ndarray:
        """Obstacle mask, shape ``(ny, nx)``, dtype bool.

        A cell is an obstacle when its terrain reaches ``alt_m - clearance_m``
        or when it lies within ``margin_m`` (horizontally, centre to centre) of
        such a cell: the paper's "equivalent obstacle ground growing", which
        makes the point-mass UAV account for its size and track error.
        ``peak``: judge a cell by the highest terrain within it (:attr:`peak_m`),
        else by its centre's elevation (the paper's mesh model).
        """
        solid = self.solid(alt_m, clearance_m, peak=peak)
        if margin_m <= 0 or not solid.any():
            return solid
        grown = _grown(solid, self.cell_m, margin_m)
        return grown if grown is not None else self.clear_distance_m(alt_m, clearance_m, peak=peak) <= margin_m

    def solid(self, alt_m: float, clearance_m: float, *, peak: bool = True) -> np.ndarray:
        """Cells whose terrain reaches ``alt_m - clearance_m``, or that are
        :attr:`blocked`; shape ``(ny, nx)`` bool.  ``peak``: the highest terrain
        within the cell (:attr:`peak_m`) counts, else the centre's elevation."""
        top = self.peak_m if (peak and self.peak_m is not None) else self.elevation_m
        return (top >= (alt_m - clearance_m)) | self.blocked

    def clear_distance_m(self, alt_m: float, clearance_m: float, *, peak: bool = True) -> np.ndarray:
        """Distance (m, centre to centre) from every cell to the nearest solid
        cell (:meth:`solid`), shape ``(ny, nx)``; 0 on solid cells, ``inf``
        everywhere when nothing is solid.  The one distance transform behind
        ``validate``'s terrain clearance and the grown obstacles (:meth:`obstacles`
        grows them the same way without it where that is less work)."""
        from . import _scipy  # noqa: F401  (before scipy: see there)
        from scipy import ndimage  # here: scipy's import is a fifth of a plan command's start

        solid = self.solid(alt_m, clearance_m, peak=peak)
        if not solid.any():
            return np.full(solid.shape, np.inf)
        return ndimage.distance_transform_edt(~solid, sampling=self.cell_m)


#: Most cell visits :func:`_grown` makes (cells x row offsets); beyond, the distance transform.
_GROW_WORK = 20_000_000


def _grown(solid: np.ndarray, cell_m: float, margin_m: float) -> np.ndarray | None:
    """``solid`` grown by ``margin_m``: the cells whose centre is within
    ``margin_m`` of a solid cell's centre, exactly ``distance_transform_edt(~solid,
    sampling=cell_m) <= margin_m`` (the same distance ``sqrt((dr·cell)² + (dc·cell)²)``
    of a row and column offset) without scipy: for each row offset the widest
    column offset within the margin, a sliding window along the rows.  None
    when that is more work than the distance transform (a wide margin on a
    fine grid)."""
    ny, nx = solid.shape
    reach = min(int(margin_m // cell_m) + 1, ny - 1)
    if solid.size * (2 * reach + 1) > _GROW_WORK:
        return None
    # A column prefix count of solid cells per row: window sums in O(1).
    count = np.zeros((ny, nx + 1), dtype=np.int32)
    np.cumsum(solid, axis=1, out=count[:, 1:])
    cols = np.arange(nx)
    out = np.zeros_like(solid, dtype=bool)
    for dr in range(-reach, reach + 1):
        w = _widest(dr, cell_m, margin_m, nx)
        if w < 0:
            continue
        lo, hi = np.maximum(cols - w, 0), np.minimum(cols + w, nx - 1) + 1
        rows_hit = count[:, hi] - count[:, lo] > 0  # (ny, nx): a solid cell within w columns, same row
        # Cell (r, c) is grown by the solid cells of row r + dr.
        if dr >= 0:
            out[:ny - dr] |= rows_hit[dr:]
        else:
            out[-dr:] |= rows_hit[:ny + dr]
    return out


def _widest(dr: int, cell_m: float, margin_m: float, nx: int) -> int:
    """The largest column offset ``dc <= nx - 1`` with ``sqrt((dr·cell)² + (dc·cell)²) <= margin``
    (the distance transform's arithmetic), or -1."""
    def within(dc: int) -> bool:
        return math.sqrt((dr * cell_m) * (dr * cell_m) + (dc * cell_m) * (dc * cell_m)) <= margin_m

    rest = margin_m * margin_m - (dr * cell_m) ** 2
    w = min(int(math.sqrt(rest) // cell_m), nx - 1) if rest > 0 else 0
    while w >= 0 and not within(w):
        w -= 1
    while w + 1 <= nx - 1 and within(w + 1):
        w += 1
    return w


@dataclass(frozen=True)
class SyntheticConstants:
    """Constants a…g of the paper's eq. (20)."""

    a: float
    b: float
    c: float
    d: float
    e: float
    f: float
    g: float


def eq20(x, y, k: SyntheticConstants):
    """The paper's height-field, eq. (20), in its own units (as printed,
    including ``f`` used both as amplitude and as frequency)."""
    r = np.sqrt(x * x + y * y)
    return (
        np.sin(y + k.a)
        + k.b * np.sin(x)
        + k.c * np.cos(k.d * r)
        + k.e * np.cos(y)
        + k.f * np.sin(k.f * r)
        + k.g * np.cos(y)
    )


def synthetic_elevation_m(east_m, north_m, *, constants: SyntheticConstants, side_m: float,
                          domain: tuple[float, float], sea_level: float,
                          height_scale_m: float, east0_m: float, north0_m: float):
    """Elevation in metres of eq. (20) mapped onto the ENU square.

    ENU ``[east0, east0 + side]`` maps linearly to the function's
    ``[domain[0], domain[1]]`` (same for north/y); elevation is
    ``height_scale_m * (z - sea_level)``, clipped at 0 (sea).
    """
    lo, hi = domain
    scale = (hi - lo) / side_m
    x = lo + (np.asarray(east_m) - east0_m) * scale
    y = lo + (np.asarray(north_m) - north0_m) * scale
    return np.maximum(height_scale_m * (eq20(x, y, constants) - sea_level), 0.0)


def _synthetic_grid_m(east_m: np.ndarray, north_m: np.ndarray, **kw) -> np.ndarray:
    """:func:`synthetic_elevation_m` on the grid ``north_m (ny,)`` x ``east_m (nx,)`` → ``(ny, nx)``,
    the same numbers: the terms of eq. (20) in x or y alone are computed once per column or row
    and broadcast, only the radial ones on the whole grid."""
    return synthetic_elevation_m(np.asarray(east_m)[None, :], np.asarray(north_m)[:, None], **kw)


def synthetic_terrain(*, constants: SyntheticConstants, side_m: float, cells: int,
                      domain: tuple[float, float] = (-6.0, 6.0), sea_level: float = 0.0,
                      height_scale_m: float = 100.0) -> Terrain:
    """The paper's synthetic island terrain over the square ``[-side/2, side/2]²``.

    The ENU origin is the centre of the square.
    """
    east0 = north0 = -side_m / 2.0
    cell = side_m / cells
    centres = east0 + (np.arange(cells) + 0.5) * cell
    kw = dict(constants=constants, side_m=side_m, domain=domain, sea_level=sea_level,
              height_scale_m=height_scale_m, east0_m=east0, north0_m=north0)
    elev = _synthetic_grid_m(centres, centres, **kw)
    d = fine_division(cells, cells)
    fine = _synthetic_peak_m(cells * d, cell / d, east0, kw)
    return Terrain(east0, north0, cell, np.ascontiguousarray(elev, dtype=np.float64),
                   "synthetic eq. (20)", peak_m=_block_max(fine, d), fine_peak_m=fine, fine_div=d)


#: Most sub-cells of the fine grid the exact checks judge by (:attr:`Terrain.fine_peak_m`).
FINE_CELLS_MAX = 9_000_000
#: Most sub-cells a side of one cell.
FINE_DIV_MAX = 3


def fine_division(ny: int, nx: int) -> int:
    """Sub-cells a side of each cell on the fine grid: odd (so a cell's centre is a sub-cell's),
    at most :data:`FINE_DIV_MAX`, within :data:`FINE_CELLS_MAX` sub-cells in all."""
    d = min(FINE_DIV_MAX, int(math.sqrt(FINE_CELLS_MAX / max(ny * nx, 1))))
    return max(1, d if d % 2 else d - 1)


def _block_max(fine: np.ndarray, d: int) -> np.ndarray:
    """``(ny * d, nx * d)`` → ``(ny, nx)`` the maximum of each ``d x d`` block."""
    ny, nx = fine.shape[0] // d, fine.shape[1] // d
    return np.ascontiguousarray(fine.reshape(ny, d, nx, d).max(axis=(1, 3)))


#: Sub-steps per (sub-)cell side at which the synthetic terrain's peaks are sampled.
PEAK_SUBSTEPS = 2
#: Lattice side (samples) from which the peaks are sampled on two threads (a few ms each below).
_THREADED_SIDE = 800


def _synthetic_peak_m(cells: int, cell_m: float, east0_m: float, kw: dict) -> np.ndarray:
    """``(cells, cells)`` the highest of eq. (20) within each cell: its maximum over a lattice of
    ``PEAK_SUBSTEPS + 1`` points a side, edges and corners included, shared with the neighbours.
    The field is smooth, so the lattice misses the true maximum by a second-order amount
    (its curvature times the squared spacing, centimetres for the paper's terrains)."""
    s = PEAK_SUBSTEPS
    fine = east0_m + np.arange(cells * s + 1) * (cell_m / s)
    out = np.empty((cells, cells))
    rows = max(1, 2_000_000 // (s * (cells * s + 1)))  # cell rows per chunk: a few MB of samples
    threads = min(usable_cpus(), 2) if cells * s >= _THREADED_SIDE else 1
    rows = min(rows, -(-cells // threads))

    def chunk(r0: int) -> None:
        r1 = min(cells, r0 + rows)
        z = _synthetic_grid_m(fine, fine[r0 * s:r1 * s + 1], **kw)
        # Max over each cell's s + 1 lattice rows, then its s + 1 columns.
        zr = np.max(np.stack([z[k:k + (r1 - r0) * s:s] for k in range(s + 1)]), axis=0)
        out[r0:r1] = np.max(np.stack([zr[:, k:k + cells * s:s] for k in range(s + 1)]), axis=0)

    if threads > 1:  # numpy's sines and cosines run without the GIL: the chunks side by side
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(chunk, range(0, cells, rows)))
    else:
        for r0 in range(0, cells, rows):
            chunk(r0)
    return np.ascontiguousarray(out)


@dataclass(frozen=True, eq=False)
class _Dem:
    """Band 1 of a GeoTIFF DEM (nodata as NaN) and its georeferencing."""

    elevation: np.ndarray  # (rows, cols) float64, NaN where nodata
    crs: object  # pyproj.CRS
    transform: object  # affine.Affine, pixel -> DEM CRS
    bounds: object  # rasterio BoundingBox
    res: tuple[float, float]


def _read_dem(path: Path) -> _Dem:
    """Open ``path`` with rasterio and read what :func:`geotiff_terrain` needs;
    :class:`TerrainError` if it is unreadable, has no CRS or no band."""
    rasterio = import_rasterio()
    from pyproj import CRS
    from rasterio.errors import RasterioIOError

    try:
        ds = rasterio.open(path)
    except RasterioIOError as exc:
        raise TerrainError(f"{path}: cannot read GeoTIFF: {exc}") from None
    with ds:
        if ds.crs is None:
            raise TerrainError(f"{path}: the GeoTIFF has no CRS; a DEM needs one (EPSG code or WKT) to be placed in "
                               "the ENU frame (set it with e.g. `rio edit-info --crs EPSG:4326`)")
        if ds.count < 1:
            raise TerrainError(f"{path}: the GeoTIFF has no band")
        band = ds.read(1, masked=True).astype(np.float64)
        elevation = band.filled(np.nan)
        if not np.isfinite(elevation).any():  # nothing to plan over: not a sea, a DEM without data
            raise TerrainError(f"{path}: every pixel of band 1 is nodata (or not a number); a DEM needs at least "
                               f"one valid elevation (is the nodata value {ds.nodata!r} right?)")
        return _Dem(elevation, CRS.from_user_input(ds.crs.to_wkt()), ds.transform, ds.bounds, ds.res)


def _dem_footprint_grid(dem: _Dem, frame: EnuFrame, to_geo, cell_m: float | None,
                        extent_m: tuple[float, float, float, float] | None, path: Path | str = "the DEM"
                        ) -> tuple[float, tuple[float, float, float, float]]:
    """Fill in a missing ``cell_m`` / ``extent_m`` from the DEM's footprint in
    ENU (a densified outline): the extent is its bounding box (parts outside
    the DEM follow ``outside``), the cell its mean side over its pixel count."""
    if extent_m is not None and cell_m is not None:
        return cell_m, extent_m
    bounds, res = dem.bounds, dem.res
    t = np.linspace(0.0, 1.0, 101)
    l, b, r, tp = bounds.left, bounds.bottom, bounds.right, bounds.top
    xs = np.concatenate([l + (r - l) * t, np.full_like(t, r), r - (r - l) * t, np.full_like(t, l)])
    ys = np.concatenate([np.full_like(t, b), b + (tp - b) * t, np.full_like(t, tp), tp - (tp - b) * t])
    lon, lat = to_geo.transform(xs, ys)
    e, n = frame.horizontal_to_enu(lat, lon)
    q = len(t)
    if extent_m is None:
        extent_m = (float(e.min()), float(n.min()), float(e.max()), float(n.max()))
    if cell_m is None:
        # DEM resolution in metres: the footprint's mean side over its pixels.
        ny_px = round((bounds.top - bounds.bottom) / res[1])
        nx_px = round((bounds.right - bounds.left) / res[0])
        side_e = np.hypot(np.diff(e[:q]), np.diff(n[:q])).sum()
        side_n = np.hypot(np.diff(e[q:2 * q]), np.diff(n[q:2 * q])).sum()
        cell_m = float(max(side_e / nx_px, side_n / ny_px))
        w, so, ea, no = extent_m
        cells = (ea - w) * (no - so) / cell_m ** 2
        if cells > MAX_GRID_CELLS:
            # A fine DEM (an SRTM 1° tile has 3601² pixels): coarser cells, not a refusal.
            fine = cell_m
            cell_m = float(math.ceil(math.sqrt((ea - w) * (no - so) / MAX_GRID_CELLS) * 1.001))
            warnings.warn(f"{path}: the DEM's {fine:.1f} m pixels over the ENU extent would make {cells:.3g} grid "
                          f"cells, above the limit of {MAX_GRID_CELLS:,}; the terrain grid uses {cell_m:g} m cells "
                          "(set terrain.cell_m, or a smaller terrain.extent_m, to choose)", TerrainWarning,
                          stacklevel=3)
    return cell_m, extent_m


def _resample_dem(dem: _Dem, frame: EnuFrame, to_dem, west: float, south: float, cell_m: float,
                  nx: int, ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bilinear samples of the DEM at the centres of the ENU grid, where they
    are off the DEM and on nodata, and the highest terrain within each cell:
    four arrays of shape ``(ny, nx)`` (float, bool, bool, float); then the
    highest terrain within each sub-cell ``(ny * d, nx * d)`` and ``d``
    (:func:`fine_division`).  Off the DEM and nodata get elevation 0."""
    from . import _scipy  # noqa: F401  (before scipy: see there)
    from scipy import ndimage  # GeoTIFF terrains only

    ce = west + (np.arange(nx) + 0.5) * cell_m
    cn = south + (np.arange(ny) + 0.5) * cell_m
    E, N = np.meshgrid(ce, cn)
    lat, lon = frame.horizontal_to_geodetic(E.ravel(), N.ravel())
    x, y = to_dem.transform(lon, lat, np.zeros_like(lat))[:2]
    cols, rows = ~dem.transform @ (np.asarray(x), np.asarray(y))
    ny_px, nx_px = dem.elevation.shape
    # Pixel centres are at +0.5; map_coordinates indexes centres at integers.
    rows = np.asarray(rows) - 0.5
    cols = np.asarray(cols) - 0.5
    inside = (rows >= -0.5) & (rows <= ny_px - 0.5) & (cols >= -0.5) & (cols <= nx_px - 0.5)
    # Within the outer half pixel the edge pixel's value holds (no fade to sea).
    rows = np.where(inside, np.clip(rows, 0.0, ny_px - 1.0), rows)
    cols = np.where(inside, np.clip(cols, 0.0, nx_px - 1.0), cols)
    nan = np.isnan(dem.elevation)
    filled = np.where(nan, 0.0, dem.elevation)
    # A cell also holds the highest DEM pixel within it, not only the bilinear sample at its
    # centre, so a peak between two cell centres still makes its cell an obstacle.
    elev = ndimage.map_coordinates(filled, [rows, cols], order=1, mode="constant", cval=0.0)
    # The sub-cells' centres in pixel space, through the local Jacobian of the cells' centres.
    d = fine_division(ny, nx)
    R, C = rows.reshape(ny, nx), cols.reshape(ny, nx)
    off = (np.arange(d) + 0.5) / d - 0.5
    fine = []
    for a in (R, C):
        de = np.gradient(a, axis=1) if nx > 1 else np.zeros_like(a)
        dn = np.gradient(a, axis=0) if ny > 1 else np.zeros_like(a)
        f = a[:, None, :, None] + off[None, None, None, :] * de[:, None, :, None] + off[None, :, None, None] * dn[:, None, :, None]
        fine.append(f.reshape(ny * d, nx * d))
    fine_peak = cell_peaks(filled, fine[0], fine[1])
    inside_f = np.repeat(np.repeat(inside.reshape(ny, nx), d, axis=0), d, axis=1)
    fine_peak = np.maximum(np.where(inside_f, fine_peak, 0.0), 0.0)
    peak = _block_max(fine_peak, d).ravel()
    # A sample mostly weighted on nodata pixels is nodata; neither it nor
    # anything outside the DEM has an elevation (0 here).
    nodata_weight = ndimage.map_coordinates(nan.astype(np.float64), [rows, cols], order=1,
                                            mode="constant", cval=1.0)
    nodata = (nodata_weight > 0.5) & inside
    elev = np.where(nodata | ~inside, 0.0, elev)
    # A cell mostly on nodata (sea) still holds any land pixel within it.
    peak = np.maximum(np.where(~inside, 0.0, peak), elev)
    return (np.maximum(elev, 0.0).reshape(ny, nx), (~inside).reshape(ny, nx), nodata.reshape(ny, nx),
            np.maximum(peak, 0.0).reshape(ny, nx), np.ascontiguousarray(fine_peak), d)


#: Most cells a terrain grid may have (the synthetic one's ``cells`` is at most 2048 a side too).
MAX_GRID_CELLS = 2048 * 2048


def geotiff_terrain(path: Path, frame: EnuFrame, *, cell_m: float | None = None,
                    extent_m: tuple[float, float, float, float] | None = None,
                    outside: str = "obstacle", nodata: str = "sea") -> Terrain:
    """Read a GeoTIFF DEM in any CRS and resample it bilinearly onto an ENU grid.

    Parameters
    ----------
    path : Path
        The DEM.  It must have a CRS; band 1 is the elevation in metres.
    frame : EnuFrame
        The planner's frame.
    cell_m : float, optional
        ENU cell size; default: the DEM's own resolution in metres at its centre.
    extent_m : (west, south, east, north), optional
        ENU extent to cover; default: the ENU bounding box of the DEM's
        footprint (a DEM in a rotated CRS leaves outside cells in the corners).
    outside : "obstacle" or "sea"
        What ENU cells whose centre is off the DEM are (default: obstacle,
        :attr:`Terrain.blocked`).
    nodata : "obstacle" or "sea"
        What cells whose bilinear sample is weighted more than half on
        nodata/NaN pixels are (default: sea, as coastal DEMs store it).

    Negative elevations (bathymetry) are sea (0); blocked cells have elevation 0.
    """
    for key, val in (("outside", outside), ("nodata", nodata)):
        if val not in ("obstacle", "sea"):
            raise ValueError(f"{key} = {val!r}: expected 'obstacle' or 'sea'")
    from pyproj import Transformer

    dem = _read_dem(path)
    to_dem = Transformer.from_crs("EPSG:4979", dem.crs, always_xy=True)
    to_geo = Transformer.from_crs(dem.crs, "EPSG:4979", always_xy=True)
    asked_extent = extent_m
    cell_m, extent_m = _dem_footprint_grid(dem, frame, to_geo, cell_m, extent_m, path)
    west, south, east, north = extent_m
    if not (east > west and north > south):
        raise TerrainError(f"{path}: the ENU extent {extent_m} is empty (is the ENU origin inside the DEM?)")
    cells = ((east - west) / cell_m) * ((north - south) / cell_m)
    if cells > MAX_GRID_CELLS:  # estimated before anything is allocated
        raise TerrainError(
            f"{path}: terrain.cell_m = {cell_m:g} m over the ENU extent {tuple(round(v) for v in extent_m)} gives "
            f"{cells:.3g} grid cells; the limit is {MAX_GRID_CELLS:,} (2048 x 2048): raise terrain.cell_m or "
            "give a smaller terrain.extent_m")
    nx = max(1, int(math.floor((east - west) / cell_m)))
    ny = max(1, int(math.floor((north - south) / cell_m)))
    short_e, short_n = east - (west + nx * cell_m), north - (south + ny * cell_m)
    if max(short_e, short_n) > 1e-3 and asked_extent is not None:  # the user's extent, trimmed: say so
        warnings.warn(f"{path}: terrain.extent_m = {tuple(float(v) for v in asked_extent)} is not a whole number of "
                      f"{cell_m:g} m cells: the grid covers east {west:g}..{west + nx * cell_m:g} m, north "
                      f"{south:g}..{south + ny * cell_m:g} m ({short_e:.0f} m less to the east, {short_n:.0f} m "
                      f"to the north); make the extent a multiple of terrain.cell_m to keep all of it",
                      TerrainWarning, stacklevel=2)
    elev, off, nod, peak, fine_peak, div = _resample_dem(dem, frame, to_dem, west, south, cell_m, nx, ny)
    blocked = np.zeros(elev.shape, dtype=bool)
    if outside == "obstacle":
        blocked |= off
    if nodata == "obstacle":
        blocked |= nod
    if np.all(elev <= 0.0):
        what = " (all of it is off the DEM)" if off.all() else ""
        warnings.warn(f"{path}: no land above sea level inside the ENU extent{what}", TerrainWarning, stacklevel=2)
    return Terrain(float(west), float(south), float(cell_m), np.ascontiguousarray(elev), str(path), blocked,
                   np.ascontiguousarray(peak), fine_peak, div)


def build_terrain(sc: ResolvedScenario) -> Terrain:
    """The scenario's terrain on its ENU grid."""
    spec = sc.doc.terrain
    if isinstance(spec, SyntheticTerrainSpec):
        return synthetic_terrain(
            constants=SyntheticConstants(**spec.constants.model_dump()), side_m=spec.side_m,
            cells=spec.cells, domain=spec.domain, sea_level=spec.sea_level,
            height_scale_m=spec.height_scale_m,
        )
    assert isinstance(spec, GeoTiffTerrainSpec)
    path = sc.geotiff_path()
    if not path.is_file():
        rel = not Path(spec.path).expanduser().is_absolute()
        base = (f"; a relative path is resolved against the scenario file's directory {path.parent.resolve()}"
                if rel and sc.loaded.path is not None else
                "; a relative path is resolved against the current directory" if rel else "")
        raise TerrainError(f"{sc.loaded.label}: terrain.path = {spec.path!r}: no such GeoTIFF file ({path}){base}")
    try:
        return geotiff_terrain(path, sc.frame, cell_m=spec.cell_m, extent_m=spec.extent_m,
                               outside=spec.outside, nodata=spec.nodata)
    except TerrainError as exc:
        raise TerrainError(f"{sc.loaded.label}: terrain.path: {exc}") from None
