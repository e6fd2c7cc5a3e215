"""Throughput and scaling of ``uavmission sweep`` against the floors of issue 19.

    python tools/bench_sweep.py [--plan-dir DIR] [--runs 2000] [--scaling-runs 10000] [--repeat 2]

* team flights per second per core for paper case 1 (3 UAVs, about 270 s of flight, 0.1 s
  steps, wind 0-8 m/s, start skew 0-2 s), in this process (one core), without the coordinator
  (floor 500/s) and with it (floor 100/s);
* a ``LocalCluster`` of 2 workers against one of 1 worker on ``--scaling-runs`` runs without
  the coordinator (floor 1.8x), each timed from a started cluster (its start-up is not a sweep's),
  and the same batches on 2 and 1 plain worker processes: the ceiling the machine itself sets
  (cores that are SMT siblings of one physical core, or busy with other work, stay below 2x for
  numpy's vectorised loops whatever schedules them).

Without ``--plan-dir`` paper case 1 is planned first (missions/paper-case1.toml).  Prints a
table; exit 1 if a floor is missed.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FLOORS = {"off": 500.0, "on": 100.0, "scaling": 1.8}


def _plan(out: Path) -> Path:
    from uavmission.pipeline import write_plan_dir
    from uavmission.planner.run import plan
    from uavmission.scenario import load_scenario, resolve

    sc = resolve(load_scenario(ROOT / "missions" / "paper-case1.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        write_plan_dir(plan(sc), out, images=False)
    return out


def _throughput(team, cfg, mode: str) -> float:
    from uavmission.sweep import run_sweep

    c = replace(cfg, coordinator=mode)
    t0 = time.perf_counter()
    run_sweep(team, c, scheduler="inline")
    return c.runs / (time.perf_counter() - t0)


def _cluster_time(team, cfg, workers: int) -> float:
    from distributed import LocalCluster

    from uavmission.sweep import run_sweep

    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        run_sweep(team, replace(cfg, runs=workers * cfg.batch_runs // 4, batch_runs=cfg.batch_runs // 4),
                  scheduler=cluster.scheduler_address)  # warm: every worker has imported the package
        t0 = time.perf_counter()
        run_sweep(team, cfg, scheduler=cluster.scheduler_address)
        return time.perf_counter() - t0


def _fly(args):
    from uavmission.sweep.run import fly_batches

    team, cfg, b = args
    fly_batches(team, cfg, b)


def _processes_time(team, cfg, workers: int) -> float:
    """The same batches on plain worker processes (no Dask): what this machine's cores give at best."""
    from concurrent.futures import ProcessPoolExecutor

    from uavmission.sweep.draws import n_batches

    with ProcessPoolExecutor(workers) as pool:
        list(pool.map(_fly, [(team, replace(cfg, runs=cfg.batch_runs // 4, batch_runs=cfg.batch_runs // 4), 0)]
                      * workers))  # warm
        t0 = time.perf_counter()
        list(pool.map(_fly, [(team, cfg, b) for b in range(n_batches(cfg))]))
        return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--plan-dir", type=Path)
    ap.add_argument("--runs", type=int, default=2000, help="runs per throughput measurement (one batch)")
    ap.add_argument("--scaling-runs", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=2, help="rounds; the best of each measure is shown")
    ap.add_argument("--scaling-batch", type=int, default=1000, help="runs per task: 10 tasks, 5 per worker")
    a = ap.parse_args(argv)
    from uavmission.sweep import SweepConfig, load_team

    with tempfile.TemporaryDirectory() as tmp:
        plan_dir = a.plan_dir or _plan(Path(tmp) / "paper-case1")
        team = load_team(plan_dir)
        cfg = SweepConfig(runs=a.runs, batch_runs=a.runs)
        scale = replace(cfg, runs=a.scaling_runs, batch_runs=a.scaling_batch, coordinator="off")
        # The best of --repeat rounds, each measure in turn: a machine shared with other work
        # (the load is printed) slows whichever measure it happens to fall on.
        best: dict[str, float] = {}
        for _ in range(a.repeat):
            for key, f, better in (("off", lambda: _throughput(team, cfg, "off"), max),
                                   ("on", lambda: _throughput(team, cfg, "on"), max),
                                   ("t1", lambda: _cluster_time(team, scale, 1), min),
                                   ("t2", lambda: _cluster_time(team, scale, 2), min),
                                   ("p1", lambda: _processes_time(team, scale, 1), min),
                                   ("p2", lambda: _processes_time(team, scale, 2), min)):
                v = f()
                best[key] = v if key not in best else better(best[key], v)
        off, on, t1, t2, p1, p2 = (best[k] for k in ("off", "on", "t1", "t2", "p1", "p2"))
    rows = [
        ("flights/s/core, no coordinator", f"{off:.0f}", f">= {FLOORS['off']:.0f}", off >= FLOORS["off"]),
        ("flights/s/core, coordinator", f"{on:.0f}", f">= {FLOORS['on']:.0f}", on >= FLOORS["on"]),
        (f"LocalCluster 1 worker, {a.scaling_runs} runs (s)", f"{t1:.1f}", "", True),
        (f"LocalCluster 2 workers, {a.scaling_runs} runs (s)", f"{t2:.1f}", "", True),
        ("speed-up 2 workers / 1", f"{t1 / t2:.2f}x", f">= {FLOORS['scaling']}x", t1 / t2 >= FLOORS["scaling"]),
        ("the same on plain processes, 2 / 1 (no Dask)", f"{p1 / p2:.2f}x", "ceiling", True),
        ("Dask's share of that ceiling", f"{(t1 / t2) / (p1 / p2):.0%}", "", True),
    ]
    print(f"sweep benchmark: {team.name}, {team.n_uav} UAVs, planned arrival {team.planned_arrival_s:.0f} s, "
          f"step {cfg.step_s} s, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    print(f"{'measure':<44}{'value':>10}  {'floor':<10}ok")
    for name, v, floor, ok in rows:
        print(f"{name:<44}{v:>10}  {floor:<10}{'yes' if ok else 'NO'}")
    return 0 if all(r[3] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
