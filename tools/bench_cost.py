#!/usr/bin/env python3
"""Benchmark of the cost kernel and of the DE solver (not a test).

For each paper case (``missions/paper-case<N>.toml``):

(a) cost throughput: ``problem.terms(X)`` on populations ``X (50, n_var)``
    drawn uniformly within the bounds, on one core, after one warm-up call
    (numba JIT / cache load), repeated for at least ``--seconds`` seconds;
(b) uavmission's ``DifferentialEvolution(problem, population=50, F=1.05,
    Cr=0.85, seed=s).solve(200)`` against ``scipy.optimize.differential_evolution``
    (rand1bin, mutation 1.05, recombination 0.85, the same 50-member initial
    population drawn with the same seed, maxiter 199, no polish, tol = atol = 0
    so it uses the whole budget of 50 x 200 = 10,000 evaluations) on the same
    cost: wall time, final cost, feasibility, evaluations.

Run from the project root::

    PYTHONPATH=. python3 tools/bench_cost.py [--cases 1,4] [--seeds 0,1,2]
"""

from __future__ import annotations

import os

from _bench import int_list  # noqa: E402  (first: one core before numpy/numba are imported)

import argparse  # noqa: E402
import inspect  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.optimize import differential_evolution  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavmission.planner.cost import CoordinationProblem  # noqa: E402
from uavmission.planner.de import DifferentialEvolution  # noqa: E402
from uavmission.terrain import build_terrain  # noqa: E402
from uavmission.scenario import load_scenario, resolve  # noqa: E402

POP = 50
F = 1.05
CR = 0.85
GENERATIONS = 200  # uavmission: generations after the initial population


def load_problem(case: int) -> tuple[str, CoordinationProblem]:
    path = ROOT / "missions" / f"paper-case{case}.toml"
    # The paper's cost (f1..f5 alone): the default algorithm's arrival-spread penalty is not part of it.
    sc = resolve(load_scenario(path).with_settings(de={"algorithm": "paper"}))
    return sc.name, CoordinationProblem(sc, build_terrain(sc))


def uniform_population(problem: CoordinationProblem, rng: np.random.Generator, n: int = POP) -> np.ndarray:
    lo, hi = problem.lower, problem.upper
    return lo + rng.random((n, lo.size)) * (hi - lo)


def bench_terms(problem: CoordinationProblem, seconds: float, seed: int = 12345) -> dict:
    rng = np.random.default_rng(seed)
    pops = [uniform_population(problem, rng) for _ in range(16)]
    t0 = time.perf_counter()
    problem.terms(pops[0])  # warm-up: JIT compile or cache load
    warm = time.perf_counter() - t0
    calls = 0
    t0 = time.perf_counter()
    while True:
        problem.terms(pops[calls % len(pops)])
        calls += 1
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            break
    per_call = elapsed / calls
    return {"warmup_s": warm, "calls": calls, "elapsed_s": elapsed,
            "evals_per_s": calls * POP / elapsed, "us_per_eval": 1e6 * per_call / POP}


def run_uavmission(problem: CoordinationProblem, seed: int) -> dict:
    t0 = time.perf_counter()
    res = DifferentialEvolution(problem, population=POP, F=F, Cr=CR, seed=seed).solve(GENERATIONS)
    wall = time.perf_counter() - t0
    return _summary(problem, res.x, wall, res.nfev, res.nit)


def _seed_kw() -> str:
    # scipy >= 1.15 calls it ``rng``; older releases only know ``seed``.
    return "rng" if "rng" in inspect.signature(differential_evolution).parameters else "seed"


def run_scipy(problem: CoordinationProblem, seed: int) -> dict:
    init = uniform_population(problem, np.random.default_rng(seed))
    bounds = list(zip(problem.lower, problem.upper))

    counted = [0]

    def func(XT):  # vectorized: XT has shape (n_var, S)
        counted[0] += XT.shape[1]
        return problem.cost(problem.terms(XT.T))

    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = differential_evolution(
            func, bounds, strategy="rand1bin", maxiter=GENERATIONS - 1, popsize=POP,
            mutation=F, recombination=CR, init=init, polish=False, tol=0, atol=0,
            updating="deferred", vectorized=True, **{_seed_kw(): seed},
        )
    wall = time.perf_counter() - t0
    # With an init array, popsize is ignored: the population is init's 50 rows.
    # With vectorized=True scipy's nfev counts calls of func, not design
    # vectors, so the evaluations are counted here as well.
    out = _summary(problem, res.x, wall, counted[0], int(res.nit), message=str(res.message))
    out["scipy_nfev"] = int(res.nfev)
    if abs(out["cost"] - float(res.fun)) > 1e-9 * max(1.0, abs(float(res.fun))):
        out["message"] += f"; res.fun = {float(res.fun)!r} differs from the re-evaluated cost"
    return out


def _summary(problem, x, wall, nfev, nit, message="") -> dict:
    terms = problem.terms(np.asarray(x)[None])
    return {"wall_s": wall, "cost": float(problem.cost(terms)[0]),
            "feasible": bool(problem.feasible(terms)[0]), "nfev": nfev, "nit": nit,
            "terms": terms[0], "message": message}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int_list, default=[1, 2, 3, 4], help="paper cases, e.g. 1,4 (default 1,2,3,4)")
    ap.add_argument("--seeds", type=int_list, default=[0, 1, 2], help="DE seeds, e.g. 0,1,2 (default 0,1,2)")
    ap.add_argument("--seconds", type=float, default=2.0, help="minimum timing per case for (a) (default 2)")
    ap.add_argument("--no-de", action="store_true", help="skip part (b)")
    args = ap.parse_args(argv)
    for c in args.cases:
        if not (ROOT / "missions" / f"paper-case{c}.toml").is_file():
            ap.error(f"--cases: no missions/paper-case{c}.toml")

    print(f"python {platform.python_version()}  numpy {np.__version__}  numba {numba.__version__}  "
          f"scipy {scipy.__version__}  ({platform.machine()}, {os.cpu_count()} CPUs visible; "
          f"NUMBA_NUM_THREADS={numba.config.NUMBA_NUM_THREADS})")
    print()

    problems = {}
    print("(a) cost throughput: problem.terms(X), X = (50, n_var) uniform in the bounds, one core")
    hdr = f"{'case':<12} {'n_var':>5} {'warm-up s':>9} {'calls':>6} {'us/eval':>8} {'evals/s':>10}"
    print(hdr)
    print("-" * len(hdr))
    for c in args.cases:
        name, problem = load_problem(c)
        problems[c] = (name, problem)
        r = bench_terms(problem, args.seconds)
        print(f"{name:<12} {problem.n_var:>5} {r['warmup_s']:>9.3f} {r['calls']:>6} "
              f"{r['us_per_eval']:>8.1f} {r['evals_per_s']:>10,.0f}")
    print()
    if args.no_de:
        return 0

    print(f"(b) DE, population {POP}, F = {F}, Cr = {CR}: uavmission solve({GENERATIONS}) "
          f"vs scipy differential_evolution(rand1bin, maxiter={GENERATIONS - 1}, same initial population)")
    hdr = (f"{'case':<12} {'seed':>4} | {'uav s':>6} {'uav cost':>10} {'feas':>5} {'nfev':>6} | "
           f"{'scipy s':>7} {'scipy cost':>10} {'feas':>5} {'nfev':>6} | {'time ratio':>10}")
    print(hdr)
    print("-" * len(hdr))
    rows = []
    for c in args.cases:
        name, problem = problems[c]
        for s in args.seeds:
            u = run_uavmission(problem, s)
            sp = run_scipy(problem, s)
            ratio = u["wall_s"] / sp["wall_s"]
            rows.append((c, s, u, sp, ratio))
            print(f"{name:<12} {s:>4} | {u['wall_s']:>6.2f} {u['cost']:>10.3f} {_yn(u['feasible']):>5} "
                  f"{u['nfev']:>6} | {sp['wall_s']:>7.2f} {sp['cost']:>10.3f} {_yn(sp['feasible']):>5} "
                  f"{sp['nfev']:>6} | {ratio:>10.2f}")
            if sp["nfev"] != POP * GENERATIONS or sp["nit"] != GENERATIONS - 1:
                print(f"    note: scipy used {sp['nfev']} evaluations in {sp['nit']} generations, not "
                      f"{POP * GENERATIONS} in {GENERATIONS - 1} ({sp['message']})")
            elif "differs" in sp["message"]:
                print(f"    note: {sp['message']}")
    print("-" * len(hdr))
    u_t = sum(r[2]["wall_s"] for r in rows)
    s_t = sum(r[3]["wall_s"] for r in rows)
    u_f = sum(r[2]["feasible"] for r in rows)
    s_f = sum(r[3]["feasible"] for r in rows)
    u_c = np.median([r[2]["cost"] for r in rows])
    s_c = np.median([r[3]["cost"] for r in rows])
    print(f"{'total':<12} {len(rows):>4} | {u_t:>6.2f} {u_c:>10.3f} {f'{u_f}/{len(rows)}':>5} {'':>6} | "
          f"{s_t:>7.2f} {s_c:>10.3f} {f'{s_f}/{len(rows)}':>5} {'':>6} | {u_t / s_t:>10.2f}")
    print("(total row: summed wall times, median final cost, feasible runs; "
          "time ratio = uavmission wall time / scipy wall time)")
    print(f"nfev = design vectors evaluated: uavmission's initial population plus {GENERATIONS} generations "
          f"({POP} + {GENERATIONS} x {POP}); scipy's initial population plus maxiter={GENERATIONS - 1} "
          f"generations ({POP} x {GENERATIONS}),")
    calls = sorted({r[3]["scipy_nfev"] for r in rows})
    print(f"counted in the objective: scipy's own res.nfev with vectorized=True counts calls of the "
          f"objective instead ({', '.join(map(str, calls))}).")
    return 0


def _yn(b: bool) -> str:
    return "yes" if b else "no"


if __name__ == "__main__":
    raise SystemExit(main())
