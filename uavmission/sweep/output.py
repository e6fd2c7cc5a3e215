"""What a sweep writes: ``sweep.parquet`` (or ``sweep.csv``), ``sweep.json``, ``sweep.png``.

The table has one row per run and coordinator mode (``coordinator``
False/True; with both, each run's conditions twice): the conditions drawn
and what the run recorded.  It is Parquet when pyarrow is installed, else
CSV (the same columns).  ``sweep.json`` holds the probabilities with their
Wilson 95 % intervals, the quantiles, the limits, the configuration and the
seed.  All three are written at once (:func:`uavmission.atomic.write_files_atomically`):
a directory never holds a mix of two sweeps.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import write_files_atomically
from .run import SweepResult, limits, summarise

__all__ = ["SCHEMA", "table_columns", "sweep_json", "write_outputs", "summary_table", "table_name"]

SCHEMA = "uavmission.sweep/1"


def _have_pyarrow() -> bool:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def table_name() -> str:
    return "sweep.parquet" if _have_pyarrow() else "sweep.csv"


def table_columns(res: SweepResult) -> dict[str, np.ndarray]:
    """Column → ``(n_rows,)``: per mode, the conditions then the results."""
    cols: dict[str, list[np.ndarray]] = {}
    for mode, c in res.results.items():
        n = c["spread_s"].size
        parts = {"coordinator": np.full(n, mode), **res.conditions, **c}
        for k, v in parts.items():
            cols.setdefault(k, []).append(np.asarray(v))
    return {k: np.concatenate(v) for k, v in cols.items()}


def _write_table(cols: dict[str, np.ndarray], path: Path) -> None:
    if path.suffix == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table(cols), path)
        return
    names = list(cols)
    rows = zip(*(cols[k] for k in names))
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(names) + "\n")
        for row in rows:
            f.write(",".join(_cell(v) for v in row) + "\n")


def _cell(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (np.integer, int)):
        return str(int(v))
    return repr(float(v))


def sweep_json(res: SweepResult, summary: dict[str, Any], elapsed_s: float | None = None) -> dict[str, Any]:
    return {
        "schema": SCHEMA, "plan_dir": str(res.team.plan_dir), "scenario": res.team.name,
        "uavs": list(res.team.names), "seed": res.cfg.seed, "runs": res.cfg.runs,
        "config": res.cfg.as_json(), "limits": limits(res.team), "executor": res.executor,
        "elapsed_s": None if elapsed_s is None else round(elapsed_s, 3), "table": table_name(),
        "modes": summary,
    }


def write_outputs(res: SweepResult, out_dir: Path, elapsed_s: float | None = None) -> dict[str, Any]:
    """Write the three files into ``out_dir`` at once; returns ``sweep.json``'s content."""
    from .plots import draw_sweep

    summary = summarise(res)
    doc = sweep_json(res, summary, elapsed_s)
    cols = table_columns(res)
    text = json.dumps(doc, indent=2, allow_nan=False) + "\n"
    write_files_atomically(Path(out_dir), {
        table_name(): lambda p: _write_table(cols, p),
        "sweep.json": lambda p: p.write_text(text, encoding="utf-8"),
        "sweep.png": lambda p: draw_sweep(res, p),
    })
    return doc


def _p(d: dict[str, Any]) -> str:
    lo, hi = d["wilson95"]
    return f"{d['p']:.3f} [{lo:.3f}, {hi:.3f}]"


def summary_table(doc: dict[str, Any], out_dir: Path) -> str:
    """The terminal summary of ``sweep.json``'s content."""
    lim = doc["limits"]
    cfg = doc["config"]
    w = cfg["wind"]
    modes = doc["modes"]
    heads = [("without_coordinator", "without coordinator"), ("with_coordinator", "with coordinator")]
    heads = [(k, h) for k, h in heads if k in modes]

    def rng(v):
        return f"{v[0]:g}..{v[1]:g}" if isinstance(v, list) else f"{v:g}"

    lines = [f"sweep {doc['scenario']}: {doc['runs']} runs per mode, seed {doc['seed']}, wind {rng(w['speed_m_s'])} m/s "
             f"from {rng(w['from_deg'])} deg, gusts {rng(w['gust_sigma_m_s'])} m/s, start skew "
             f"{rng(cfg['start']['skew_s'])} s ({doc['executor']}"
             + (f", {doc['elapsed_s']:.1f} s)" if doc.get("elapsed_s") is not None else ")"),
             "", f"{'':<34}" + "".join(f"{h:<28}" for _, h in heads)]
    rows = [(f"P(spread <= {lim['arrival_tolerance_s']:g} s)", "P_spread_within_tolerance"),
            (f"P(separation >= {lim['d_safe_m']:g} m)", "P_separation_at_least_d_safe"),
            (f"P(clearance >= {lim['vertical_clearance_m']:g} m)", "P_clearance_at_least_vertical_clearance"),
            ("P(speeds within limits)", "P_speeds_within_limits"), ("P(all arrived)", "P_all_arrived"),
            ("P(all of these)", "P_all")]
    for label, key in rows:
        lines.append(f"{label:<34}" + "".join(f"{_p(modes[k][key]):<28}" for k, _ in heads))

    def q(m, key, a, b):
        d = m[key]
        return "-" if d[a] is None else f"{d[a]:.2f} / {d[b]:.2f}"

    lines.append(f"{'spread s (median / p95)':<34}" + "".join(f"{q(modes[k], 'spread_s', 'median', 'p95'):<28}"
                                                              for k, _ in heads))
    lines.append(f"{'min separation m (min / p05)':<34}"
                 + "".join(f"{q(modes[k], 'min_separation_m', 'min', 'p05'):<28}" for k, _ in heads))
    lines.append(f"{'min clearance m (min / p05)':<34}"
                 + "".join(f"{q(modes[k], 'min_clearance_m', 'min', 'p05'):<28}" for k, _ in heads))
    lines += ["", f"written to {out_dir}/ ({doc['table']}, sweep.json, sweep.png)"]
    return "\n".join(lines)
