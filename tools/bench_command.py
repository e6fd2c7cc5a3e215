#!/usr/bin/env python3
"""Benchmark of ``uavmission plan`` as a user runs it, against the program a
user would write without this project (issue 18; not a test).

Every figure is a new process, the median of ``--repeats`` rounds; each round
runs, one after the other (interleaved, so both see the same machine):

* the peer, ``tools/peer_numpy_de.py``: the paper's f1..f5 in plain numpy,
  vectorised over the population, under ``scipy.optimize.differential_evolution``
  with the paper's budget (population 50, maxiter 200: 10,050 evaluations,
  ``vectorized=True``, ``polish=False``); its bare DE time, measured inside it;
* ours: ``uavmission plan SCENARIO -o DIR --json`` (interpreter start, imports,
  terrain, the DE with its seeding, repair and refinement, plan.json,
  timeline.csv, map.png, convergence.png and the missions), timed from outside,
  and its ``evaluations``, ``optimizer_s`` and ``kernel_load_s``;
* ``uavmission --version``, ``uavmission plan --help`` and ``python -c pass``.

Floors (issue 18): the whole command <= 0.5 x the peer's bare DE; throughput,
evaluations / optimizer_s, >= 25 x the peer's evaluations per second;
``uavmission --version`` <= 0.15 s.  Wall clock decides; the processes' CPU
time (user + sys, children included) is shown beside it.

``uavmission`` is the console script beside this interpreter, run with
``PYTHONPATH`` set to this checkout.  The package's bytecode is compiled first
(as ``pip install`` does; this environment may set ``PYTHONDONTWRITEBYTECODE``),
and one unmeasured round warms up (the first ``plan`` after an edit of the
kernels builds them).  Run from the project root::

    python3 tools/bench_command.py [--cases 1] [--repeats 5]
"""

from __future__ import annotations

import argparse
import compileall
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from _bench import int_list, uavmission_command  # noqa: E402

FLOOR_COMMAND = 0.5  # whole command / the peer's bare DE, at most
FLOOR_THROUGHPUT = 25.0  # our evaluations per optimiser second / the peer's, at least
FLOOR_VERSION_S = 0.15


def _uavmission() -> list[str]:
    return uavmission_command()


def _run(argv: list[str]) -> tuple[float, float, str]:
    """Wall and CPU seconds (user + sys, its children included) of one new process, and its stdout."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode not in (0, 1):  # 1: a plan that is not coordinated, still a timed run
        raise SystemExit(f"{' '.join(argv)} exited {proc.returncode}:\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, proc.stdout


def _paper_de(scenario: Path, tmp: Path) -> Path:
    """A copy of ``scenario`` planned by the paper's DE alone (``[de] algorithm = "paper"``)."""
    path = tmp / f"{scenario.stem}-paper-de.toml"
    if not path.is_file():
        text = scenario.read_text()
        if "\n[de]\n" not in text:
            raise SystemExit(f"{scenario}: no [de] table to set algorithm = \"paper\" in")
        path.write_text(text.replace("\n[de]\n", '\n[de]\nalgorithm = "paper"\n', 1))
    return path


def _round(scenario: Path, out: Path) -> dict[str, float]:
    r: dict[str, float] = {}
    _, r["peer_cpu"], text = _run([sys.executable, str(ROOT / "tools" / "peer_numpy_de.py"), str(scenario), "--json"])
    peer = json.loads(text)
    r["peer_de"], r["peer_de_cpu"] = peer["de_s"], peer["de_cpu_s"]
    r["peer_eps"] = peer["evaluations"] / peer["de_s"]
    shutil.rmtree(out, ignore_errors=True)
    r["plan"], r["plan_cpu"], text = _run(_uavmission() + ["plan", str(scenario), "-o", str(out), "--json", "-q"])
    ours = json.loads(text)
    r["optimizer"], r["kernel_load"] = ours["optimizer_s"], ours["kernel_load_s"]
    r["our_eps"] = ours["evaluations"] / ours["optimizer_s"]
    r["evaluations"] = ours["evaluations"]
    # The same command with the paper's DE (``[de] algorithm = "paper"``): the peer's budget, 10,050
    # evaluations, so the two throughputs count the same work.
    shutil.rmtree(out, ignore_errors=True)
    r["paper_plan"], _, text = _run(_uavmission() + ["plan", str(_paper_de(scenario, out.parent)), "-o", str(out),
                                                      "--json", "-q"])
    ours = json.loads(text)
    r["paper_optimizer"], r["paper_evaluations"] = ours["optimizer_s"], ours["evaluations"]
    r["paper_eps"] = ours["evaluations"] / ours["optimizer_s"]
    # Every cost evaluation of that optimiser time: the DE's and the time-on-target refinement's.
    r["paper_cost_evaluations"] = ours.get("cost_evaluations", ours["evaluations"])
    r["paper_all_eps"] = r["paper_cost_evaluations"] / ours["optimizer_s"]
    r["version"], r["version_cpu"], _ = _run(_uavmission() + ["--version"])
    r["help"], r["help_cpu"], _ = _run(_uavmission() + ["plan", "--help"])
    r["python"], r["python_cpu"], _ = _run([sys.executable, "-c", "pass"])
    return r


def _report(name: str, rounds: list[dict[str, float]]) -> list[str]:
    m = {k: statistics.median(r[k] for r in rounds) for k in rounds[0]}
    cmd_ratio = m["plan"] / m["peer_de"]
    thr_ratio = m["our_eps"] / m["peer_eps"]
    paper_ratio = m["paper_eps"] / m["peer_eps"]

    def verdict(ok: bool) -> str:
        return "meets the floor" if ok else "BELOW THE FLOOR"

    lines = [
        f"{name}: medians of {len(rounds)} rounds",
        f"  peer, scipy DE on the numpy cost   {m['peer_de']:7.3f} s (CPU {m['peer_de_cpu']:.3f} s)   "
        f"{m['peer_eps']:9.0f} evaluations/s",
        f"  uavmission plan, new process       {m['plan']:7.3f} s (CPU {m['plan_cpu']:.3f} s, images included)",
        f"    optimizer_s                      {m['optimizer']:7.3f} s (kernel_load_s {m['kernel_load']:.4f} s)   "
        f"{m['our_eps']:9.0f} evaluations/s ({m['evaluations']:.0f} evaluations)",
        f"  (a) whole command / peer's DE      {cmd_ratio:7.2f} x   floor <= {FLOOR_COMMAND} x: "
        f"{verdict(cmd_ratio <= FLOOR_COMMAND)}",
        f"  (b) throughput ours / peer's       {thr_ratio:7.1f} x   floor >= {FLOOR_THROUGHPUT:g} x: "
        f"{verdict(thr_ratio >= FLOOR_THROUGHPUT)}",
        f"      the paper's DE alone ([de] algorithm = \"paper\"): the command {m['paper_plan']:.3f} s, "
        f"optimizer_s {m['paper_optimizer']:.3f} s for {m['paper_evaluations']:.0f} evaluations, "
        f"{m['paper_eps']:.0f} evaluations/s: {paper_ratio:.1f} x the peer's; counting the refinement's "
        f"too, {m['paper_cost_evaluations']:.0f} cost evaluations, {m['paper_all_eps']:.0f}/s: "
        f"{m['paper_all_eps'] / m['peer_eps']:.1f} x",
        f"  (c) uavmission --version           {m['version']:7.3f} s (CPU {m['version_cpu']:.3f} s)   floor <= "
        f"{FLOOR_VERSION_S} s: {verdict(m['version'] <= FLOOR_VERSION_S)}",
        f"      uavmission plan --help         {m['help']:7.3f} s (CPU {m['help_cpu']:.3f} s)",
        f"      python -c pass                 {m['python']:7.3f} s (CPU {m['python_cpu']:.3f} s)",
        "  per round (peer DE s, plan s, optimizer_s, --version s): "
        + "; ".join(f"{r['peer_de']:.2f} {r['plan']:.2f} {r['optimizer']:.3f} {r['version']:.3f}" for r in rounds),
    ]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int_list, default=[1], help="paper cases, e.g. 1,4 (default 1)")
    ap.add_argument("--repeats", type=int, default=5, help="rounds per case, the median is shown (default 5)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats {args.repeats}: must be >= 1")
    compileall.compile_dir(str(ROOT / "uavmission"), quiet=1)
    compileall.compile_dir(str(ROOT / "tools"), quiet=1, maxlevels=0)
    print(f"python {sys.version.split()[0]} on {os.cpu_count()} CPUs, load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; uavmission = {' '.join(_uavmission())}")
    with tempfile.TemporaryDirectory() as tmp:
        for case in args.cases:
            scenario = ROOT / "missions" / f"paper-case{case}.toml"
            _round(scenario, Path(tmp) / "warm")  # warm-up, not counted
            rounds = [_round(scenario, Path(tmp) / f"r{i}") for i in range(args.repeats)]
            print("\n".join(_report(f"paper-case{case}", rounds)))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
