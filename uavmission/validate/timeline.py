"""Recorded timelines of a plan's UAVs (the columns of ``timeline.csv``).

The timeline itself is the flight model's :class:`uavmission.flight.Timeline`;
this module reads one for a plan under validation.
"""

from __future__ import annotations

from pathlib import Path

from ..flight import Timeline
from ..flight import read_timeline_csv as _read_timeline_csv
from .plan import ValidationPlan

__all__ = ["read_timeline_csv"]


def read_timeline_csv(path: str | Path, plan: ValidationPlan) -> Timeline:
    """A timeline CSV of ``plan``'s UAVs in its ENU frame
    (:func:`uavmission.flight.read_timeline_csv`)."""
    return _read_timeline_csv(path, plan.names, plan.frame)
