#!/usr/bin/env python3
"""Time on target in wind (issue 12): wind-aware plans against calm plans flown in the wind (not a test).

For each wind scenario (``missions/*wind*.toml``, default ``short3-wind`` and
``paper-case1-wind``) and seed, two plans, both exported for the scenario's
profile (ArduPlane: DO_CHANGE_SPEED type 0, airspeed, 9..22 m/s):

* **wind plan**: the scenario as shipped, planned for its ``[wind]``;
* **calm plan**: the same scenario without ``[wind]``;

each re-flown independently by ``validate`` (the mission files from disk,
each leg at its commanded airspeed, crabbing, in the scenario's wind) and the
calm plan also in calm air, and both in the ``--also`` winds (default 5 m/s
from 270°, a wind neither plan knows).  Per row: planning time, the worst waypoint time
error, the arrival spread, the smallest separation outside the terminal zone
against d_safe, the exit code ``uavmission validate`` would give (0 pass, 3 a
check fails), the range of commanded speeds, and the airspeeds it would take
to keep the plan's schedule on its paths in the wind (ArduPlane's 9..22 m/s
or not: a calm plan may need new paths, not only new speeds).  Markdown::

    python tools/bench_wind.py [--scenarios short3-wind,paper-case1-wind] [--seeds 3] [--also 5@270]

One core.  ``--figure FILE`` also draws the arrival errors per UAV (PNG).
"""

from __future__ import annotations

import _bench  # noqa: F401  (first: one core before numpy/numba are imported)

import argparse  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavmission.flight import UniformWind, leg_airspeeds_m_s  # noqa: E402
from uavmission.pipeline import write_plan_dir  # noqa: E402
from uavmission.planner.run import plan as run_plan  # noqa: E402
from uavmission.scenario import load_scenario, resolve  # noqa: E402
from uavmission.terrain import build_terrain  # noqa: E402
from uavmission.validate import parse_wind, validate_plan_dir  # noqa: E402

log = logging.getLogger("bench_wind")


def _row(report) -> dict:
    err = np.concatenate([u.time_error_s for u in report.uavs])
    arr = np.array([u.t_flown_s[-1] for u in report.uavs])
    seps = [c.value for c in report.fleet if c.check == "separation" and c.value is not None]
    return {"worst_wp_s": float(np.nanmax(np.abs(err))), "spread_s": float(np.ptp(arr)),
            "min_sep_m": min(seps) if seps else float("nan"), "exit": 0 if report.passed else 3,
            "arrival_err_s": [u.arrival_error_s for u in report.uavs]}


def hold_airspeeds(doc, wind: UniformWind) -> tuple[float, float]:
    """The airspeeds that would keep the plan's ground schedule in ``wind`` (its paths unchanged)."""
    va = []
    for u in doc.uavs:
        gs = np.hypot(*np.diff(u.points_m, axis=0).T) / np.diff(u.t_s)
        va.append(leg_airspeeds_m_s(gs, *wind.leg_components(u.points_m)))
    va = np.concatenate(va)
    return float(np.nanmin(va)), float(np.nanmax(va))


def run_case(name: str, seed: int, work: Path, extra: list[str]) -> list[dict]:
    loaded = load_scenario(ROOT / "missions" / f"{name}.toml")
    w = loaded.doc.wind
    wind = UniformWind.from_metar(w.speed_m_s, w.from_deg)
    rows = []
    for variant, ld in (("wind plan", loaded), ("calm plan", replace(loaded, doc=loaded.doc.model_copy(
            update={"wind": None})))):
        sc = resolve(ld)
        terrain = build_terrain(sc)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t0 = time.perf_counter()
            p = run_plan(sc, seed=seed, terrain=terrain)
            plan_s = time.perf_counter() - t0
            d = work / f"{name}-{variant.split()[0]}-{seed}"
            write_plan_dir(p, d, images=False)
            flights = [("in the wind", wind)] + ([("calm air", UniformWind())] if variant == "calm plan" else [])
            flights += [(f"in {parse_wind(e).text()} (unplanned)", parse_wind(e)) for e in extra]
            for label, fw in flights:
                rep = validate_plan_dir(d, wind=fw)
                speeds = np.concatenate([u.leg_speeds_m_s for u in rep.plan.doc.missions.uavs])
                rows.append({"scenario": name, "seed": seed, "variant": variant, "flown": label, "plan_s": plan_s,
                             "d_safe_m": p.problem.d_safe_m, "airspeeds": (float(speeds.min()), float(speeds.max())),
                             "hold": hold_airspeeds(rep.plan.doc, wind),
                             "coordinated": bool(np.ptp(p.paths.arrival_s) <= sc.doc.coordination.arrival_tolerance_s),
                             "names": rep.plan.names, **_row(rep)})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| scenario | seed | plan | re-flown | plan time s | worst waypoint error s | arrival spread s | "
           "min separation m (d_safe) | commanded m/s | airspeeds to keep it in the wind m/s | validate exit |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {r['seed']} | {r['variant']} | {r['flown']} | {r['plan_s']:.2f} | "
                   f"{r['worst_wp_s']:.3f} | {r['spread_s']:.3f} | {r['min_sep_m']:.0f} ({r['d_safe_m']:g}) | "
                   f"{r['airspeeds'][0]:.1f}..{r['airspeeds'][1]:.1f} | {r['hold'][0]:.1f}..{r['hold'][1]:.1f} | "
                   f"{r['exit']} |")
    return "\n".join(out)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    labels = [f"{r['scenario']} s{r['seed']}\n{r['variant']}, {r['flown']}" for r in rows]
    for i, r in enumerate(rows):
        ax.scatter(np.full(len(r["arrival_err_s"]), i), r["arrival_err_s"], s=18)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(range(len(rows)), labels, rotation=90, fontsize=6)
    ax.set_ylabel("arrival error, s (flown − planned)")
    ax.set_title("Re-flown missions: arrival error per UAV")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", default="short3-wind,paper-case1-wind",
                    help="comma-separated scenario names of missions/ (each with a [wind] section)")
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0 .. N-1")
    ap.add_argument("--figure", type=Path, help="also draw the arrival errors to this PNG")
    ap.add_argument("--also", default="5@270", help="comma-separated further winds SPEED@FROM to re-fly both plans in "
                                                   "(unplanned; '' for none)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in [s.strip() for s in args.scenarios.split(",") if s.strip()]:
            for seed in range(args.seeds):
                rows += run_case(name, seed, Path(tmp), [w for w in args.also.split(",") if w.strip()])
    sys.stdout.write(table(rows) + "\n")
    if args.figure is not None:
        figure(rows, args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
