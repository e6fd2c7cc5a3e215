"""PNG figures of a plan: the map (terrain, obstacles, paths) and the DE
convergence history (the paper's Fig. 7).

Uses matplotlib's object API with the Agg canvas (``Figure`` +
``FigureCanvasAgg``); importing this module does not touch ``pyplot`` or the
global backend, so it is safe in threads and in headless processes.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib import colors as mcolors
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.colors import LightSource
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import MaxNLocator

if TYPE_CHECKING:  # pragma: no cover
    from .de import DEResult
    from .run import Plan

__all__ = ["plot_map", "plot_convergence"]

SEA_RGB = np.array(mcolors.to_rgb("#a9cfe8"))
_LAND_CMAP = mcolors.LinearSegmentedColormap.from_list(
    "land", ["#e8dfb0", "#b5c98a", "#7aa35a", "#9c8552", "#c9b9a6", "#f4f1ec"])
_UAV_COLORS = ("#d62728", "#1f4fd6", "#ff7f0e", "#9400d3", "#008b8b", "#e377c2",
               "#5a3d1e", "#000000", "#6b8e00", "#17becf")


def _uav_color(j: int) -> str:
    return _UAV_COLORS[j % len(_UAV_COLORS)]


def _save(fig: Figure, path, dpi: float) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(str(Path(path)), dpi=dpi, format="png")


def _terrain_rgb(elev: np.ndarray, cell_m: float) -> tuple[np.ndarray, float]:
    """Hill-shaded land over a flat sea colour; returns ``(rgb (ny, nx, 3), max elevation)``."""
    elev = np.asarray(elev, dtype=float)
    top = float(np.nanmax(elev)) if elev.size else 0.0
    land = elev > 0.0
    rgb = np.empty(elev.shape + (3,))
    rgb[...] = SEA_RGB
    if top > 0.0 and land.any():
        norm = elev / top
        base = _LAND_CMAP(norm)[..., :3]
        ls = LightSource(azdeg=315, altdeg=45)
        # Row 0 is south but LightSource assumes row 0 at the top: flip in and out.
        shaded = ls.shade_rgb(base[::-1], elev[::-1], fraction=1.0, blend_mode="soft",
                              vert_exag=1.0, dx=cell_m, dy=cell_m)[::-1]
        rgb[land] = shaded[land][:, :3]
    return rgb, top


def plot_map(plan: "Plan", path) -> None:
    """Write a map of ``plan`` to ``path`` (PNG, about 1000 x 1000 px).

    Terrain (hill-shaded, sea flat blue), the grown obstacle outline, each
    UAV's start, path and waypoints, the target, the terminal zone and the
    final approach directions.
    """
    sc, terrain, paths = plan.scenario, plan.terrain, plan.paths
    wp = np.asarray(paths.waypoints_m, dtype=float)
    n_uav = wp.shape[0]
    names = [u.name for u in sc.doc.uav]
    target = np.asarray(sc.target_m, dtype=float)
    w, s, e, n = terrain.extent_m

    fig = Figure(figsize=(10.0, 10.0), dpi=100, layout="constrained")
    ax = fig.add_subplot()

    rgb, top = _terrain_rgb(terrain.elevation_m, terrain.cell_m)
    ax.imshow(rgb, origin="lower", extent=(w, e, s, n), interpolation="bilinear", zorder=0)
    if top > 0.0:
        sm = ScalarMappable(norm=mcolors.Normalize(0.0, top), cmap=_LAND_CMAP)
        cb = fig.colorbar(sm, ax=ax, shrink=0.6, pad=0.01, aspect=30)
        cb.set_label("land elevation (m above sea level)")

    # Grown obstacle outline(s): one per distinct mask (UAVs at one altitude share it).
    ny, nx = terrain.shape
    ce = terrain.east0_m + (np.arange(nx) + 0.5) * terrain.cell_m
    cn = terrain.north0_m + (np.arange(ny) + 0.5) * terrain.cell_m
    handles: list = []
    masks = np.asarray(plan.problem.masks)
    drawn: list[np.ndarray] = []
    styles = ("-", "--", ":", "-.")
    for j in range(masks.shape[0]):
        m = masks[j]
        if any(np.array_equal(m, d) for d in drawn):
            continue
        drawn.append(m)
        if not m.any() or m.all():
            continue
        ls = styles[(len(drawn) - 1) % len(styles)]
        ax.contour(ce, cn, m.astype(float), levels=[0.5], colors="#3a0000", linewidths=1.4,
                   linestyles=ls, zorder=2)
        alt = float(sc.alt_m[j])
        label = "grown obstacle outline" if masks.shape[0] == 1 or all(
            np.array_equal(masks[0], masks[k]) for k in range(masks.shape[0])) \
            else f"grown obstacles at {alt:.0f} m"
        handles.append(Line2D([], [], color="#3a0000", lw=1.4, ls=ls,
                              label=f"{label} (margin {sc.doc.flight.margin_m:.0f} m)"))

    # Terminal zone.
    r_term = float(sc.terminal_radius_m)
    if r_term > 0.0:
        ax.add_patch(Circle(tuple(target), r_term, fill=False, ls=(0, (6, 4)), lw=1.6,
                            ec="k", zorder=3))
        handles.append(Line2D([], [], color="k", lw=1.6, ls=(0, (6, 4)),
                              label=f"terminal zone (r = {r_term:.0f} m)"))

    # Paths, waypoints, starts and the final approach arrows.
    approach = np.asarray(plan.approach_deg, dtype=float)
    span = max(e - w, n - s)
    for j in range(n_uav):
        c = _uav_color(j)
        ax.plot(wp[j, :, 0], wp[j, :, 1], "-", color="white", lw=4.2, zorder=4, solid_capstyle="round")
        ax.plot(wp[j, :, 0], wp[j, :, 1], "-", color=c, lw=2.2, zorder=5, solid_capstyle="round")
        ax.plot(wp[j, 1:-1, 0], wp[j, 1:-1, 1], "o", ms=6.5, mfc="white", mec=c, mew=2.0, zorder=6)
        ax.plot(wp[j, 0, 0], wp[j, 0, 1], "s", ms=10, mfc=c, mec="white", mew=1.5, zorder=7)
        # Name label beside the start, pushed away from the path's first leg.
        d0 = wp[j, 1] - wp[j, 0]
        nd = float(np.hypot(*d0))
        off = (-d0 / nd) * 14.0 if nd > 0 else np.array([10.0, 10.0])
        ax.annotate(names[j], xy=tuple(wp[j, 0]), xytext=(off[0], off[1]), textcoords="offset points",
                    ha="center", va="center", fontsize=12, fontweight="bold", color=c, zorder=8,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=c, lw=1.0, alpha=0.9))
        # Arrow on the last leg, ending at the target.
        a, b = wp[j, -2], wp[j, -1]
        leg = b - a
        length = float(np.hypot(*leg))
        if length > 0:
            tail = b - leg / length * min(length, 0.12 * span)
            ax.annotate("", xy=tuple(b), xytext=tuple(tail), zorder=6,
                        arrowprops=dict(arrowstyle="-|>,head_length=0.9,head_width=0.45",
                                        color=c, lw=2.6, shrinkA=0, shrinkB=6))
        t_arr = float(paths.arrival_s[j])
        handles.append(Line2D([], [], color=c, lw=2.2, marker="o", mfc="white", mec=c, mew=2.0,
                              label=f"{names[j]}: {paths.length_m[j] / 1000:.2f} km, arrives {t_arr:.0f} s, "
                                    f"approach azimuth {approach[j]:.0f}°"))

    ax.plot(*target, marker="*", ms=24, mfc="gold", mec="k", mew=1.3, ls="none", zorder=9)
    handles.insert(0, Line2D([], [], marker="*", ms=16, mfc="gold", mec="k", ls="none", label="target"))
    handles.insert(1, Line2D([], [], marker="s", ms=9, mfc="0.4", mec="white", ls="none", label="start"))
    handles.append(Patch(fc=SEA_RGB, ec="0.5", label="sea"))

    # Limits: the terrain, widened if a path leaves it.
    lo = np.minimum([w, s], wp.reshape(-1, 2).min(axis=0))
    hi = np.maximum([e, n], wp.reshape(-1, 2).max(axis=0))
    pad = 0.02 * float(max(hi - lo))
    ax.set_xlim(lo[0] - pad * (lo[0] < w), hi[0] + pad * (hi[0] > e))
    ax.set_ylim(lo[1] - pad * (lo[1] < s), hi[1] + pad * (hi[1] > n))
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.ticklabel_format(style="plain", useOffset=False)
    ax.grid(True, color="k", alpha=0.12, lw=0.6)
    # Below the map, so it never hides a start or a path.
    fig.legend(handles=handles, loc="outside lower center", ncols=2, fontsize=9.5, frameon=False)

    status = "feasible" if plan.feasible else "INFEASIBLE"
    ref = getattr(plan, "refinement", None)
    refined = ", arrival times refined" if ref is not None and getattr(ref, "applied", False) else ""
    fig.suptitle(f"{sc.name}: {status}, arrival spread {plan.arrival_spread_pct:.2f} %, "
                 f"cost {plan.cost:.4g}\n"
                 f"seed {plan.seed}, {plan.result.nit} generations, {plan.result.nfev} evaluations{refined}; "
                 f"approach azimuth = target \u2192 last free waypoint, deg CCW from east", fontsize=12)
    _save(fig, path, dpi=100)


def plot_convergence(result: "DEResult", path, title: str = "") -> None:
    """Write the best and worst cost per generation (log scale) to ``path`` (PNG)."""
    best = np.asarray(result.best_history, dtype=float)
    worst = np.asarray(result.worst_history, dtype=float)
    gen = np.arange(best.size)
    fig = Figure(figsize=(8.0, 5.0), dpi=100, layout="constrained")
    ax = fig.add_subplot()
    # Markers only when there are few generations (a single point needs one).
    mk = dict(marker="o", ms=4) if best.size <= 30 else {}
    # Log axis: mask non-positive costs (a perfect 0 cannot be drawn).
    ax.plot(gen, np.where(worst > 0, worst, np.nan), "-", color="#d62728", lw=1.8,
            label="worst individual", **mk)
    ax.plot(gen, np.where(best > 0, best, np.nan), "-", color="#1f4fd6", lw=1.8,
            label="best individual", **mk)
    ax.set_yscale("log")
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
    ax.grid(True, which="minor", alpha=0.12)
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title(title or "Convergence history")
    ax.text(0.0, 1.0, f" {result.nfev} evaluations", transform=ax.transAxes, ha="left", va="bottom",
            fontsize=9, color="0.35")
    _save(fig, path, dpi=100)
