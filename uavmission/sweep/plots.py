"""``sweep.png``: per measure (arrival spread, minimum separation, minimum
terrain clearance) a histogram and the empirical CDF of every coordinator
mode, against its limit (a dashed line; the side that fails is shaded).
matplotlib's object API on an Agg canvas (:func:`uavmission.plotstyle.save_png`)."""

from __future__ import annotations

import numpy as np

from ..plotstyle import save_png
from .run import SweepResult

__all__ = ["draw_sweep"]

_COLORS = {False: "#d62728", True: "#1f4fd6"}
_LABEL = {False: "without coordinator", True: "with coordinator"}


def _measure(ax_h, ax_c, res: SweepResult, key: str, limit: float, xlabel: str, fail_below: bool,
             log: bool = False) -> None:
    finite = [c[key][np.isfinite(c[key])] for c in res.results.values()]
    allv = np.concatenate(finite) if finite else np.zeros(0)
    if log:  # spreads from milliseconds to minutes: a log axis, zeros drawn at a millisecond
        allv = np.maximum(allv, 1e-3)
    lo, hi = (float(allv.min()), float(allv.max())) if allv.size else (0.0, 1.0)
    lo, hi = min(lo, limit), max(hi, limit)
    if hi <= lo:
        hi = lo + 1.0
    if log:  # room on both sides, so a value at an edge is seen
        lo, hi = lo / 1.5, hi * 1.5
    else:
        lo, hi = lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo)
    bins = np.geomspace(lo, hi, 41) if log else np.linspace(lo, hi, 41)
    for mode, c in res.results.items():
        v = c[key]
        f = v[np.isfinite(v)]
        if log:
            f, v = np.maximum(f, 1e-3), np.maximum(v, 1e-3)
        missing = v.size - f.size
        label = _LABEL[mode] + (f" ({missing} not arrived)" if missing else "")
        ax_h.hist(f, bins=bins, color=_COLORS[mode], alpha=0.45, label=label)
        x = np.sort(v)  # inf (not arrived) stays at the top: the CDF never reaches 1 then
        y = np.arange(1, x.size + 1) / max(x.size, 1)
        ok = np.isfinite(x)
        ax_c.step(x[ok], y[ok], where="post", color=_COLORS[mode], label=_LABEL[mode])
    for ax in (ax_h, ax_c):
        ax.axvline(limit, color="k", ls="--", lw=1.2)
        if fail_below:
            ax.axvspan(lo, limit, color="k", alpha=0.06)
        else:
            ax.axvspan(limit, hi, color="k", alpha=0.06)
        ax.set_xlim(lo, hi)
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.grid(True, alpha=0.2)
    ax_h.set_ylabel("runs")
    ax_c.set_ylabel("fraction of runs")
    ax_c.set_ylim(0, 1.02)
    ax_h.legend(fontsize=8, loc="best")


def draw_sweep(res: SweepResult, path) -> None:
    from matplotlib.figure import Figure

    team = res.team
    fig = Figure(figsize=(11, 11))
    axes = fig.subplots(3, 2)
    _measure(axes[0, 0], axes[0, 1], res, "spread_s", team.arrival_tolerance_s,
             f"arrival spread (s, log); limit {team.arrival_tolerance_s:g} s", fail_below=False, log=True)
    _measure(axes[1, 0], axes[1, 1], res, "min_separation_m", team.d_safe_m,
             f"minimum separation outside the final approach (m); d_safe {team.d_safe_m:g} m", fail_below=True)
    _measure(axes[2, 0], axes[2, 1], res, "min_clearance_m", team.vertical_clearance_m,
             f"minimum height over terrain (m); vertical clearance {team.vertical_clearance_m:g} m", fail_below=True)
    cfg = res.cfg
    fig.suptitle(f"{team.name}: {cfg.runs} runs per mode, seed {cfg.seed}; wind {cfg.wind_speed_m_s.text()} m/s "
                 f"from {cfg.wind_from_deg.text()} deg, gusts {cfg.gust_sigma_m_s.text()} m/s, start skew "
                 f"{cfg.start_skew_s.text()} s")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    save_png(fig, path)
