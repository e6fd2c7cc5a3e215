"""Errors and warnings of ``uavmission validate``.

Errors derive from :class:`ValidationInputError`, an
:class:`~uavmission.errors.InputError` (the CLI exits with code 2): the
plan directory, a mission file, a timeline (:class:`TimelineFileError`) or
a flight log (:class:`FlightLogError`) cannot be validated.  Warnings derive
from :class:`ValidationWarning`, a
:class:`~uavmission.errors.UavMissionWarning`; ``validate_plan_dir`` also
keeps their texts in the report.
"""

from __future__ import annotations

from ..errors import InputError, UavMissionWarning

__all__ = [
    "ValidationInputError", "TimelineFileError", "FlightLogError", "ValidationWarning", "LogDamagedWarning",
    "TrackGapWarning", "LogMatchWarning", "MissionFilesDifferWarning", "LogClockWarning",
]


class ValidationInputError(InputError, ValueError):
    """The plan directory, a mission file, a timeline or a log cannot be
    validated; the message names the file, what was wrong and what is
    allowed (exit code 2)."""


class TimelineFileError(ValidationInputError):
    """A timeline CSV is missing or not in the columns of ``timeline.csv``."""


class FlightLogError(ValidationInputError):
    """A flight log cannot be used: missing, of an unsupported format, no
    position messages, or no UAV of this plan in it."""


class ValidationWarning(UavMissionWarning):
    """Root of the warnings of ``validate``."""


class LogDamagedWarning(ValidationWarning):
    """A log is damaged or cut off; it was read as far as it goes (the
    message names the bytes and the log time where reading stopped)."""


class TrackGapWarning(ValidationWarning):
    """A UAV's recorded track has a gap longer than ``Thresholds.max_gap_s``."""


class LogMatchWarning(ValidationWarning):
    """A UAV of the plan is not in the log, or a system of the log is not
    one of the plan's UAVs (far from its path)."""


class MissionFilesDifferWarning(ValidationWarning):
    """A UAV's ``.plan`` and ``.waypoints`` files hold different missions."""


class LogClockWarning(ValidationWarning):
    """The vehicle clock and the log clock run at different rates (SITL
    speed-up): time errors on the log clock are scaled."""
