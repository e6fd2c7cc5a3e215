"""The planner's flight simulation: its paths flown by the one flight model.

All UAVs launch together at ``t = 0`` and fly their waypoints with the speed
varying linearly in time along each leg (:meth:`uavmission.flight.Flight.ramp`);
each stops at the target.  The timeline has one row per UAV per time step
``t = k * dt`` while it flies, plus one row at its exact arrival time.
"""

from __future__ import annotations

import numpy as np

from ..flight import PairSeparation, Timeline, pair_separations as _pair_separations
from .cost import Paths

__all__ = ["simulate", "pair_separations", "min_separation_m"]


def simulate(paths: Paths, dt_s: float, names: tuple[str, ...], *, mission_speeds: bool = False) -> Timeline:
    """Fly ``paths`` with time step ``dt_s``; see the module docstring.

    ``mission_speeds``: fly each leg at one constant speed, its mean (leg
    length / leg duration), as a vehicle does that holds the mission's
    DO_CHANGE_SPEED values (:meth:`~uavmission.flight.Flight.mean_speeds`).
    """
    flights = paths.flights()
    if mission_speeds:
        flights = [f.mean_speeds() for f in flights]
    return Timeline.from_tracks(names, [f.track(dt_s) for f in flights])


def pair_separations(tl: Timeline, target_m: np.ndarray, terminal_radius_m: float, dt_s: float,
                     final_approach_s: np.ndarray) -> list[PairSeparation]:
    """Separation of every pair of a simulated timeline at its time steps
    ``k · dt_s`` where both fly (a UAV that has arrived leaves the check);
    ``final_approach_s (n_uav,)``: when each UAV begins its last leg
    (``Paths.t_s[:, -2]``), from which it is exempt inside the terminal zone."""
    tracks = [tl.of(j) for j in range(len(tl.names))]
    return _pair_separations(tracks, [None] * len(tracks), target_m, terminal_radius_m, dt_s,
                             final_approach_s=list(final_approach_s))


def min_separation_m(tl: Timeline, target_m: np.ndarray, terminal_radius_m: float, dt_s: float,
                     final_approach_s: np.ndarray) -> float:
    """Smallest distance between two flying UAVs, neither inside the terminal
    zone on its final approach (``inf`` for a single UAV)."""
    best = np.inf
    for p in pair_separations(tl, target_m, terminal_radius_m, dt_s, final_approach_s):
        d = p.distance_m[~p.exempt]
        if d.size:
            best = min(best, float(d.min()))
    return best
