"""One batch of team flights in fast time, vectorised across runs: :func:`fly_batch`.

Every state is an array ``(R, J)`` (runs × UAVs).  The vehicle follows the
rules of :class:`uavmission.vehicles.flying.PointMass` (the loopback
ArduPlane the coordinator's tests fly):

* towards the current waypoint with the heading crabbed into the wind so the
  ground track points at it, the heading turning at most the turn rate;
* the airspeed follows its target as a first-order lag (here with a
  tracking bias added to the target);
* a waypoint is reached within the acceptance radius or once past the line
  through it square to the leg (ArduPlane's ``verify_nav_wp``); the next leg
  begins with the mission's own DO_CHANGE_SPEED (the manifest's
  ``leg_speeds_m_s``); a ground-speed command (type 1) is turned into the
  airspeed that flies it on the current course, as ``PointMass._set_speed`` does.

Unlike ``PointMass`` the switch costs no time (it spends two 0.05 s
sub-steps on the mission items at each waypoint; ArduPlane does not), and
the heading is kept as a unit vector (the same turns, no trigonometry).
After the target item the vehicle flies to the mission's run-out waypoint
(``missions.build``: on the final leg's line beyond the target; the
manifest's ``run_out_m``), then on along its ground track, until it is past
its closest approach to the target point: that instant (interpolated within
the step) is its **arrival**, as ``coordinate`` measures it.  A UAV
released late (its start skew) waits at its start, moves for the part of the
step after its release, and counts in the separations from the start.

With the coordinator, every ``tick_s`` from the team's start (t = 0): the
telemetry (quantised as GLOBAL_POSITION_INT and VFR_HUD carry it) feeds the
:class:`~uavmission.coordinate.schedule.WindEstimator`'s smoothing, the
common arrival is chosen and each UAV gets its command when
``coordinate.live._decide`` would send it (a new leg at once, else at most
once per ``period_s`` and a change of ``min_change_m_s``), all from
:class:`~.law.Law`.

Per run: the arrival spread, the smallest pair distance outside the final
approach's exemption (``flight.pair_separations``' rule: a pair is exempt
while a UAV is inside the terminal zone on its last leg; only while both
fly), the smallest vertical clearance over the highest terrain of the cell
below (off the map: −inf, as the planner counts it an obstacle), and whether
the speed flown (airspeed for fixed wing, ground speed otherwise) stayed in
the profile's limits (± validate's ``speed_tolerance_m_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..coordinate.live import CoordinatorSettings
from .config import SweepConfig
from .draws import Draws
from .law import Law, common_arrival, norm, row_any, row_min
from .team import Team

__all__ = ["fly_batch", "RUN_FIELDS"]

#: The per-run results :func:`fly_batch` returns (besides the per-UAV arrivals).
RUN_FIELDS = ("spread_s", "min_separation_m", "min_clearance_m", "speed_ok", "all_arrived", "commands", "saturated")


@dataclass
class _State:
    e: np.ndarray
    n: np.ndarray
    hx: np.ndarray       # heading as a unit vector (east, north): sin and cos of the heading clockwise from north
    hy: np.ndarray
    va: np.ndarray
    va_cmd: np.ndarray
    ge: np.ndarray
    gn: np.ndarray
    k: np.ndarray        # leg flown; n_leg once the target is reached
    wpx: np.ndarray      # the waypoint flown to (the end of leg k; the target once past it)
    wpy: np.ndarray
    prev_e: np.ndarray
    prev_n: np.ndarray
    done: np.ndarray     # past the closest approach to the target
    ca_d: np.ndarray
    ca_t: np.ndarray
    clear_min: np.ndarray    # (R,)
    sep_min: np.ndarray      # (R,)
    speed_ok: np.ndarray     # (R,)

    @property
    def heading_rad(self) -> np.ndarray:
        return np.arctan2(self.hx, self.hy)

    def take(self, rows: np.ndarray) -> "_State":
        return _State(**{f.name: getattr(self, f.name)[rows] for f in fields(self)})


def _airspeed_for(speed, speed_type, ge, gn, hx, hy, we, wn):
    """``PointMass._set_speed``: a ground speed (type 1) as the airspeed that flies it on the current course."""
    if not np.any(speed_type == 1):
        return speed
    g = norm(ge, gn)
    moving = g > 0
    sx = np.where(moving, ge / np.where(moving, g, 1.0), hx)  # sin and cos of the course
    sy = np.where(moving, gn / np.where(moving, g, 1.0), hy)
    along = we * sx + wn * sy
    cross = we * sy - wn * sx
    return np.where(speed_type == 1, norm(np.maximum(speed - along, 0.1), cross), speed)


def _want_heading(dx, dy, va, we, wn):
    """``PointMass._fly``'s heading, ``course − asin(cross / va)``, as a unit vector (no trigonometry)."""
    inv = 1.0 / np.maximum(norm(dx, dy), 1e-9)  # the waypoint is never under it: it is reached first
    cx, cy = dx * inv, dy * inv
    s = np.minimum(np.maximum((we * cy - wn * cx) / np.maximum(va, 1e-3), -1.0), 1.0)
    cb = np.sqrt(1.0 - s * s)
    return cx * cb - cy * s, cy * cb + cx * s


def _initial(team: Team, d: Draws) -> _State:
    R, J = d.skew_s.shape
    p0 = team.points_m[:, 0]
    e = np.broadcast_to(p0[:, 0], (R, J)).copy()
    n = np.broadcast_to(p0[:, 1], (R, J)).copy()
    we, wn = d.wind_e_m_s[:, None], d.wind_n_m_s[:, None]
    p1 = team.points_m[:, 1]
    va0 = np.broadcast_to(team.leg_speeds_m_s[:, 0], (R, J)).copy()
    hx, hy = _want_heading(p1[:, 0] - e, p1[:, 1] - n, va0, we, wn)
    va_cmd = _airspeed_for(va0, team.speed_type, va0 * hx + we, va0 * hy + wn, hx, hy, we, wn)
    va = va_cmd + d.bias_m_s
    return _State(e=e, n=n, hx=hx, hy=hy, va=va, va_cmd=va_cmd, ge=va * hx + we, gn=va * hy + wn,
                  k=np.zeros((R, J), dtype=np.int64), wpx=np.broadcast_to(p1[:, 0], (R, J)).copy(),
                  wpy=np.broadcast_to(p1[:, 1], (R, J)).copy(), prev_e=e.copy(), prev_n=n.copy(),
                  done=np.zeros((R, J), dtype=bool), ca_d=np.full((R, J), np.inf), ca_t=np.full((R, J), np.nan),
                  clear_min=np.full(R, np.inf), sep_min=np.full(R, np.inf), speed_ok=np.ones(R, dtype=bool))


@dataclass(frozen=True)
class _Step:
    """What one step of length ``dt_e`` ``(R, J)`` needs beyond the state: the turn limit's
    cosine and sine and the airspeed lag's gain (computed once for full steps)."""

    dt_e: np.ndarray
    cos_lim: np.ndarray
    sin_lim: np.ndarray
    gain: np.ndarray

    @classmethod
    def of(cls, d: Draws, dt_e) -> "_Step":
        lim = np.radians(d.turn_deg_s) * dt_e
        return cls(dt_e, np.cos(lim), np.sin(lim), 1.0 - np.exp(-dt_e / d.tau_s))


def _move(team: Team, d: Draws, s: _State, st: _Step, we, wn) -> None:
    """``PointMass._fly``: steer, lag the airspeed, move."""
    wx, wy = _want_heading(s.wpx - s.e, s.wpy - s.n, s.va, we, wn)
    sin_t = wx * s.hy - wy * s.hx          # sin and cos of the turn asked for
    cos_t = wy * s.hy + wx * s.hx
    within = cos_t >= st.cos_lim
    sl = np.copysign(st.sin_lim, sin_t)    # turn towards it at the limit
    s.hx, s.hy = (np.where(within, wx, s.hx * st.cos_lim + s.hy * sl),
                  np.where(within, wy, s.hy * st.cos_lim - s.hx * sl))
    s.va = s.va + (s.va_cmd + d.bias_m_s - s.va) * st.gain
    s.ge = s.va * s.hx + we
    s.gn = s.va * s.hy + wn
    s.e = s.e + s.ge * st.dt_e
    s.n = s.n + s.gn * st.dt_e


def _reach(team: Team, d: Draws, s: _State, we, wn) -> None:
    """``MissionFollower._reached`` and the next leg's DO_CHANGE_SPEED; past the target the run-out
    waypoint (no speed item of its own), then on along the ground track."""
    # Past the last waypoint the one flown to is 1e7 m ahead: never reached, so no mask is needed.
    de, dn = s.wpx - s.e, s.wpy - s.n
    le, ln = s.wpx - s.prev_e, s.wpy - s.prev_n
    hit = (de * de + dn * dn <= d.accept_m * d.accept_m) | (le * de + ln * dn < 0)  # in the circle | past the line
    r, c = np.nonzero(hit)
    if not r.size:
        return
    s.k[r, c] += 1
    s.prev_e[r, c] = s.wpx[r, c]
    s.prev_n[r, c] = s.wpy[r, c]
    k = s.k[r, c]
    nl = team.n_leg[c]
    nxt = team.points_m[c, np.minimum(k + 1, nl)]
    nxt = np.where((k == nl)[:, None], team.run_out_point_m[c], nxt)
    on = k >= team.last_wp[c]  # nothing left to fly to: a point far ahead on the ground track
    g = np.maximum(norm(s.ge[r, c], s.gn[r, c]), 1e-9)
    s.wpx[r, c] = np.where(on, s.e[r, c] + 1e7 * s.ge[r, c] / g, nxt[:, 0])
    s.wpy[r, c] = np.where(on, s.n[r, c] + 1e7 * s.gn[r, c] / g, nxt[:, 1])
    new_leg = k < nl
    mission = team.leg_speeds_m_s[c, np.minimum(k, team.leg_speeds_m_s.shape[1] - 1)]
    cmd = _airspeed_for(mission, team.speed_type[c], s.ge[r, c], s.gn[r, c], s.hx[r, c], s.hy[r, c],
                        we[r, 0], wn[r, 0])
    s.va_cmd[r, c] = np.where(new_leg, cmd, s.va_cmd[r, c])


def _closest(team: Team, s: _State, e0, n0, t0_e, dt_e) -> None:
    """The closest approach to the target on the step's segment, on the last leg or after it."""
    f = np.flatnonzero((s.k >= team.n_leg[None, :] - 1) & ~s.done)  # flat indices: cheaper than (row, col)
    if not f.size:
        return
    tx, ty = team.target_m
    a_e, a_n = e0.ravel()[f], n0.ravel()[f]
    b_e, b_n = s.e.ravel()[f], s.n.ravel()[f]
    se, sn = b_e - a_e, b_n - a_n
    ll = se * se + sn * sn
    u = np.minimum(np.maximum(((tx - a_e) * se + (ty - a_n) * sn) / np.where(ll > 0, ll, 1.0), 0.0), 1.0)
    dist = norm(a_e + u * se - tx, a_n + u * sn - ty)
    ca_d, ca_t, done = s.ca_d.ravel(), s.ca_t.ravel(), s.done.ravel()  # views: written in place
    better = dist < ca_d[f]
    fb = f[better]
    ca_d[fb] = dist[better]
    ca_t[fb] = t0_e.ravel()[fb] + u[better] * dt_e.ravel()[fb]
    # Receding (by a millimetre: a + 1 * (b - a) is not b to the last bit) once the target is behind.
    past = norm(b_e - tx, b_n - ty) > ca_d[f] + 1e-3
    done[f[past & (s.k.ravel()[f] >= team.n_leg[f % team.n_uav])]] = True


def _separation(team: Team, s: _State, flying: np.ndarray, pairs) -> None:
    """The smallest pair distance outside the final approach's exemption, while both fly."""
    pa, pb = pairs
    if not pa.size:
        return
    dist2 = (s.e[:, pa] - s.e[:, pb]) ** 2 + (s.n[:, pa] - s.n[:, pb]) ** 2
    r_t2 = (s.e - team.target_m[0]) ** 2 + (s.n - team.target_m[1]) ** 2
    zone = (r_t2 < team.terminal_radius_m ** 2) & (s.k >= team.n_leg[None, :] - 1)
    counted = flying[:, pa] & flying[:, pb] & ~zone[:, pa] & ~zone[:, pb]
    s.sep_min = np.minimum(s.sep_min, np.sqrt(row_min(np.where(counted, dist2, np.inf))))


def _clearance(team: Team, s: _State, flying: np.ndarray) -> None:
    """Height above the highest terrain of the cell below (off the map: -inf)."""
    cell = team.terrain_cell_m
    col = np.floor((s.e - team.terrain_east0_m) / cell).astype(np.int64)
    row = np.floor((s.n - team.terrain_north0_m) / cell).astype(np.int64)
    ny, nx = team.terrain_top_m.shape
    inside = (col >= 0) & (col < nx) & (row >= 0) & (row < ny)
    top = np.where(inside, team.terrain_top_m[np.clip(row, 0, ny - 1), np.clip(col, 0, nx - 1)], np.inf)
    clear = np.where(flying, team.alt_m[None, :] - top, np.inf)
    s.clear_min = np.minimum(s.clear_min, row_min(clear))


def _speeds(team: Team, s: _State, in_air: np.ndarray) -> None:
    """The speed flown against the profile's limits (airspeed; ground speed for a type-1 vehicle)."""
    flown = np.where(team.speed_type[None, :] == 1, norm(s.ge, s.gn), s.va) if np.any(team.speed_type == 1) else s.va
    tol = team.speed_tolerance_m_s
    bad = in_air & ((flown < team.speed_min_m_s - tol) | (flown > team.speed_max_m_s + tol))
    s.speed_ok &= ~row_any(bad)


def terrain_every(team: Team, cfg: SweepConfig) -> int:
    """Steps between terrain samples: half a cell at the fastest ground speed (validate densifies so)."""
    fastest = float(team.speed_max_m_s.max()) + cfg.wind_speed_m_s.hi + 4.0 * cfg.gust_sigma_m_s.hi + 1.0
    return max(1, int(0.5 * team.terrain_cell_m / (fastest * cfg.step_s)))


def _subset(d: Draws, rows: np.ndarray) -> Draws:
    return Draws(**{f.name: getattr(d, f.name)[rows] for f in fields(d)})


class _Out:
    """The batch's results, filled in as runs finish (rows leave the arrays flown)."""

    def __init__(self, R: int, J: int):
        self.sep = np.full(R, np.inf)
        self.clear = np.full(R, np.inf)
        self.speed_ok = np.ones(R, dtype=bool)
        self.done = np.zeros((R, J), dtype=bool)
        self.ca_t = np.full((R, J), np.nan)
        self.sent = np.zeros(R, dtype=np.int64)
        self.saturated = np.zeros(R, dtype=bool)

    def put(self, rows, s: _State, co) -> None:
        self.sep[rows], self.clear[rows], self.speed_ok[rows] = s.sep_min, s.clear_min, s.speed_ok
        self.done[rows], self.ca_t[rows] = s.done, s.ca_t
        if co is not None:
            self.sent[rows], self.saturated[rows] = co.sent.sum(axis=1), co.saturated.any(axis=1)

    def result(self) -> dict[str, np.ndarray]:
        arrival = np.where(self.done, self.ca_t, np.nan)
        arrived = self.done.all(axis=1)
        with np.errstate(invalid="ignore"):
            spread = np.where(arrived, np.max(np.where(self.done, arrival, -np.inf), axis=1)
                              - np.min(np.where(self.done, arrival, np.inf), axis=1), np.inf)
        return {"spread_s": spread, "min_separation_m": self.sep, "min_clearance_m": self.clear,
                "speed_ok": self.speed_ok, "all_arrived": arrived, "commands": self.sent,
                "saturated": self.saturated, "arrival_s": arrival}


#: Steps between looks for finished runs, and the share of them that makes the arrays shrink.
_COMPACT_EVERY, _COMPACT_SHARE = 25, 0.15


def fly_batch(team: Team, law: Law, cfg: SweepConfig, d: Draws, coordinator: bool,
              gusts: np.random.SeedSequence) -> dict[str, np.ndarray]:
    """Fly one batch; per-run results ``(R,)`` (:data:`RUN_FIELDS`) and ``arrival_s`` ``(R, J)``."""
    R, J = d.skew_s.shape
    dt = cfg.step_s
    s = _initial(team, d)
    out = _Out(R, J)
    rows = np.arange(R)  # the runs still flown: row i of the arrays is run rows[i] of the batch
    pairs = np.triu_indices(J, 1)
    i0 = int(math.ceil(max(0.0, -float(d.skew_s.min(initial=0.0))) / dt - 1e-9))  # steps before t = 0
    tick = int(round(cfg.tick_s / dt))
    every = terrain_every(team, cfg)
    g_rng = np.random.default_rng(gusts)
    phi = math.exp(-dt / cfg.gust_tau_s)
    sig_all = d.gust_sigma_m_s[:, None]
    gusty = bool(np.any(sig_all > 0))
    g_all = sig_all * g_rng.standard_normal((R, 2))  # stationary from the start; every run's, always
    co = _Coordinator(team, law, R, cfg) if coordinator else None
    full = _Step.of(d, np.full((R, J), dt))
    i = 0
    while True:
        t = (i - i0) * dt
        if t > team.deadline_s or not rows.size:
            break
        g = g_all[rows] if rows.size < R else g_all
        we = d.wind_e_m_s[:, None] + g[:, :1]
        wn = d.wind_n_m_s[:, None] + g[:, 1:]
        if co is not None and t >= 0 and (i - i0) % tick == 0:
            co.tick(t, s, d.skew_s <= t, we, wn)
        released = d.skew_s <= t + dt
        st = full if released.all() else _Step.of(d, np.where(released, np.minimum(t + dt - d.skew_s, dt), 0.0))
        e0, n0 = s.e, s.n
        _move(team, d, s, st, we, wn)
        _closest(team, s, e0, n0, t + dt - st.dt_e, st.dt_e)
        _reach(team, d, s, we, wn)
        flying = ~s.done
        _separation(team, s, flying, pairs)
        if i % every == 0:
            _clearance(team, s, flying)
        _speeds(team, s, released & flying)
        if gusty:
            g_all = g_all * phi + sig_all * math.sqrt(1.0 - phi * phi) * g_rng.standard_normal((R, 2))
        i += 1
        if i % _COMPACT_EVERY == 0:
            fin = s.done.all(axis=1)
            if fin.sum() >= max(1, _COMPACT_SHARE * rows.size):
                _clearance(team, s, flying)
                out.put(rows[fin], s.take(fin), None if co is None else co.take(fin))
                keep = ~fin
                rows, s, d, full = rows[keep], s.take(keep), _subset(d, keep), _subset_step(full, keep)
                if co is not None:
                    co = co.take(keep)
    _clearance(team, s, ~s.done)
    out.put(rows, s, co)
    return out.result()


def _subset_step(st: _Step, rows) -> _Step:
    return _Step(st.dt_e[rows], st.cos_lim[rows], st.sin_lim[rows], st.gain[rows])


class _Coordinator:
    """``coordinate.live``'s loop state per (run, UAV), and one tick of it."""

    def __init__(self, team: Team, law: Law, R: int, cfg: SweepConfig):
        J = team.n_uav
        self.team, self.law = team, law
        self.settings = CoordinatorSettings(period_s=cfg.period_s, min_change_m_s=cfg.min_change_m_s)
        self.leg_commanded = np.full((R, J), -1, dtype=np.int64)
        self.last_sent = np.full((R, J), np.nan)
        self.last_at = np.full((R, J), -np.inf)
        self.sent = np.zeros((R, J), dtype=np.int64)
        self.saturated = np.zeros((R, J), dtype=bool)
        # WindEstimator per (run, UAV): the smoothed vector, samples seen, last sample time.
        self.est_e = np.zeros((R, J))
        self.est_n = np.zeros((R, J))
        self.samples = np.zeros((R, J), dtype=np.int64)
        self.last_t: float | None = None  # the previous tick (every UAV reporting was sampled then)
        pw = team.planned_wind
        self.prior = (0.0, 0.0, False) if pw is None else (pw[0], pw[1], True)
        self.tau_s = 8.0       # WindEstimator's defaults
        self.min_samples = 3
        self.jj = np.broadcast_to(np.arange(J)[None, :], (R, J))

    def take(self, rows) -> "_Coordinator":
        new = object.__new__(_Coordinator)
        new.__dict__.update({k: (v[rows] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})
        return new

    def _commanded(self, s: _State) -> np.ndarray:
        """``live._decide``: on a coordinated leg, or past the target item with a run-out while
        not yet over the target (along the final leg)."""
        team = self.team
        J = team.n_uav
        a, b = team.points_m[np.arange(J), team.n_leg - 1], team.points_m[np.arange(J), team.n_leg]
        dd = b - a
        f = ((s.e - a[:, 0]) * dd[:, 0] + (s.n - a[:, 1]) * dd[:, 1]) / np.maximum((dd * dd).sum(axis=1), 1e-12)
        return (s.k < team.n_leg[None, :]) | ((team.run_out_m[None, :] > 0) & (f < 1.0))

    def _estimate(self, t: float, s: _State, live: np.ndarray) -> None:
        """``WindEstimator.update`` with what GLOBAL_POSITION_INT and VFR_HUD carry (cm/s, centidegrees, float32)."""
        ge = np.round(s.ge * 100.0) / 100.0
        gn = np.round(s.gn * 100.0) / 100.0
        hdg = (np.round(np.degrees(s.heading_rad) % 360.0 * 100).astype(np.int64) % 36000) / 100.0
        va = s.va.astype(np.float32).astype(float)
        h = np.radians(hdg)
        we, wn = ge - va * np.sin(h), gn - va * np.cos(h)
        first = live & (self.samples == 0)
        later = live & (self.samples > 0)
        # A UAV reports from its release to its arrival without a gap: every earlier sample of one
        # seen before was taken at the previous tick, so the smoothing's gain is one number.
        a = 0.0 if self.last_t is None else 1.0 - math.exp(-max(t - self.last_t, 0.0) / self.tau_s)
        self.est_e = np.where(first, we, np.where(later, self.est_e + a * (we - self.est_e), self.est_e))
        self.est_n = np.where(first, wn, np.where(later, self.est_n + a * (wn - self.est_n), self.est_n))
        self.last_t = t
        self.samples = self.samples + live

    def tick(self, t: float, s: _State, released: np.ndarray, we_true, wn_true) -> None:
        team, law, st = self.team, self.law, self.settings
        active = released & ~s.done  # live._common_arrival: every UAV heard that has not arrived
        self._estimate(t, s, active)
        known = self.samples >= self.min_samples
        we = np.where(known, np.round(self.est_e, 3), self.prior[0])
        wn = np.where(known, np.round(self.est_n, 3), self.prior[1])
        windy = known | self.prior[2]
        idx = np.nonzero(active)
        early = np.zeros(active.shape)
        late = np.zeros(active.shape)
        if not idx[0].size:
            return
        prep = law.prepare(self.jj[idx], s.e[idx], s.n[idx], s.k[idx], we[idx], wn[idx], windy[idx])
        tt = np.full(idx[0].size, t)
        win = law.window_of(prep, tt)
        early[idx], late[idx] = win
        T = common_arrival(law, t, active, early, late)
        new_leg = self.leg_commanded != s.k
        due = t - self.last_at >= st.period_s
        want = ((new_leg | due) & self._commanded(s))[idx]
        if not want.any():
            return
        ask = (idx[0][want], idx[1][want])
        sub = tuple(x[want] for x in prep[:2]) + (tuple(x[want] for x in prep[2]), tuple(x[want] for x in prep[3]))
        speed, _, sat = law.command_of(sub, tt[want], T[ask[0]], (win[0][want], win[1][want]))
        last = self.last_sent[ask]
        changed = np.isnan(last) | (np.abs(speed - last) >= st.min_change_m_s)
        send = new_leg[ask] | (due[ask] & changed)
        r, c = ask[0][send], ask[1][send]
        sp = speed[send]
        self.saturated[r, c] |= sat[send]
        self.leg_commanded[r, c] = s.k[r, c]
        self.last_sent[r, c] = sp
        self.last_at[r, c] = t
        self.sent[r, c] += 1
        va = _airspeed_for(sp, team.speed_type[c], s.ge[r, c], s.gn[r, c], s.hx[r, c], s.hy[r, c], we_true[r, 0],
                          wn_true[r, 0])
        s.va_cmd[r, c] = va
