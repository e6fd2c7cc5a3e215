#!/usr/bin/env python3
"""Wind-aware plans flown by JSBSim J3Cubs in their planned wind, without ``coordinate`` (issue 20; not a test).

Makes ``--instances`` random three-UAV J3Cub scenarios (``missions/short3-j3cub.toml``'s map,
speeds and Cub guidance; starts 1.8-2.8 km out at random bearings at least 90° apart; a wind
of 3-7 m/s from a random direction, which the plan knows), plans each, and flies its missions
twice with the JSBSim J3Cubs (``uavmission.vehicles.jsbsim``) in that wind, in fast time:
as exported (turn timing on: each leg's airspeed allows for the Cub's turns, ``flight.l1``)
and with ``export --no-turn-timing`` (the straight legs' speeds).  Per UAV: when it passes over
the target (closest approach, from its own track) against the planned arrival.  Markdown::

    python tools/bench_jsbsim_wind.py [--instances 8] [--seed 7] [--speedup 25]

Needs the ``sim`` extra (jsbsim).
"""

from __future__ import annotations

import _bench  # noqa: F401  (first: one core before numpy/numba are imported)

import argparse
import math
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
for p in (ROOT, ROOT / "tests"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from uavmission.cli import sim as sim_cli  # noqa: E402
from uavmission.flight import UniformWind  # noqa: E402
from uavmission.plandir import load_plan_doc  # noqa: E402

from _bench import uavmission_command  # noqa: E402


def make_scenario(rng: random.Random, i: int) -> tuple[str, UniformWind]:
    base = (ROOT / "missions" / "short3-j3cub.toml").read_text()
    head = base.partition("[[uav]]")[0]
    ws, wf = round(rng.uniform(3.0, 7.0), 1), float(round(rng.uniform(0.0, 359.0)))
    text = head.replace("[de]", f"[wind]\nspeed_m_s = {ws}\nfrom_deg = {wf}\n\n[de]", 1)
    text = text.replace('name = "short3-j3cub"', f'name = "cub-wind-{i:02d}"', 1).replace("seed = 0", f"seed = {i}")
    a0 = rng.uniform(0.0, 360.0)
    a1 = a0 + rng.uniform(90.0, 150.0)
    a2 = a1 + rng.uniform(90.0, min(150.0, 360.0 - (a1 - a0) - 60.0))
    for k, a in enumerate((a0, a1, a2)):
        r = rng.uniform(1800.0, 2800.0)
        text += (f'[[uav]]\nname = "u{k}"\nsysid = {k + 1}\n'
                 f'start = {{ east_m = {r * math.cos(math.radians(a)):.1f}, north_m = {r * math.sin(math.radians(a)):.1f} }}\n'
                 "speed_initial_m_s = 30.0\nspeed_final_m_s = 30.0\nspeed_min_m_s = 27.0\nspeed_max_m_s = 33.0\n\n")
    return text, UniformWind.from_metar(ws, wf)


def fly(plan: Path, wind: UniformWind, speedup: float) -> dict[str, tuple[float, float]]:
    """name → (passed over the target minus the planned arrival s, closest approach m)."""
    from cli_helpers import invoke
    from mavlink_peers import free_udp_port, wait_until

    doc = load_plan_doc(plan)
    team = sim_cli._team(plan, "jsbsim", wind, speedup, free_udp_port(), "freeze")
    for *_, v in team:
        v.dynamics.record = True
        v.__enter__()
    try:
        connect = [a for (_, _, _, port, _) in team for a in ("--connect", f"udpout:127.0.0.1:{port}")]
        for cmd in (("upload", plan, *connect, "-q"), ("start", plan, *connect, "-q")):
            r = invoke(*cmd)
            if r.exit_code != 0:
                raise RuntimeError(f"{cmd[0]} exited {r.exit_code}: {r.output[-500:]}")
        last = {v.sysid: v.item_count(0) - 1 for *_, v in team}
        wait_until(lambda: all(v.current_seq >= last[v.sysid] for *_, v in team), 400.0 / speedup + 30.0, 0.05)
    finally:
        for *_, v in team:
            v.__exit__(None, None, None)
    man = {m.name: m for m in doc.missions.uavs}
    out = {}
    for (name, *_, v), u in zip(team, doc.uavs):
        samples = v.dynamics.samples
        t0 = next(s.sim_t_s for s in samples if s.seq >= man[name].start_seq)
        tgt = u.waypoints[-1]
        k = math.cos(math.radians(tgt.lat_deg))

        def dist(s):
            return math.hypot((s.lat_deg - tgt.lat_deg) * 111_320.0, (s.lon_deg - tgt.lon_deg) * 111_320.0 * k)

        over = min((s for s in samples if s.sim_t_s >= t0), key=dist)
        out[name] = (over.sim_t_s - t0 - tgt.t_s, dist(over))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", type=int, default=8)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--speedup", type=float, default=25.0)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    exe = uavmission_command()
    rows, worst = [], {"on": [], "off": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(a.instances):
            text, wind = make_scenario(rng, i)
            scn = Path(tmp) / f"cub-{i:02d}.toml"
            scn.write_text(text)
            d = Path(tmp) / f"p{i:02d}"
            t = time.perf_counter()
            r = subprocess.run([*exe, "plan", str(scn), "-o", str(d), "-q", "--no-images"], capture_output=True,
                               text=True)
            plan_s = time.perf_counter() - t
            if r.returncode != 0:
                rows.append(f"| {i} | {wind.text()} | plan exit {r.returncode} | | |")
                continue
            warned = "TurnTimingWarning" in r.stderr
            off = Path(tmp) / f"p{i:02d}-straight"
            subprocess.run([*exe, "export", str(d), "--no-turn-timing", "-o", str(off), "-q"], check=True)
            res = {"on": fly(d, wind, a.speedup), "off": fly(off, wind, a.speedup)}
            for key in res:
                worst[key].append(max(abs(x[0]) for x in res[key].values()))
            cell = {key: " ".join(f"{e:+.2f}" for e, _ in res[key].values()) for key in res}
            miss = max(m for _, m in res["on"].values())
            rows.append(f"| {i} | {wind.text()} | {plan_s:.1f} | {cell['on']} | {cell['off']} | {miss:.1f} |"
                        f"{' TurnTimingWarning' if warned else ''}")
    print("| # | wind | plan s | over the target − planned (s), turn timing | without | closest m |")
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))
    for key in worst:
        w = worst[key]
        if w:
            print(f"\nturn timing {key}: worst UAV per instance median {statistics.median(w):.2f} s, "
                  f"max {max(w):.2f} s; within 2 s: {sum(x <= 2.0 for x in w)}/{len(w)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
