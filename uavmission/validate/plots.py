"""``validation.png``: what ``uavmission validate`` found, as a picture.

Left, the planned paths (dashed) and the flown tracks (solid) over the
terrain with the grown obstacles and the terminal zone, and a cross at the
worst point of every failed check; right, the distance of each pair over
time (solid outside the terminal zone, faint inside it), the planned
distance (dashed) and ``d_safe``.

Same style as :mod:`uavmission.planner.plots` (shared through
:mod:`uavmission.plotstyle`, which loads neither numba nor the planner):
matplotlib's object API with the Agg canvas, no ``pyplot`` state.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..atomic import write_files_atomically
from ..plotstyle import (OUTLINE_STYLES, cell_centres, draw_terrain, obstacle_outline, save_png, sea_patch,
                         style_map_axes, terminal_zone, uav_color)

if TYPE_CHECKING:  # pragma: no cover
    from . import ValidationReport

__all__ = ["plot_validation", "write_validation_png"]

_PAIR_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d", "#666666")


def _terrain_layer(ax, report: "ValidationReport", handles: list) -> tuple[np.ndarray, np.ndarray]:
    """The terrain and the grown obstacles at each UAV altitude; the map's
    extent (lower left, upper right; infinite without terrain)."""
    plan = report.plan
    terrain = report.terrain
    lo = np.array([np.inf, np.inf])
    hi = -lo
    if terrain is None:
        return lo, hi
    w, s, e, n = terrain.extent_m
    draw_terrain(ax, terrain)
    lo, hi = np.array([w, s]), np.array([e, n])
    ce, cn = cell_centres(terrain)
    done: set[float] = set()
    for u in plan.uavs:
        if u.alt_m in done:
            continue
        done.add(u.alt_m)
        mask = terrain.obstacles(u.alt_m, plan.vertical_clearance_m, plan.margin_m)
        if mask.any() and not mask.all():
            handles.append(obstacle_outline(
                ax, ce, cn, mask, ls=OUTLINE_STYLES[(len(done) - 1) % len(OUTLINE_STYLES)], lw=1.2,
                label=f"grown obstacles at {u.alt_m:.0f} m (margin {plan.margin_m:.0f} m)"))
    handles.append(sea_patch())
    return lo, hi


def _paths_and_tracks(ax, report: "ValidationReport", lo, hi, handles: list) -> tuple[np.ndarray, np.ndarray]:
    """Each UAV's planned path (dashed, waypoints, start square) and flown
    track from the coordinated start on (solid); the extent grown to them."""
    plan = report.plan
    for j, u in enumerate(plan.uavs):
        c = uav_color(j)
        wp = u.waypoints_m
        ax.plot(wp[:, 0], wp[:, 1], "--", color=c, lw=1.4, zorder=4, dashes=(5, 3))
        ax.plot(wp[1:-1, 0], wp[1:-1, 1], "o", ms=5, mfc="white", mec=c, mew=1.5, zorder=6)
        ax.plot(wp[0, 0], wp[0, 1], "s", ms=9, mfc=c, mec="white", mew=1.2, zorder=7)
        tr = report.flown.of(j)
        sel = tr["t_s"] >= 0.0
        rep = report.uav(u.name)
        label = f"{u.name}: {'pass' if rep.passed else 'FAIL'}"
        if sel.any():
            ax.plot(tr["east_m"][sel], tr["north_m"][sel], "-", color="white", lw=3.6, zorder=4.5, alpha=0.8)
            ax.plot(tr["east_m"][sel], tr["north_m"][sel], "-", color=c, lw=1.8, zorder=5)
            lo = np.minimum(lo, [tr["east_m"][sel].min(), tr["north_m"][sel].min()])
            hi = np.maximum(hi, [tr["east_m"][sel].max(), tr["north_m"][sel].max()])
        else:
            label += " (not flown)"
        lo = np.minimum(lo, wp.min(axis=0))
        hi = np.maximum(hi, wp.max(axis=0))
        handles.append(Line2D([], [], color=c, lw=1.8, label=label))
    return lo, hi


def _failure_marks(ax, report: "ValidationReport", span: float) -> int:
    """A cross at the worst point of each failed check (the first eight
    labelled); the number of crosses."""
    shown = 0
    labelled: list[tuple[float, float]] = []
    for c in report.failures:
        wh = c.where
        if wh is None or wh.east_m is None or wh.north_m is None or c.check == "arrival_spread":
            continue
        ax.plot(wh.east_m, wh.north_m, marker="X", ms=13, mfc="#ff1a1a", mec="k", mew=1.0, ls="none", zorder=10)
        if shown < 8:
            # Labels of points close together (two checks failing at one waypoint) are stacked.
            near = sum(1 for e, n in labelled if np.hypot(e - wh.east_m, n - wh.north_m) < 0.04 * span)
            labelled.append((wh.east_m, wh.north_m))
            ax.annotate(f"{c.subject} {c.check}", xy=(wh.east_m, wh.north_m), xytext=(8, 8 + 14 * near),
                        textcoords="offset points", fontsize=8.5, zorder=11,
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="#ff1a1a", lw=0.8, alpha=0.9))
        shown += 1
    return shown


def _map(ax, report: "ValidationReport") -> list:
    plan = report.plan
    handles: list = []
    lo, hi = _terrain_layer(ax, report, handles)
    r = report.thresholds.terminal_radius_m or 0.0
    if r > 0:
        handles.append(terminal_zone(ax, plan.target_m, r, lw=1.4))
    lo, hi = _paths_and_tracks(ax, report, lo, hi, handles)
    ax.plot(*plan.target_m, marker="*", ms=20, mfc="gold", mec="k", mew=1.2, ls="none", zorder=9)
    shown = _failure_marks(ax, report, float(max(hi - lo)) if np.all(np.isfinite(lo)) else 1000.0)
    handles[:0] = [
        Line2D([], [], color="0.3", lw=1.4, ls="--", dashes=(5, 3), label="planned path"),
        Line2D([], [], color="0.3", lw=1.8, label="flown track"),
        Line2D([], [], marker="*", ms=14, mfc="gold", mec="k", ls="none", label="target"),
    ]
    if shown:
        handles.append(Line2D([], [], marker="X", ms=10, mfc="#ff1a1a", mec="k", ls="none",
                              label="worst point of a failed check"))
    if np.all(np.isfinite(lo)):
        pad = 0.03 * float(max(hi - lo))
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    style_map_axes(ax)
    ax.set_title("planned (dashed) and flown (solid) over the terrain")
    return handles


def _separation(ax, report: "ValidationReport") -> None:
    plan = report.plan
    d_safe = report.thresholds.min_separation_m
    top = d_safe or 0.0
    for k, (s, ps) in enumerate(zip(report.separations, report.planned_separations)):
        c = _PAIR_COLORS[k % len(_PAIR_COLORS)]
        name = f"{plan.uavs[s.a].name}/{plan.uavs[s.b].name}"
        if ps.t_s.size:
            ax.plot(ps.t_s, ps.distance_m, "--", color=c, lw=1.0, alpha=0.8)
        if s.t_s.size:
            ax.plot(s.t_s, s.distance_m, "-", color=c, lw=1.0, alpha=0.3)
            outside = np.where(s.exempt, np.nan, s.distance_m)
            top = max(top, float(np.nanmax(s.distance_m)))
            m = s.min_outside()
            # The minimum goes in the legend, not beside its marker: close pairs' labels would pile up.
            label = name if m is None else f"{name}: min {m[0]:.0f} m at {float(s.t_s[m[1]]):.0f} s"
            ax.plot(s.t_s, outside, "-", color=c, lw=2.0, label=label)
            if m is not None:
                dmin, i = m
                ok = d_safe is None or dmin >= d_safe
                ax.plot(s.t_s[i], dmin, marker="o" if ok else "X", ms=7 if ok else 11, color=c,
                        mec="k" if ok else "#ff1a1a", zorder=5)
        else:
            ax.plot([], [], "-", color=c, lw=2.0, label=f"{name} (no common flight)")
    if d_safe is not None:
        ax.axhline(d_safe, color="#d62728", ls="--", lw=1.6, label=f"d_safe = {d_safe:g} m")
    ax.plot([], [], "--", color="0.4", lw=1.0, label="planned")
    ax.plot([], [], "-", color="0.4", lw=1.0, alpha=0.3, label="inside the terminal zone (exempt)")
    ax.set_ylim(0, 1.08 * top if top > 0 else 1.0)
    ax.set_xlabel("time after the coordinated start (s)")
    ax.set_ylabel("distance between the two UAVs (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=9)
    ax.set_title(f"separation of each pair (sampled every {report.thresholds.step_s:g} s)")


def plot_validation(report: "ValidationReport", path) -> None:
    """Write ``validation.png`` of ``report`` to ``path`` (PNG, about
    1600 x 850 px)."""
    fig = Figure(figsize=(16.0, 8.5), dpi=100, layout="constrained")
    gs = fig.add_gridspec(1, 2, width_ratios=[1.05, 1.0])
    handles = _map(fig.add_subplot(gs[0, 0]), report)
    _separation(fig.add_subplot(gs[0, 1]), report)
    fig.legend(handles=handles, loc="outside lower left", ncols=3, fontsize=9, frameon=False)
    fails = report.failures
    status = "all checks pass" if not fails else f"{len(fails)} of {len(report.checks)} checks FAIL"
    src = report.source.get("label", report.source.get("kind", ""))
    wind = report.source.get("wind")
    if wind is not None and (wind["planned"]["speed_m_s"] or wind["flown"]["speed_m_s"]):
        src += f" in {wind['flown']['text']} (planned: {wind['planned']['text']})"
    names = ", ".join(f"{c.subject} {c.check}" for c in fails[:6]) + (" …" if len(fails) > 6 else "")
    fig.suptitle(f"{report.plan.name}: validation of the {src}: {status}" + (f"\n{names}" if fails else ""),
                 fontsize=13, color="k" if not fails else "#b00000")
    save_png(fig, path, dpi=100)


def write_validation_png(report: "ValidationReport", out_dir=None) -> Path:
    """Write ``validation.png`` into ``out_dir`` (default: the plan
    directory) atomically; returns its path."""
    out_dir = Path(out_dir) if out_dir is not None else report.plan.plan_dir
    return write_files_atomically(out_dir, {"validation.png": lambda p: plot_validation(report, p)})[0]
