"""Batches of runs, where they are flown, and what they add up to.

:func:`run_sweep` splits ``cfg.runs`` into batches of ``cfg.batch_runs``
(:func:`fly_batches` flies one: its draws, then each coordinator mode on
the same draws) and flies them

* in this process, one after the other (``scheduler="inline"``, or when
  ``dask.distributed`` is not installed: a message says how to get it);
* on a ``distributed.LocalCluster`` of this machine's cores started for
  the sweep (``"local"``, the default; one batch or one core: inline);
* on an existing Dask cluster (``"tcp://HOST:8786"``): its workers need
  uavmission installed.

The results are put together in batch order, so they are the same, bit for
bit, whatever ran them.  :func:`summarise` turns them into the
probabilities with Wilson 95 % intervals.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..errors import SweepInputError, UavMissionError
from .config import SweepConfig
from .draws import batch_streams, draw, n_batches
from .fly import RUN_FIELDS, fly_batch
from .law import Law
from .team import Team

log = logging.getLogger("uavmission.sweep")

__all__ = ["SweepResult", "run_sweep", "fly_batches", "wilson", "summarise", "DASK_HINT"]

DASK_HINT = "pip install 'uavmission[sweep]'"
Z95 = 1.959963984540054


@dataclass(frozen=True, eq=False)
class SweepResult:
    """Per mode (``False``: without the coordinator, ``True``: with it) the
    columns of every run ``(n_runs,)``, and the draws' columns (shared)."""

    team: Team
    cfg: SweepConfig
    conditions: dict[str, np.ndarray]          # column → (n_runs,) (per UAV: "<column>.<uav>")
    results: dict[bool, dict[str, np.ndarray]]  # mode → column → (n_runs,)
    executor: str


def fly_batches(team: Team, cfg: SweepConfig, batch: int) -> dict[str, Any]:
    """Batch ``batch``: its conditions and, per mode, its results (plain arrays: what a Dask task returns)."""
    d = draw(cfg, team, batch)
    law = Law(team)
    gusts = batch_streams(cfg.seed, batch)[1]
    out: dict[str, Any] = {"batch": batch, "conditions": _conditions(team, d), "modes": {}}
    for mode in cfg.modes:
        out["modes"][mode] = fly_batch(team, law, cfg, d, mode, gusts)
    return out


def _conditions(team: Team, d) -> dict[str, np.ndarray]:
    c = {"run": d.run, "wind_speed_m_s": d.wind_speed_m_s, "wind_from_deg": d.wind_from_deg,
         "gust_sigma_m_s": d.gust_sigma_m_s}
    for key, arr in (("start_skew_s", d.skew_s), ("airspeed_bias_m_s", d.bias_m_s), ("airspeed_tau_s", d.tau_s),
                     ("acceptance_radius_m", d.accept_m), ("turn_rate_deg_s", d.turn_deg_s)):
        for j, name in enumerate(team.names):
            c[f"{key}.{name}"] = arr[:, j]
    return c


def _inline(team, cfg, batches, progress):
    for b in batches:
        out = fly_batches(team, cfg, b)
        progress(out)
        yield out


def _dask(team, cfg, batches, progress, address: str | None, workers: int | None):
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    if address is None:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise UavMissionError(f"--scheduler {address}: cannot reach the Dask scheduler: {exc}") from None
    try:
        team_f = client.scatter(team, broadcast=True)
        futures = client.map(fly_batches, [team_f] * len(batches), [cfg] * len(batches), batches, pure=False)
        got = {}
        for fut in as_completed(futures):
            out = fut.result()
            progress(out)
            got[out["batch"]] = out
        return [got[b] for b in batches]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def executor_for(scheduler: str, cfg: SweepConfig, workers: int | None) -> str:
    """What will fly the batches: ``inline``, ``local:N`` or the scheduler's address."""
    if scheduler not in ("local", "inline") and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise SweepInputError(f"--scheduler {scheduler!r}: allowed are local (this machine's cores), inline (this "
                              f"process) or a Dask scheduler address tcp://HOST:PORT")
    if scheduler == "inline":
        return "inline"
    try:
        import distributed  # noqa: F401
    except ImportError:
        if scheduler != "local":
            raise SweepInputError(f"--scheduler {scheduler}: dask.distributed is not installed; "
                                  f"{DASK_HINT}") from None
        log.warning("dask.distributed is not installed: the runs are flown in this process on one core; "
                    "for all cores or a cluster: %s", DASK_HINT)
        return "inline"
    if scheduler == "local":
        n = workers or os.cpu_count() or 1
        return "inline" if n <= 1 or n_batches(cfg) <= 1 else f"local:{n}"
    return scheduler


def run_sweep(team: Team, cfg: SweepConfig, *, scheduler: str = "local", workers: int | None = None,
              progress: Callable[[int], None] | None = None) -> SweepResult:
    """Fly every batch (see the module docstring); ``progress(runs_done)`` after each batch."""
    how = executor_for(scheduler, cfg, workers)
    batches = list(range(n_batches(cfg)))

    def tick(out):
        if progress is not None:
            progress(int(out["conditions"]["run"].size))

    if how == "inline":
        outs = list(_inline(team, cfg, batches, tick))
    elif how.startswith("local:"):
        outs = _dask(team, cfg, batches, tick, None, int(how.split(":")[1]))
    else:
        outs = _dask(team, cfg, batches, tick, how, None)
    conditions = {k: np.concatenate([o["conditions"][k] for o in outs]) for k in outs[0]["conditions"]}
    results = {}
    for mode in cfg.modes:
        cols = {}
        for k in (*RUN_FIELDS, "arrival_s"):
            a = np.concatenate([o["modes"][mode][k] for o in outs])
            if k == "arrival_s":
                for j, name in enumerate(team.names):
                    cols[f"arrival_s.{name}"] = a[:, j]
            else:
                cols[k] = a
        results[mode] = cols
    return SweepResult(team, cfg, conditions, results, how)


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of ``k`` successes in ``n`` trials."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def _prob(ok: np.ndarray) -> dict[str, Any]:
    k, n = int(np.count_nonzero(ok)), int(ok.size)
    lo, hi = wilson(k, n)
    return {"p": k / n if n else None, "k": k, "n": n, "wilson95": [lo, hi]}


def _quantiles(x: np.ndarray) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    if not x.size:
        return {"min": None, "p05": None, "median": None, "p95": None, "max": None}
    q = np.quantile(x, [0.0, 0.05, 0.5, 0.95, 1.0])
    return dict(zip(("min", "p05", "median", "p95", "max"), (round(float(v), 4) for v in q)))


def limits(team: Team) -> dict[str, float]:
    return {"arrival_tolerance_s": team.arrival_tolerance_s, "d_safe_m": team.d_safe_m,
            "vertical_clearance_m": team.vertical_clearance_m, "terminal_radius_m": team.terminal_radius_m,
            "speed_tolerance_m_s": team.speed_tolerance_m_s}


def summarise(res: SweepResult) -> dict[str, Any]:
    """The probabilities (Wilson 95 % intervals) and quantiles, per mode."""
    team = res.team
    out = {}
    for mode, c in res.results.items():
        spread, sep, clear = c["spread_s"], c["min_separation_m"], c["min_clearance_m"]
        all_ok = ((spread <= team.arrival_tolerance_s) & (sep >= team.d_safe_m)
                  & (clear >= team.vertical_clearance_m) & c["speed_ok"])
        out["with_coordinator" if mode else "without_coordinator"] = {
            "runs": int(spread.size),
            "P_spread_within_tolerance": _prob(spread <= team.arrival_tolerance_s),
            "P_separation_at_least_d_safe": _prob(sep >= team.d_safe_m),
            "P_clearance_at_least_vertical_clearance": _prob(clear >= team.vertical_clearance_m),
            "P_speeds_within_limits": _prob(c["speed_ok"]),
            "P_all_arrived": _prob(c["all_arrived"]),
            "P_all": _prob(all_ok),
            "spread_s": _quantiles(spread), "min_separation_m": _quantiles(sep),
            "min_clearance_m": _quantiles(clear),
            "speed_commands_per_run": float(np.mean(c["commands"])) if spread.size else 0.0,
            "P_saturated": _prob(c["saturated"]),
        }
    return out
