"""``uavmission plan``: optimise a scenario and write the plan directory."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from .common import EXIT_RUNTIME, done_fast_exit, handle_errors, one_blas_thread, output_options, setup_logging


@click.command("plan")
@click.argument("scenario", required=False, type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(file_okay=False, path_type=Path),
              help="Output directory [default: out/<scenario name>].")
@click.option("--seed", type=click.IntRange(min=0), help="Seed of every random stream [default: the scenario's].")
@click.option("--generations", type=click.IntRange(min=0), help="DE generations [default: the scenario's].")
@click.option("--population", type=click.IntRange(min=4), help="DE population size [default: the scenario's].")
@click.option("--images/--no-images", default=True, show_default=True,
              help="Draw map.png, convergence.png and profile.png (in a second process, while this one plans).")
@click.option("--fit-profile", is_flag=True,
              help="Plan each UAV's speeds within the [mission] vehicle's limits (clamped, with a warning) "
                   "instead of refusing a speed outside them.")
@output_options(json_help="Print a JSON summary on stdout instead of the table.", quiet_help="No progress bar and no warnings; the summary and errors still print.")
@handle_errors
def plan_cmd(scenario, output, seed, generations, population, images, fit_profile, as_json, verbose, quiet):
    """Plan coordinated paths for SCENARIO (a .toml file; default: the
    built-in paper case 1) and write plan.json, timeline.csv, map.png,
    convergence.png, profile.png and the missions of the scenario's [mission] section
    (see `uavmission export`) to the output directory."""
    from ..planner.image_worker import ImageWorker

    one_blas_thread()  # before numpy is imported; the image worker inherits it

    # The images are drawn by a second process, which imports matplotlib while this one plans.
    worker = ImageWorker.start() if images else None
    try:
        _plan(scenario, output, seed, generations, population, images, as_json, verbose, quiet, worker, fit_profile)
    finally:
        if worker is not None:
            worker.close()
    # Everything is written (atomically) and the worker is gone: the console script may skip the
    # interpreter's teardown of numpy, scipy and pydantic (main.main).
    done_fast_exit()


def _plan(scenario, output, seed, generations, population, images, as_json, verbose, quiet, worker, fit_profile):
    from ..errors import MissionError, MissionTimingError
    from ..pipeline import write_plan_dir
    from ..planner.output import summary
    from ..planner.cost import CoordinationProblem
    from ..planner.run import check_points, plan
    from ..terrain import build_terrain
    from ..scenario import load_scenario, resolve

    setup_logging(verbose, quiet)
    loaded = load_scenario(scenario)
    # The options go through the scenario's own schema and work limits.
    overrides = {k: v for k, v in (("seed", seed), ("generations", generations), ("population", population))
                 if v is not None}
    if overrides:
        loaded = loaded.with_settings(de=overrides)
    from ..missions.speed_check import check_speeds, fit_to_profile

    # The vehicle's speed limits before any work: a speed its firmware would refuse is bad input.
    loaded = fit_to_profile(loaded) if fit_profile else loaded
    sc = resolve(loaded)
    check_speeds(loaded)
    terrain = build_terrain(sc)
    check_points(sc, terrain, CoordinationProblem(sc, terrain))  # bad points fail before the bar
    out_dir = output if output is not None else Path("out") / sc.name
    from .. import _compiled

    if _compiled.needs_build() and not quiet:  # once per install: not a generation's time in the bar
        click.echo("uavmission: compiling the planner's kernels (once per installation, about 20 s) ...", err=True)
    _compiled.ensure_loaded()
    n_gen = sc.doc.de.generations
    if quiet or not n_gen or not _interactive(sys.stderr):  # no bar: tqdm is not even imported
        result = plan(sc, terrain=terrain)
    else:
        result = _plan_with_bar(sc, terrain, n_gen, plan)
    mission_error = None
    try:
        write_plan_dir(result, out_dir, images=images, image_worker=worker)
    except (MissionError, MissionTimingError) as exc:  # the plan is written; report it, then the error
        mission_error = exc
    s = summary(result)
    if as_json:
        s["output"] = str(out_dir)
        click.echo(json.dumps(s, indent=2))
    else:  # -q hides the bar and the warnings, not the result
        click.echo(_table(s, out_dir, missions=not isinstance(mission_error, MissionError), images=images))
    if s["problems"]:
        # Never a success for a broken plan: name the UAV and the constraint of each failure; the
        # planner's verdict comes first, and a mission-file error after it.
        from ..planner.diagnose import grouped_problems

        for problem in grouped_problems(s["problems"]):
            click.echo(f"uavmission: error: {sc.name}: {problem}", err=True)
        if mission_error is not None:
            click.echo(f"uavmission: error: {mission_error}", err=True)
        click.echo(f"uavmission: error: {sc.name}: the plan is not coordinated; outputs written to {out_dir} "
                   f"for inspection", err=True)
        sys.exit(EXIT_RUNTIME)
    if mission_error is not None:
        raise mission_error


def _interactive(stream) -> bool:
    """A bar only on a terminal: a redirected stderr (a log file, a pipe) gets the warnings and
    errors without the bar's carriage-return redraws (as pip's and tqdm's own default do)."""
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def _plan_with_bar(sc, terrain, n_gen: int, plan):
    """``plan(sc)`` with a tqdm bar of its generations on stderr."""
    from tqdm import tqdm

    bar = tqdm(total=n_gen, desc=sc.name, unit="gen", file=sys.stderr, leave=False, dynamic_ncols=True)

    def progress(gen):
        if bar.n >= bar.total:  # a restart of the DE: the bar grows by an attempt
            bar.total += n_gen
            bar.set_description(f"{sc.name} (attempt {bar.n // n_gen + 1})", refresh=False)
        bar.update(1)
        bar.set_postfix_str(f"best {gen.best:.4g}" + (" feasible" if gen.any_feasible else ""), refresh=False)

    try:
        return plan(sc, terrain=terrain, callback=progress)
    finally:
        if bar.n < bar.total:  # the refinement stopped early: a full bar at its end
            bar.total = bar.n
            bar.refresh()
        bar.close()


def _table(s: dict, out_dir: Path, missions: bool = True, images: bool = True) -> str:
    t = s["terms"]
    lines = [
        f"scenario {s['scenario']}  seed {s['seed']}  "
        f"{'COORDINATED' if s['coordinated'] else 'FEASIBLE, NOT COORDINATED' if s['feasible'] else 'NOT FEASIBLE'}",
        f"cost {s['cost']:.4f}   f1 {t['f1']:.4f}  f2 {t['f2']:g}  f3 {t['f3']:.4f}  f4 {t['f4']:g}  f5 {t['f5']:.5f}",
        _source_line(s),
        f"first feasible generation {s['generations_to_feasible']}   {s['attempts']} attempt(s), "
        f"{s['generations_total']} generations, {s['evaluations_total']} evaluations in {s['optimizer_s']:.2f} s",
        f"arrival spread {s['arrival_spread_pct']:.3f} % (optimiser {s['arrival_spread_optimizer_pct']:.3f} %)   "
        f"min separation {s['min_separation_m']} m (d_safe {s['d_safe_m']:g} m, outside {s['terminal_radius_m']:.0f} m of the target)",
        "",
        f"{'uav':<12}{'sysid':>6}{'arrival_s':>12}{'length_m':>12}{'approach_deg':>14}",
    ]
    for u in s["uavs"]:
        lines.append(f"{u['name']:<12}{u['sysid']:>6}{u['arrival_s']:>12.2f}{u['length_m']:>12.1f}{u['approach_deg']:>14.1f}")
    lines += ["", f"written to {out_dir}/ (plan.json, timeline.csv" + (", map.png, convergence.png, profile.png" if images else "")
                  + (", missions" if missions else "") + ")"]
    return "\n".join(lines)


def _source_line(s: dict) -> str:
    c = s.get("construction")
    where = {"construction": "constructed", "de refinement": "constructed, refined by the DE",
             "de": "the DE's"}.get(s.get("source"), s.get("source"))
    line = f"plan: {where} ({s['algorithm']}), {s['free_waypoints']} free waypoints"
    if c and c.get("built"):
        line += (f", gates {c['gate_radius_m']:.0f} m out; planned margin {c['planned_margin_m']:.0f} m on the routes "
                 f"(separation_margin_m {s['separation_margin_m']:g} m)")
    elif c:
        line += f"; no plan could be constructed ({', '.join(k['kind'] for k in c['causes'])})"
    return line
