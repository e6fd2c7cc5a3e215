"""Timing of the constructive planner: arrival windows, the common arrival
and each UAV's waypoint speeds.

A UAV's free-waypoint speeds are a *shape* (from the middle of its speed
range, tilted by ``beta`` in ``[-1, 1]``: fast first and slow later, or the
other way round) moved by one factor ``alpha`` towards its top or bottom
speed (as :mod:`.refine` does)::

    c_k = mid + beta * ramp_k * half_range        ramp_k from -1 (first) to +1 (last)
    c'  = c + alpha (v_max - c)   (alpha >= 0),   c + alpha (c - v_min)   (alpha < 0)

The arrival time is monotone in ``alpha``, so bisection meets a chosen time
exactly; ``alpha = ±1`` gives the window ``[earliest, latest]`` whatever the
tilt.  The tilt moves *when* a UAV passes a point of its route while it still
arrives on time: the planner's lever against a conflict.
"""

from __future__ import annotations

import numpy as np

from .cost import CoordinationProblem

__all__ = ["speeds_for", "windows_s", "shape_speeds", "common_arrival_s"]


def shape_speeds(problem: CoordinationProblem, beta: np.ndarray) -> np.ndarray:
    """Speed shapes ``(n_uav, n_free)`` for tilts ``beta (n_uav,)``."""
    k = problem.n_free
    ramp = np.linspace(-1.0, 1.0, k) if k > 1 else np.zeros(1)
    mid = 0.5 * (problem.vmin + problem.vmax)
    half = 0.5 * (problem.vmax - problem.vmin)
    return np.clip(mid[:, None] + np.asarray(beta)[:, None] * ramp[None, :] * half[:, None],
                   problem.vmin[:, None], problem.vmax[:, None])


def _moved(c: np.ndarray, alpha: np.ndarray, vmin: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    a = alpha[..., None]
    return np.where(a >= 0, c + a * (vmax[..., None] - c), c + a * (c - vmin[..., None]))


def _arrival(problem: CoordinationProblem, wp: np.ndarray, c: np.ndarray) -> np.ndarray:
    v = np.concatenate([problem.v0[:, None], c, problem.vf[:, None]], axis=1)
    return problem.arrival_s(wp, v)


def windows_s(problem: CoordinationProblem, wp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Earliest and latest arrival ``(n_uav,)`` on waypoints ``wp (n_uav, K + 2, 2)``."""
    n, k = problem.n_uav, problem.n_free
    fast = _arrival(problem, wp, np.repeat(problem.vmax[:, None], k, axis=1))
    slow = _arrival(problem, wp, np.repeat(problem.vmin[:, None], k, axis=1))
    return fast.reshape(n), slow.reshape(n)


def speeds_for(problem: CoordinationProblem, wp: np.ndarray, arrival_s: np.ndarray, beta: np.ndarray,
               iterations: int = 60) -> np.ndarray:
    """Free-waypoint speeds ``(n_uav, K)`` that arrive at ``arrival_s (n_uav,)``
    (clipped to each window) with tilts ``beta (n_uav,)``."""
    c = shape_speeds(problem, beta)
    lo = np.full(problem.n_uav, -1.0)
    hi = np.full(problem.n_uav, 1.0)
    for _ in range(iterations):
        a = 0.5 * (lo + hi)
        t = _arrival(problem, wp, _moved(c, a, problem.vmin, problem.vmax))
        late = ~(t <= arrival_s)  # NaN (an airspeed that cannot hold a track) counts as late
        lo = np.where(late, a, lo)
        hi = np.where(late, hi, a)
    return _moved(c, 0.5 * (lo + hi), problem.vmin, problem.vmax)


def common_arrival_s(problem: CoordinationProblem, wp: np.ndarray, early: np.ndarray, late: np.ndarray) -> float:
    """The common arrival: the slowest-to-arrive UAV at the middle of its range
    (the team keeps the pace of its longest route flown at cruise), moved into
    ``[max(early), min(late)]`` (the caller has checked it is not empty), and
    away from that window's edges where it can be, so every UAV keeps room to
    speed up and to slow down in flight."""
    lo, hi = float(early.max()), float(late.min())
    cruise = _arrival(problem, wp, shape_speeds(problem, np.zeros(problem.n_uav)))
    t = float(np.nanmax(cruise))
    pad = 0.1 * (hi - lo)
    return float(np.clip(t, lo + pad, hi - pad))
