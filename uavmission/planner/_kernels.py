"""Compiled inner loops (numba) of the cost and the flight simulator.

Everything here works on plain arrays; the public wrappers live in
:mod:`uavmission.cost` and :mod:`uavmission.simulator`.  Shapes:

* ``X``: ``(pop, n_var)`` design vectors, ``n_var = n_uav * n_free * 3``,
  laid out as ``X[p].reshape(n_uav, n_free, 3)`` with the last axis
  ``(seg_length_m, seg_angle_deg, speed_m_s)``.
* ``starts``: ``(n_uav, 2)`` east/north; ``target``: ``(2,)``.
* ``v0``, ``vf``: ``(n_uav,)`` speeds at the start and at the target.
* ``masks``: ``(n_uav, ny, nx)`` uint8 obstacle masks (one per UAV, since
  UAVs may fly at different altitudes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi
REF_ANGLE = math.pi / 20.0  # eq. (9)


@njit(cache=True)
def decode_one(x, starts, target, v0, vf, n_free, wp, v):
    """Fill waypoints ``wp (n_uav, n_free + 2, 2)`` and speeds ``v (n_uav, n_free + 2)``."""
    n_uav = starts.shape[0]
    for j in range(n_uav):
        e = starts[j, 0]
        n = starts[j, 1]
        wp[j, 0, 0] = e
        wp[j, 0, 1] = n
        v[j, 0] = v0[j]
        heading = 0.0
        base = j * n_free * 3
        for k in range(n_free):
            length = x[base + 3 * k]
            # First angle is absolute from east; the others are relative.
            heading = heading + x[base + 3 * k + 1]
            h = math.radians(heading)
            e += length * math.cos(h)
            n += length * math.sin(h)
            wp[j, k + 1, 0] = e
            wp[j, k + 1, 1] = n
            v[j, k + 1] = x[base + 3 * k + 2]
        wp[j, n_free + 1, 0] = target[0]
        wp[j, n_free + 1, 1] = target[1]
        v[j, n_free + 1] = vf[j]


@njit(cache=True)
def leg_timing(wp, v, seg_len, seg_dur, seg_acc, t_start, arrival):
    """Per-leg length, duration and (constant) acceleration; speed varies
    linearly with time between waypoints, so ``T = 2 L / (v_a + v_b)``."""
    n_uav = wp.shape[0]
    n_leg = wp.shape[1] - 1
    for j in range(n_uav):
        t = 0.0
        for k in range(n_leg):
            de = wp[j, k + 1, 0] - wp[j, k, 0]
            dn = wp[j, k + 1, 1] - wp[j, k, 1]
            length = math.sqrt(de * de + dn * dn)
            dur = 2.0 * length / (v[j, k] + v[j, k + 1])
            seg_len[j, k] = length
            seg_dur[j, k] = dur
            seg_acc[j, k] = (v[j, k + 1] - v[j, k]) / dur if dur > 0.0 else 0.0
            t_start[j, k] = t
            t += dur
        arrival[j] = t


@njit(cache=True)
def leg_timing_wind(wp, v, wind_e, wind_n, seg_len, seg_dur, seg_acc, seg_v0, t_start, arrival):
    """:func:`leg_timing` in a uniform wind ``(wind_e, wind_n)`` (m/s, towards):
    ``v`` are airspeeds; on each leg the ground speed ramps from
    ``seg_v0[j, k]`` to ``seg_v0[j, k] + seg_acc[j, k] * seg_dur[j, k]``, the
    ground speeds of its end airspeeds on its track (crabbing,
    ``gs = w_along + sqrt(va² − w_cross²)``; the flight model's
    ``ramp_ground_speeds_m_s``).  Returns False when an airspeed cannot hold
    a track (the scenario's checks keep the airspeeds above the wind)."""
    n_uav = wp.shape[0]
    n_leg = wp.shape[1] - 1
    ok = True
    for j in range(n_uav):
        t = 0.0
        for k in range(n_leg):
            de = wp[j, k + 1, 0] - wp[j, k, 0]
            dn = wp[j, k + 1, 1] - wp[j, k, 1]
            length = math.sqrt(de * de + dn * dn)
            ga, gb = _leg_ground_speeds(de, dn, length, v[j, k], v[j, k + 1], wind_e, wind_n)
            if not (ga > 0.0 and gb > 0.0):
                ok = False
                ga = 1e-3 if not ga > 0.0 else ga
                gb = 1e-3 if not gb > 0.0 else gb
            dur = 2.0 * length / (ga + gb)
            seg_len[j, k] = length
            seg_dur[j, k] = dur
            seg_acc[j, k] = (gb - ga) / dur if dur > 0.0 else 0.0
            seg_v0[j, k] = ga
            t_start[j, k] = t
            t += dur
        arrival[j] = t
    return ok


@njit(cache=True)
def _leg_ground_speeds(de, dn, length, va, vb, wind_e, wind_n):
    """Ground speeds of airspeeds ``va``, ``vb`` on a leg ``(de, dn)`` of
    ``length`` (NaN where the airspeed is not above the crosswind)."""
    if length > 0.0:
        ue = de / length
        un = dn / length
        along = wind_e * ue + wind_n * un
        cross = wind_n * ue - wind_e * un
    else:
        along = 0.0
        cross = math.sqrt(wind_e * wind_e + wind_n * wind_n)
    c2 = cross * cross
    ga = along + math.sqrt(va * va - c2) if va * va > c2 else math.nan
    gb = along + math.sqrt(vb * vb - c2) if vb * vb > c2 else math.nan
    return ga, gb


@njit(cache=True)
def position_at(j, t, wp, v, seg_len, seg_dur, seg_acc, t_start, arrival, out):
    """Position of UAV ``j`` at time ``t`` into ``out[0:2]``; returns the leg
    index (``n_leg`` once arrived, the UAV then holds at the target)."""
    n_leg = wp.shape[1] - 1
    if t >= arrival[j]:
        out[0] = wp[j, n_leg, 0]
        out[1] = wp[j, n_leg, 1]
        return n_leg
    k = 0
    while k < n_leg - 1 and t >= t_start[j, k + 1]:
        k += 1
    tau = t - t_start[j, k]
    s = v[j, k] * tau + 0.5 * seg_acc[j, k] * tau * tau
    length = seg_len[j, k]
    frac = s / length if length > 0.0 else 0.0
    out[0] = wp[j, k, 0] + frac * (wp[j, k + 1, 0] - wp[j, k, 0])
    out[1] = wp[j, k, 1] + frac * (wp[j, k + 1, 1] - wp[j, k, 1])
    return k


@njit(cache=True)
def _blocked(e, n, mask, east0, north0, cell):
    ny = mask.shape[0]
    nx = mask.shape[1]
    c = math.floor((e - east0) / cell)
    r = math.floor((n - north0) / cell)
    # Outside the known terrain counts as an obstacle: the map is the limit.
    if c < 0 or r < 0 or c >= nx or r >= ny:
        return True
    return mask[int(r), int(c)] != 0


@njit(cache=True)
def _f1_excess_length(seg_len, direct):
    """f1, eqs. (2)-(4): non-dimensional excess length."""
    n_uav, n_leg = seg_len.shape
    f1 = 0.0
    for j in range(n_uav):
        total = 0.0
        for k in range(n_leg):
            total += seg_len[j, k]
        f1 += total / direct[j] - 1.0
    return f1


@njit(cache=True)
def _f2_obstacles(wp, seg_len, masks, east0, north0, cell, spacing, sample_penalty, path_penalty):
    """f2: samples no farther apart than ``spacing`` along every leg."""
    n_uav, n_leg = seg_len.shape
    f2 = 0.0
    for j in range(n_uav):
        mask = masks[j]
        hits = 0
        if _blocked(wp[j, 0, 0], wp[j, 0, 1], mask, east0, north0, cell):
            hits += 1
        for k in range(n_leg):
            m = int(math.ceil(seg_len[j, k] / spacing))
            if m < 1:
                m = 1
            e0 = wp[j, k, 0]
            n0 = wp[j, k, 1]
            de = (wp[j, k + 1, 0] - e0) / m
            dn = (wp[j, k + 1, 1] - n0) / m
            for i in range(1, m + 1):
                if _blocked(e0 + i * de, n0 + i * dn, mask, east0, north0, cell):
                    hits += 1
        if hits > 0:
            f2 += sample_penalty * hits + path_penalty
    return f2


@njit(cache=True)
def _f3_uniformity(wp, target, n_free, ang):
    """f3, eqs. (5)-(9): azimuth of (last free waypoint - target), sorted
    descending into ``ang (n_uav,)``, against the uniform spread."""
    n_uav = wp.shape[0]
    for j in range(n_uav):
        a = math.atan2(wp[j, n_free, 1] - target[1], wp[j, n_free, 0] - target[0])
        if a < 0.0:
            a += TWO_PI
        # insertion into descending order
        i = j
        while i > 0 and ang[i - 1] < a:
            ang[i] = ang[i - 1]
            i -= 1
        ang[i] = a
    opt_angle = TWO_PI / n_uav
    f3 = 0.0
    for j in range(n_uav):
        nxt = ang[j + 1] if j + 1 < n_uav else ang[0] - TWO_PI
        f3 += abs(opt_angle - (ang[j] - nxt))
    return f3 / REF_ANGLE


@njit(cache=True)
def _f5_spread(arrival):
    """f5, eq. (10): arrival spread; also returns the last arrival."""
    n_uav = arrival.shape[0]
    t_max = 0.0
    for j in range(n_uav):
        if arrival[j] > t_max:
            t_max = arrival[j]
    f5 = 0.0
    for j in range(n_uav):
        f5 += (t_max - arrival[j]) / t_max
    return f5, t_max


@njit(cache=True)
def _second_last_arrival(arrival, t_max):
    """The time from which fewer than two UAVs fly (f4 looks no further)."""
    n_uav = arrival.shape[0]
    second_last = 0.0
    for j in range(n_uav):
        if arrival[j] < t_max and arrival[j] > second_last:
            second_last = arrival[j]
    if n_uav > 1:
        cnt = 0
        for j in range(n_uav):
            if arrival[j] == t_max:
                cnt += 1
        if cnt > 1:
            second_last = t_max
    return second_last


# long: the hot loop of the cost; with its pair check in a function of its own the
# cost runs about 30 % slower (measured against this form, tools/bench_cost.py).
@njit(cache=True)
def _f4_violations(wp, v, seg_len, seg_dur, seg_acc, t_start, arrival, t_max, target, d_safe, r_term, dt,
                   pos, leg, vmax, next_check):
    """f4: time steps with a pair of flying UAVs closer than d_safe, neither
    inside the terminal zone on its final approach (last leg).  A UAV leaves
    the check on arrival.  ``v[j, k]``: the ground speed at the start of leg
    ``k`` (calm air: the waypoint speeds); ``vmax (n_uav,)``: each UAV's top
    ground speed (:func:`_top_speeds`).

    A pair more than d_safe apart cannot close in faster than the sum of the
    two UAVs' top speeds, so it need not be looked at again before then;
    this skips most steps without changing the count."""
    n_uav, n_leg = seg_len.shape
    second_last = _second_last_arrival(arrival, t_max)
    n_pair = next_check.shape[0]
    d_safe2 = d_safe * d_safe
    r_term2 = r_term * r_term
    for q in range(n_pair):
        next_check[q] = 0.0
    f4 = 0.0
    step = 0
    while True:
        t = step * dt
        if t >= second_last:
            break
        earliest = next_check[0]
        for q in range(1, n_pair):
            if next_check[q] < earliest:
                earliest = next_check[q]
        if earliest > t:
            step = int(math.ceil(earliest / dt))
            continue
        for j in range(n_uav):
            leg[j] = position_at(j, t, wp, v, seg_len, seg_dur, seg_acc, t_start, arrival, pos[j])
        bad = False
        sure_until = -1.0
        q = 0
        for a_ in range(n_uav):
            for b_ in range(a_ + 1, n_uav):
                if next_check[q] <= t and (leg[a_] == n_leg or leg[b_] == n_leg):
                    next_check[q] = math.inf  # arrived UAVs leave the check
                elif next_check[q] <= t:
                    de = pos[a_, 0] - pos[b_, 0]
                    dn = pos[a_, 1] - pos[b_, 1]
                    d2 = de * de + dn * dn
                    if d2 < d_safe2:
                        next_check[q] = t + dt
                        ea = pos[a_, 0] - target[0]
                        na = pos[a_, 1] - target[1]
                        eb = pos[b_, 0] - target[0]
                        nb = pos[b_, 1] - target[1]
                        ra2 = ea * ea + na * na
                        rb2 = eb * eb + nb * nb
                        # Exempt only while a UAV is inside the terminal zone on its
                        # final approach (its last leg): it flies straight in and never
                        # leaves before arriving, so the pair stays exempt until then.
                        in_a = ra2 < r_term2 and leg[a_] == n_leg - 1
                        in_b = rb2 < r_term2 and leg[b_] == n_leg - 1
                        if in_a or in_b:
                            hold = 0.0
                            if in_a:
                                hold = arrival[a_]
                            if in_b and arrival[b_] > hold:
                                hold = arrival[b_]
                            if hold > next_check[q]:
                                next_check[q] = hold
                        else:
                            bad = True
                            # The violation must last until the pair can have
                            # opened to d_safe or one of them reached the zone
                            # (a UAV inside it but not on its last leg: no bound).
                            vsum = vmax[a_] + vmax[b_]
                            w = (d_safe - math.sqrt(d2)) / vsum
                            wa = (math.sqrt(ra2) - r_term) / vmax[a_]
                            wb = (math.sqrt(rb2) - r_term) / vmax[b_]
                            if wa < w:
                                w = wa
                            if wb < w:
                                w = wb
                            until = t + 0.999 * w
                            # ...and only while both still fly.
                            pair_end = arrival[a_] if arrival[a_] < arrival[b_] else arrival[b_]
                            if until >= pair_end:
                                until = pair_end - 1e-9
                            if until > sure_until:
                                sure_until = until
                    else:
                        gap = math.sqrt(d2) - d_safe
                        # 0.999: stay clear of rounding at the boundary.
                        next_check[q] = t + 0.999 * gap / (vmax[a_] + vmax[b_])
                q += 1
        if bad:
            f4 += 1.0
            # Steps up to sure_until (and before either UAV of that pair
            # arrives) violate for certain: count them without looking.
            last = int(math.floor(sure_until / dt))
            limit = int(math.ceil(second_last / dt)) - 1
            if last > limit:
                last = limit
            while last * dt >= second_last:
                last -= 1
            if last > step:
                f4 += last - step
                step = last
        step += 1
    return f4


@njit(cache=True)
def _top_speeds(v, vmax):
    """``vmax[j]``: the top of the speeds ``v (n_uav, m)``."""
    n_uav, m = v.shape
    for j in range(n_uav):
        vmax_j = 0.0
        for k in range(m):
            if v[j, k] > vmax_j:
                vmax_j = v[j, k]
        vmax[j] = vmax_j


@njit(cache=True)
def _top_ground_speeds(seg_v0, seg_acc, seg_dur, vmax):
    """``vmax[j]``: the top ground speed of UAV ``j``'s legs (start or end of one)."""
    n_uav, n_leg = seg_v0.shape
    for j in range(n_uav):
        vmax_j = 0.0
        for k in range(n_leg):
            ve = seg_v0[j, k] + seg_acc[j, k] * seg_dur[j, k]
            if seg_v0[j, k] > vmax_j:
                vmax_j = seg_v0[j, k]
            if ve > vmax_j:
                vmax_j = ve
        vmax[j] = vmax_j


# long: one pass over the population with every term's work arrays allocated once.
@njit(cache=True)
def population_terms(X, starts, target, v0, vf, n_free, masks, east0, north0, cell,
                     spacing, sample_penalty, path_penalty, d_safe, r_term, dt, wind_e, wind_n, out):
    """Cost terms ``out (pop, 5)`` = f1…f5 of eqs. (2)–(10) for every row of ``X``.
    ``(wind_e, wind_n)``: a uniform wind (m/s, towards; zero: calm air, the
    paper's arithmetic): the speeds are airspeeds, f4 and f5 fly the ground
    tracks (:func:`leg_timing_wind`); an airspeed that cannot hold its track
    counts as an obstacle path (``path_penalty`` in f2)."""
    pop = X.shape[0]
    n_uav = starts.shape[0]
    n_wp = n_free + 2
    n_leg = n_free + 1
    wp = np.empty((n_uav, n_wp, 2))
    v = np.empty((n_uav, n_wp))
    seg_len = np.empty((n_uav, n_leg))
    seg_dur = np.empty((n_uav, n_leg))
    seg_acc = np.empty((n_uav, n_leg))
    t_start = np.empty((n_uav, n_leg))
    arrival = np.empty(n_uav)
    direct = np.empty(n_uav)
    ang = np.empty(n_uav)
    pos = np.empty((n_uav, 2))
    leg = np.empty(n_uav, dtype=np.int64)
    vmax = np.empty(n_uav)
    next_check = np.empty(max(1, n_uav * (n_uav - 1) // 2))
    calm = wind_e == 0.0 and wind_n == 0.0
    seg_v0 = np.empty((n_uav, n_leg))
    for j in range(n_uav):
        de = target[0] - starts[j, 0]
        dn = target[1] - starts[j, 1]
        direct[j] = math.sqrt(de * de + dn * dn)
    for p in range(pop):
        decode_one(X[p], starts, target, v0, vf, n_free, wp, v)
        flyable = True
        if calm:
            leg_timing(wp, v, seg_len, seg_dur, seg_acc, t_start, arrival)
            _top_speeds(v, vmax)
            vstart = v
        else:
            flyable = leg_timing_wind(wp, v, wind_e, wind_n, seg_len, seg_dur, seg_acc, seg_v0, t_start, arrival)
            _top_ground_speeds(seg_v0, seg_acc, seg_dur, vmax)
            vstart = seg_v0
        out[p, 0] = _f1_excess_length(seg_len, direct)
        out[p, 1] = _f2_obstacles(wp, seg_len, masks, east0, north0, cell, spacing, sample_penalty, path_penalty)
        if not flyable:
            out[p, 1] += path_penalty
        out[p, 2] = _f3_uniformity(wp, target, n_free, ang)
        f5, t_max = _f5_spread(arrival)
        out[p, 3] = _f4_violations(wp, vstart, seg_len, seg_dur, seg_acc, t_start, arrival, t_max, target, d_safe,
                                   r_term, dt, pos, leg, vmax, next_check)
        out[p, 4] = f5


@njit(cache=True)
def _arrival_at(L, v0, vf, c, alpha, vmin, vmax):
    """Ramp-law arrival of one UAV whose free-waypoint speeds ``c (n_free,)``
    move towards ``vmax`` (``alpha > 0``) or ``vmin`` (``alpha < 0``)."""
    n_free = c.shape[0]
    t = 0.0
    va = v0
    for k in range(n_free + 1):
        if k < n_free:
            if alpha >= 0.0:
                vb = c[k] + alpha * (vmax - c[k])
            else:
                vb = c[k] + alpha * (c[k] - vmin)
        else:
            vb = vf
        t += 2.0 * L[k] / (va + vb)
        va = vb
    return t


@njit(cache=True)
def _arrival_at_wind(L, along, cross2, v0, vf, c, alpha, vmin, vmax):
    """:func:`_arrival_at` in wind: ``along``, ``cross2 (n_free + 1,)`` the
    wind along each leg and the square of the wind across it; each leg's
    ground speeds are those of its end airspeeds, ``w_along + sqrt(va² − w_cross²)``
    (an airspeed not above the crosswind: 1 mm/s, so far too late).  A copy of
    the calm loop, not a branch in it: calm air keeps its arithmetic bit for bit
    and the retime repair's hot loop stays branch-free."""
    n_free = c.shape[0]
    t = 0.0
    va = v0
    for k in range(n_free + 1):
        if k < n_free:
            if alpha >= 0.0:
                vb = c[k] + alpha * (vmax - c[k])
            else:
                vb = c[k] + alpha * (c[k] - vmin)
        else:
            vb = vf
        ga = along[k] + math.sqrt(va * va - cross2[k]) if va * va > cross2[k] else 1e-3
        gb = along[k] + math.sqrt(vb * vb - cross2[k]) if vb * vb > cross2[k] else 1e-3
        ga = ga if ga > 1e-3 else 1e-3
        gb = gb if gb > 1e-3 else 1e-3
        t += 2.0 * L[k] / (ga + gb)
        va = vb
    return t


@njit(cache=True)
def _uav_arrival(calm, L, along, cross2, v0, vf, c, alpha, vmin, vmax):
    if calm:
        return _arrival_at(L, v0, vf, c, alpha, vmin, vmax)
    return _arrival_at_wind(L, along, cross2, v0, vf, c, alpha, vmin, vmax)


# long: the repair's bisection per UAV, kept in one loop with its work arrays.
@njit(cache=True)
def retime_population(X, starts, target, v0, vf, n_free, vmin, vmax, iterations, wind_e, wind_n, out):
    """Re-time every design vector of ``X (pop, n_var)`` into ``out``: its
    paths kept, each UAV's free-waypoint speeds scaled by one factor towards
    its top or bottom speed so that all arrive at one common time ``T`` (the
    mean of their arrivals, clipped to what every UAV can make; where no
    common time exists, as close as each can).  ``vmin``, ``vmax``: ``(n_uav,)``
    airspeeds; ``(wind_e, wind_n)``: a uniform wind (zero: calm air), the
    arrivals are those of the ground tracks in it (:func:`_arrival_at_wind`)."""
    pop = X.shape[0]
    n_uav = starts.shape[0]
    n_wp = n_free + 2
    wp = np.empty((n_uav, n_wp, 2))
    v = np.empty((n_uav, n_wp))
    L = np.empty((n_uav, n_free + 1))
    early = np.empty(n_uav)
    late = np.empty(n_uav)
    now = np.empty(n_uav)
    c = np.empty(n_free)
    calm = wind_e == 0.0 and wind_n == 0.0
    along = np.zeros((n_uav, n_free + 1))
    cross2 = np.zeros((n_uav, n_free + 1))
    for p in range(pop):
        for i in range(X.shape[1]):
            out[p, i] = X[p, i]
        decode_one(X[p], starts, target, v0, vf, n_free, wp, v)
        for j in range(n_uav):
            for k in range(n_free + 1):
                de = wp[j, k + 1, 0] - wp[j, k, 0]
                dn = wp[j, k + 1, 1] - wp[j, k, 1]
                L[j, k] = math.sqrt(de * de + dn * dn)
                if not calm:
                    if L[j, k] > 0.0:
                        along[j, k] = (wind_e * de + wind_n * dn) / L[j, k]
                        cr = (wind_n * de - wind_e * dn) / L[j, k]
                    else:
                        along[j, k] = 0.0
                        cr = math.sqrt(wind_e * wind_e + wind_n * wind_n)
                    cross2[j, k] = cr * cr
            for k in range(n_free):
                c[k] = v[j, k + 1]
            early[j] = _uav_arrival(calm, L[j], along[j], cross2[j], v0[j], vf[j], c, 1.0, vmin[j], vmax[j])
            late[j] = _uav_arrival(calm, L[j], along[j], cross2[j], v0[j], vf[j], c, -1.0, vmin[j], vmax[j])
            now[j] = _uav_arrival(calm, L[j], along[j], cross2[j], v0[j], vf[j], c, 0.0, vmin[j], vmax[j])
        lo = early.max()
        hi = late.min()
        T = now.mean()
        if lo <= hi:
            T = min(max(T, lo), hi)
        else:
            T = 0.5 * (lo + hi)
        for j in range(n_uav):
            for k in range(n_free):
                c[k] = v[j, k + 1]
            Tj = min(max(T, early[j]), late[j])
            Lj = L[j]
            a_lo = -1.0
            a_hi = 1.0
            for _ in range(iterations):
                a = 0.5 * (a_lo + a_hi)
                # The branch here, not in a helper: a call per iteration with array views costs 4x.
                if calm:
                    t_a = _arrival_at(Lj, v0[j], vf[j], c, a, vmin[j], vmax[j])
                else:
                    t_a = _arrival_at_wind(Lj, along[j], cross2[j], v0[j], vf[j], c, a, vmin[j], vmax[j])
                if t_a > Tj:
                    a_lo = a  # too late: speed up
                else:
                    a_hi = a
            a = 0.5 * (a_lo + a_hi)
            base = j * n_free * 3
            for k in range(n_free):
                if a >= 0.0:
                    out[p, base + 3 * k + 2] = c[k] + a * (vmax[j] - c[k])
                else:
                    out[p, base + 3 * k + 2] = c[k] + a * (c[k] - vmin[j])



@njit(cache=True)
def population_spread(X, starts, target, v0, vf, n_free, wind_e, wind_n, out):
    """Arrival spread (latest − earliest arrival, s) ``out (pop,)`` of every row
    of ``X``, in the wind ``(wind_e, wind_n)`` (zero: calm air)."""
    n_uav = starts.shape[0]
    n_wp = n_free + 2
    wp = np.empty((n_uav, n_wp, 2))
    v = np.empty((n_uav, n_wp))
    seg_len = np.empty((n_uav, n_wp - 1))
    seg_dur = np.empty((n_uav, n_wp - 1))
    seg_acc = np.empty((n_uav, n_wp - 1))
    t_start = np.empty((n_uav, n_wp - 1))
    arrival = np.empty(n_uav)
    seg_v0 = np.empty((n_uav, n_wp - 1))
    calm = wind_e == 0.0 and wind_n == 0.0
    for p in range(X.shape[0]):
        decode_one(X[p], starts, target, v0, vf, n_free, wp, v)
        if calm:
            leg_timing(wp, v, seg_len, seg_dur, seg_acc, t_start, arrival)
        else:
            leg_timing_wind(wp, v, wind_e, wind_n, seg_len, seg_dur, seg_acc, seg_v0, t_start, arrival)
        out[p] = arrival.max() - arrival.min()
