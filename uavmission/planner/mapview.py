"""What the map shows of a plan, without matplotlib: its extent and its lat/lon axes (the main
process computes them for the image worker, which has no frame)."""

from __future__ import annotations

import numpy as np

__all__ = ["view", "geo_ticks"]


#: The longest side of the map at most this many times its shortest (a thin flight still reads as a map).
MAX_ASPECT = 4.0


def view(plan) -> tuple[float, float, float, float]:
    """``(west, south, east, north)`` the map shows: the flight (starts, paths, target, the terminal
    zone) with a margin on each axis of a sixth of its size that way (at least a twentieth of its
    largest size, and 300 m), so the flight fills three quarters of each axis (at least half, for a
    flight ten times longer than wide); no thinner than 1 : :data:`MAX_ASPECT`; within the terrain
    unless a path leaves it; the whole terrain when the flight spans most of it both ways."""
    wp = np.asarray(plan.paths.waypoints_m, dtype=float).reshape(-1, 2)
    tgt = np.asarray(plan.scenario.target_m, dtype=float)
    r = float(plan.scenario.terminal_radius_m)
    lo = np.minimum(wp.min(axis=0), tgt - r)
    hi = np.maximum(wp.max(axis=0), tgt + r)
    size = hi - lo
    pad = np.maximum(np.maximum(size / 6.0, 0.05 * float(size.max())), 300.0)
    lo, hi = lo - pad, hi + pad
    grow = np.maximum(float((hi - lo).max()) / MAX_ASPECT - (hi - lo), 0.0) / 2.0
    lo, hi = lo - grow, hi + grow
    w, s, e, n = plan.terrain.extent_m
    # Within the terrain, except where a path itself leaves it.
    lo = np.maximum(lo, np.minimum([w, s], wp.min(axis=0) - 0.02 * pad))
    hi = np.minimum(hi, np.maximum([e, n], wp.max(axis=0) + 0.02 * pad))
    if ((hi - lo) > 0.8 * np.array([e - w, n - s])).all():
        lo = np.minimum([w, s], lo)
        hi = np.maximum([e, n], hi)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def geo_ticks(plan, view: tuple[float, float, float, float]) -> tuple[float, float, float, float, float, float]:
    """``(east0, north0, lat0, lon0, dlat/dnorth, dlon/deast)`` at the centre of ``view``: the
    local linear map from ENU metres to degrees that the map's lat/lon axes use."""
    w, s, e, n = view
    ce, cn = 0.5 * (w + e), 0.5 * (s + n)
    f = plan.scenario.frame
    lat, lon = (np.asarray(v, dtype=float) for v in f.horizontal_to_geodetic([ce, ce + 1000.0, ce], [cn, cn, cn + 1000.0]))
    return ce, cn, float(lat[0]), float(lon[0]), float(lat[2] - lat[0]) / 1000.0, float(lon[1] - lon[0]) / 1000.0
