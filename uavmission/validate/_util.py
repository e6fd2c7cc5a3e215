"""Helpers shared by the modules of :mod:`uavmission.validate`: a log time
as UTC text, and the distance of points ``(m,)`` to a polyline ``(k, 2)``."""

from __future__ import annotations

from datetime import datetime, timezone

import numpy as np


def _utc(t: float) -> str:
    try:
        return datetime.fromtimestamp(t, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"
    except (OverflowError, OSError, ValueError):
        return f"{t:.3f} s"


def _polyline_distance(e: np.ndarray, n: np.ndarray, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance ``(m,)`` of points to a polyline ``(k, 2)`` and the index of
    the nearest segment."""
    a = poly[:-1]
    b = poly[1:]
    ab = b - a
    ll = np.maximum((ab * ab).sum(axis=1), 1e-12)
    px = e[:, None] - a[None, :, 0]
    py = n[:, None] - a[None, :, 1]
    f = np.clip((px * ab[None, :, 0] + py * ab[None, :, 1]) / ll[None, :], 0.0, 1.0)
    dx = px - f * ab[None, :, 0]
    dy = py - f * ab[None, :, 1]
    d = np.hypot(dx, dy)
    k = np.argmin(d, axis=1)
    return d[np.arange(d.shape[0]), k], k
