"""The chain from a finished plan to a plan directory: the planner's
document and files (:mod:`uavmission.planner.output`) and the missions
(:mod:`uavmission.missions.export`), written together atomically.

It sits above both stages, so neither imports the other.
"""

from __future__ import annotations

from pathlib import Path

from .missions.export import write_plan_dir as _write_plan_dir
from .planner.output import plan_files
from .planner.run import Plan

__all__ = ["write_plan_dir"]


def write_plan_dir(plan: Plan, out_dir: str | Path, *, images: bool = True, missions: bool = True) -> list[Path]:
    """Write ``plan.json``, ``timeline.csv``, (``images``) the PNGs and
    (``missions``) the mission files of the scenario's ``[mission]`` section
    into ``out_dir``.  If the missions cannot be built (a speed outside the
    vehicle's limits) the rest is written and
    :class:`~uavmission.errors.MissionError` raised."""
    doc, files = plan_files(plan, images=images)
    return _write_plan_dir(doc, out_dir, files, missions=missions)
