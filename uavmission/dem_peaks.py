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


def _cell_peaks_numpy(z: np.ndarray, rows: np.ndarray, cols: np.ndarray, jac, u: np.ndarray) -> np.ndarray:
    """The lattice of :func:`cell_peaks` in numpy, one sample of every cell at a time (the
    compiled kernel's reference, ``tests/test_compiled.py``); ``-inf`` where no sample is on the DEM."""
    ny, nx = rows.shape
    ny_px, nx_px = z.shape
    out = np.full((ny, nx), -np.inf)
    flat = z.ravel()
    r, c, v = (np.empty((ny, nx)) for _ in range(3))
    ok, ok_c = np.empty((ny, nx), bool), np.empty((ny, nx), bool)
    idx = np.empty((ny, nx), np.int64)
    for ue in u:
        # (rows + ue * de) + un * dn, as the sum is written: the same samples, in place.
        r_e, c_e = rows + ue * jac[0][0], cols + ue * jac[1][0]
        for un in u:
            np.rint(r_e + un * jac[0][1], out=r)
            np.rint(c_e + un * jac[1][1], out=c)
            np.greater_equal(r, 0, out=ok)
            ok &= r < ny_px
            np.greater_equal(c, 0, out=ok_c)
            ok &= ok_c
            ok &= c < nx_px
            np.clip(r, 0, ny_px - 1, out=r)
            np.clip(c, 0, nx_px - 1, out=c)
            np.multiply(r.astype(np.int64), nx_px, out=idx)
            idx += c.astype(np.int64)
            np.take(flat, idx, out=v)
            np.maximum(out, v, out=out, where=ok)
    return out
