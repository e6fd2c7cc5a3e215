#!/usr/bin/env python3
"""The peer of ``tools/bench_command.py`` (not a test): the program a user would
write without this project.

The paper's cost, eqs. (1)-(10), the five terms f1..f5 as
``uavmission/planner/_kernels.py`` defines them, written in plain numpy and
vectorised over the population, under ``scipy.optimize.differential_evolution``
with the paper's budget: a population of 50 (an ``init`` array of 50 rows:
scipy's ``popsize`` is a multiple of the 27 variables), ``maxiter=200`` (50 +
200 x 50 = 10,050 evaluations), ``vectorized=True``, ``polish=False``,
``updating='deferred'``, F = 1.05, Cr = 0.85, rand1bin, ``tol = atol = 0`` (the
whole budget is used).

* f1: sum over UAVs of path length / straight distance - 1;
* f2: every leg sampled at most half a cell apart (``ceil(L / spacing)``
  samples, its end included, and the start); each sample in an obstacle or off
  the map adds ``obstacle_sample_penalty``, each path with any
  ``obstacle_path_penalty``;
* f3: the azimuths (target -> last free waypoint) sorted, sum of
  ``|2 pi / N - gap|`` over ``pi / 20``;
* f4: a time-stepped simulation (every ``dt_s`` from t = 0 until fewer than two
  UAVs fly; speed linear in time along each leg): the steps at which two flying
  UAVs are closer than ``d_safe``, a pair exempt while one of them is inside the
  terminal zone on its last leg;
* f5: sum over UAVs of ``(t_max - t_j) / t_max``.

Only the inputs come from uavmission (the scenario, the terrain and its grown
obstacle masks, as ``CoordinationProblem`` builds them); the cost and the DE are
numpy + scipy alone (``uavmission.planner`` and numba are never imported,
except by ``--check``, which compares these terms with the project's kernel on
random populations).

    PYTHONPATH=. python3 tools/peer_numpy_de.py [missions/paper-case1.toml] [--seed 0] [--json] [--check]
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import differential_evolution

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from uavmission.scenario import load_scenario, resolve  # noqa: E402
from uavmission.terrain import build_terrain  # noqa: E402

POPULATION = 50
MAXITER = 200
F = 1.05
CR = 0.85


class PaperCost:
    """The inputs of the cost (from the scenario) and ``terms(X)`` in numpy."""

    def __init__(self, sc):
        doc = sc.doc
        terrain = build_terrain(sc)
        self.n_uav, self.n_free = sc.n_uav, doc.path.free_waypoints
        # The obstacles as the planner grows them: margin plus half a cell's diagonal, the map's edge too.
        growth = doc.flight.margin_m + 0.5 * math.sqrt(2.0) * terrain.cell_m
        ny, nx = terrain.shape
        edge = np.minimum.outer(np.minimum(np.arange(ny), ny - 1 - np.arange(ny)),
                                np.minimum(np.arange(nx), nx - 1 - np.arange(nx)))
        border = (edge + 1) * terrain.cell_m <= growth
        self.masks = np.stack([terrain.obstacles(float(a), doc.flight.vertical_clearance_m, growth) | border
                               for a in sc.alt_m])
        self.east0, self.north0, self.cell = terrain.east0_m, terrain.north0_m, terrain.cell_m
        self.spacing = terrain.cell_m / 2.0
        self.starts = np.asarray(sc.starts_m, dtype=float)
        self.target = np.asarray(sc.target_m, dtype=float)
        self.v0 = np.array([u.speed_initial_m_s for u in doc.uav], dtype=float)
        self.vf = np.array([u.speed_final_m_s for u in doc.uav], dtype=float)
        c, co = doc.cost, doc.coordination
        self.weights = np.array([c.w1, c.w2, c.w3, c.w4, c.w5])
        self.sample_penalty, self.path_penalty = c.obstacle_sample_penalty, c.obstacle_path_penalty
        self.d_safe, self.r_term, self.dt = co.d_safe_m, sc.terminal_radius_m, co.dt_s
        lo = np.empty((self.n_uav, self.n_free, 3))
        hi = np.empty_like(lo)
        for j, u in enumerate(doc.uav):
            lo[j, :, 0], hi[j, :, 0] = doc.path.seg_length_m
            lo[j, :, 1], hi[j, :, 1] = doc.path.seg_angle_deg
            lo[j, 0, 1], hi[j, 0, 1] = sc.first_angle_deg[j]
            lo[j, :, 2], hi[j, :, 2] = u.speed_min_m_s, u.speed_max_m_s
        self.lower, self.upper = lo.ravel(), hi.ravel()

    def paths(self, X):
        """Waypoints ``(P, U, n + 2, 2)``, speeds ``(P, U, n + 2)``."""
        P, U, n = X.shape[0], self.n_uav, self.n_free
        x = X.reshape(P, U, n, 3)
        heading = np.radians(np.cumsum(x[..., 1], axis=-1))
        steps = np.stack([x[..., 0] * np.cos(heading), x[..., 0] * np.sin(heading)], axis=-1)
        free = self.starts[None, :, None, :] + np.cumsum(steps, axis=2)
        wp = np.concatenate([np.broadcast_to(self.starts[None, :, None, :], (P, U, 1, 2)), free,
                             np.broadcast_to(self.target, (P, U, 1, 2))], axis=2)
        v = np.concatenate([np.broadcast_to(self.v0[None, :, None], (P, U, 1)), x[..., 2],
                            np.broadcast_to(self.vf[None, :, None], (P, U, 1))], axis=2)
        return wp, v

    def _blocked(self, pts, mask_of_uav):
        """``pts (P, U, ..., 2)`` → bool: in an obstacle of its UAV's mask, or off the map."""
        ny, nx = self.masks.shape[1:]
        c = np.floor((pts[..., 0] - self.east0) / self.cell)
        r = np.floor((pts[..., 1] - self.north0) / self.cell)
        off = (c < 0) | (r < 0) | (c >= nx) | (r >= ny)
        ci = np.clip(c, 0, nx - 1).astype(np.intp)
        ri = np.clip(r, 0, ny - 1).astype(np.intp)
        return off | self.masks[mask_of_uav, ri, ci]

    def f2(self, wp, seg_len):
        P, U, n_leg = seg_len.shape
        m = np.maximum(np.ceil(seg_len / self.spacing), 1.0)  # samples per leg
        i = np.arange(1, int(m.max()) + 1, dtype=float)
        step = (wp[:, :, 1:] - wp[:, :, :-1]) / m[..., None]
        pts = wp[:, :, :-1, None, :] + i[:, None] * step[:, :, :, None, :]  # (P, U, n_leg, M, 2)
        uav = np.arange(U)[None, :, None, None]
        hits = (self._blocked(pts, uav) & (i <= m[..., None])).sum(axis=(2, 3))
        hits = hits + self._blocked(wp[:, :, 0], np.arange(U)[None, :])
        return np.where(hits > 0, self.sample_penalty * hits + self.path_penalty, 0.0).sum(axis=1)

    def f3(self, wp):
        U = self.n_uav
        d = wp[:, :, self.n_free] - self.target
        ang = np.mod(np.arctan2(d[..., 1], d[..., 0]), 2 * np.pi)
        ang = -np.sort(-ang, axis=1)  # descending
        nxt = np.concatenate([ang[:, 1:], ang[:, :1] - 2 * np.pi], axis=1)
        return np.abs(2 * np.pi / U - (ang - nxt)).sum(axis=1) / (np.pi / 20.0)

    def f4(self, wp, v, seg_len, seg_dur, t_start, arrival):
        P, U, n_leg = seg_len.shape
        t_max = arrival.max(axis=1, keepdims=True)
        earlier = np.where(arrival < t_max, arrival, 0.0).max(axis=1)
        second_last = np.where((arrival == t_max).sum(axis=1) > 1, t_max[:, 0], earlier)  # fewer than 2 fly after
        t = np.arange(int(math.ceil(second_last.max() / self.dt)) + 1) * self.dt  # (K,)
        # Leg of each UAV at each step (n_leg once arrived) and its position on it.
        leg = np.zeros((P, U, t.size), dtype=np.intp)
        for k in range(1, n_leg):
            leg += t >= t_start[:, :, k, None]
        arrived = t >= arrival[:, :, None]
        at = np.arange(P * U).reshape(P, U, 1) * n_leg + leg  # flat index of (p, j, leg)

        def per_leg(a):  # (P, U, n_leg) → (P, U, K)
            return a.ravel()[at]

        va, vb = v[:, :, :-1], v[:, :, 1:]
        acc = np.divide(vb - va, seg_dur, out=np.zeros_like(seg_dur), where=seg_dur > 0)
        inv_len = np.divide(1.0, seg_len, out=np.zeros_like(seg_len), where=seg_len > 0)
        tau = t - per_leg(t_start)
        frac = (per_leg(va) + 0.5 * per_leg(acc) * tau) * tau * per_leg(inv_len)
        d = wp[:, :, 1:] - wp[:, :, :-1]
        east = np.where(arrived, self.target[0], per_leg(wp[:, :, :-1, 0]) + frac * per_leg(d[..., 0]))
        north = np.where(arrived, self.target[1], per_leg(wp[:, :, :-1, 1]) + frac * per_leg(d[..., 1]))
        r2 = (east - self.target[0]) ** 2 + (north - self.target[1]) ** 2
        # Exempt while inside the terminal zone on the last leg; arrived UAVs leave the check.
        final = (r2 < self.r_term ** 2) & (leg == n_leg - 1) & ~arrived
        free = ~arrived & ~final
        bad = np.zeros((P, t.size), dtype=bool)
        for ia in range(U):
            for ib in range(ia + 1, U):
                d2 = (east[:, ia] - east[:, ib]) ** 2 + (north[:, ia] - north[:, ib]) ** 2
                bad |= free[:, ia] & free[:, ib] & (d2 < self.d_safe ** 2)
        return (bad & (t < second_last[:, None])).sum(axis=1).astype(float)

    def terms(self, X):
        """f1..f5 of a population: ``X (P, n_var)`` → ``(P, 5)``."""
        wp, v = self.paths(np.asarray(X, dtype=float))
        d = wp[:, :, 1:] - wp[:, :, :-1]
        seg_len = np.hypot(d[..., 0], d[..., 1])
        seg_dur = 2.0 * seg_len / (v[:, :, :-1] + v[:, :, 1:])
        t_start = np.concatenate([np.zeros(seg_dur.shape[:2] + (1,)), np.cumsum(seg_dur, axis=2)[:, :, :-1]], axis=2)
        arrival = seg_dur.sum(axis=2)
        direct = np.hypot(*(self.target - self.starts).T)
        f1 = (seg_len.sum(axis=2) / direct - 1.0).sum(axis=1)
        t_max = arrival.max(axis=1, keepdims=True)
        f5 = ((t_max - arrival) / t_max).sum(axis=1)
        f4 = self.f4(wp, v, seg_len, seg_dur, t_start, arrival)
        return np.stack([f1, self.f2(wp, seg_len), self.f3(wp), f4, f5], axis=1)

    def cost(self, X):
        return self.terms(X) @ self.weights


def solve(cost: PaperCost, seed: int) -> dict:
    """scipy's DE on the cost with the paper's budget; the DE alone is timed."""
    rng = np.random.default_rng(seed)
    init = cost.lower + rng.random((POPULATION, cost.lower.size)) * (cost.upper - cost.lower)
    counted = [0]

    def func(XT):  # vectorized=True: XT is (n_var, S)
        counted[0] += XT.shape[1]
        return cost.cost(XT.T)

    seed_kw = "rng" if "rng" in inspect.signature(differential_evolution).parameters else "seed"
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = differential_evolution(func, list(zip(cost.lower, cost.upper)), strategy="rand1bin", maxiter=MAXITER,
                                     mutation=F, recombination=CR, init=init, polish=False, tol=0, atol=0,
                                     updating="deferred", vectorized=True, **{seed_kw: seed})
    de_s, cpu_s = time.perf_counter() - t0, time.process_time() - c0
    terms = cost.terms(res.x[None])[0]
    return {"de_s": de_s, "de_cpu_s": cpu_s, "evaluations": counted[0], "evaluations_per_s": counted[0] / de_s,
            "nit": int(res.nit), "cost": float(res.fun), "terms": [float(t) for t in terms],
            "feasible": bool(terms[1] == 0 and terms[3] == 0), "seed": seed}


def check(sc, cost: PaperCost, n: int = 2000) -> float:
    """Largest difference of these terms from the project's kernel on random populations."""
    from uavmission.planner.cost import CoordinationProblem

    problem = CoordinationProblem(sc, build_terrain(sc))
    rng = np.random.default_rng(1)
    X = cost.lower + rng.random((n, cost.lower.size)) * (cost.upper - cost.lower)
    ours, theirs = cost.terms(X), problem.terms(X)
    return float(np.max(np.abs(ours - theirs) / np.maximum(1.0, np.abs(theirs))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "missions" / "paper-case1.toml"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--check", action="store_true", help="compare the terms with uavmission's kernel and exit")
    args = ap.parse_args(argv)
    sc = resolve(load_scenario(Path(args.scenario)))
    cost = PaperCost(sc)
    if args.check:
        diff = check(sc, cost)
        print(f"largest relative difference of f1..f5 from uavmission's kernel: {diff:.3g}")
        return 0 if diff < 1e-9 else 1
    out = solve(cost, args.seed)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"scipy DE on the numpy cost: {out['de_s']:.3f} s (CPU {out['de_cpu_s']:.3f} s), "
              f"{out['evaluations']} evaluations ({out['evaluations_per_s']:.0f}/s), cost {out['cost']:.4g}, "
              f"feasible {out['feasible']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
