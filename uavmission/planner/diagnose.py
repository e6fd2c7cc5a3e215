"""What is wrong with a plan, in words a user can act on.

:func:`plan_problems` checks a finished :class:`~uavmission.planner.run.Plan`
against every requirement and names the UAV and the constraint of each
failure: which leg crosses which obstacle (ENU and lat/lon), which pair
breaks d_safe and when, which UAVs do not arrive within the tolerance and,
when no schedule can make them, which UAV's path and speed range rule the
common arrival out.  An empty list: the plan is coordinated.
"""

from __future__ import annotations

import numpy as np

from ..flight import pair_separations
from .refine import arrival_range_s
from .run import Plan, mission_separation_m

__all__ = ["plan_problems", "grouped_problems"]


def _where(plan: Plan, e: float, n: float) -> str:
    lat, lon = plan.scenario.frame.horizontal_to_geodetic(e, n)
    return f"E{e:.0f} N{n:.0f} m ({float(lat):.6f}, {float(lon):.6f})"


def _obstacle_problems(plan: Plan) -> list[str]:
    """The first blocked sample of every leg that has one (f2's sampling)."""
    P, t = plan.problem, plan.terrain
    out = []
    wp = plan.paths.waypoints_m
    for j, u in enumerate(plan.scenario.doc.uav):
        for k in range(wp.shape[1] - 1):
            a, b = wp[j, k], wp[j, k + 1]
            m = max(1, int(np.ceil(np.hypot(*(b - a)) / P.sample_spacing_m)))
            f = np.arange(m + 1)[:, None] / m
            pts = a + f * (b - a)
            inside = t.contains(pts[:, 0], pts[:, 1])
            r, c = t.cell_index(pts[:, 0], pts[:, 1])
            ny, nx = t.shape
            blocked = ~inside | (P.masks[j][np.clip(r, 0, ny - 1), np.clip(c, 0, nx - 1)] != 0)
            if not blocked.any():
                continue
            i = int(np.argmax(blocked))
            e, n = pts[i]
            if not inside[i]:
                what = "leaves the terrain"
            elif t.blocked is not None and t.blocked[r[i], c[i]]:
                what = "enters cells outside the DEM's data (terrain outside / nodata = obstacle)"
            else:
                limit = plan.scenario.alt_m[j] - plan.scenario.doc.flight.vertical_clearance_m
                elev = float(t.elevation_m[r[i], c[i]])
                what = (f"crosses terrain of {elev:.0f} m (obstacles: terrain >= {limit:.0f} m)" if elev >= limit
                        else f"passes within {P.growth_m:.0f} m (margin_m = {plan.scenario.doc.flight.margin_m:g} m"
                             + ("" if P.growth_m <= plan.scenario.doc.flight.margin_m else
                                " plus the grid's slack") + f") of terrain >= {limit:.0f} m")
            out.append(f"{u.name} leg {k + 1} (waypoint {k} -> {k + 1}) {what} at {_where(plan, e, n)}")
    for c in plan.clearance:  # free on the grid, too close on the exact check
        u = plan.scenario.doc.uav[c.uav]
        out.append(f"{u.name} leg {c.leg + 1} (waypoint {c.leg} -> {c.leg + 1}) passes {c.distance_m:.0f} m from "
                   f"terrain >= {plan.scenario.alt_m[c.uav] - plan.scenario.doc.flight.vertical_clearance_m:.0f} m "
                   f"(margin_m = {plan.scenario.doc.flight.margin_m:g} m) at {_where(plan, c.east_m, c.north_m)}")
    return out


def _separation_problems(plan: Plan) -> list[str]:
    """Every pair closer than d_safe outside the final-approach exemption, at its worst."""
    sc, P = plan.scenario, plan.problem
    tl = plan.timeline
    tracks = [tl.of(j) for j in range(len(tl.names))]
    seps = pair_separations(tracks, [None] * len(tracks), sc.target_m, sc.terminal_radius_m, P.dt_s,
                            final_approach_s=list(plan.paths.t_s[:, -2]))
    out = []
    for s in sorted(seps, key=lambda s: (s.min_outside() or (np.inf,))[0]):  # the closest pair first
        low = s.min_outside()
        if low is None or low[0] >= P.d_safe_m:
            continue
        d, i = low
        t = float(s.t_s[i])
        n_bad = int(np.count_nonzero((s.distance_m < P.d_safe_m) & ~s.exempt))
        pos = [tracks[k] for k in (s.a, s.b)]
        mid = [0.5 * (float(np.interp(t, pos[0]["t_s"], pos[0][c])) + float(np.interp(t, pos[1]["t_s"], pos[1][c])))
               for c in ("east_m", "north_m")]
        out.append(f"{tl.names[s.a]} and {tl.names[s.b]} are {d:.0f} m apart at t = {t:.0f} s near "
                   f"{_where(plan, *mid)} (d_safe {P.d_safe_m:g} m; {n_bad} time step(s) below it)")
    names = [u.name for u in sc.doc.uav]
    for c in plan.separation_gaps:
        out.append(f"{names[c.a]} and {names[c.b]} are {c.distance_m:.0f} m apart at t = {c.t_s:.1f} s near "
                   f"{_where(plan, *c.where_m)} (d_safe {P.d_safe_m:g} m; between the planner's time steps, "
                   f"{'the plan' if c.law == 'ramp' else 'at the missions constant leg speeds'})")
    if not out and plan.feasible:
        flown = mission_separation_m(P, plan.x)
        if flown < P.d_safe_m:
            out.append(f"flown at the missions' constant leg speeds two UAVs come within {flown:.0f} m "
                       f"(d_safe {P.d_safe_m:g} m)")
    return out


def _arrival_problems(plan: Plan) -> list[str]:
    sc = plan.scenario
    tol = sc.doc.coordination.arrival_tolerance_s
    arr = plan.paths.arrival_s
    names = [u.name for u in sc.doc.uav]
    spread = float(arr.max() - arr.min())
    if len(arr) < 2 or spread <= tol:
        return []
    first, last = int(np.argmin(arr)), int(np.argmax(arr))
    msg = (f"{names[last]} arrives at {arr[last]:.1f} s, {spread:.1f} s after {names[first]} "
           f"({arr[first]:.1f} s): more than arrival_tolerance_s = {tol:g} s")
    early, late = arrival_range_s(plan.problem, plan.x)
    slow, fast = int(np.argmax(early)), int(np.argmin(late))
    if early[slow] > late[fast]:
        length = plan.paths.length_m
        u, w = sc.doc.uav[slow], sc.doc.uav[fast]
        msg += (f"; no common arrival exists on these paths: {u.name} cannot arrive before {early[slow]:.1f} s "
                f"({length[slow]:.0f} m at up to {u.speed_max_m_s:g} m/s) and {w.name} not after "
                f"{late[fast]:.1f} s ({length[fast]:.0f} m at down to {w.speed_min_m_s:g} m/s)")
    return [msg]


def plan_problems(plan: Plan) -> list[str]:
    """Every failed requirement of ``plan``, one sentence each (empty: coordinated);
    when the plan fails and the constructive planner could not build one, its
    causes (what makes the scenario unsolvable, and what would fix it) first."""
    out = _obstacle_problems(plan) + _separation_problems(plan) + _arrival_problems(plan)
    c = plan.construction
    if out and c is not None and not c.ok:
        out = [k.message for k in c.causes] + out
    return out


#: Kinds of problem, by the words that begin or mark them (a cause of the constructive planner first).
_KINDS = (("cause", ("terminal geometry:", "arrival windows:", "enclosed start:", "free waypoints:", "separation:")),
          ("obstacle", (" leg ",)), ("separation", (" apart at t = ", "flown at the missions'")),
          ("arrival", (" arrives at ",)))


def grouped_problems(problems: list[str], per_kind: int = 3) -> list[str]:
    """``problems`` for a terminal: every cause, then at most ``per_kind`` of
    each other kind (worst first, as :func:`plan_problems` orders them) and
    how many more; the full list is in plan.json (``summary.problems``)."""
    groups: dict[str, list[str]] = {}
    for p in problems:
        kind = next((k for k, marks in _KINDS if any(p.startswith(m) if k == "cause" else m in p for m in marks)),
                    "other")
        groups.setdefault(kind, []).append(p)
    out = list(groups.pop("cause", []))
    label = {"obstacle": "legs crossing obstacles", "separation": "pairs below d_safe",
             "arrival": "arrivals outside the tolerance", "other": "other problems"}
    for kind in ("obstacle", "separation", "arrival", "other"):
        items = groups.get(kind, [])
        if len(items) > per_kind:
            out.append(f"{len(items)} {label[kind]}; the worst {per_kind}:")
        out.extend(items[:per_kind])
        if len(items) > per_kind:
            out.append(f"... and {len(items) - per_kind} more {label[kind]} (all of them: plan.json, summary.problems)")
    return out
