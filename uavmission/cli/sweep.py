"""``uavmission sweep``: Monte Carlo robustness of a plan directory's missions."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import click

from .common import handle_errors, output_options, setup_logging


@click.command("sweep")
@click.argument("plan_dir", type=click.Path(file_okay=False, path_type=Path))
@click.option("--config", "config_file", type=click.Path(dir_okay=False, path_type=Path),
              help="A TOML file with a [sweep] table (its keys: see README, 'Robustness sweeps'); the options "
                   "below override it.")
@click.option("--runs", type=click.IntRange(1, 1_000_000), help="Team flights per coordinator mode [default: 2000].")
@click.option("--seed", type=click.IntRange(min=0, max=2**63 - 1), help="Seed of every random stream [default: 0].")
@click.option("--batch-runs", type=click.IntRange(1, 100_000),
              help="Runs per task [default: 1000]; with the seed it fixes the draws.")
@click.option("--coordinator", type=click.Choice(["on", "off", "both"]),
              help="Fly with the live coordinator's law, without it, or both on the same draws [default: both].")
@click.option("--wind-speed", metavar="LO:HI", help="Wind speed, m/s, uniform per run [default: 0:8].")
@click.option("--wind-from", metavar="LO:HI",
              help="Where the wind blows from, degrees clockwise from north, uniform per run [default: 0:360].")
@click.option("--gusts", metavar="LO:HI", help="Gust standard deviation, m/s, per run [default: 0].")
@click.option("--skew", metavar="LO:HI", help="Start skew per UAV, s, uniform [default: 0:2].")
@click.option("--scheduler", default="local", show_default=True,
              help="local (this machine's cores, a Dask LocalCluster), inline (this process) or the address of "
                   "a Dask scheduler (tcp://HOST:8786).")
@click.option("--workers", type=click.IntRange(1, 4096), help="Workers of the local cluster [default: all cores].")
@click.option("-o", "--output", type=click.Path(file_okay=False, path_type=Path),
              help="Directory for sweep.parquet (or .csv), sweep.json and sweep.png [default: PLAN_DIR].")
@output_options(json_help="Print sweep.json on stdout instead of the table.",
                quiet_help="No progress bar and no warnings; the summary and errors still print.")
@handle_errors
def sweep_cmd(plan_dir, config_file, runs, seed, batch_runs, coordinator, wind_speed, wind_from, gusts, skew,
              scheduler, workers, output, as_json, verbose, quiet):
    """Fly the missions of PLAN_DIR many times in fast time, in closed loop, in
    conditions drawn from ranges (wind, gusts, start skew, airspeed tracking,
    acceptance radius, turn rate), with and without the live coordinator's
    law, and report how likely the arrival spread, the separation and the
    terrain clearance hold their limits (Wilson 95 % intervals)."""
    from tqdm import tqdm

    from ..errors import PlanDirError
    from ..sweep.config import check, load_config, parse_range
    from ..sweep.output import summary_table, write_outputs
    from ..sweep.run import executor_for, run_sweep
    from ..sweep.team import load_team

    setup_logging(verbose, quiet)
    cfg = load_config(config_file)
    over = {k: v for k, v in (("runs", runs), ("seed", seed), ("batch_runs", batch_runs),
                              ("coordinator", coordinator)) if v is not None}
    for opt, text, key, field in (("--wind-speed", wind_speed, "wind.speed_m_s", "wind_speed_m_s"),
                                  ("--wind-from", wind_from, "wind.from_deg", "wind_from_deg"),
                                  ("--gusts", gusts, "wind.gust_sigma_m_s", "gust_sigma_m_s"),
                                  ("--skew", skew, "start.skew_s", "start_skew_s")):
        if text is not None:
            over[field] = parse_range(opt, text, key)
    cfg = check(replace(cfg, **over), "options")
    executor_for(scheduler, cfg, workers)  # a bad --scheduler fails before anything is read
    if not plan_dir.is_dir():
        raise PlanDirError(f"{plan_dir}: no such plan directory (make one with `uavmission plan SCENARIO -o DIR`)")
    team = load_team(plan_dir)
    total = cfg.runs * len(cfg.modes)
    # disable=None: no bar when stderr is not a terminal (a log file, a pipe), as upload's.
    bar = tqdm(total=total, desc=f"sweep {team.name}", unit="flight", file=sys.stderr,
               disable=True if quiet else None, leave=False, dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        res = run_sweep(team, cfg, scheduler=scheduler, workers=workers,
                        progress=lambda n: bar.update(n * len(cfg.modes)))
    finally:
        bar.close()
    elapsed = time.perf_counter() - t0
    out_dir = output if output is not None else plan_dir
    doc = write_outputs(res, out_dir, elapsed)
    if as_json:
        click.echo(json.dumps(doc, indent=2))
    else:
        click.echo(summary_table(doc, out_dir))
