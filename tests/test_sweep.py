"""``uavmission sweep``: the vectorised law against ``UavSchedule``, the fast
flights against a slow per-run loop written here (plain Python, the live
coordinator's own ``_common_arrival``/``_decide`` and ``WindEstimator``), the
same results from a two-worker ``LocalCluster`` as in this process, the same
seed giving the same files, bad input (exit 2) and the three files written at
once.  A short plan (``missions/short3.toml``, 5 generations) keeps it quick."""

from __future__ import annotations

import json
import logging
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import as_json, assert_exit, invoke
from uavmission.coordinate.live import CoordinatorSettings, UavState, _common_arrival, _decide
from uavmission.coordinate.schedule import WindEstimator
from uavmission.flight import UniformWind
from uavmission.sweep import SweepConfig, load_team, run_sweep, summarise
from uavmission.sweep.config import Range
from uavmission.sweep.draws import draw, n_batches
from uavmission.sweep.law import Law

ROOT = Path(__file__).resolve().parents[1]

#: Coarse steps keep the slow loop quick; the laws and rules are the same at any step.
FAST = dict(step_s=0.2, tick_s=0.4, batch_runs=20, wind_speed_m_s=Range(0.0, 8.0), start_skew_s=Range(0.0, 2.0))


@pytest.fixture(scope="session")
def short_dir(tmp_path_factory) -> Path:
    from conftest import quick_plan_dir

    return quick_plan_dir(tmp_path_factory, "short3.toml", "sweep")


@pytest.fixture(scope="session")
def team(short_dir):
    return load_team(short_dir)


# ---------------------------------------------------------------- the law is UavSchedule's

def test_vectorised_law_is_uav_schedule_command(team):
    law = Law(team)
    rng = np.random.default_rng(7)
    M = 1500
    j = rng.integers(0, team.n_uav, M)
    leg = rng.integers(0, team.n_leg[j] + 1)  # past the target item too (clipped as UavSchedule clips)
    k = np.minimum(leg, team.n_leg[j] - 1)
    f = rng.uniform(0, 1, M)
    a, b = team.points_m[j, k], team.points_m[j, k + 1]
    p = a + f[:, None] * (b - a) + rng.normal(0, 60, (M, 2))
    t = team.t_s[j, k] + f * (team.t_s[j, k + 1] - team.t_s[j, k]) + rng.normal(0, 8, M)
    sp, ang = rng.uniform(0, 9, M), rng.uniform(0, 2 * np.pi, M)
    we, wn = np.round(sp * np.cos(ang), 3), np.round(sp * np.sin(ang), 3)
    windy = rng.random(M) < 0.8
    T = law.planned_T + rng.normal(0, 6, M)
    speed, gs, sat = law.command(j, t, p[:, 0], p[:, 1], leg, we, wn, windy, T)
    early, late = law.window(j, t, p[:, 0], p[:, 1], leg, we, wn, windy)
    for i in range(M):
        s = team.schedules[j[i]]
        w = UniformWind(float(we[i]), float(wn[i])) if windy[i] else None
        c = s.command(float(t[i]), float(p[i, 0]), float(p[i, 1]), int(leg[i]), w, arrival_s=float(T[i]))
        assert c.speed_m_s == pytest.approx(speed[i], abs=1e-9), i
        assert c.ground_speed_m_s == pytest.approx(gs[i], abs=1e-9), i
        assert c.saturated == sat[i], i
        e, l = s.window(float(t[i]), float(p[i, 0]), float(p[i, 1]), int(leg[i]), w)
        assert (e, l) == pytest.approx((early[i], late[i]), abs=1e-9), i


# ---------------------------------------------------------------- a slow, independent loop

class _Slow:
    """One run, UAV by UAV, in plain Python: PointMass's rules (uavmission.vehicles.flying), the
    coordinator through coordinate.live's own functions."""

    def __init__(self, team, d, r: int, cfg: SweepConfig, coordinator: bool):
        self.team, self.cfg, self.co = team, cfg, coordinator
        self.we, self.wn = float(d.wind_e_m_s[r]), float(d.wind_n_m_s[r])
        self.skew, self.bias, self.tau = d.skew_s[r], d.bias_m_s[r], d.tau_s[r]
        self.acc, self.turn = d.accept_m[r], d.turn_deg_s[r]
        J = team.n_uav
        self.u = []
        for jj in range(J):
            pts = team.points_m[jj, :team.n_leg[jj] + 1]
            va = float(team.leg_speeds_m_s[jj, 0])
            h = self._want(pts[1][0] - pts[0][0], pts[1][1] - pts[0][1], va)
            self.u.append(dict(e=float(pts[0][0]), n=float(pts[0][1]), h=h, va=va + self.bias[jj], cmd=va, k=0,
                               prev=(float(pts[0][0]), float(pts[0][1])), wp=(float(pts[1][0]), float(pts[1][1])),
                               done=False, ca=(math.inf, math.nan), ge=0.0, gn=0.0))
        pw = team.planned_wind
        self.states = [UavState(s, WindEstimator(None if pw is None else UniformWind(*pw))) for s in team.schedules]
        self.sep, self.clear, self.speed_ok = math.inf, math.inf, True

    def _want(self, dx, dy, va):
        course = math.atan2(dx, dy)
        cross = self.we * math.cos(course) - self.wn * math.sin(course)
        return course - math.asin(max(-1.0, min(1.0, cross / max(va, 1e-3))))

    def _step(self, jj, t, dt_e):
        u, team = self.u[jj], self.team
        want = self._want(u["wp"][0] - u["e"], u["wp"][1] - u["n"], u["va"])
        turn = (want - u["h"] + math.pi) % (2 * math.pi) - math.pi
        lim = math.radians(self.turn[jj]) * dt_e
        u["h"] += max(-lim, min(lim, turn))
        u["va"] += (u["cmd"] + self.bias[jj] - u["va"]) * (1 - math.exp(-dt_e / self.tau[jj]))
        u["ge"], u["gn"] = u["va"] * math.sin(u["h"]) + self.we, u["va"] * math.cos(u["h"]) + self.wn
        e0, n0 = u["e"], u["n"]
        u["e"] += u["ge"] * dt_e
        u["n"] += u["gn"] * dt_e
        nl = int(team.n_leg[jj])
        tx, ty = team.target_m
        if u["k"] >= nl - 1 and not u["done"]:
            se, sn = u["e"] - e0, u["n"] - n0
            ll = se * se + sn * sn
            f = 0.0 if ll <= 0 else min(max(((tx - e0) * se + (ty - n0) * sn) / ll, 0.0), 1.0)
            dist = math.hypot(e0 + f * se - tx, n0 + f * sn - ty)
            if dist < u["ca"][0]:
                u["ca"] = (dist, t + 0.2 - dt_e + f * dt_e)
            if u["k"] >= nl and math.hypot(u["e"] - tx, u["n"] - ty) > u["ca"][0] + 1e-3:
                u["done"] = True
        last = nl + (1 if team.run_out_m[jj] > 0 else 0)
        if u["k"] < last:
            de, dn = u["wp"][0] - u["e"], u["wp"][1] - u["n"]
            le, ln = u["wp"][0] - u["prev"][0], u["wp"][1] - u["prev"][1]
            if math.hypot(de, dn) <= self.acc[jj] or le * -de + ln * -dn > 0:
                u["k"] += 1
                u["prev"] = u["wp"]
                k = u["k"]
                if k >= last:
                    g = max(math.hypot(u["ge"], u["gn"]), 1e-9)
                    u["wp"] = (u["e"] + 1e7 * u["ge"] / g, u["n"] + 1e7 * u["gn"] / g)
                elif k == nl:
                    u["wp"] = tuple(float(v) for v in team.run_out_point_m[jj])
                else:
                    u["wp"] = tuple(float(v) for v in team.points_m[jj, k + 1])
                if k < nl:
                    u["cmd"] = float(team.leg_speeds_m_s[jj, k])

    def _tick(self, t):
        settings = CoordinatorSettings()
        for s, u in zip(self.states, self.u):
            sch = s.schedule
            s.east_m, s.north_m = u["e"], u["n"]
            s.current_seq = sch.start_seq + (2 * u["k"] + 1 if u["k"] < sch.n_leg else 2 * sch.n_leg)
            if u["done"]:
                s.arrived_s = u["ca"][1]
            live = s.arrived_s is None and t >= self.skew[self.states.index(s)]
            if live:  # GLOBAL_POSITION_INT and VFR_HUD as they carry it
                hdg = (int(round(math.degrees(u["h"]) % 360.0 * 100)) % 36000) / 100.0
                s.wind.update(t, round(u["ge"] * 100) / 100, round(u["gn"] * 100) / 100,
                              float(np.float32(u["va"])), hdg)
            else:
                s.current_seq = None if s.arrived_s is None else s.current_seq
        T = _common_arrival(self.states, t)
        for s, u in zip(self.states, self.u):
            cmd = _decide(s, t, t, T, settings)
            s.in_flight = False  # acknowledged at once
            if cmd is not None:
                u["cmd"] = cmd.speed_m_s

    def fly(self):
        team, dt = self.team, self.cfg.step_s
        i0 = int(math.ceil(max(0.0, -min(0.0, float(np.min(self.skew)))) / dt - 1e-9))
        tick = int(round(self.cfg.tick_s / dt))
        every = max(1, int(0.5 * team.terrain_cell_m / ((float(team.speed_max_m_s.max()) + self.cfg.wind_speed_m_s.hi
                                                          + 1.0) * dt)))
        i = 0
        while True:
            t = (i - i0) * dt
            if t > team.deadline_s or all(u["done"] for u in self.u):
                break
            if self.co and t >= 0 and (i - i0) % tick == 0:
                self._tick(t)
            for jj in range(team.n_uav):
                dt_e = min(max(t + dt - self.skew[jj], 0.0), dt)
                if dt_e > 0 and not self.u[jj]["done"]:
                    self._step(jj, t, dt_e)
            self._record(i % every == 0, t)
            i += 1
        self._record(True, t, only_clearance=True)
        arrivals = [u["ca"][1] if u["done"] else math.nan for u in self.u]
        spread = max(arrivals) - min(arrivals) if all(u["done"] for u in self.u) else math.inf
        return spread, self.sep, self.clear, self.speed_ok

    def _record(self, terrain: bool, t: float, only_clearance: bool = False):
        team = self.team
        fly = [not u["done"] for u in self.u]
        tx, ty = team.target_m
        if not only_clearance:
            for a in range(team.n_uav):
                for b in range(a + 1, team.n_uav):
                    ua, ub = self.u[a], self.u[b]
                    zone = [math.hypot(x["e"] - tx, x["n"] - ty) < team.terminal_radius_m
                            and x["k"] >= team.n_leg[q] - 1 for q, x in ((a, ua), (b, ub))]
                    if fly[a] and fly[b] and not any(zone):
                        self.sep = min(self.sep, math.hypot(ua["e"] - ub["e"], ua["n"] - ub["n"]))
            tol = team.speed_tolerance_m_s
            for jj, u in enumerate(self.u):
                if fly[jj] and self.skew[jj] <= t + self.cfg.step_s and not (
                        team.speed_min_m_s[jj] - tol <= u["va"] <= team.speed_max_m_s[jj] + tol):
                    self.speed_ok = False
        if terrain:
            for jj, u in enumerate(self.u):
                if not fly[jj]:
                    continue
                col = math.floor((u["e"] - team.terrain_east0_m) / team.terrain_cell_m)
                row = math.floor((u["n"] - team.terrain_north0_m) / team.terrain_cell_m)
                ny, nx = team.terrain_top_m.shape
                top = team.terrain_top_m[row, col] if 0 <= row < ny and 0 <= col < nx else math.inf
                self.clear = min(self.clear, team.alt_m[jj] - top)


@pytest.mark.parametrize("mode, runs", [(False, 40), (True, 12)])
def test_probabilities_agree_with_a_slow_per_run_loop(team, mode, runs, caplog):
    caplog.set_level(logging.ERROR, "uavmission")  # the live law's warnings of saturated UAVs
    cfg = SweepConfig(runs=runs, coordinator="on" if mode else "off", **FAST)
    res = run_sweep(team, cfg, scheduler="inline")
    summary = summarise(res)["with_coordinator" if mode else "without_coordinator"]
    slow = []
    for b in range(n_batches(cfg)):
        d = draw(cfg, team, b)
        slow += [_Slow(team, d, r, cfg, mode).fly() for r in range(d.n_runs)]
    keys = (("P_spread_within_tolerance", 0, lambda v: v <= team.arrival_tolerance_s),
            ("P_separation_at_least_d_safe", 1, lambda v: v >= team.d_safe_m),
            ("P_clearance_at_least_vertical_clearance", 2, lambda v: v >= team.vertical_clearance_m),
            ("P_speeds_within_limits", 3, bool))
    for key, col, ok in keys:
        p_slow = float(np.mean([ok(x[col]) for x in slow]))
        lo, hi = summary[key]["wilson95"]
        assert lo <= p_slow <= hi, (key, p_slow, summary[key])
    # Per run too: the same conditions fly the same way (a waypoint may switch a step apart).
    fast = res.results[mode]["spread_s"]
    got = np.array([x[0] for x in slow])
    assert np.array_equal(np.isfinite(fast), np.isfinite(got))
    both = np.isfinite(fast)
    assert np.mean(np.abs(fast[both] - got[both]) < 0.25) >= 0.9, (fast, got)


# ---------------------------------------------------------------- where it runs does not matter

def _same(a, b):
    assert a.conditions.keys() == b.conditions.keys()
    for k in a.conditions:
        assert np.array_equal(a.conditions[k], b.conditions[k]), k
    for mode in a.results:
        for k, v in a.results[mode].items():
            assert np.array_equal(v, b.results[mode][k], equal_nan=True), (mode, k)


def test_local_cluster_of_two_workers_gives_the_in_process_results(team):
    distributed = pytest.importorskip("distributed")
    cfg = SweepConfig(runs=40, coordinator="both", gust_sigma_m_s=Range(0.0, 1.5), **FAST)
    inline = run_sweep(team, cfg, scheduler="inline")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        on_cluster = run_sweep(team, cfg, scheduler=cluster.scheduler_address)
    assert on_cluster.executor.startswith("tcp://127.0.0.1")
    _same(inline, on_cluster)


def test_same_seed_same_results_and_the_seed_matters(team):
    cfg = SweepConfig(runs=20, coordinator="off", **FAST)
    a, b = run_sweep(team, cfg, scheduler="inline"), run_sweep(team, cfg, scheduler="inline")
    _same(a, b)
    c = run_sweep(team, replace(cfg, seed=1), scheduler="inline")
    assert not np.array_equal(a.conditions["wind_speed_m_s"], c.conditions["wind_speed_m_s"])


# ---------------------------------------------------------------- the command

def _files(d: Path) -> set[str]:
    return {p.name for p in d.iterdir()}


def test_cli_writes_the_three_files_at_once_and_the_same_seed_gives_the_same_files(short_dir, tmp_path):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text("[sweep]\nruns = 10\nbatch_runs = 5\nstep_s = 0.2\n[sweep.loop]\ntick_s = 0.4\n")
    r = invoke("sweep", short_dir, "--config", cfg, "--scheduler", "inline", "-o", tmp_path / "a", "-q")
    assert_exit(r, 0)
    assert "P(spread <= 1 s)" in r.stdout and "with coordinator" in r.stdout and str(tmp_path / "a") in r.stdout
    r = invoke("sweep", short_dir, "--config", cfg, "--scheduler", "inline", "-o", tmp_path / "b", "--json", "-q")
    assert_exit(r, 0)
    doc = as_json(r)
    for name in ("a", "b"):
        assert _files(tmp_path / name) == {"sweep.parquet", "sweep.json", "sweep.png"}
    assert json.loads((tmp_path / "b" / "sweep.json").read_text()) == doc
    docs = [json.loads((tmp_path / name / "sweep.json").read_text()) for name in ("a", "b")]
    for d in docs:
        d.pop("elapsed_s")
    assert docs[0] == docs[1]
    m = doc["modes"]["with_coordinator"]
    assert m["runs"] == 10 and m["P_spread_within_tolerance"]["n"] == 10
    lo, hi = m["P_spread_within_tolerance"]["wilson95"]
    assert 0 <= lo <= m["P_spread_within_tolerance"]["p"] <= hi <= 1
    import pyarrow.parquet as pq

    a, b = pq.read_table(tmp_path / "a" / "sweep.parquet"), pq.read_table(tmp_path / "b" / "sweep.parquet")
    assert a.num_rows == 20 and a.equals(b)
    assert (tmp_path / "a" / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_failing_output_leaves_nothing_behind(short_dir, tmp_path, monkeypatch):
    from uavmission.sweep import plots

    def broken(res, path):
        raise OSError("disk full")

    monkeypatch.setattr(plots, "draw_sweep", broken)
    out = tmp_path / "out"
    r = invoke("sweep", short_dir, "--runs", 4, "--batch-runs", 4, "--coordinator", "off", "--scheduler", "inline",
               "-o", out, "-q")
    assert_exit(r, 1)
    assert "disk full" in r.stderr
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("args, words", [
    (("--wind-speed", "5:1"), ["--wind-speed", "lo must not exceed hi"]),
    (("--wind-speed", "fast"), ["--wind-speed", "LO:HI"]),
    (("--wind-from", "0:400"), ["--wind-from", "400", "0 to 360"]),
    (("--skew", "nan"), ["--skew", "from -600 to 600"]),
    (("--runs", "0"), ["--runs", "0"]),
    (("--coordinator", "maybe"), ["--coordinator", "maybe"]),
    (("--scheduler", "udp://x"), ["--scheduler", "tcp://HOST:PORT"]),
])
def test_bad_options_exit_2_naming_the_option(short_dir, args, words):
    r = invoke("sweep", short_dir, *args, "--scheduler" if "--scheduler" not in args else "--quiet",
               *(["inline"] if "--scheduler" not in args else []))
    assert_exit(r, 2)
    for w in words:
        assert w in r.stderr, (w, r.stderr)


@pytest.mark.parametrize("text, words", [
    ("[sweep]\nrunz = 3\n", ["runz is not a key of [sweep]", "allowed are"]),
    ("[sweep.wind]\nspeed_m_s = [1, 2, 3]\n", ["wind.speed_m_s", "[lo, hi]"]),
    ("[sweep]\nruns = 2.5\n", ["runs = 2.5", "whole number"]),
    ("[sweep]\nstep_s = 0.3\n", ["tick_s", "whole multiple of step_s"]),
    ("[sweep.profile.arduplane]\nturn_rate_deg_s = -1\n", ["profile.arduplane.turn_rate_deg_s", "0.5 to 720"]),
    ("[sweep\n", ["TOML syntax error"]),
    ("[other]\n", ["no [sweep] table"]),
    # Refused before TOML reads it (its parser would take minutes, and may run out of memory).
    ("[sweep]\n" + "a" + ".a" * 50_000 + " = 1\n", ["50001 levels deep", "sweep.wind.speed_m_s"]),
])
def test_bad_config_exits_2_naming_the_file_and_key(short_dir, tmp_path, text, words):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(text)
    r = invoke("sweep", short_dir, "--config", cfg, "--scheduler", "inline")
    assert_exit(r, 2)
    assert str(cfg) in r.stderr
    for w in words:
        assert w in r.stderr, (w, r.stderr)


def test_not_a_plan_directory_exits_2(tmp_path):
    r = invoke("sweep", tmp_path / "nothing", "--scheduler", "inline")
    assert_exit(r, 2)
    assert "nothing" in r.stderr and "uavmission plan" in r.stderr
    (tmp_path / "empty").mkdir()
    r = invoke("sweep", tmp_path / "empty", "--scheduler", "inline")
    assert_exit(r, 2)
    assert "plan.json" in r.stderr


def test_without_pyarrow_the_table_is_csv(team, tmp_path, monkeypatch):
    from uavmission.sweep import output

    monkeypatch.setattr(output, "_have_pyarrow", lambda: False)
    res = run_sweep(team, SweepConfig(runs=3, coordinator="off", **FAST), scheduler="inline")
    doc = output.write_outputs(res, tmp_path / "out")
    assert doc["table"] == "sweep.csv" and _files(tmp_path / "out") == {"sweep.csv", "sweep.json", "sweep.png"}
    lines = (tmp_path / "out" / "sweep.csv").read_text().splitlines()
    head = lines[0].split(",")
    assert len(lines) == 4 and head[:3] == ["coordinator", "run", "wind_speed_m_s"] and "spread_s" in head
    row = dict(zip(head, lines[1].split(",")))
    assert row["coordinator"] == "false" and float(row["spread_s"]) == res.results[False]["spread_s"][0]


def test_the_documented_example_file_is_the_defaults():
    from uavmission.sweep.config import load_config

    assert load_config(ROOT / "docs" / "sweep.toml") == SweepConfig()
    live = CoordinatorSettings()
    assert (SweepConfig().period_s, SweepConfig().min_change_m_s) == (live.period_s, live.min_change_m_s)


def test_the_mode_key_and_the_loop_table_together(tmp_path):
    from uavmission.sweep.config import load_config

    p = tmp_path / "s.toml"
    p.write_text('[sweep]\ncoordinator = "on"\nstep_s = 0.05\n[sweep.loop]\ntick_s = 0.5\n')
    cfg = load_config(p)
    assert cfg.modes == (True,) and cfg.tick_s == 0.5 and cfg.step_s == 0.05


def test_without_distributed_it_runs_in_process_and_says_how_to_get_more(monkeypatch, caplog):
    import sys

    from uavmission.sweep.run import executor_for

    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    caplog.set_level(logging.WARNING, "uavmission")
    cfg = SweepConfig(runs=40, batch_runs=10)
    assert executor_for("local", cfg, 2) == "inline"
    assert "pip install 'uavmission[sweep]'" in caplog.text
    r = invoke("sweep", ROOT, "--scheduler", "tcp://127.0.0.1:8786")
    assert_exit(r, 2)
    assert "uavmission[sweep]" in r.stderr
