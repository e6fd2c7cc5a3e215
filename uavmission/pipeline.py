"""The chain from a finished plan to a plan directory: the planner's
document and files (:mod:`uavmission.planner.output`) and the missions
(:mod:`uavmission.missions.export`), written together atomically.

It sits above both stages, so neither imports the other.
"""

from __future__ import annotations

from pathlib import Path

from .errors import MissionError, MissionTimingError

from .missions.export import write_plan_dir as _write_plan_dir
from .planner.image_worker import ImageWorker
from .planner.output import IMAGE_FILES, plan_files
from .planner.run import Plan

__all__ = ["write_plan_dir"]


def write_plan_dir(plan: Plan, out_dir: str | Path, *, images: bool = True, missions: bool = True,
                   image_worker: ImageWorker | None = None) -> list[Path]:
    """Write ``plan.json``, ``timeline.csv``, (``images``) the PNGs (drawn by
    ``image_worker`` if given) and (``missions``) the mission files of the
    scenario's ``[mission]`` section into ``out_dir``.  If the missions cannot
    be built (a speed outside the vehicle's limits) the rest is written and
    :class:`~uavmission.errors.MissionError` raised; if, flown with their turns, they miss the
    arrival tolerance, everything is written and :class:`~uavmission.errors.MissionTimingError`
    raised."""
    doc, files = plan_files(plan, images=images, image_worker=image_worker)
    try:
        written = _write_plan_dir(doc, out_dir, files, missions=missions, terrain=plan.terrain)
    except (MissionError, MissionTimingError):  # plan.json was written all the same
        _drop_old_images(out_dir, images)
        raise
    _drop_old_images(out_dir, images)
    return written


def _drop_old_images(out_dir: str | Path, images: bool) -> None:
    if not images:  # images of an earlier plan would show another plan than plan.json's
        for name in IMAGE_FILES:
            Path(out_dir, name).unlink(missing_ok=True)
