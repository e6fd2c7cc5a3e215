"""Time-on-target refinement: equalise the arrival times by re-timing the legs.

After optimisation the paths are kept and only the speeds at the free
waypoints change.  For a common arrival time ``T`` each UAV's speeds are
moved towards its top speed (to arrive earlier) or its bottom speed (later)
by one factor ``alpha`` in ``[-1, 1]``::

    c' = c + alpha * (v_max - c)   (alpha >= 0)
    c' = c + alpha * (c - v_min)   (alpha < 0)

Arrival time is monotone in ``alpha``, so bisection finds the ``alpha`` that
hits ``T``.  Several ``T`` across the range every UAV can reach are tried
together with small staggers around them (one batch of the cost) and the
feasible one with the lowest cost wins; the separation check (f4) is re-run
by that same cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .cost import CoordinationProblem


@dataclass(frozen=True)
class Refinement:
    """Outcome of :func:`time_on_target`."""

    x: np.ndarray  # (n_var,) refined design vector (equal to the input if not improved)
    spread_before_s: float
    spread_after_s: float
    applied: bool
    message: str


def _speeds(c, alpha, vmin, vmax):
    a = alpha[..., None]
    return np.where(a >= 0, c + a * (vmax - c), c + a * (c - vmin))


def _alphas(problem: CoordinationProblem, jobs: list["_Job"]) -> list[np.ndarray]:
    """For each job, the factor ``alpha (nC, n_uav)`` of each UAV's speeds ``c (n_uav, n_free)``
    on its path that arrives at ``targets (nC, n_uav)`` s: 60 bisection steps over every job's
    and UAV's distinct targets at once (a UAV's candidates share most of theirs; the arithmetic
    per element is that of every candidate on its own, so the result is the same bit for bit)."""
    rows, invs = [], []
    for k, job in enumerate(jobs):
        for j in range(problem.n_uav):
            want, inv = np.unique(job.targets[:, j], return_inverse=True)
            rows.append((k, j, want))
            invs.append(inv.ravel())
    sizes = [want.size for _, _, want in rows]
    want = np.concatenate([w for _, _, w in rows])
    job_of = np.repeat([k for k, _, _ in rows], sizes)
    uav_of = np.repeat([j for _, j, _ in rows], sizes)
    c = np.stack([jobs[k].c[j] for k, j, _ in rows])[np.repeat(np.arange(len(rows)), sizes)]  # (M, n_free)
    wp = np.stack([job.waypoints_m for job in jobs])[job_of, uav_of]  # (M, n_wp, 2)
    vmin, vmax = problem.vmin[uav_of][:, None], problem.vmax[uav_of][:, None]
    ends = (problem.v0[uav_of][:, None], problem.vf[uav_of][:, None])
    a_lo, a_hi = np.full(want.size, -1.0), np.full(want.size, 1.0)
    for _ in range(60):
        a = 0.5 * (a_lo + a_hi)
        v = np.concatenate([ends[0], _speeds(c, a, vmin, vmax), ends[1]], axis=1)
        late = problem.arrival_s(wp, v) > want
        a_lo = np.where(late, a, a_lo)  # too late: speed up
        a_hi = np.where(late, a_hi, a)
    alpha = np.split(0.5 * (a_lo + a_hi), np.cumsum(sizes)[:-1])
    out = [np.empty(job.targets.shape) for job in jobs]
    for (k, j, _), al, inv in zip(rows, alpha, invs):
        out[k][:, j] = al[inv]
    return out


def arrival_range_s(problem: CoordinationProblem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Earliest and latest arrival ``(n_uav,)`` each UAV can make on the paths
    of ``x (n_var,)``: its free-waypoint speeds all the way to its top
    (bottom) speed, start and target speeds as the scenario fixes them."""
    x = np.asarray(x, dtype=float).ravel()
    wp = problem.decode(x).waypoints_m
    c = x.reshape(problem.n_uav, problem.n_free, 3)[:, :, 2]

    def at(alpha: float) -> np.ndarray:
        v = _speeds(c, np.full(problem.n_uav, alpha), problem.vmin[:, None], problem.vmax[:, None])
        # In the problem's wind (the ground tracks), exactly the ramp law in calm air.
        return problem.arrival_s(wp, np.concatenate([problem.v0[:, None], v, problem.vf[:, None]], axis=1))

    return at(1.0), at(-1.0)


@dataclass
class _Job:
    """One design vector's candidate schedules, waiting for their speeds (:func:`_alphas`)."""

    x: np.ndarray  # (n_var,)
    before_s: float
    c: np.ndarray  # (n_uav, n_free) its speeds at the free waypoints
    waypoints_m: np.ndarray  # (n_uav, n_wp, 2)
    targets: np.ndarray  # (nC, n_uav) the arrival times of each candidate


def time_on_target(problem: CoordinationProblem, x: np.ndarray, *, tolerance_s: float = 0.01,
                   n_candidates: int = 33, stagger_frac: float = 0.0045) -> Refinement:
    """Re-time the legs of ``x (n_var,)`` so that all UAVs arrive together.

    Returns the refined vector only if it stays feasible (f2 = f4 = 0 when
    the input was) and does not cost more than the input.
    """
    return time_on_target_many(problem, [x], tolerance_s=tolerance_s, n_candidates=n_candidates,
                               stagger_frac=stagger_frac)[0]


def time_on_target_many(problem: CoordinationProblem, xs: list[np.ndarray], *, tolerance_s: float = 0.01,
                        n_candidates: int = 33, stagger_frac: float = 0.0045) -> list[Refinement]:
    """:func:`time_on_target` of each of ``xs`` (design vectors ``(n_var,)``), computed together:
    one bisection and one batch of the cost for all (each result as on its own, bit for bit)."""
    done: list[Refinement | _Job] = [_prepare(problem, x, tolerance_s, n_candidates, stagger_frac) for x in xs]
    jobs = [j for j in done if isinstance(j, _Job)]
    if not jobs:
        return done  # type: ignore[return-value]
    vmin, vmax = problem.vmin, problem.vmax
    flats = []
    for job, alpha in zip(jobs, _alphas(problem, jobs)):
        cand = np.repeat(job.x.reshape(problem.n_uav, problem.n_free, 3)[None], job.targets.shape[0], axis=0)
        cand[:, :, :, 2] = _speeds(job.c[None], alpha, vmin[:, None], vmax[:, None])  # (nC, n_uav, n_free, 3)
        flats.append(cand.reshape(job.targets.shape[0], -1))
    terms_all = problem.terms(np.vstack([row for job, flat in zip(jobs, flats) for row in (job.x[None], flat)]))
    bounds = np.cumsum([0] + [1 + f.shape[0] for f in flats])
    results = iter(_choose(problem, job, flat, terms_all[b0:b1])
                   for job, flat, b0, b1 in zip(jobs, flats, bounds[:-1], bounds[1:]))
    return [next(results) if isinstance(d, _Job) else d for d in done]


def _prepare(problem: CoordinationProblem, x: np.ndarray, tolerance_s: float, n_candidates: int,
             stagger_frac: float) -> "Refinement | _Job":
    """The candidate schedules of ``x``, or its result where there is nothing to re-time."""
    x = np.asarray(x, dtype=float).ravel()
    paths = problem.decode(x)
    arr = paths.arrival_s
    before = float(arr.max() - arr.min())
    if problem.n_uav < 2 or before <= tolerance_s:
        return Refinement(x, before, before, False, "arrivals already together")
    c = x.reshape(problem.n_uav, problem.n_free, 3)[:, :, 2]
    earliest, latest = arrival_range_s(problem, x)
    lo_T, hi_T = float(earliest.max()), float(latest.min())
    if lo_T > hi_T:
        return Refinement(x, before, before, False,
                          f"speed limits do not allow a common arrival (earliest possible "
                          f"{lo_T:.1f} s is after the latest possible {hi_T:.1f} s)")
    # Candidate schedules: a common time T (the current mean first: the
    # smallest change), then small staggers around it, which separate pairs
    # that would otherwise cross the terminal zone's edge together.
    mid = float(np.clip(arr.mean(), lo_T, hi_T))
    Ts = np.unique(np.concatenate([[mid], np.linspace(lo_T, hi_T, n_candidates)]))
    Ts = Ts[np.argsort(np.abs(Ts - mid), kind="stable")]
    n = problem.n_uav
    if n <= 4:
        grid = np.array(np.meshgrid(*[[-1.0, -0.5, 0.0, 0.5, 1.0]] * n, indexing="ij")).reshape(n, -1).T
    else:
        ramp = np.linspace(-1.0, 1.0, n)
        grid = np.array([np.zeros(n), ramp, -ramp, np.roll(ramp, n // 2), -np.roll(ramp, n // 2)])
    grid = grid[np.argsort(np.abs(grid).sum(axis=1), kind="stable")]
    targets = [np.repeat(Ts[:, None], n, axis=1)]
    for T in Ts[:5]:
        targets.append(np.clip(T + stagger_frac * T * grid[1:], earliest, latest))
    return _Job(x, before, c, paths.waypoints_m, np.vstack(targets))


def _choose(problem: CoordinationProblem, job: _Job, flat: np.ndarray, terms: np.ndarray) -> Refinement:
    """The cheapest feasible candidate of ``flat (nC, n_var)`` (``terms (1 + nC, 5)``: the
    input's first), if it costs no more than the input."""
    x, before = job.x, job.before_s
    cost = problem.cost(terms)
    feas = problem.feasible(terms)
    ok = feas[1:] if feas[0] else np.ones(flat.shape[0], bool)
    ok &= cost[1:] <= cost[0]
    if not ok.any():
        return Refinement(x, before, before, False,
                          "no common arrival time keeps the plan feasible; kept the optimiser's timing")
    best = int(np.flatnonzero(ok)[np.argmin(cost[1:][ok])])
    xr = flat[best].copy()
    after_arr = problem.decode(xr).arrival_s
    after = float(after_arr.max() - after_arr.min())
    return Refinement(xr, before, after, True,
                      f"arrival spread {before:.2f} s -> {after:.3f} s")
