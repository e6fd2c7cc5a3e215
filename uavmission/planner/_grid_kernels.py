"""Compiled grid checks the constructive planner calls from Python (built with :mod:`._kernels`)."""

from __future__ import annotations

from numba import njit

from ._kernels import _blocked


@njit(cache=True)
def segments_free(mask, east0, north0, cell, a, b, u, out):
    """Segments ``a[m]``–``b[m]`` ``(n_seg, 2)`` sampled at the fractions ``u (n_s,)``: ``out[m]``
    1 when no sample is blocked on ``mask (ny, nx)`` (off the map is), else 0; each segment stops at
    its first blocked sample.  The samples are numpy's ``a + u * (b - a)``, bit for bit."""
    for m in range(a.shape[0]):
        dx = b[m, 0] - a[m, 0]
        dy = b[m, 1] - a[m, 1]
        ok = 1
        for i in range(u.shape[0]):
            if _blocked(a[m, 0] + u[i] * dx, a[m, 1] + u[i] * dy, mask, east0, north0, cell):
                ok = 0
                break
        out[m] = ok
