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


# ---------------------------------------------------------------- plan directory

class PlanDirError(InputError, ValueError):
    """A plan directory is missing, or its ``plan.json`` is damaged."""


# ---------------------------------------------------------------- missions

class WindError(InputError, ValueError):
    """A wind the vehicle cannot fly in: an airspeed at or below the crosswind
    of a leg (no crab angle holds the track), or a bad wind value."""


class MissionError(InputError, ValueError):
    """A mission cannot be built as asked (a speed outside the vehicle's
    limits, an unknown profile, a damaged plan)."""


class MissionTimingError(UavMissionError, RuntimeError):
    """The missions, flown as the vehicles fly their turns, miss the plan's arrival tolerance
    (missions.build.turn_timing_miss): written, but not a coordinated flight (exit 1)."""


class MissionFileError(InputError, ValueError):
    """A mission file is missing, unreadable or malformed (names the file and the item)."""


# ---------------------------------------------------------------- link (upload, download, start)

class ConnectionStringError(InputError, ValueError):
    """A ``--connect`` string is not one of the forms pymavlink understands."""


class SerialDeviceError(InputError, FileNotFoundError):
    """A serial device named in ``--connect`` does not exist."""


class SigningKeyError(InputError, ValueError):
    """A ``--signing-key`` is empty or not usable."""


class SelectionError(InputError, ValueError):
    """An option names a UAV or vehicle that the plan does not have (``--only uav9``)."""


class TimingError(InputError, ValueError):
    """A timeout, retry or attempt count outside its allowed range."""


class LinkError(UavMissionError, RuntimeError):
    """A MAVLink link failed at run time (cannot open, lost, refused)."""

    def __init__(self, message: str, *, sysid: int | None = None):
        super().__init__(message)
        self.sysid = sysid


class LinkCancelled(LinkError):
    """The operation was cancelled by the user (Ctrl-C) or by the program;
    every wait on the link ends with it at once."""


class LinkTimeout(LinkError, TimeoutError):
    """Nothing matching arrived in time.

    ``awaited`` says what was awaited (``"MISSION_REQUEST_INT for item 3"``),
    ``sysid`` from which vehicle, ``timeout_s`` how long in total.
    """

    def __init__(self, message: str, *, sysid: int | None = None, awaited: str = "", timeout_s: float = 0.0):
        super().__init__(message, sysid=sysid)
        self.awaited = awaited
        self.timeout_s = timeout_s


class VehicleNotFound(LinkTimeout):
    """No HEARTBEAT from the system id on any of the links."""


class AckLost(LinkTimeout):
    """Every item of an upload was requested and sent, but the vehicle's
    final MISSION_ACK never arrived: the mission may well be on the
    vehicle, which only a download can tell."""


class MissionTransferError(LinkError):
    """The vehicle ended a mission transfer with an error (a NACK:
    MISSION_ACK with a MAV_MISSION_RESULT other than ACCEPTED)."""

    def __init__(self, message: str, *, sysid: int | None = None, result: int = 1, result_name: str = ""):
        super().__init__(message, sysid=sysid)
        self.result = result
        self.result_name = result_name


class MissionProtocolError(LinkError):
    """The vehicle broke the mission protocol (a request out of range)."""


class VerificationError(LinkError):
    """The mission downloaded back differs from the one uploaded."""


class CommandRejected(LinkError):
    """A COMMAND_ACK with a MAV_RESULT other than ACCEPTED."""

    def __init__(self, message: str, *, sysid: int | None = None, result: int = 4, result_name: str = ""):
        super().__init__(message, sysid=sysid)
        self.result = result
        self.result_name = result_name


class FleetError(LinkError):
    """At least one vehicle failed; the message lists each failure, the
    result rows of every vehicle are in ``result``."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class BackendUnavailableError(InputError, ImportError):
    """An optional backend is not installed (``--backend mavsdk`` without
    the ``uavmission[mavsdk]`` extra); the message says what to install."""


class FleetInputError(FleetError, InputError):
    """A vehicle failed because of bad input (e.g. a mission file with a bad
    item), not the link: exit code 2."""


class PreflightError(InputError, ValueError):
    """The vehicle's parameters say the mission would not fly as planned (a
    speed outside its limits); names the vehicle, parameter, value and leg."""


# ---------------------------------------------------------------- validate

class ValidationInputError(InputError, ValueError):
    """The plan directory, a mission file, a timeline or a log cannot be
    validated; the message names the file, what was wrong and what is
    allowed (exit code 2)."""


class TimelineFileError(ValidationInputError):
    """A timeline CSV is missing or not in the columns of ``timeline.csv``."""


class FlightLogError(ValidationInputError):
    """A flight log cannot be used: missing, of an unsupported format, no
    position messages, or no UAV of this plan in it."""


# ---------------------------------------------------------------- warnings

class UavMissionWarning(UserWarning):
    """Root of every uavmission warning."""


class PreflightWarning(UavMissionWarning):
    """A vehicle parameter that may keep the mission from flying as planned (or could not be read)."""


class InfeasiblePlanWarning(UavMissionWarning):
    """The optimiser ended without a feasible individual."""


class TerrainWarning(UavMissionWarning):
    """The terrain was usable but something about it looks wrong."""


class RunOutWarning(UavMissionWarning):
    """A mission's run-out beyond the target is cut short or left out (terrain or the map's edge,
    or a plan that records no room for it): that vehicle may turn away before the target."""


class TurnTimingWarning(UavMissionWarning):
    """A fixed wing's leg speeds cannot make up, within its speed limits, the time its turns at
    the waypoints cost (missions.build, flight.l1): it passes the target off the planned time."""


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


# ---------------------------------------------------------------- sweep

class SweepInputError(InputError, ValueError):
    """A sweep's configuration (``--config`` file, its ``[sweep]`` keys, or an
    option) holds a bad value; the message names the key and what is allowed."""
