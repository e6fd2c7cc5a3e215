"""The DEM sub-cell peaks of :func:`uavmission.dem_peaks.cell_peaks`, compiled (built with the
planner's kernels, :mod:`uavmission._compiled`).  A maximum is exact whatever the order, and the
samples are numpy's ``rint((rows + ue * de) + un * dn)``, so the result is numpy's bit for bit."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def cell_peaks_lattice(z, rows, cols, de_r, dn_r, de_c, dn_c, u, out):
    """``out (ny, nx)``: the highest pixel of ``z (ny_px, nx_px)`` at the lattice ``u (steps,)``
    of each cell, its centre at pixel ``rows``, ``cols`` ``(ny, nx)`` and its axes ``de``, ``dn``
    (pixels per cell, for rows ``_r`` and columns ``_c``); ``-inf`` where no sample is on the DEM,
    NaN where one is on a NaN pixel (as ``np.maximum``)."""
    ny_px, nx_px = z.shape
    for i in range(rows.shape[0]):
        for j in range(rows.shape[1]):
            m = -math.inf
            for ue in u:
                r_e = rows[i, j] + ue * de_r[i, j]
                c_e = cols[i, j] + ue * de_c[i, j]
                for un in u:
                    r = np.rint(r_e + un * dn_r[i, j])
                    c = np.rint(c_e + un * dn_c[i, j])
                    if 0 <= r < ny_px and 0 <= c < nx_px:
                        v = z[int(r), int(c)]
                        if math.isnan(v) or math.isnan(m):
                            m = math.nan
                        elif v > m:
                            m = v
            out[i, j] = m
