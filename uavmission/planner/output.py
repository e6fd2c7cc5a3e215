"""The planner's outputs: the ``plan.json`` document (:class:`~uavmission.plandir.PlanDocument`),
``timeline.csv``, the PNGs, and the summary ``uavmission plan --json`` prints.
"""

from __future__ import annotations

import copy

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
from pydantic import ValidationError

from .. import __version__
from ..errors import PlannerError
from ..plandir import PLAN_SCHEMA, PlanDocument, describe_error
from .clearance import run_out_clear_m
from .diagnose import plan_problems
from .image_worker import convergence_title
from .run import Plan, mission_separation_m

if TYPE_CHECKING:  # pragma: no cover
    from .image_worker import ImageWorker



def _f(x: float, nd: int = 6) -> float | None:
    x = float(x)
    return None if not math.isfinite(x) else round(x, nd)


def summary(plan: Plan) -> dict[str, Any]:
    """The machine-readable summary printed by ``uavmission plan --json`` (a fresh copy each
    call: ``plan.json`` and the command's output both want it, and for a large team it costs
    a tenth of a second)."""
    cached = plan.__dict__.get("_summary")
    if cached is None:
        cached = _summary(plan)
        object.__setattr__(plan, "_summary", cached)  # a frozen Plan: computed once, from what never changes
    return copy.deepcopy(cached)


def _summary(plan: Plan) -> dict[str, Any]:
    t = plan.terms
    ff = plan.result.first_feasible_generation
    sep = plan.min_separation_m
    problems = plan_problems(plan)
    return {
        "scenario": plan.scenario.name,
        "feasible": plan.feasible,
        # Feasible, apart at the missions' speeds and arriving within the tolerance.
        "coordinated": not problems,
        "problems": problems,
        "arrival_tolerance_s": plan.scenario.doc.coordination.arrival_tolerance_s,
        "algorithm": plan.scenario.doc.de.algorithm,
        "source": plan.source,
        "free_waypoints": plan.problem.n_free,
        "separation_margin_m": _f(plan.scenario.doc.coordination.margin_m, 3),
        "construction": construction_summary(plan),
        "attempts": plan.attempts,
        "cost": _f(plan.cost),
        "terms": {f"f{i + 1}": _f(t[i]) for i in range(5)},
        "arrival_spread_pct": _f(plan.arrival_spread_pct, 4),
        "arrival_spread_optimizer_pct": _f(_spread_pct(plan.problem.decode(plan.result.x).arrival_s), 4),
        "min_separation_m": _f(sep, 2),
        # As the missions fly it: each leg at its mean speed.
        "min_separation_missions_m": _f(mission_separation_m(plan.problem, plan.x), 2),
        "d_safe_m": plan.scenario.doc.coordination.d_safe_m,
        "terminal_radius_m": _f(plan.scenario.approach_radius_m, 2),
        # The paper's zone d_safe / (2 sin(pi / N)) (or the scenario's): the plan keeps d_safe outside it.
        "exempt_radius_m": _f(plan.scenario.terminal_radius_m, 2),
        "generations_to_feasible": ff,
        "generations": plan.result.nit,
        "evaluations": plan.result.nfev,
        # Over every attempt (restarts of the DE included): what the run cost.
        "generations_total": plan.generations_total or plan.result.nit,
        "evaluations_total": plan.evaluations_total or plan.result.nfev,
        # Every design vector the cost evaluated within optimizer_s: the DE's and the refinement's.
        "cost_evaluations": plan.cost_evaluations,
        "optimizer_s": _f(plan.optimizer_s, 3),
        "kernel_load_s": _f(plan.kernel_load_s, 4),  # of optimizer_s: loading the compiled kernels
        "seed": plan.seed,
        "message": plan.result.message,
        "refinement": None if plan.refinement is None else plan.refinement.message,
        "uavs": [
            {
                "name": u.name,
                "sysid": u.sysid,
                "arrival_s": _f(plan.paths.arrival_s[j], 3),
                "length_m": _f(plan.paths.length_m[j], 2),
                "approach_deg": _f(plan.approach_deg[j], 2),
            }
            for j, u in enumerate(plan.scenario.doc.uav)
        ],
    }


def construction_summary(plan: Plan) -> dict[str, Any] | None:
    """What the constructive planner built, or why it could not (None: another algorithm)."""
    c = plan.construction
    if c is None:
        return None
    if not c.ok:
        return {"built": False, "causes": [{"kind": k.kind, "uavs": [plan.scenario.doc.uav[j].name for j in k.uavs],
                                             "message": k.message} for k in c.causes]}
    return {"built": True, "gate_radius_m": _f(c.gate_radius_m, 2),
            "approach_slots_deg": [_f(a, 3) for a in c.approach_deg],
            "min_separation_routes_m": _f(c.min_separation_route_m, 2),
            "min_separation_final_legs_m": _f(c.min_separation_final_m, 2),
            "planned_margin_m": _f(c.min_separation_route_m - plan.problem.d_safe_m, 2)
            if c.min_separation_route_m is not None and np.isfinite(c.min_separation_route_m) else None}


def _spread_pct(a: np.ndarray) -> float:
    return float(100.0 * (a.max() - a.min()) / a.max())


def plan_document(plan: Plan) -> PlanDocument:
    """Everything ``plan.json`` holds (see :mod:`uavmission.plandir`)."""
    sc = plan.scenario
    frame = sc.frame
    o = frame.origin
    tlat, tlon = frame.horizontal_to_geodetic(sc.target_m[0], sc.target_m[1])
    wp = plan.paths.waypoints_m
    lat, lon = frame.horizontal_to_geodetic(wp[..., 0], wp[..., 1])
    uavs = []
    run_out = run_out_clear_m(plan.problem, wp)
    for j, u in enumerate(sc.doc.uav):
        points = []
        for k in range(wp.shape[1]):
            points.append({
                "seq": k,
                "kind": "start" if k == 0 else "target" if k == wp.shape[1] - 1 else "waypoint",
                "east_m": _f(wp[j, k, 0], 3),
                "north_m": _f(wp[j, k, 1], 3),
                "lat_deg": _f(lat[j, k], 9),
                "lon_deg": _f(lon[j, k], 9),
                "alt_m": _f(sc.alt_m[j], 3),
                "speed_m_s": _f(plan.paths.speeds_m_s[j, k], 6),
                "t_s": _f(plan.paths.t_s[j, k], 6),
            })
        ground = float(plan.terrain.elevation_at(wp[j, 0, 0], wp[j, 0, 1]))
        uavs.append({
            "name": u.name,
            "sysid": u.sysid,
            "alt_m": _f(sc.alt_m[j], 3),
            # Home of the mission: the ground (sea: 0) under the start point.
            "home_alt_m": _f(max(0.0, ground) if math.isfinite(ground) else 0.0, 3),
            "speed_min_m_s": u.speed_min_m_s,
            "speed_max_m_s": u.speed_max_m_s,
            "arrival_s": _f(plan.paths.arrival_s[j], 6),
            "length_m": _f(plan.paths.length_m[j], 3),
            "approach_deg": _f(plan.approach_deg[j], 3),
            "waypoints": points,
            "run_out_clear_m": _f(run_out[j], 3),
        })
    record = {
        "schema": PLAN_SCHEMA,
        "generator": f"uavmission {__version__}",
        "scenario": {
            "name": sc.name,
            # Absolute: export and validate rebuild the terrain from anywhere.
            "file": None if sc.loaded.path is None else str(Path(sc.loaded.path).resolve()),
            "resolved": sc.doc.model_dump(mode="json"),
        },
        "frame": {"type": "ENU", "origin": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "alt_m": o.alt_m},
                  "pipeline": "+proj=cart +ellps=WGS84, +proj=topocentric"},
        "terrain": {"source": plan.terrain.source, "extent_m": [_f(v, 3) for v in plan.terrain.extent_m],
                    "cell_m": _f(plan.terrain.cell_m, 3), "shape": list(plan.terrain.shape)},
        "target": {"east_m": _f(sc.target_m[0], 3), "north_m": _f(sc.target_m[1], 3),
                   "lat_deg": _f(tlat, 9), "lon_deg": _f(tlon, 9)},
        "d_safe_m": sc.doc.coordination.d_safe_m,
        # The zone validate and coordinate exempt from d_safe in flight: the ring the approach slots
        # lie on (the plan keeps d_safe down to the paper's smaller zone, summary.terminal_radius_m).
        "terminal_radius_m": _f(sc.approach_radius_m, 3),
        "dt_s": sc.doc.coordination.dt_s,
        "design_vector": [float(v) for v in plan.x],
        "summary": summary(plan),
        "uavs": uavs,
        "convergence": {
            "best": [float(v) for v in plan.result.best_history],
            "worst": [float(v) for v in plan.result.worst_history],
            "first_feasible_generation": plan.result.first_feasible_generation,
        },
    }
    try:
        return PlanDocument.model_validate(record)
    except ValidationError as exc:  # e.g. a leg so short that its times round together
        raise PlannerError(f"{sc.name}: the plan cannot be recorded in plan.json: "
                           f"{describe_error('plan.json', exc)}") from None


def timeline_csv(plan: Plan) -> str:
    """``timeline.csv`` text: one row per UAV per time step (and at arrival)."""
    return plan.timeline.with_geodetic(plan.scenario.frame, plan.scenario.alt_m).csv_text()


#: The images ``plan_files`` draws (``images=True``).
IMAGE_FILES = ("map.png", "convergence.png", "profile.png")


def plan_files(plan: Plan, *, images: bool = True,
               image_worker: "ImageWorker | None" = None) -> tuple[PlanDocument, dict[str, Callable[[Path], None]]]:
    """``plan.json``'s document and the writers of the planner's other files:
    ``timeline.csv`` and (``images``) ``map.png``, ``convergence.png`` and ``profile.png``, drawn
    by ``image_worker`` if one is given (it gets the plan now), else here
    (nothing is written yet; :func:`uavmission.pipeline.write_plan_dir` writes them
    with the missions, atomically)."""
    writers: dict[str, Callable[[Path], None]] = {
        "timeline.csv": lambda p: p.write_text(timeline_csv(plan), encoding="utf-8")}
    if images and image_worker is not None:
        image_worker.submit(plan)
        for name in IMAGE_FILES:
            writers[name] = lambda p, name=name: image_worker.png(name, p)
    elif images:
        from . import plots  # matplotlib: only when images are drawn here

        writers["map.png"] = lambda p: plots.plot_map(plan, p)
        writers["convergence.png"] = lambda p: plots.plot_convergence(plan.result, p, title=convergence_title(plan))
        writers["profile.png"] = lambda p: plots.plot_profile(plan, p)
    return plan_document(plan), writers
