"""The highest DEM pixel within each cell of the ENU grid, so a peak between
two cell centres still makes its cell an obstacle (used by
:func:`uavmission.terrain.geotiff_terrain`)."""

from __future__ import annotations

import math

import numpy as np

from . import _compiled

__all__ = ["PEAK_WORK", "cell_peaks"]


#: Most DEM lookups :func:`cell_peaks` makes on its lattice; beyond, a coarser max filter.
PEAK_WORK = 60_000_000


def cell_peaks(z: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``(ny, nx)`` the highest DEM pixel within each ENU cell.  ``rows``, ``cols`` ``(ny, nx)``: the
    cells' centres in pixel coordinates (pixel centres at integers).  Each cell is sampled on a
    lattice at most half a pixel apart, edges and corners included, mapped to pixels through the
    local Jacobian of the cells' centres, and the pixel holding each sample (the DEM's own value
    there) counts.  A lattice that would be too much work falls back to a max filter as wide as a
    cell's footprint at the four pixels around its centre, which covers every such pixel and more."""
    ny, nx = rows.shape
    ny_px, nx_px = z.shape
    # Pixels per cell along east and north, per cell (one-sided at the grid's edges).
    jac = []
    for a in (rows, cols):
        de = np.gradient(a, axis=1) if nx > 1 else np.zeros_like(a)
        dn = np.gradient(a, axis=0) if ny > 1 else np.zeros_like(a)
        jac.append((de, dn))
    extent = max(float(np.max(np.abs(jac[0][0]) + np.abs(jac[0][1]), initial=0.0)),
                 float(np.max(np.abs(jac[1][0]) + np.abs(jac[1][1]), initial=0.0)))
    steps = int(math.ceil(2.0 * extent)) + 1  # lattice points a side: spacing <= half a pixel
    if ny * nx * steps * steps > PEAK_WORK:
        from . import _scipy  # noqa: F401  (before scipy: see there)
        from scipy import ndimage

        half = [0.5 * extent, 0.5 * extent]
        size = tuple(int(min(2 * math.ceil(h) + 1, 129)) for h in half)
        mf = ndimage.maximum_filter(z, size=size, mode="nearest")
        r0 = np.clip(np.floor(rows), 0, ny_px - 1).astype(np.int64)
        c0 = np.clip(np.floor(cols), 0, nx_px - 1).astype(np.int64)
        r1, c1 = np.minimum(r0 + 1, ny_px - 1), np.minimum(c0 + 1, nx_px - 1)
        return np.maximum(np.maximum(mf[r0, c0], mf[r0, c1]), np.maximum(mf[r1, c0], mf[r1, c1]))
    u = np.linspace(-0.5, 0.5, steps)
    out = np.empty((ny, nx))
    c2 = np.ascontiguousarray
    _compiled.kernels().cell_peaks_lattice(c2(z, dtype=np.float64), c2(rows, dtype=np.float64),
                                           c2(cols, dtype=np.float64), *(c2(a, dtype=np.float64) for pair in jac
                                                                        for a in pair), u, out)
    return np.where(np.isfinite(out), out, 0.0)

