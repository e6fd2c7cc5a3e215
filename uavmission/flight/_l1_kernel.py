"""The time loop of :func:`uavmission.flight.l1.fly_l1`, compiled (built with the planner's
kernels, :mod:`uavmission._compiled`).

The loop is the one documented in :mod:`.l1`: ArduPlane's L1 demand
(:func:`_l1_accel`, the arithmetic of :func:`.l1.l1_lateral_accel` on scalars) as a
bank within the roll limit, reached as a first-order lag, the air heading turned at
``g tan(phi) / va``, the leg's airspeed reached at ``dv_max`` per step, the wind's
drift, a waypoint reached at its acceptance radius or once past it
(``Plane::verify_nav_wp``), the straight parts skipped.  A length is
``sqrt(x*x + y*y)`` here (not ``math.hypot``, whose last bit differs between
CPython's own algorithm and the C library's), so the compiled module, numba's JIT
and the plain Python function (``fly_l1_steps.py_func``) give the same numbers.
"""

from __future__ import annotations

import math

from numba import njit

G = 9.80665


@njit(cache=True)
def _len(x, y):
    return math.sqrt(x * x + y * y)


@njit(cache=True)
def _l1_accel(pn, pe, vn, ve, tn, te, an, ae, period_s, damping):
    """The lateral acceleration demand (m/s², positive: to the right) at ``(pn, pe)`` flying
    ``(vn, ve)`` on the leg ``(an, ae)`` → ``(tn, te)`` (north, east)."""
    gs = max(_len(vn, ve), 0.1)
    l1_dist = max(damping * period_s * gs / math.pi, 0.1)
    k_l1 = 4.0 * damping * damping
    abn, abe = tn - an, te - ae
    ab_len = _len(abn, abe)
    has_ab = ab_len > 1e-3
    if has_ab:
        abn, abe = abn / ab_len, abe / ab_len
    else:  # no leg: fly to the point
        an, ae, ab_len = tn, te, 0.0
    a0, a1 = pn - an, pe - ae
    wp_a_dist = _len(a0, a1)
    along = a0 * abn + a1 * abe if has_ab else 0.0
    if not has_ab or (wp_a_dist > l1_dist and along / max(wp_a_dist, 1.0) < -0.7071):
        if wp_a_dist < 1e-3:
            return 0.0
        u0, u1 = -a0 / wp_a_dist, -a1 / wp_a_dist
        nu = math.atan2(vn * u1 - ve * u0, vn * u0 + ve * u1)
    elif along > ab_len + gs * 3.0:  # past B: fly to B
        b0, b1 = pn - tn, pe - te
        d = max(_len(b0, b1), 1e-3)
        u0, u1 = -b0 / d, -b1 / d
        nu = math.atan2(vn * u1 - ve * u0, vn * u0 + ve * u1)
    else:
        xtrack_err = a0 * abe - a1 * abn
        nu2 = math.atan2(vn * abe - ve * abn, vn * abn + ve * abe)
        sine_nu1 = max(-0.7071, min(0.7071, xtrack_err / l1_dist))
        nu = math.asin(sine_nu1) + nu2
    nu = max(-1.5708, min(1.5708, nu))
    return k_l1 * gs * gs / l1_dist * math.sin(nu)


# long: the one time loop of the flight, as documented in the module docstring
@njit(cache=True)
def fly_l1_steps(pts, va_leg, acc, we, wn, t_max, roll_lim, lag, dv_max, period_s, damping, dt_s, out, miss):
    """Fly ``pts (n_pts, 2)`` (east, north; the start, the waypoints, the target, the run-on
    point) at ``va_leg (n_pts - 1,)``, each point reached at ``acc (n_pts,)`` or once past
    it, for at most ``t_max`` s: ``out (n_pts - 1,)`` the time of the closest approach to
    each point but the run-on (the start: 0; NaN if never near it), ``miss (n_pts - 1,)``
    its distance (m; inf if never near it)."""
    n_wp = pts.shape[0] - 1
    te, tn = pts[n_wp - 1, 0], pts[n_wp - 1, 1]
    best_d = [math.inf] * n_wp
    for i in range(n_wp):
        out[i] = math.nan
    best_d[0], out[0] = 0.0, 0.0
    e, n = pts[0, 0], pts[0, 1]
    psi = math.atan2(pts[1, 1] - n, pts[1, 0] - e)  # air heading, rad CCW from east
    va, phi = va_leg[0], 0.0
    k, t = 1, 0.0  # flying to waypoint k
    while t < t_max:
        ae, an, be, bn = pts[k - 1, 0], pts[k - 1, 1], pts[k, 0], pts[k, 1]
        ve, vn = va * math.cos(psi) + we, va * math.sin(psi) + wn
        le, ln = be - ae, bn - an
        ab = _len(le, ln)
        ue, un = (le / ab, ln / ab) if ab > 1e-9 else (0.0, 0.0)
        along = (e - ae) * ue + (n - an) * un
        cross = (e - ae) * un - (n - an) * ue
        gs = _len(ve, vn)
        # Settled on the leg: skip the straight flight to just before the switch.
        if (abs(cross) < 0.2 and abs(phi) < 1e-3 and abs(va - va_leg[k - 1]) < 1e-6 and along > 0.0
                and abs(ve * un - vn * ue) < 1e-3 * gs and k < n_wp):
            skip = ab - along - acc[k] - 2.0 * gs * dt_s
            if skip > gs * dt_s:
                e, n = e + ue * skip, n + un * skip
                t += skip / (ve * ue + vn * un)
                continue
        a_lat = _l1_accel(n, e, vn, ve, bn, be, an, ae, period_s, damping)
        phi += (max(-roll_lim, min(roll_lim, math.atan(a_lat / G))) - phi) * lag
        psi -= G * math.tan(phi) / max(va, 1.0) * dt_s  # a right bank turns clockwise
        va += max(-dv_max, min(dv_max, va_leg[k - 1] - va))
        ve, vn = va * math.cos(psi) + we, va * math.sin(psi) + wn
        qe, qn = e + ve * dt_s, n + vn * dt_s
        se, sn = qe - e, qn - n
        s2 = max(se * se + sn * sn, 1e-12)
        for i in range(k - 1, k + 1):  # the closest approach within the step, to the last and the next waypoint
            if 1 <= i < n_wp:
                wpe, wpn = pts[i, 0], pts[i, 1]
                u = min(1.0, max(0.0, ((wpe - e) * se + (wpn - n) * sn) / s2))
                dd = _len(e + u * se - wpe, n + u * sn - wpn)
                if dd < best_d[i]:
                    best_d[i], out[i] = dd, t + u * dt_s
        e, n = qe, qn
        t += dt_s
        if k == n_wp:  # on the run-on: done once moving away from the target, past it
            if (e - te) * ve + (n - tn) * vn > 0 and _len(e - te, n - tn) > 2.0 * gs * dt_s:
                break
            continue
        de, dn = e - be, n - bn
        if _len(de, dn) <= acc[k] or le * de + ln * dn > 0:  # Plane::verify_nav_wp
            k += 1
    for i in range(n_wp):
        miss[i] = best_d[i]
