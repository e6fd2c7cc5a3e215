#!/usr/bin/env python3
"""Benchmark of the whole ``uavmission plan`` command against scipy's DE (not a test).

For each paper case, in one run and on one core:

* the peer: ``scipy.optimize.differential_evolution`` alone on the same
  problem and budget (50 x 200 evaluations of the paper's cost, vectorized
  over the population, as in ``tools/bench_cost.py``);
* ``plan()`` alone (the default planner, in this process, warm);
* the whole ``plan`` command in this process, warm (scenario, terrain,
  planner, plan.json, timeline.csv, map.png, convergence.png and the
  missions, written atomically), with and without the images;
* the whole command as a new process (interpreter start-up, imports and the
  compiled kernels' cache load included), and ``python -c "import numpy"``
  as the floor of any Python process.

Each figure is the median of ``--repeats`` runs.  Run from the project root::

    PYTHONPATH=. python3 tools/bench_command.py [--cases 1] [--repeats 5]
"""

from __future__ import annotations

from _bench import int_list  # noqa: E402  (first: one core before numpy/numba are imported)

import argparse  # noqa: E402
import os  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench_cost import load_problem, run_scipy  # noqa: E402

from uavmission.cli.main import cli  # noqa: E402
from uavmission.planner.run import plan  # noqa: E402
from uavmission.scenario import load_scenario, resolve  # noqa: E402


def _median_s(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _command(args: list[str]) -> None:
    try:
        cli.main(args, standalone_mode=False)
    except SystemExit as exc:  # a plan that is not coordinated exits 1: still a timed run
        if exc.code not in (0, None, 1):
            raise


def _in_process(scenario: Path, work: Path, extra: list[str]) -> None:
    out = work / "out"
    shutil.rmtree(out, ignore_errors=True)
    _command(["plan", str(scenario), "-o", str(out), "-q", *extra])


def _new_process(argv: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run(argv, check=False, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int_list, default=[1], help="paper cases, e.g. 1,4 (default 1)")
    ap.add_argument("--repeats", type=int, default=5, help="runs per figure, the median is shown (default 5)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: must be >= 1")
    hdr = (f"{'case':<12} {'scipy DE s':>10} | {'plan() s':>8} {'command s':>9} {'no images s':>11} "
           f"{'new process s':>13} | {'command/scipy':>13} {'process/scipy':>13}")
    print(f"medians of {args.repeats} runs; one core; 'command' = the whole plan command in this process (warm)")
    print(hdr)
    print("-" * len(hdr))
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for case in args.cases:
            scenario = ROOT / "missions" / f"paper-case{case}.toml"
            name, problem = load_problem(case)
            run_scipy(problem, 0)  # warm-up (numba cache load)
            scipy_s = _median_s(lambda: run_scipy(problem, 0), args.repeats)
            sc = resolve(load_scenario(scenario))
            _in_process(scenario, work, [])  # warm-up: imports, kernels, matplotlib's font cache
            plan_s = _median_s(lambda: plan(sc, seed=sc.doc.de.seed), args.repeats)
            cmd_s = _median_s(lambda: _in_process(scenario, work, []), args.repeats)
            noimg_s = _median_s(lambda: _in_process(scenario, work, ["--no-images"]), args.repeats)
            proc = [sys.executable, "-m", "uavmission.cli.main", "plan", str(scenario), "-o",
                    str(work / "proc"), "-q"]
            proc_s = _median_s(lambda: _new_process(proc), args.repeats)
            print(f"{name:<12} {scipy_s:>10.3f} | {plan_s:>8.3f} {cmd_s:>9.3f} {noimg_s:>11.3f} "
                  f"{proc_s:>13.3f} | {cmd_s / scipy_s:>13.2f} {proc_s / scipy_s:>13.2f}")
        numpy_s = _median_s(lambda: _new_process([sys.executable, "-c", "import numpy"]), args.repeats)
    print("-" * len(hdr))
    print(f"a new Python process that only imports numpy: {numpy_s:.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
