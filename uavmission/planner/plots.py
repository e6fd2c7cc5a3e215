"""PNG figures of a plan: the map (terrain, obstacles, paths) and the DE
convergence history (the paper's Fig. 7).

Uses matplotlib's object API with the Agg canvas (``Figure`` +
``FigureCanvasAgg``); importing this module does not touch ``pyplot`` or the
global backend, so it is safe in threads and in headless processes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colors as mcolors
from matplotlib.cm import ScalarMappable
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter, NullLocator

from .mapview import geo_ticks, view as _view
from ..plotstyle import (LAND_CMAP, OUTLINE_STYLES, cell_centres, draw_terrain, obstacle_outline, save_png,
                         sea_patch, style_map_axes, terminal_zone, uav_color)

if TYPE_CHECKING:  # pragma: no cover
    from ..terrain import Terrain
    from .de import DEResult
    from .run import Plan

__all__ = ["plot_map", "plot_convergence", "plot_profile"]


def _terrain_layer(fig: Figure, ax, terrain: "Terrain") -> None:
    """The hill-shaded terrain and, when there is land, its elevation colour bar."""
    top = draw_terrain(ax, terrain)
    if top > 0.0:
        sm = ScalarMappable(norm=mcolors.Normalize(0.0, top), cmap=LAND_CMAP)
        cb = fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.1, aspect=30)  # room for the latitude axis
        cb.set_label("land elevation (m above sea level)")


def _obstacle_outlines(ax, plan: "Plan", handles: list) -> None:
    """The grown obstacle outline(s): one per distinct mask (UAVs at one
    altitude share it)."""
    sc = plan.scenario
    ce, cn = cell_centres(plan.terrain)
    masks = np.asarray(plan.problem.masks)
    shared = masks.shape[0] == 1 or all(np.array_equal(masks[0], masks[k]) for k in range(masks.shape[0]))
    drawn: list[np.ndarray] = []
    for j in range(masks.shape[0]):
        m = masks[j]
        if any(np.array_equal(m, d) for d in drawn):
            continue
        drawn.append(m)
        if not m.any() or m.all():
            continue
        label = "grown obstacle outline" if shared else f"grown obstacles at {float(sc.alt_m[j]):.0f} m"
        handles.append(obstacle_outline(ax, ce, cn, m, ls=OUTLINE_STYLES[(len(drawn) - 1) % len(OUTLINE_STYLES)],
                                        lw=1.4, label=f"{label} (margin {sc.doc.flight.margin_m:.0f} m)"))


def _uav_path(ax, wp: np.ndarray, name: str, c: str, span: float, crowd: int = 0) -> None:
    """One UAV's path ``wp`` (shape ``(n, 2)``): line, waypoints, start,
    name label and the arrow of the final approach."""
    ax.plot(wp[:, 0], wp[:, 1], "-", color="white", lw=4.2, zorder=4, solid_capstyle="round")
    ax.plot(wp[:, 0], wp[:, 1], "-", color=c, lw=2.2, zorder=5, solid_capstyle="round")
    ax.plot(wp[1:-1, 0], wp[1:-1, 1], "o", ms=6.5, mfc="white", mec=c, mew=2.0, zorder=6)
    ax.plot(wp[0, 0], wp[0, 1], "s", ms=10, mfc=c, mec="white", mew=1.5, zorder=7)
    # Name label beside the start, pushed away from the path's first leg.
    d0 = wp[1] - wp[0]
    nd = float(np.hypot(*d0))
    # ``crowd`` starts already labelled close by: this label goes that many lines farther out.
    off = (-d0 / nd) * (14.0 + 17.0 * crowd) if nd > 0 else np.array([10.0, 10.0 + 17.0 * crowd])
    ax.annotate(name, xy=tuple(wp[0]), xytext=(off[0], off[1]), textcoords="offset points",
                ha="center", va="center", fontsize=12, fontweight="bold", color=c, zorder=8,
                bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=c, lw=1.0, alpha=0.9))
    # Arrow on the last leg, ending at the target.
    a, b = wp[-2], wp[-1]
    leg = b - a
    length = float(np.hypot(*leg))
    if length > 0:
        tail = b - leg / length * min(length, 0.12 * span)
        ax.annotate("", xy=tuple(b), xytext=tuple(tail), zorder=6,
                    arrowprops=dict(arrowstyle="-|>,head_length=0.9,head_width=0.45",
                                    color=c, lw=2.6, shrinkA=0, shrinkB=6))


def _paths(ax, plan: "Plan", handles: list) -> None:
    """Every UAV's path, waypoints, start and final approach arrow, with
    its legend entry (length, arrival, approach azimuth)."""
    paths = plan.paths
    wp = np.asarray(paths.waypoints_m, dtype=float)
    names = [u.name for u in plan.scenario.doc.uav]
    approach = np.asarray(plan.approach_deg, dtype=float)
    w, s, e, n = _view(plan)
    span = max(e - w, n - s)
    starts = wp[:, 0]
    for j in range(wp.shape[0]):
        c = uav_color(j)
        crowd = int(np.count_nonzero(np.hypot(*(starts[:j] - starts[j]).T) < 0.06 * span)) if j else 0
        _uav_path(ax, wp[j], names[j], c, span, crowd)
        t_arr = float(paths.arrival_s[j])
        handles.append(Line2D([], [], color=c, lw=2.2, marker="o", mfc="white", mec=c, mew=2.0,
                              label=f"{names[j]}: {paths.length_m[j] / 1000:.2f} km, arrives {t_arr:.0f} s, "
                                    f"approach azimuth {approach[j]:.0f}°"))


def _map_limits(ax, plan: "Plan") -> None:
    w, s, e, n = _view(plan)
    ax.set_xlim(w, e)
    ax.set_ylim(s, n)


def _geo_axes(ax, plan) -> None:
    """Longitude along the top and latitude along the right, at the map's centre lines."""
    g = getattr(plan, "geo", None) or geo_ticks(plan, _view(plan))
    ce, cn, lat0, lon0, dlat, dlon = g
    if dlat == 0.0 or dlon == 0.0:
        return
    top = ax.secondary_xaxis("top", functions=(lambda x: lon0 + (x - ce) * dlon, lambda v: ce + (v - lon0) / dlon))
    right = ax.secondary_yaxis("right", functions=(lambda y: lat0 + (y - cn) * dlat, lambda v: cn + (v - lat0) / dlat))
    for a, what in ((top, "longitude (°, along the map's centre line)"), (right, "latitude (°)")):
        a.set_xlabel(what, fontsize=9) if a is top else a.set_ylabel(what, fontsize=9)
        a.tick_params(labelsize=8)


def _terminal_inset(fig: Figure, ax, plan: "Plan") -> None:
    """An inset of the terminal zone and the final approaches, where the zone is small on the map."""
    sc = plan.scenario
    r = float(sc.terminal_radius_m)
    w, s, e, n = _view(plan)
    if r <= 0.0 or 2.0 * r > 0.06 * max(e - w, n - s):
        return
    tgt = np.asarray(sc.target_m, dtype=float)
    wp = np.asarray(plan.paths.waypoints_m, dtype=float)
    # The zone and the gates (the last free waypoints), which the final approaches start from.
    half = 1.15 * max(r, float(np.max(np.hypot(*(wp[:, -2] - tgt).T), initial=0.0)))
    # In the corner of the map the paths cross least.
    pts = np.concatenate([np.linspace(a, b, 20) for j in range(wp.shape[0]) for a, b in zip(wp[j, :-1], wp[j, 1:])])
    u = (pts - [w, s]) / [max(e - w, 1e-9), max(n - s, 1e-9)]
    corners = [(x0, y0) for y0 in (0.64, 0.01) for x0 in (0.64, 0.01)]
    x0, y0 = min(corners, key=lambda c: int(np.count_nonzero((u[:, 0] >= c[0] - 0.02) & (u[:, 0] <= c[0] + 0.37)
                                                                & (u[:, 1] >= c[1] - 0.02) & (u[:, 1] <= c[1] + 0.37))))
    ins = ax.inset_axes([x0, y0, 0.35, 0.35])
    draw_terrain(ins, plan.terrain)
    terminal_zone(ins, tgt, r, lw=1.2)
    for j in range(wp.shape[0]):
        c = uav_color(j)
        ins.plot(wp[j, :, 0], wp[j, :, 1], "-", color="white", lw=3.0, zorder=4)
        ins.plot(wp[j, :, 0], wp[j, :, 1], "-", color=c, lw=1.6, zorder=5)
        ins.plot(wp[j, 1:-1, 0], wp[j, 1:-1, 1], "o", ms=4, mfc="white", mec=c, mew=1.4, zorder=6)
    ins.plot(*tgt, marker="*", ms=13, mfc="gold", mec="k", mew=1.0, ls="none", zorder=9)
    ins.set_xlim(tgt[0] - half, tgt[0] + half)
    ins.set_ylim(tgt[1] - half, tgt[1] + half)
    ins.set_aspect("equal")
    ins.set_xticks([])
    ins.set_yticks([])
    ins.set_title(f"terminal zone, {2 * half / 1000:.1f} km across", fontsize=9, pad=3)
    for sp in ins.spines.values():
        sp.set_edgecolor("k")
        sp.set_linewidth(1.2)


def _attempts(plan) -> str:
    """"A attempt(s), G generations, E evaluations", over every attempt of the DE."""
    n = int(getattr(plan, "attempts", 1) or 1)
    gens = int(getattr(plan, "generations_total", 0) or plan.result.nit)
    evals = int(getattr(plan, "evaluations_total", 0) or plan.result.nfev)
    return f"{n} attempt{'s' if n != 1 else ''}, {gens} generations, {evals} evaluations"


def _map_title(fig: Figure, plan: "Plan") -> None:
    status = "feasible" if plan.feasible else "INFEASIBLE"
    ref = getattr(plan, "refinement", None)
    refined = ", arrival times refined" if ref is not None and getattr(ref, "applied", False) else ""
    fig.suptitle(f"{plan.scenario.name}: {status}, arrival spread {plan.arrival_spread_pct:.2f} %, "
                 f"cost {plan.cost:.4g}\n"
                 f"seed {plan.seed}, {_attempts(plan)}{refined}\n"
                 f"approach azimuth = target \u2192 last free waypoint, deg CCW from east", fontsize=12)


def plot_map(plan: "Plan", path) -> None:
    """Write a map of ``plan`` to ``path`` (PNG, about 1000 x 1000 px).

    Terrain (hill-shaded, sea flat blue), the grown obstacle outline, each
    UAV's start, path and waypoints, the target, the terminal zone and the
    final approach directions.
    """
    sc = plan.scenario
    target = np.asarray(sc.target_m, dtype=float)
    fig = Figure(figsize=(10.0, 10.0), dpi=100)
    ax = fig.add_subplot()
    _terrain_layer(fig, ax, plan.terrain)
    handles: list = []
    _obstacle_outlines(ax, plan, handles)
    r_term = float(sc.terminal_radius_m)
    if r_term > 0.0:
        handles.append(terminal_zone(ax, target, r_term, lw=1.6))
    _paths(ax, plan, handles)
    ax.plot(*target, marker="*", ms=24, mfc="gold", mec="k", mew=1.3, ls="none", zorder=9)
    handles.insert(0, Line2D([], [], marker="*", ms=16, mfc="gold", mec="k", ls="none", label="target"))
    handles.insert(1, Line2D([], [], marker="s", ms=9, mfc="0.4", mec="white", ls="none", label="start"))
    handles.append(sea_patch())
    _map_limits(ax, plan)
    style_map_axes(ax, km=True)
    _geo_axes(ax, plan)
    _terminal_inset(fig, ax, plan)
    # Below the map, so it never hides a start or a path.  A fixed layout
    # (no constrained layout: it costs more than the drawing); the figure
    # grows by the legend's rows.
    rows = -(-len(handles) // 2)
    # The map's height follows the view's shape (the axes keep equal scales): no empty bands.
    w, s, e, n = _view(plan)
    # The title's three lines above the top axis's longitude label (1.05 in let them touch).
    legend_in, title_in, map_in = 0.25 + 0.2 * rows, 1.3, 7.7 * min(max((n - s) / max(e - w, 1e-9), 0.4), 1.25)
    height_in = map_in + legend_in + title_in + 0.5
    fig.set_size_inches(10.0, height_in)
    fig.subplots_adjust(left=0.09, right=0.97, bottom=(legend_in + 0.45) / height_in,
                        top=1.0 - title_in / height_in)
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.0), ncols=2, fontsize=9.5,
               frameon=False)
    _map_title(fig, plan)
    save_png(fig, path, dpi=100)


def plot_convergence(result: "DEResult", path, title: str = "") -> None:
    """Write the best and worst cost per generation (log scale) to ``path`` (PNG)."""
    best = np.asarray(result.best_history, dtype=float)
    worst = np.asarray(result.worst_history, dtype=float)
    gen = np.arange(best.size)
    fig = Figure(figsize=(8.0, 5.0), dpi=100)
    fig.subplots_adjust(left=0.125, right=0.97, bottom=0.11, top=0.9)  # fixed: constrained layout is slow
    ax = fig.add_subplot()
    # Markers only when there are few generations (a single point needs one).
    mk = dict(marker="o", ms=4) if best.size <= 30 else {}
    # Log axis: mask non-positive costs (a perfect 0 cannot be drawn).
    ax.plot(gen, np.where(worst > 0, worst, np.nan), "-", color="#d62728", lw=1.8,
            label="worst individual", **mk)
    ax.plot(gen, np.where(best > 0, best, np.nan), "-", color="#1f4fd6", lw=1.8,
            label="best individual", **mk)
    ax.set_yscale("log")
    # Plain labels (1, 10, 100, 0.1): the default 10^k labels go through mathtext, a third of the plot's time.
    ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _pos: f"{y:g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ffg = result.first_feasible_generation
    if ffg is not None:
        ax.axvline(ffg, color="#2ca02c", ls="--", lw=1.4,
                   label=f"first feasible individual (generation {ffg})")
    else:
        ax.plot([], [], " ", label="no feasible individual")
    if best.size and best[-1] > 0:
        ax.annotate(f"final best {best[-1]:.4g}", xy=(gen[-1], best[-1]), xytext=(-8 if gen[-1] > 0 else 8, 10),
                    textcoords="offset points", ha="right" if gen[-1] > 0 else "left", fontsize=9,
                    color="#1f4fd6")
    ax.set_xlim(0, max(1, int(gen[-1]) if gen.size else 1))
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel("cost function")
    ax.grid(True, which="major", alpha=0.35)
    _minor_grid(ax)
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title(title or "Convergence history")
    ax.text(0.0, 1.0, f" {result.nfev} evaluations", transform=ax.transAxes, ha="left", va="bottom",
            fontsize=9, color="0.35")
    save_png(fig, path, dpi=100)


def _minor_grid(ax) -> None:
    """The log axis' minor grid (2..9 x 10^k) as lines of their own, without
    minor ticks: matplotlib's minor ticks were half the convergence plot's time."""
    lo, hi = ax.get_ylim()
    minor = LogLocator(base=10.0, subs=np.arange(2.0, 10.0)).tick_values(lo, hi)
    ax.yaxis.set_minor_locator(NullLocator())
    ax.hlines(minor[(minor >= lo) & (minor <= hi)], 0.0, 1.0, transform=ax.get_yaxis_transform(),
              colors=mcolors.to_rgba("#b0b0b0", 0.12), lw=0.8, zorder=1.5)
    ax.set_ylim(lo, hi)  # the lines are not data: the limits stay


#: Most UAV panels of profile.png (a larger team shows those with the least vertical clearance).
MAX_PROFILE_PANELS = 12


def _along(terrain, grid: np.ndarray, e: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``grid (ny, nx)`` of ``terrain`` at the cells holding the points (NaN off the terrain)."""
    ny, nx = grid.shape
    c = np.floor((e - terrain.east0_m) / terrain.cell_m).astype(np.int64)
    r = np.floor((n - terrain.north0_m) / terrain.cell_m).astype(np.int64)
    inside = (c >= 0) & (r >= 0) & (c < nx) & (r < ny)
    return np.where(inside, grid[np.clip(r, 0, ny - 1), np.clip(c, 0, nx - 1)], np.nan)


def plot_profile(plan: "Plan", path) -> None:
    """Write ``profile.png``: per UAV, along the distance flown, the terrain under its track (each
    cell's centre and its highest point), the altitude flown, the clearance floor (alt_m -
    vertical_clearance_m, where terrain becomes an obstacle) and the waypoints."""
    sc, t = plan.scenario, plan.terrain
    wp = np.asarray(plan.paths.waypoints_m, dtype=float)
    names = [u.name for u in sc.doc.uav]
    vclear = float(sc.doc.flight.vertical_clearance_m)
    peak_grid = getattr(t, "peak_m", None)
    rows = []
    for j in range(wp.shape[0]):
        seg = np.hypot(*np.diff(wp[j], axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        d = np.linspace(0.0, cum[-1], max(2, int(cum[-1] / (0.25 * t.cell_m)) + 1))
        e, n = np.interp(d, cum, wp[j, :, 0]), np.interp(d, cum, wp[j, :, 1])
        ground = _along(t, np.asarray(t.elevation_m), e, n)
        top = _along(t, np.asarray(peak_grid), e, n) if peak_grid is not None else ground
        alt = float(sc.alt_m[j])
        rows.append((j, d, cum, ground, top, alt, alt - vclear - float(np.nanmax(top, initial=0.0))))
    if len(rows) > MAX_PROFILE_PANELS:
        rows = sorted(rows, key=lambda r: r[6])[:MAX_PROFILE_PANELS]
    ncol = 1 if len(rows) <= 3 else 2
    nrow = -(-len(rows) // ncol)
    fig = Figure(figsize=(10.0 if ncol == 2 else 9.0, 1.2 + 2.1 * nrow), dpi=100)
    height = 1.2 + 2.1 * nrow
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.85 / height, top=1.0 - 0.7 / height, hspace=0.6, wspace=0.18)
    for k, (j, d, cum, ground, top, alt, slack) in enumerate(rows):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        c = uav_color(j)
        km = d / 1000.0
        ax.fill_between(km, 0.0, np.nan_to_num(ground), color="#c8b48a", lw=0, label="terrain under the track")
        ax.plot(km, top, color="#7a6340", lw=0.9, label="highest terrain in the cell")
        ax.axhline(alt - vclear, color="#d62728", ls="--", lw=1.1, label=f"obstacle floor (alt - {vclear:g} m)")
        ax.plot([0.0, km[-1]], [alt, alt], color=c, lw=2.0, label="altitude flown")
        ax.plot(cum / 1000.0, np.full(cum.size, alt), "o", ms=5, mfc="white", mec=c, mew=1.6, label="waypoints")
        ax.set_xlim(0.0, km[-1])
        ax.set_ylim(0.0, max(alt * 1.15, float(np.nanmax(top, initial=0.0)) * 1.1, 1.0))
        peak = float(np.nanmax(top, initial=0.0))
        ax.set_title(f"{names[j]}: highest terrain under it {peak:.0f} m, {abs(slack):.0f} m "
                     f"{'below' if slack >= 0 else 'ABOVE'} the obstacle floor", fontsize=9.5)
        ax.grid(True, alpha=0.2)
        if k >= len(rows) - ncol:
            ax.set_xlabel("distance flown (km)")
        if k % ncol == 0:
            ax.set_ylabel("m above sea level")
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncols=5, fontsize=8.5, frameon=False)
    more = "" if len(rows) == wp.shape[0] else f" ({len(rows)} of {wp.shape[0]} UAVs: the least vertical clearance)"
    fig.suptitle(f"{sc.name}: terrain profile along each UAV's path{more}", fontsize=12)
    save_png(fig, path, dpi=100)
