"""The live coordinator's control law, vectorised across runs.

:class:`Law` computes, for ``M`` (run, UAV) elements at once, what
:meth:`uavmission.coordinate.schedule.UavSchedule.command` and
:meth:`~uavmission.coordinate.schedule.UavSchedule.window` compute for one:
the same steps in the same order (the remaining legs, the schedule kept to
the end of the current leg when it can be, else the one common fraction of
the way to the speed limits that arrives on time), written on arrays ``(M,)``
and ``(M, L)``.  Where ``UavSchedule`` bisects 40 times for that fraction,
this finds the same root (to 2^-40) in closed form on the last leg, else by
regula falsi between the breaks of the arrival time (:meth:`Law._root`).  ``tests/test_sweep.py`` checks it against ``UavSchedule``
on random states, to 1e-9, so it stays the same law; a change to
``schedule.py`` that this module does not follow fails there.

:func:`common_arrival` is ``coordinate.live._common_arrival`` over ``(R, J)``.
"""

from __future__ import annotations

import numpy as np

from .team import Team

__all__ = ["Law", "common_arrival", "row_sum", "row_min", "row_max", "row_any", "norm"]


# numpy reduces along a short last axis (a few legs, a few UAVs) about twenty times slower than it
# adds columns; these add them one by one, in the order np.sum does below eight terms, so the
# results are np.sum's bit for bit (and the same on every machine: no BLAS, no libm hypot).
def row_sum(a: np.ndarray) -> np.ndarray:
    """``np.sum(a, axis=-1)`` for a short last axis."""
    out = a[..., 0] + 0.0
    for i in range(1, a.shape[-1]):
        out = out + a[..., i]
    return out


def row_min(a: np.ndarray) -> np.ndarray:
    out = a[..., 0]
    for i in range(1, a.shape[-1]):
        out = np.minimum(out, a[..., i])
    return out


def row_max(a: np.ndarray) -> np.ndarray:
    out = a[..., 0]
    for i in range(1, a.shape[-1]):
        out = np.maximum(out, a[..., i])
    return out


def row_any(a: np.ndarray) -> np.ndarray:
    out = a[..., 0]
    for i in range(1, a.shape[-1]):
        out = out | a[..., i]
    return out


def norm(x, y):
    """``sqrt(x² + y²)``: np.hypot's value to an ulp, at a third of its time, correctly rounded everywhere."""
    return np.sqrt(x * x + y * y)

_BISECTIONS = 40  # UavSchedule.command's: the most halvings of a bracket _root makes (twice, at worst)


class Law:
    """The schedules of a :class:`Team` as arrays, and the law on them."""

    def __init__(self, team: Team):
        s0 = team.schedules
        self.J = len(s0)
        L = team.points_m.shape[1] - 1
        self.L = L
        self.pts = team.points_m                      # (J, L+1, 2)
        self.t_s = team.t_s                           # (J, L+1)
        self.n_leg = team.n_leg                       # (J,)
        d = np.diff(self.pts, axis=1)                 # (J, L, 2)
        length = np.hypot(d[..., 0], d[..., 1])
        self.leg_len = length                         # (J, L); 0 on padding
        real = np.arange(L)[None, :] < self.n_leg[:, None]
        dt = np.diff(self.t_s, axis=1)
        self.leg_gs = np.where(real, length / np.where(real, dt, 1.0), 1.0)  # planned ground speeds, 1 on padding
        ok = length > 0
        safe = np.where(ok, length, 1.0)
        self.ue = np.where(ok, d[..., 0] / safe, 0.0)
        self.un = np.where(ok, d[..., 1] / safe, 0.0)
        self.ok = ok
        self.real = real
        self.lo = np.array([s.speed_min_m_s for s in s0])
        self.hi = np.array([s.speed_max_m_s for s in s0])
        self.airspeed = np.array([s.airspeed for s in s0])
        self.r = np.array([s.acceptance_radius_m for s in s0])          # where the autopilot switches legs
        self.offset = np.array([s.arrival_offset_m for s in s0])        # the arrival this far before the target
        self.reported_s = np.array([s.reported_arrival_s() for s in s0])  # (J,)
        self.planned_T = float(np.mean(self.reported_s))
        self._tables()

    def _tables(self) -> None:
        """Per (UAV, leg flown): the planned lengths still to fly after that leg (the last to the
        arrival, :attr:`UavSchedule.arrival_offset_m` before the target) ``(J, L, L)``, and where the leg flown itself is (one-hot)."""
        J, L = self.J, self.L
        rem = np.zeros((J, L, L))
        for jj in range(J):
            nl = int(self.n_leg[jj])
            for k in range(nl):
                row = np.where(np.arange(L) > k, self.leg_len[jj], 0.0)
                row[nl:] = 0.0
                if nl - 1 > k:
                    row[nl - 1] = max(row[nl - 1] - self.offset[jj], 0.0)
                rem[jj, k] = row
        self.rem = rem
        self.eye = np.eye(L)
        self.notok = (~self.ok).astype(float)

    # ------------------------------------------------------------ UavSchedule._remaining_legs
    def _legs(self, j, e, n, k, we, wn, windy):
        """``(lengths, along, cross, planned, first)`` of elements ``(M,)``: legs
        ``(M, L)`` (0 before ``k`` and on padding), ``first`` the straight
        distance to the end of leg ``k``."""
        end = self.pts[j, k + 1]                                       # (M, 2)
        first = norm(end[:, 0] - e, end[:, 1] - n)
        is_last = k == self.n_leg[j] - 1
        now = np.where(is_last, np.maximum(first - self.offset[j], 0.0), first)
        lengths = self.rem[j, k] + self.eye[k] * now[:, None]
        gs = self.leg_gs[j]
        wxe, wxn = we[:, None], wn[:, None]
        ue, un = self.ue[j], self.un[j]
        along = wxe * ue + wxn * un                       # 0 on a leg of length 0 (ue = un = 0)
        cross = wxn * ue - wxe * un + self.notok[j] * norm(wxe, wxn)  # all of the wind across it
        use = self.airspeed[j] & windy
        a = gs - along
        with np.errstate(invalid="ignore"):
            va = np.sqrt(a * a + cross * cross)
        va = np.where(a > 0, va, self.lo[j][:, None])      # NaN (no heading flies it): the bottom speed
        if use.all():
            planned = va
        else:
            u = use[:, None]
            planned = np.where(u, va, gs)
            along = np.where(u, along, 0.0)
            cross = np.where(u, cross, 0.0)
        planned = np.minimum(np.maximum(planned, self.lo[j][:, None]), self.hi[j][:, None])
        return lengths, along, cross, planned, first

    # ------------------------------------------------------------ UavSchedule._profile / _arrival
    def _profile(self, j, planned, along, cross, alpha):
        """Speeds ``(M, L)`` moved ``alpha`` ``(M,)`` of the way to the limits, and their ground speeds;
        with ``alpha`` ``(M, B)``, ``(M, B, L)`` (and the legs broadcast)."""
        if alpha.ndim == 2:
            planned, along, cross = planned[:, None], along[:, None], cross[:, None]
            hi, lo, air = self.hi[j][:, None, None], self.lo[j][:, None, None], self.airspeed[j][:, None, None]
        else:
            hi, lo, air = self.hi[j][:, None], self.lo[j][:, None], self.airspeed[j][:, None]
        a = alpha[..., None]
        speed = np.where(a >= 0, planned + a * (hi - planned), planned + a * (planned - lo))
        with np.errstate(invalid="ignore"):
            g = along + np.sqrt(speed * speed - cross * cross)
        g = np.where((np.abs(cross) < speed) & (g > 0), g, np.nan)
        g = np.where(np.isfinite(g) & (g > 0.1), g, 0.1)
        gs = np.where(air, g, speed)
        return speed, gs

    def _arrival(self, j, t, legs, alpha):
        lengths, along, cross, planned = legs[:4]
        gs = self._profile(j, planned, along, cross, alpha)[1]
        if alpha.ndim == 2:
            return t[:, None] + row_sum(lengths[:, None] / gs)
        return t + row_sum(lengths / gs)

    def prepare(self, j, e, n, leg, we, wn, windy):
        """What :meth:`window_of` and :meth:`command_of` share for elements ``(M,)``: the leg
        flown (clipped as ``UavSchedule`` does) and the legs left (``_remaining_legs``)."""
        k = np.minimum(np.maximum(leg, 0), self.n_leg[j] - 1)
        windy = windy & ((we != 0) | (wn != 0))  # UniformWind.calm: no wind at all
        return j, k, (we, wn, windy), self._legs(j, e, n, k, we, wn, windy)

    def _at_limit(self, j, t, legs, top: bool):
        """``_arrival`` at ``alpha = ±1`` (every leg at the top or bottom speed), fewer operations."""
        lengths, along, cross, planned = legs[:4]
        lim = (self.hi if top else self.lo)[j][:, None]
        speed = planned + (lim - planned) if top else planned + -1.0 * (planned - lim)  # as _profile has it
        with np.errstate(invalid="ignore"):
            g = along + np.sqrt(speed * speed - cross * cross)
        g = np.where((np.abs(cross) < speed) & (g > 0.1), g, 0.1)  # NaN compares False: floored too
        gs = np.where(self.airspeed[j][:, None], g, speed)
        return t + row_sum(lengths / gs)

    def window_of(self, prep, t):
        """Earliest and latest arrival (closest approach to the target), each ``(M,)``."""
        j, _, _, legs = prep
        return self._at_limit(j, t, legs, True), self._at_limit(j, t, legs, False)

    def window(self, j, t, e, n, leg, we, wn, windy):
        """:meth:`UavSchedule.window` of every element."""
        return self.window_of(self.prepare(j, e, n, leg, we, wn, windy), t)

    # ------------------------------------------------------------ UavSchedule._keep_schedule
    def _keep(self, j, t, k, wind, shift, legs):
        """``(ok, speed, gs)``: the speed that reaches the end of leg ``k`` at its shifted planned time."""
        we, wn, windy = wind
        first = legs[4]
        r = self.r[j]
        gs_plan = self.leg_gs[j, k]
        to_switch = np.maximum(first - r, 0.0)
        left = self.t_s[j, k + 1] - r / gs_plan + shift - t
        ok = (k < self.n_leg[j] - 1) & (left >= 2.0)
        gs = to_switch / np.where(ok, left, 1.0)
        ue, un, okl = self.ue[j, k], self.un[j, k], self.ok[j, k]
        along = np.where(okl, we * ue + wn * un, 0.0)
        cross = np.where(okl, wn * ue - we * un, norm(we, wn))
        a = gs - along
        with np.errstate(invalid="ignore"):
            va = np.where(a > 0, np.sqrt(a * a + cross * cross), np.nan)
        speed = np.where(self.airspeed[j] & windy, va, gs)
        ok &= np.isfinite(speed) & (self.lo[j] <= speed) & (speed <= self.hi[j])
        return ok, speed, gs

    # ------------------------------------------------------------ UavSchedule.command
    def command(self, j, t, e, n, leg, we, wn, windy, T):
        """``(speed_m_s, ground_speed_m_s, saturated)``, each ``(M,)``: the
        DO_CHANGE_SPEED value of :meth:`UavSchedule.command` for every element.

        ``j`` UAV index, ``t`` plan time, ``e, n`` position, ``leg`` the leg
        flown, ``we, wn`` the wind the law assumes and ``windy`` False where
        it has none (``UavSchedule.command``'s ``wind=None``), ``T`` the
        common arrival (``arrival_s``)."""
        return self.command_of(self.prepare(j, e, n, leg, we, wn, windy), t, T)

    def command_of(self, prep, t, T, window=None):
        """:meth:`command` on prepared elements; ``window``: their :meth:`window_of`, if known."""
        j, k, wind, legs = prep
        ok, speed_keep, gs_keep = self._keep(j, t, k, wind, T - self.reported_s[j], legs)
        speed = speed_keep.copy()
        gs = gs_keep.copy()
        saturated = np.zeros(t.shape, dtype=bool)
        b = np.flatnonzero(~ok)
        if b.size:
            legs_b = tuple(x[b] for x in legs)
            win = self.window_of((j[b], k[b], None, legs_b), t[b]) if window is None else (window[0][b], window[1][b])
            sp, g, sat = self._aim(j[b], t[b], k[b], legs_b, T[b], win)
            speed[b], gs[b], saturated[b] = sp, g, sat
        return speed, gs, saturated

    def _aim(self, j, t, k, legs, T, window):
        """The common fraction of the way to the limits that arrives at ``T`` (``UavSchedule.command``'s
        bisection), and its speed on leg ``k``."""
        T = np.maximum(T, t + 0.5)
        early, late = window
        alpha = np.zeros_like(t)
        sat = np.zeros(t.shape, dtype=bool)
        fast, slow = early >= T, late <= T
        alpha[fast], sat[fast] = 1.0, early[fast] > T[fast] + 0.25
        slow &= ~fast
        alpha[slow], sat[slow] = -1.0, late[slow] < T[slow] - 0.25
        mid = ~fast & ~slow
        # One leg left (the last): the root in closed form, what the bisection converges to (to 2^-40).
        one_leg = mid & (k == self.n_leg[j] - 1)
        if one_leg.any():
            alpha[one_leg] = self._one_leg(j[one_leg], t[one_leg], k[one_leg], tuple(x[one_leg] for x in legs),
                                           T[one_leg])
        many = np.flatnonzero(mid & ~one_leg)
        if many.size:
            alpha[many] = self._root(j[many], t[many], tuple(x[many] for x in legs), T[many])
        speed, gs = self._profile(j, legs[3], legs[1], legs[2], alpha)
        rows = np.arange(t.size)
        return speed[rows, k], gs[rows, k], sat

    def _one_leg(self, j, t, k, legs, T):
        rows = np.arange(t.size)
        length, along, cross, planned = (x[rows, k] for x in legs[:4])
        gs = length / (T - t)
        a = gs - along
        va = np.where(self.airspeed[j], np.sqrt(a * a + cross * cross), gs)
        hi, lo = self.hi[j], self.lo[j]
        return np.where(va >= planned, (va - planned) / np.where(hi > planned, hi - planned, 1.0),
                        (va - planned) / np.where(planned > lo, planned - lo, 1.0))

    def _bracket(self, j, t, legs, T):
        """``(lo, hi, f_lo, f_hi, root)``: the piece of ``[-1, 1]`` between two breaks of
        ``arrival(alpha)`` (``alpha = 0`` and, per leg, the speed below which the ground speed
        is floored at 0.1 m/s) where it crosses ``T``; ``root`` NaN, or the break itself where
        the arrival jumps across ``T`` there (where the bisection converges then)."""
        lengths, along, cross, planned = legs[:4]
        M = t.size
        hi_, lo_ = self.hi[j][:, None], self.lo[j][:, None]
        crit = norm(np.maximum(0.1 - along, 0.0), cross)
        with np.errstate(divide="ignore", invalid="ignore"):
            a_pos = (crit - planned) / (hi_ - planned)
            a_neg = (crit - planned) / (planned - lo_)
        a_pos = np.where((a_pos >= 0) & (a_pos <= 1) & self.airspeed[j][:, None], a_pos, 1.0)
        a_neg = np.where((a_neg >= -1) & (a_neg < 0) & self.airspeed[j][:, None], a_neg, 1.0)
        bp = np.sort(np.concatenate([np.tile([-1.0, 0.0, 1.0], (M, 1)), a_pos, a_neg], axis=1), axis=1)
        f = self._arrival(j, t, legs, bp) - T[:, None]
        n_pos = np.count_nonzero(f > 0, axis=1)  # f falls with alpha: the first n_pos breaks are late
        rows = np.arange(M)
        i_lo, i_hi = np.maximum(n_pos - 1, 0), np.minimum(n_pos, bp.shape[1] - 1)
        lo, hi, f_lo, f_hi = bp[rows, i_lo], bp[rows, i_hi], f[rows, i_lo], f[rows, i_hi]
        just = np.minimum(lo + 1e-13, hi)
        f_just = self._arrival(j, t, legs, just) - T
        root = np.where(f_hi == 0, hi, np.where(f_just <= 0, lo, np.nan))
        return lo, hi, f_lo, f_hi, root

    def _root(self, j, t, legs, T):
        """The root of ``arrival(alpha) = T`` on ``[-1, 1]`` (``late - T > 0 > early - T``), where the
        bisection of ``UavSchedule.command`` converges (within 2^-40): its smooth piece
        (:meth:`_bracket`), then regula falsi with the Illinois weighting there (halving the
        bracket every other step after a dozen, so no element takes more than twice the bisection's)."""
        lo, hi, flo, fhi, out = self._bracket(j, t, legs, T)
        last = np.zeros(t.size, dtype=np.int8)  # the end replaced last: -1 lo, +1 hi
        todo = np.flatnonzero(np.isnan(out))
        for it in range(2 * _BISECTIONS + 12):
            if not todo.size:
                break
            l, h, fl, fh = lo[todo], hi[todo], flo[todo], fhi[todo]
            mid = 0.5 * (l + h)
            if it < 12 or it % 2 == 0:
                c = l - fl * (h - l) / (fh - fl)
                c = np.where(np.isfinite(c) & (c > l) & (c < h), c, mid)
            else:
                c = mid
            fc = self._arrival(j[todo], t[todo], tuple(x[todo] for x in legs), c) - T[todo]
            late = fc > 0  # too late: the root is faster
            lst = last[todo]
            lo[todo], flo[todo] = np.where(late, c, l), np.where(late, fc, np.where(lst == 1, 0.5 * fl, fl))
            hi[todo], fhi[todo] = np.where(late, h, c), np.where(late, np.where(lst == -1, 0.5 * fh, fh), fc)
            last[todo] = np.where(late, -1, 1)
            out[todo] = c
            conv = (np.abs(fc) <= 1e-10) | (hi[todo] - lo[todo] <= 1e-12)
            todo = todo[~conv]
        return out


def common_arrival(law: Law, t: float, active: np.ndarray, early: np.ndarray, late: np.ndarray) -> np.ndarray:
    """``coordinate.live._common_arrival`` per run: the plan's common arrival
    (mean of the reported arrivals), moved only as far as the active UAVs'
    windows need; ``active, early, late`` ``(R, J)`` (early/late anything
    where not active) → ``(R,)``."""
    lo = row_max(np.where(active, early, -np.inf))
    hi = row_min(np.where(active, late, np.inf))
    planned = law.planned_T
    with np.errstate(invalid="ignore"):  # a run with none active: inf - inf, replaced below
        T = np.where(lo <= hi, np.minimum(np.maximum(planned, lo), hi), 0.5 * (lo + hi))
    return np.where(row_any(active), T, planned)
