"""What the map shows of a plan, without matplotlib: its extent and its lat/lon axes (the main
process computes them for the image worker, which has no frame)."""

from __future__ import annotations

import numpy as np

__all__ = ["view", "geo_ticks"]


def view(plan) -> tuple[float, float, float, float]:
    """``(west, south, east, north)`` the map shows: the flight (starts, paths, target, the terminal
    zone) with a margin of a sixth of its size (at least a kilometre), within the terrain unless a
    path leaves it; the whole terrain when the flight spans most of it anyway."""
    wp = np.asarray(plan.paths.waypoints_m, dtype=float).reshape(-1, 2)
    tgt = np.asarray(plan.scenario.target_m, dtype=float)
    r = float(plan.scenario.terminal_radius_m)
    lo = np.minimum(wp.min(axis=0), tgt - r)
    hi = np.maximum(wp.max(axis=0), tgt + r)
    pad = max(float(max(hi - lo)) / 6.0, 1000.0)
    lo, hi = lo - pad, hi + pad
    # About square, so the map fills its square figure.
    side = float(max(hi - lo))
    mid = 0.5 * (lo + hi)
    lo, hi = mid - 0.5 * side, mid + 0.5 * side
    w, s, e, n = plan.terrain.extent_m
    # Within the terrain, except where a path itself leaves it.
    lo = np.maximum(lo, np.minimum([w, s], wp.min(axis=0) - 0.02 * pad))
    hi = np.minimum(hi, np.maximum([e, n], wp.max(axis=0) + 0.02 * pad))
    if (hi - lo).prod() > 0.6 * (e - w) * (n - s):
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
