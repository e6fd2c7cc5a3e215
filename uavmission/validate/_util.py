"""Helpers shared by the modules of :mod:`uavmission.validate`: a log time
as UTC text, the projection of points onto segments
(:func:`project_to_segments`) and the distance of points ``(m,)`` to a
polyline ``(k, 2)``."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np


def _utc(t: float) -> str:
    try:
        return datetime.fromtimestamp(t, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    except (OverflowError, OSError, ValueError):
        return f"{t:.3f} s"


def project_to_segments(px, py, ax, ay, bx, by, *, ends_only=None) -> tuple[np.ndarray, np.ndarray]:
    """Project points ``p`` onto segments ``a → b``: the fraction ``f`` of the
    nearest point of each segment (``a + f·(b − a)``, ``f`` in ``[0, 1]``)
    and the distance from ``p`` to it.

    Every argument is an array (or scalar) of east or north metres; they
    broadcast against each other and so do the results, e.g. points ``(m,
    1)`` against segments ``(k,)`` give ``(m, k)``, one point (scalars)
    against ``(k,)`` gives ``(k,)``.  ``ends_only`` (bool, broadcasting with
    the segments): for those segments only their two end points count, the
    one nearer the projection (``f`` 0 below one half, else 1; a track
    across a gap, where the straight line between samples was not
    observed).  A segment of zero length projects at ``f = 0``."""
    dx, dy = bx - ax, by - ay
    ll = np.maximum(dx * dx + dy * dy, 1e-12)
    f = np.clip(((px - ax) * dx + (py - ay) * dy) / ll, 0.0, 1.0)
    if ends_only is not None:
        f = np.where(ends_only, np.where(f < 0.5, 0.0, 1.0), f)
    d = np.hypot(ax + f * dx - px, ay + f * dy - py)
    return f, d


def _polyline_distance(e: np.ndarray, n: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance ``(m,)`` of points to a polyline ``(k, 2)`` and the index of
    the nearest segment."""
    _, d = project_to_segments(e[:, None], n[:, None], poly[None, :-1, 0], poly[None, :-1, 1],
                               poly[None, 1:, 0], poly[None, 1:, 1])
    k = np.argmin(d, axis=1)
    return d[np.arange(d.shape[0]), k], k
