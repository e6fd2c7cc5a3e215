#!/usr/bin/env python3
"""The paper's four test cases, many seeds, next to what the paper reports (not a test).

For each case ``missions/paper-case<N>.toml`` and seeds ``0 .. N-1``:

* **raw DE**: the paper's DE as published: the scenario with
  ``[coordination] time_on_target = false`` (no re-timing after the
  optimiser) and, where the scenario model has it, ``[de] algorithm =
  "paper"`` (no re-timing repair inside the DE);
* **default planner**: the scenario as shipped (``uavmission plan``).

Per case and variant: % feasible (f2 = f4 = 0), median and mean arrival spread
(100 (t_max - t_min) / t_max, %), median generation of the first feasible
individual (runs that never get one count as never: the median is "never"
when more than half of them do), next to the paper's own numbers.  Markdown::

    python tools/bench_paper_table.py [--seeds 20] [--first-seed 0] [--cases 1,2,3,4]

``--seeds`` is how many seeds (0 .. N-1, from ``--first-seed``).  One core.
"""

from __future__ import annotations


from _bench import int_list  # noqa: E402  (first: one core before numpy/numba are imported)

import argparse  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavmission.planner.run import plan  # noqa: E402
from uavmission.scenario import LoadedScenario, load_scenario, resolve  # noqa: E402
from uavmission.terrain import build_terrain  # noqa: E402

# What the paper reports (../shared/paper/coordinated-uav-path-planning-de.md).  The paper has
# no results table: these are the numbers of its section 4.2 "Simulation Results" text, one run
# per case.  Arrival spread: "0.84% for the 1st case, 0.64% for the 2nd case, 0.55% for the 3rd
# case and 0.43% for the 4th case" (the interval between the first and the last arrival, as a
# share of the flight duration).  Feasible: "For all test cases, term f4 of the cost function
# converged to zero" (f2 is not reported per case; the figures show paths clear of the islands).
# Generations to feasible: "feasible solutions can be reached in less than 30 iterations", and
# for case 4 (Fig. 7) "less than 30 generations are needed in order to produce feasible solutions".
PAPER_SPREAD_PCT = {1: 0.84, 2: 0.64, 3: 0.55, 4: 0.43}
PAPER_FEASIBLE = {c: "yes (the run shown)" for c in (1, 2, 3, 4)}
PAPER_GENERATIONS_TO_FEASIBLE = {1: "< 30", 2: "< 30", 3: "< 30", 4: "< 30 (Fig. 7)"}

VARIANTS = ("raw DE", "default planner")


def raw_de(loaded: LoadedScenario) -> LoadedScenario:
    """The paper's DE as published: ``[de] algorithm = "paper"``, no time-on-target refinement."""
    return loaded.with_settings(de={"algorithm": "paper"}, coordination={"time_on_target": False})


def run(loaded: LoadedScenario, seeds: list[int]) -> list[dict]:
    sc = resolve(loaded)
    terrain = build_terrain(sc)
    out = []
    for s in seeds:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = plan(sc, seed=s, terrain=terrain)
        out.append({"feasible": p.feasible, "spread_pct": p.arrival_spread_pct,
                    "ffg": p.result.first_feasible_generation})
    return out


def _median_generation(runs: list[dict]) -> str:
    g = sorted(math.inf if r["ffg"] is None else r["ffg"] for r in runs)
    m = float(np.median(g)) if g else math.inf
    never = sum(r["ffg"] is None for r in runs)
    text = "never" if math.isinf(m) else f"{m:g}"
    return text + (f" ({never} never)" if never else "")


def rows_for(case: int, results: dict[str, list[dict]]) -> list[str]:
    lines = [f"| {case} | paper (published) | 1 | {PAPER_FEASIBLE[case]} | {PAPER_SPREAD_PCT[case]:.2f} | "
             f"{PAPER_SPREAD_PCT[case]:.2f} | {PAPER_GENERATIONS_TO_FEASIBLE[case]} |"]
    for v in VARIANTS:
        runs = results[v]
        spread = np.array([r["spread_pct"] for r in runs])
        feas = 100.0 * sum(r["feasible"] for r in runs) / len(runs)
        lines.append(f"| {case} | {v} | {len(runs)} | {feas:.0f} % | {np.median(spread):.2f} | {spread.mean():.2f} | "
                     f"{_median_generation(runs)} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20, help="number of seeds (default 20)")
    ap.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--cases", type=int_list, default=[1, 2, 3, 4], help="paper cases, e.g. 1,4")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.first_seed < 0:
        ap.error("--seeds must be >= 1 and --first-seed >= 0")
    for c in args.cases:
        if c not in PAPER_SPREAD_PCT:
            ap.error(f"--cases: the paper has cases 1-4, not {c}")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    raw_key = 'time_on_target = false, algorithm = "paper"'
    print(f"python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}, "
          f"NUMBA_NUM_THREADS={numba.config.NUMBA_NUM_THREADS}; seeds {seeds[0]}..{seeds[-1]}; "
          f"raw DE = the scenario with {raw_key}")
    print()
    print("| case | variant | runs | feasible (f2 = f4 = 0) | median arrival spread (%) | mean arrival spread (%) | "
          "median generations to first feasible |")
    print("|---|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    for case in args.cases:
        loaded = load_scenario(ROOT / "missions" / f"paper-case{case}.toml")
        results = {"raw DE": run(raw_de(loaded), seeds), "default planner": run(loaded, seeds)}
        for line in rows_for(case, results):
            print(line, flush=True)
    print()
    print(f"paper: section 4.2's text (the paper has no results table; one run per case). "
          f"{2 * len(seeds) * len(args.cases)} plans in {time.perf_counter() - t0:.0f} s.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
