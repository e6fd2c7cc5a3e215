#!/usr/bin/env python3
"""The general benchmark of issue 17: generated instances, the planner as a user runs it, an independent check.

Generates fixed-seed instances with ``tools/gen_scenarios.py`` (certified-solvable and
planted-infeasible), runs ``uavmission plan SCENARIO -o DIR --json --no-images -q`` on each as a
subprocess (timeout 120 s), checks every plan directory with ``tests/independent_check.py`` and
prints one markdown table by kind, then the acceptance floors of issue 17.

    python tools/bench_general.py [--count 200] [--seed 0] [--jobs 2] [--kinds syn,...] [--out DIR]
                                  [--timeout 120] [--no-scale] [--reuse] [--table-only]

Solved = exit 0 and the independent check passes.  For planted-infeasible kinds: exit-1 rate, the
rate within 10 s, the rate whose stderr names the planted cause (its words, e.g. "terminal" /
"sector", "arrival window" / "common arrival", "enclosed" / "no route") and the exit-0 count
(must be 0).  ``--scale`` (default on) also times one 64 UAVs x 6 free waypoints instance.
Results go to ``OUT/results.json`` too (``--table-only`` prints them again).  Time is the whole
command as a new process; planning is its ``optimizer_s`` (construction, DE and refinement).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tools"))
import gen_scenarios as gen  # noqa: E402
import independent_check as ic  # noqa: E402
from _bench import uavmission_command  # noqa: E402


def run_one(inst: dict, out: Path, timeout: float) -> dict:
    plan_dir = out / "plans" / inst["name"]
    cmd = uavmission_command() + ["plan", inst["scenario"], "-o", str(plan_dir), "--json", "--no-images", "-q"]
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        rc, stdout, stderr = p.returncode, p.stdout, p.stderr
    except subprocess.TimeoutExpired as exc:
        rc, stdout, stderr = None, exc.stdout or "", exc.stderr or ""
        stdout = stdout.decode() if isinstance(stdout, bytes) else stdout
        stderr = stderr.decode() if isinstance(stderr, bytes) else stderr
    dt = time.monotonic() - t0
    rec = {**inst, "rc": rc, "time_s": round(dt, 2), "stderr_tail": stderr[-1500:]}
    try:
        js = json.loads(stdout) if stdout.strip() else {}
    except ValueError:
        js = {}
    rec["plan_feasible"] = js.get("feasible")
    rec["optimizer_s"] = js.get("optimizer_s")  # the planning itself, without the process start
    rec["plan_spread_pct"] = js.get("arrival_spread_pct")
    rec["plan_min_sep_m"] = js.get("min_separation_m")
    margin = js.get("separation_margin_m")
    if margin is None and (plan_dir / "plan.json").is_file():
        try:
            pj = json.loads((plan_dir / "plan.json").read_text())
            margin = (pj.get("summary") or {}).get("separation_margin_m", pj.get("separation_margin_m"))
        except ValueError:
            pass
    rec["separation_margin_m"] = margin
    if not inst["solvable"]:
        words = gen.CAUSE_WORDS[inst["cause"]]
        rec["named_cause"] = any(w in stderr.lower() for w in words)
        other = {c: any(w in stderr.lower() for w in ws) for c, ws in gen.CAUSE_WORDS.items()}
        rec["causes_named"] = [c for c, v in other.items() if v]
    rec["check_ok"] = None
    if (rc == 0 or inst["solvable"]) and (plan_dir / "plan.json").is_file() and rc is not None and rc in (0, 1):
        try:
            res = ic.check_plan_dir(inst["scenario"], plan_dir)
            rec["check_ok"] = res.ok
            rec["check_kinds"] = sorted({v.kind for v in res.violations})
            rec["check_first"] = [str(v) for v in res.violations[:4]]
            rec["min_sep_m"] = res.min_separation_m
            rec["d_safe_m"] = res.d_safe_m
            rec["spread_pct"] = res.arrival_spread_pct
        except Exception as exc:  # noqa: BLE001 - a checker crash is a reported failure, not the end of the run
            rec["check_ok"] = False
            rec["check_first"] = [f"checker error: {exc!r}"]
    rec["solved"] = bool(rc == 0 and rec["check_ok"])
    return rec


def _med(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def _f(x, fmt="{:.1f}"):
    return "–" if x is None else fmt.format(x)


def table(recs: list[dict]) -> str:
    kinds = []
    for r in recs:
        if r["kind"] not in kinds:
            kinds.append(r["kind"])
    L = ["| kind | n | N range | K range | solved | exit 0 / 1 / 2 / timeout | median time s | median planning s | max time s | "
         "median spread % | min sep − d_safe (m) | min sep / d_safe | failures (rc 0 but check fails: kinds) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    Li = ["| infeasible kind | n | exit 1 | exit 1 within 10 s | names the planted cause | exit 0 | exit 2 | timeout | "
          "median time s | causes the planner named |", "|---|---|---|---|---|---|---|---|---|---|"]
    for k in kinds:
        rs = [r for r in recs if r["kind"] == k]
        n = len(rs)
        rcs = [r["rc"] for r in rs]
        cnt = lambda v: sum(1 for x in rcs if x == v)  # noqa: E731
        Ns = [r["n_uav"] for r in rs]
        Ks = [r["free_waypoints"] for r in rs]
        if rs[0]["solvable"]:
            solved = [r for r in rs if r["solved"]]
            seps = [r["min_sep_m"] - r["d_safe_m"] for r in solved if r.get("min_sep_m") is not None]
            marg = [r["min_sep_m"] - r["d_safe_m"] - r["separation_margin_m"] for r in solved
                    if r.get("separation_margin_m") is not None and r.get("min_sep_m") is not None]
            ratio = [r["min_sep_m"] / r["d_safe_m"] for r in solved if r.get("min_sep_m") is not None]
            bad = [r for r in rs if r["rc"] == 0 and not r["check_ok"]]
            bk: dict[str, int] = {}
            for r in bad:
                for c in r.get("check_kinds", ["?"]):
                    bk[c] = bk.get(c, 0) + 1
            sep_txt = _f(min(seps) if seps else None) + ("" if not marg else f" (beyond the margin: {min(marg):.1f})")
            L.append(f"| {k} | {n} | {min(Ns)}–{max(Ns)} | {min(Ks)}–{max(Ks)} | {len(solved)}/{n} ({100 * len(solved) / n:.0f} %) | "
                     f"{cnt(0)} / {cnt(1)} / {cnt(2)} / {cnt(None)} | {_f(_med([r['time_s'] for r in rs]))} | "
                     f"{_f(_med([r.get('optimizer_s') for r in rs]), '{:.2f}')} | "
                     f"{_f(max(r['time_s'] for r in rs))} | {_f(_med([r.get('spread_pct') for r in solved]), '{:.3f}')} | "
                     f"{sep_txt} | {_f(min(ratio) if ratio else None, '{:.4f}')} | "
                     f"{len(bad)}{'' if not bk else ': ' + ', '.join(f'{a} {b}' for a, b in sorted(bk.items()))} |")
        else:
            e1 = [r for r in rs if r["rc"] == 1]
            fast = [r for r in e1 if r["time_s"] <= 10.0]
            named = [r for r in rs if r.get("named_cause")]
            cn: dict[str, int] = {}
            for r in rs:
                for c in r.get("causes_named", []):
                    cn[c] = cn.get(c, 0) + 1
            Li.append(f"| {k} | {n} | {len(e1)}/{n} ({100 * len(e1) / n:.0f} %) | {len(fast)}/{n} ({100 * len(fast) / n:.0f} %) | "
                      f"{len(named)}/{n} ({100 * len(named) / n:.0f} %) | {cnt(0)} | {cnt(2)} | {cnt(None)} | "
                      f"{_f(_med([r['time_s'] for r in rs]))} | {', '.join(f'{a} {b}' for a, b in sorted(cn.items())) or 'none'} |")
    return "\n".join(L) + "\n\n" + "\n".join(Li)


def floors(recs: list[dict], scale: dict | None) -> str:
    sol = [r for r in recs if r["solvable"]]
    inf = [r for r in recs if not r["solvable"]]
    L = ["| floor (issue 17) | measured | met |", "|---|---|---|"]
    if sol:
        s = sum(r["solved"] for r in sol) / len(sol)
        L.append(f"| certified-solvable solved and passing the dense check ≥ 98 % | {100 * s:.1f} % ({sum(r['solved'] for r in sol)}/{len(sol)}) | {'yes' if s >= 0.98 else 'NO'} |")

    def med_time(sel, lim, label):
        ts = [r["time_s"] for r in sel]
        if ts:
            m = statistics.median(ts)
            p = _med([r.get("optimizer_s") for r in sel])
            L.append(f"| median time {label} ≤ {lim:g} s | the command {m:.1f} s (n = {len(ts)}), of it planning "
                     f"{_f(p, '{:.2f}')} s | {'yes' if m <= lim else 'NO'} |")

    med_time([r for r in sol if r["n_uav"] <= 5], 1.0, "N ≤ 5")
    med_time([r for r in sol if r["n_uav"] == 8 and r["free_waypoints"] == 5], 5.0, "8 × 5")
    med_time([r for r in sol if r["n_uav"] == 24 and r["free_waypoints"] == 8], 30.0, "24 × 8")
    if scale:
        ok = scale["solved"] and scale["time_s"] <= 120
        L.append(f"| 64 × 6 coordinated plan ≤ 120 s | exit {scale['rc']}, {scale['time_s']:.1f} s, check "
                 f"{'pass' if scale['check_ok'] else 'fail'} | {'yes' if ok else 'NO'} |")
    if inf:
        e1 = sum(1 for r in inf if r["rc"] == 1 and r["time_s"] <= 10)
        nm = sum(1 for r in inf if r.get("named_cause"))
        e0 = sum(1 for r in inf if r["rc"] == 0)
        L.append(f"| planted-infeasible: exit 1 within 10 s = 100 % | {100 * e1 / len(inf):.1f} % | {'yes' if e1 == len(inf) else 'NO'} |")
        L.append(f"| planted-infeasible: naming the planted cause ≥ 90 % | {100 * nm / len(inf):.1f} % | {'yes' if nm >= 0.9 * len(inf) else 'NO'} |")
        L.append(f"| planted-infeasible: none exit 0 | {e0} | {'yes' if e0 == 0 else 'NO'} |")
    crossing = sum(1 for r in sol if r.get("crosses_land"))
    if sol:
        L.append(f"| (benchmark) solvable instances with a straight line across land ≥ 1/3 | {crossing}/{len(sol)} | "
                 f"{'yes' if crossing * 3 >= len(sol) else 'NO'} |")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--kinds", default="")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--timeout", type=float, default=120.0)
    ap.add_argument("--scale", dest="scale", action="store_true", default=True)
    ap.add_argument("--no-scale", dest="scale", action="store_false")
    ap.add_argument("--reuse", action="store_true", help="reuse the instances already generated in OUT/scenarios")
    ap.add_argument("--table-only", action="store_true", help="print the tables of OUT/results.json, run nothing")
    a = ap.parse_args(argv)
    out = a.out or Path(f"/tmp/bench_general-{a.seed}")
    if a.table_only:
        res = json.loads((out / "results.json").read_text())
        print(table(res["records"]) + "\n\n" + floors(res["records"], res["scale"]))
        return 0
    sdir = out / "scenarios"
    kinds = [k for k in a.kinds.split(",") if k] or None
    t0 = time.time()
    if a.reuse and (sdir / "index.json").is_file():
        insts = json.loads((sdir / "index.json").read_text())
    else:
        insts = gen.generate(sdir, a.count, a.seed, kinds, a.jobs)
    print(f"{len(insts)} instances in {sdir} ({time.time() - t0:.0f} s to generate)", file=sys.stderr, flush=True)
    recs: list[dict] = []
    done = [0]

    log = open(out / "records.jsonl", "w", encoding="utf-8")

    def go(inst):
        r = run_one(inst, out, a.timeout)
        log.write(json.dumps(r, default=str) + "\n")
        log.flush()
        done[0] += 1
        print(f"[{done[0]}/{len(insts)}] {inst['name']}: rc={r['rc']} {r['time_s']:.1f}s "
              f"{'solved' if r['solved'] else ('check ' + str(r.get('check_kinds')) if r.get('check_ok') is False else '')}",
              file=sys.stderr, flush=True)
        return r

    with ThreadPoolExecutor(max(1, a.jobs)) as ex:
        recs = list(ex.map(go, insts))
    log.close()
    scale = None
    if a.scale:
        try:
            s64 = out / "scale"
            inst = gen.generate(s64, 1, a.seed, ["team64x6"], 1)[0]
            scale = run_one(inst, out, max(a.timeout, 300.0))
            print(f"64x6: rc={scale['rc']} {scale['time_s']:.1f}s", file=sys.stderr)
        except Exception as exc:  # noqa: BLE001 - the table still prints
            print(f"64x6: not run: {exc!r}", file=sys.stderr)
    (out / "results.json").write_text(json.dumps({"records": recs, "scale": scale}, indent=1, default=str) + "\n")
    cmd = " ".join(["python", "tools/bench_general.py"] + (argv if argv is not None else sys.argv[1:]))
    print(f"`{cmd}` (seed {a.seed}, {len(recs)} instances, jobs {a.jobs}, timeout {a.timeout:g} s)\n")
    print(table(recs))
    print()
    print(floors(recs, scale))
    return 0


if __name__ == "__main__":
    sys.exit(main())
