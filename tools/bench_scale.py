#!/usr/bin/env python3
"""Benchmark of the planner against problem size (not a test).

One markdown table: UAVs x free waypoints (paper-case1 3x3, unseen-5uav-islands
5x3, unseen-8uav-5wp 8x5, unseen-24uav-8wp 24x8) against

* wall time to a plan: the ``uavmission.planner.run.plan`` call (terrain
  built beforehand, numba warmed up on a 1-generation plan first), one core;
* evaluations (``result.nfev``) and the generation of the first feasible
  individual;
* feasible (f2 = f4 = 0 for the plan's final design vector);
* arrival spread, 100 (t_max - t_min) / t_max, of the plan (after refinement);
* minimum separation outside the terminal zone (m), against d_safe;
* the violations ``tools/terrain_check.py`` finds on the written plan
  directory against the raw terrain (samples <= 10 m apart, the scenario's
  margin; in brackets the deepest intrusion into the margin, m).

Each scenario is planned with its own settings (the paper's DE: population
50, F 1.05, Cr 0.85, 200 generations), once per seed::

    python tools/bench_scale.py [--seeds 0,1,2] [--cases case1,5uav,8x5,24x8]

``--cases`` takes the short names above, scenario stems of missions/
(``unseen-strait``) or paths to scenario files.
"""

from __future__ import annotations


from _bench import int_list  # noqa: E402  (first: one core before numpy/numba are imported)

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
for _p in (ROOT, ROOT / "tools"):
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import terrain_check  # noqa: E402
from uavmission.pipeline import write_plan_dir  # noqa: E402
from uavmission.planner.run import plan  # noqa: E402
from uavmission.scenario import load_scenario, resolve  # noqa: E402
from uavmission.terrain import build_terrain  # noqa: E402

CASES = {
    "case1": "paper-case1",
    "5uav": "unseen-5uav-islands",
    "8x5": "unseen-8uav-5wp",
    "24x8": "unseen-24uav-8wp",
}
DEFAULT_CASES = "case1,5uav,8x5,24x8"


def scenario_path(name: str) -> Path:
    """A case's scenario file: a short name, a stem of missions/ or a path."""
    stem = CASES.get(name, name)
    for p in (ROOT / "missions" / f"{stem}.toml", Path(name)):
        if p.is_file():
            return p
    raise argparse.ArgumentTypeError(f"{name!r}: not one of {', '.join(CASES)}, a missions/ stem or a file")


def warm_up() -> None:
    """JIT compile (or load the cache of) the kernels on a tiny plan."""
    sc = resolve(load_scenario(ROOT / "missions" / "paper-case1.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan(sc, generations=1, population=8)


def run_case(path: Path, seed: int) -> dict:
    """Plan one scenario with one seed; the row of the table."""
    sc = resolve(load_scenario(path))
    terrain = build_terrain(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        t0 = time.perf_counter()
        p = plan(sc, seed=seed, terrain=terrain)
        wall = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bench_scale_") as tmp:
        d = Path(tmp) / "plan"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            write_plan_dir(p, d, images=False, missions=False)
        found = terrain_check.check_plan_dir(d)
    margin = sc.doc.flight.margin_m
    deepest = max((margin - v.distance_m for v in found), default=None)
    return {
        "name": sc.name, "n_uav": sc.n_uav, "n_free": sc.doc.path.free_waypoints, "n_var": p.problem.n_var,
        "seed": seed, "wall_s": wall, "nfev": int(p.result.nfev), "ffg": p.result.first_feasible_generation,
        "feasible": p.feasible, "f2": float(p.terms[1]), "f4": float(p.terms[3]),
        "spread_pct": p.arrival_spread_pct, "min_sep_m": p.min_separation_m,
        "d_safe_m": sc.doc.coordination.d_safe_m, "violations": len(found),
        "off_terrain": sum(v.reason == "outside" for v in found),
        "deepest_m": deepest,
    }


def _fmt_violations(r: dict) -> str:
    if not r["violations"]:
        return "0"
    extra = f", {r['off_terrain']} off the terrain" if r["off_terrain"] else ""
    return f"{r['violations']} ({r['deepest_m']:.0f} m{extra})"


def table(rows: list[dict]) -> str:
    head = ("| scenario | UAVs x free wp | variables | seed | wall time to plan (s) | evaluations | "
            "first feasible gen | feasible (f2 = f4 = 0) | arrival spread (%) | min separation (m) / d_safe | "
            "terrain_check violations (deepest) |")
    sep = "|" + "|".join("---" for _ in range(head.count("|") - 1)) + "|"
    lines = [head, sep]
    for r in rows:
        feas = "yes" if r["feasible"] else f"no (f2 = {r['f2']:g}, f4 = {r['f4']:g})"
        ffg = "never" if r["ffg"] is None else str(r["ffg"])
        lines.append(
            f"| {r['name']} | {r['n_uav']} x {r['n_free']} | {r['n_var']} | {r['seed']} | {r['wall_s']:.2f} | "
            f"{r['nfev']} | {ffg} | {feas} | {r['spread_pct']:.2f} | {r['min_sep_m']:.0f} / {r['d_safe_m']:.0f} | "
            f"{_fmt_violations(r)} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int_list, default=[0], help="DE seeds, e.g. 0,1,2 (default 0)")
    ap.add_argument("--cases", default=DEFAULT_CASES,
                    help=f"comma-separated: {', '.join(CASES)}, missions/ stems or files (default {DEFAULT_CASES})")
    args = ap.parse_args(argv)
    try:
        paths = [scenario_path(c.strip()) for c in args.cases.split(",") if c.strip()]
    except argparse.ArgumentTypeError as exc:
        ap.error(f"--cases: {exc}")
    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__} "
          f"({platform.machine()}, NUMBA_NUM_THREADS={numba.config.NUMBA_NUM_THREADS}); "
          f"each scenario's own [de] settings")
    print()
    warm_up()
    rows = [run_case(p, s) for p in paths for s in args.seeds]
    print(table(rows))
    print()
    print("wall time: the plan() call (optimiser, refinement, simulation), terrain built before; "
          "terrain_check: raw terrain, samples <= 10 m apart, the scenario's margin; deepest = margin - "
          "distance of the nearest offending terrain (= margin: the path crosses it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
