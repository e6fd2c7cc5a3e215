"""The one flight model: a point mass flying a piecewise-linear path.

Every stage that needs to know where a UAV is and when uses this module:
the planner's simulator and its time-on-target refinement, the mission
speeds of the export and its timing check, and ``validate``'s re-flight of
the mission files.  (The planner's numba kernel keeps a compiled copy of
the ramp law for speed; ``tests/test_flight.py`` checks it against this one.)

A path is ``waypoints_m`` ``(n_wp, 2)`` (east, north), flown leg by leg,
``n_leg = n_wp - 1``.  On leg ``k`` the speed is piecewise linear in time:
it starts at ``v_in[k]``, changes at ``accel[k]`` for ``ramp_s[k]``
seconds, then holds ``v_cruise[k]``.  Two speed laws fill these in:

* **ramp** (the paper's model, the planner's): a speed at every waypoint,
  varying linearly in time along each leg, so leg ``k`` lasts
  ``T = 2 L / (v_k + v_{k+1})`` (:func:`ramp_durations_s`);
* **constant** (the missions', one DO_CHANGE_SPEED per leg): each leg at
  its own speed, reached at once or at an acceleration limit.
  :meth:`Flight.mean_speeds` turns a ramp flight into the constant-speed
  flight that reaches every waypoint at the same time (leg length / leg
  duration, what the missions command).

Ground speed: speeds are airspeeds, flown in calm air unless a
:class:`~.wind.UniformWind` is given (:mod:`.wind`): then the ramp law's
ground speed ramps along each leg between the ground speeds its end
airspeeds give on the leg's track, and the constant law flies each leg at
the ground speed of its airspeed (crabbing into the crosswind).  Calm air
takes exactly the calm-air arithmetic (bit for bit).  The turn model
(:mod:`uavmission.flight.turns`) integrates the same legs with a turn-rate
limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .wind import UniformWind, as_wind, check_airspeeds, ground_speed_m_s

__all__ = ["UniformWind", "Flight", "leg_lengths_m", "ramp_durations_s", "ramp_times_s", "ground_speed_m_s",
           "mean_leg_speeds", "ramp_ground_speeds_m_s"]


def leg_lengths_m(waypoints_m: np.ndarray) -> np.ndarray:
    """Leg lengths: waypoints ``(..., n_wp, 2)`` → ``(..., n_leg)``."""
    d = np.diff(np.asarray(waypoints_m, dtype=float), axis=-2)
    de, dn = d[..., 0], d[..., 1]
    return np.sqrt(de * de + dn * dn)


def ramp_durations_s(length_m: np.ndarray, speeds_m_s: np.ndarray) -> np.ndarray:
    """Leg durations under the ramp law: lengths ``(..., n_leg)`` and waypoint
    speeds ``(..., n_leg + 1)`` → ``(..., n_leg)``, ``T = 2 L / (v_a + v_b)``."""
    v = np.asarray(speeds_m_s, dtype=float)
    return 2.0 * np.asarray(length_m, dtype=float) / (v[..., :-1] + v[..., 1:])


def ramp_ground_speeds_m_s(waypoints_m: np.ndarray, speeds_m_s: np.ndarray, wind: UniformWind,
                           who: str = "path") -> tuple[np.ndarray, np.ndarray]:
    """The ramp law in wind: waypoint airspeeds ``(..., n_wp)`` on paths
    ``(..., n_wp, 2)`` → the ground speeds at the start and at the end of each
    leg ``(..., n_leg)``, each on that leg's track (the ground speed jumps at a
    waypoint where the track turns; the airspeed does not).  A
    :class:`~uavmission.errors.WindError` when an airspeed cannot hold a track."""
    v = np.asarray(speeds_m_s, dtype=float)
    along, cross = wind.leg_components(waypoints_m)
    g_in = check_airspeeds(who, v[..., :-1].ravel(), along.ravel(), cross.ravel(), wind).reshape(along.shape)
    g_out = check_airspeeds(who, v[..., 1:].ravel(), along.ravel(), cross.ravel(), wind).reshape(along.shape)
    return g_in, g_out


def ramp_times_s(waypoints_m: np.ndarray, speeds_m_s: np.ndarray,
                 wind: UniformWind | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ramp-law timing of paths ``(..., n_wp, 2)`` with waypoint speeds
    ``(..., n_wp)``: leg lengths and durations ``(..., n_leg)`` and the time
    at every waypoint ``(..., n_wp)`` (launch at 0).  With ``wind`` the
    speeds are airspeeds and each leg's ground speed ramps linearly in time
    between those its end airspeeds give on its track
    (:func:`ramp_ground_speeds_m_s`): ``T = 2 L / (gs_a + gs_b)``."""
    L = leg_lengths_m(waypoints_m)
    wind = as_wind(wind)
    if wind is None:
        T = ramp_durations_s(L, speeds_m_s)
    else:
        g_in, g_out = ramp_ground_speeds_m_s(waypoints_m, speeds_m_s, wind)
        T = 2.0 * L / (g_in + g_out)
    t = np.concatenate([np.zeros(T.shape[:-1] + (1,)), np.cumsum(T, axis=-1)], axis=-1)
    return L, T, t


def mean_leg_speeds(waypoints_m: np.ndarray, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lengths, durations and constant speeds ``(n_leg,)`` of legs reaching
    waypoints ``(n_wp, 2)`` at times ``t_s (n_wp,)``: the speed a mission
    commands for each leg so the vehicle keeps the planned times."""
    L = leg_lengths_m(waypoints_m)
    T = np.diff(np.asarray(t_s, dtype=float))
    return L, T, L / T


@dataclass(frozen=True, eq=False)
class Flight:
    """One UAV's flight along ``waypoints_m (n_wp, 2)``; every per-leg array
    has shape ``(n_leg,)``, every per-waypoint array ``(n_wp,)``.

    ``t_s`` is the time at each waypoint (launch at ``t_s[0]``), ``leg_length_m``
    and ``leg_duration_s`` the legs' (``leg_duration_s[k]`` is the law's duration,
    ``t_s`` its running sum); on leg ``k`` the speed starts at ``v_in_m_s[k]``,
    changes at ``accel_m_s2[k]`` for ``ramp_s[k]`` seconds (``inf``: the whole
    leg) and then holds ``v_cruise_m_s[k]``.  ``v_end_m_s`` is the speed at
    arrival; ``alt_m`` optional altitudes at the waypoints (linear along legs).
    """

    waypoints_m: np.ndarray
    t_s: np.ndarray
    leg_length_m: np.ndarray
    leg_duration_s: np.ndarray
    v_in_m_s: np.ndarray
    accel_m_s2: np.ndarray
    ramp_s: np.ndarray
    v_cruise_m_s: np.ndarray
    v_end_m_s: float
    alt_m: np.ndarray | None = None

    @property
    def n_leg(self) -> int:
        return int(self.leg_length_m.size)

    @property
    def arrival_s(self) -> float:
        return float(self.t_s[-1])

    # ------------------------------------------------------------ speed laws
    @classmethod
    def ramp(cls, waypoints_m: np.ndarray, speeds_m_s: np.ndarray, *, alt_m: np.ndarray | None = None,
             timing: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
             wind: UniformWind | None = None) -> "Flight":
        """The paper's law: ``speeds_m_s (n_wp,)`` at the waypoints, linear in
        time along each leg.  ``timing``: ``(lengths, durations, t_s)`` of
        :func:`ramp_times_s` when already computed.  With ``wind`` the speeds
        are airspeeds and the ground speed ramps along each leg between the
        ground speeds of its end airspeeds (:func:`ramp_ground_speeds_m_s`)."""
        wp = np.asarray(waypoints_m, dtype=float)
        v = np.asarray(speeds_m_s, dtype=float)
        wind = as_wind(wind)
        if wind is not None:
            g_in, g_out = ramp_ground_speeds_m_s(wp, v, wind)
            L = leg_lengths_m(wp)
            T = 2.0 * L / (g_in + g_out)
            t = np.concatenate([[0.0], np.cumsum(T)])
            ok = T > 0
            acc = np.where(ok, (g_out - g_in) / np.where(ok, T, 1.0), 0.0)
            return cls(wp, t, L, T, g_in, acc, np.full(L.shape, np.inf), g_out, float(g_out[-1]),
                       None if alt_m is None else np.asarray(alt_m, dtype=float))
        L, T, t = ramp_times_s(wp, v) if timing is None else timing
        ok = T > 0
        acc = np.where(ok, (v[1:] - v[:-1]) / np.where(ok, T, 1.0), 0.0)
        return cls(wp, t, L, T, v[:-1].copy(), acc, np.full(L.shape, np.inf), v[1:].copy(), float(v[-1]),
                   None if alt_m is None else np.asarray(alt_m, dtype=float))

    @classmethod
    def constant(cls, waypoints_m: np.ndarray, leg_speeds_m_s: np.ndarray, *, v_start_m_s: float | None = None,
                 accel_limit_m_s2: float | None = None, wind: UniformWind | None = None,
                 alt_m: np.ndarray | None = None, who: str = "flight") -> "Flight":
        """The missions' law: leg ``k`` at ``leg_speeds_m_s[k]`` (an airspeed;
        the ground speed along the leg with ``wind``; ``who`` names the flight
        in a :class:`~uavmission.errors.WindError`), entered at
        ``accel_limit_m_s2`` (None: at once) from the speed in force
        (``v_start_m_s`` at launch, default the first leg's)."""
        wp = np.asarray(waypoints_m, dtype=float)
        L = leg_lengths_m(wp)
        wind = as_wind(wind)
        if wind is None:
            vc_all = np.asarray(leg_speeds_m_s, dtype=float)
        else:  # airspeeds: the ground speed on each leg's track, or a WindError naming the leg
            vc_all = check_airspeeds(who, np.asarray(leg_speeds_m_s, dtype=float), *wind.leg_components(wp), wind)
        a_lim = np.inf if accel_limit_m_s2 is None else float(accel_limit_m_s2)
        v = float(vc_all[0]) if v_start_m_s is None else float(v_start_m_s)
        n = L.size
        T, v_in, acc, tr_all, vcr = (np.empty(n) for _ in range(5))
        for k in range(n):
            vc = float(vc_all[k])
            if a_lim == np.inf:
                v = vc  # an instant change: the leg starts at its own speed
            s = 1.0 if vc > v else -1.0
            tr = 0.0 if a_lim == np.inf else abs(vc - v) / a_lim
            dr = 0.5 * (v + vc) * tr
            if dr <= L[k]:
                T[k] = tr + (L[k] - dr) / vc
                v_out = vc
            else:  # the leg ends during the speed change
                disc = max(v * v + 2.0 * s * a_lim * L[k], 0.0)
                T[k] = tr = (np.sqrt(disc) - v) / (s * a_lim)
                v_out = v + s * a_lim * tr
            v_in[k], acc[k], tr_all[k], vcr[k] = v, (0.0 if a_lim == np.inf else s * a_lim), tr, vc
            v = v_out
        t = np.concatenate([[0.0], np.cumsum(T)])
        return cls(wp, t, L, T, v_in, acc, tr_all, vcr, float(v),
                   None if alt_m is None else np.asarray(alt_m, dtype=float))

    def mean_speeds(self) -> "Flight":
        """The same legs and waypoint times, each leg flown at one constant
        speed, its mean ``L / T`` (what the mission's DO_CHANGE_SPEED holds):
        it reaches every waypoint when this flight does, but lies up to
        ``|v_b − v_a| T / 8`` along the leg from a ramp."""
        T, L = self.leg_duration_s, self.leg_length_m
        ok = T > 0
        v = np.where(ok, L / np.where(ok, T, 1.0), self.v_in_m_s)
        return Flight(self.waypoints_m, self.t_s, L, T, v, np.zeros_like(v), np.zeros_like(v), v,
                      self.v_end_m_s, self.alt_m)

    # ------------------------------------------------------------ positions
    def leg_at(self, t_s: np.ndarray, *, arriving: bool = False) -> np.ndarray:
        """Leg flown at times ``t_s (m,)``; a time on a waypoint belongs to the
        leg leaving it (``arriving``: the leg ending there)."""
        side = "left" if arriving else "right"
        return np.clip(np.searchsorted(self.t_s, t_s, side=side) - 1, 0, self.n_leg - 1)

    def sample(self, t_s: np.ndarray, *, arriving: bool = False) -> dict[str, np.ndarray]:
        """Position and speed at times ``t_s (m,)`` before arrival: columns
        ``t_s, east_m, north_m, speed_m_s, leg`` (and ``alt_m``), each ``(m,)``."""
        t = np.asarray(t_s, dtype=float)
        leg = self.leg_at(t, arriving=arriving)
        tau = t - self.t_s[leg]
        if arriving:
            tau = np.clip(tau, 0.0, self.leg_duration_s[leg])
        v_in, a, vc = self.v_in_m_s[leg], self.accel_m_s2[leg], self.v_cruise_m_s[leg]
        t1 = np.minimum(tau, self.ramp_s[leg])  # the time spent changing speed
        s = v_in * t1 + 0.5 * a * t1 * t1 + vc * (tau - t1)
        length = self.leg_length_m[leg]
        frac = np.where(length > 0, s / np.where(length > 0, length, 1.0), 0.0)
        if arriving:
            frac = np.clip(frac, 0.0, 1.0)
        wp = self.waypoints_m
        out = {"t_s": t,
               "east_m": wp[leg, 0] + frac * (wp[leg + 1, 0] - wp[leg, 0]),
               "north_m": wp[leg, 1] + frac * (wp[leg + 1, 1] - wp[leg, 1]),
               "speed_m_s": v_in + a * t1, "leg": leg}
        if self.alt_m is not None:
            out["alt_m"] = self.alt_m[leg] + frac * (self.alt_m[leg + 1] - self.alt_m[leg])
        return out

    def track(self, dt_s: float, *, waypoint_rows: bool = False) -> dict[str, np.ndarray]:
        """Rows at ``t = k · dt_s`` while flying, plus one at the exact arrival
        (at the target, leg ``n_leg``, speed ``v_end_m_s``); ``waypoint_rows``
        adds a row at every waypoint's time (on the leg arriving there)."""
        arrival = self.arrival_s
        t = np.arange(int(np.floor(arrival / dt_s)) + 1) * dt_s
        t = t[t < arrival]
        if waypoint_rows:
            t = np.unique(np.concatenate([t, self.t_s[:-1]]))
        rows = self.sample(t, arriving=waypoint_rows)
        end = {"t_s": arrival, "east_m": self.waypoints_m[-1, 0], "north_m": self.waypoints_m[-1, 1],
               "speed_m_s": self.v_end_m_s, "leg": self.n_leg}
        if self.alt_m is not None:
            end["alt_m"] = self.alt_m[-1]
        return {k: np.concatenate([v, [end[k]]]) for k, v in rows.items()}
