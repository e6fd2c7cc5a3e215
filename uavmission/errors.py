"""Exceptions and warnings of uavmission.

Every error a user can cause derives from :class:`UavMissionError` and from
the builtin that fits it, so ``except ValueError`` keeps working for callers
that do not know this package.  The CLI maps :class:`InputError` to exit
code 2 and every other :class:`UavMissionError` to exit code 1.
"""

from __future__ import annotations


class UavMissionError(Exception):
    """Root of every uavmission error."""


class InputError(UavMissionError):
    """Bad input from the user (exit code 2)."""


class ScenarioError(InputError, ValueError):
    """A scenario file is missing, unreadable or holds a bad value.

    The message names the file, the key, the value and what is allowed.
    """


class TerrainError(InputError, ValueError):
    """A terrain source cannot be used (no CRS, no overlap, unreadable)."""


class FrameError(UavMissionError, ValueError):
    """A coordinate cannot be transformed between geodetic and ENU."""


class PlannerError(UavMissionError, RuntimeError):
    """The optimiser failed at run time (exit code 1)."""


class OutputError(UavMissionError, OSError):
    """An output could not be written (exit code 1)."""


class UavMissionWarning(UserWarning):
    """Root of every uavmission warning."""


class InfeasiblePlanWarning(UavMissionWarning):
    """The optimiser ended without a feasible individual."""


class TerrainWarning(UavMissionWarning):
    """The terrain was usable but something about it looks wrong."""
