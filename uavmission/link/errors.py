"""Errors of the MAVLink link: upload, download and start.

Each derives from :class:`~uavmission.errors.UavMissionError` and from the
builtin that fits it.  Bad input (a connection string, a serial device, a
signing key) is an :class:`~uavmission.errors.InputError` (exit code 2);
everything that goes wrong on the link at run time is a :class:`LinkError`
(exit code 1).  Messages name the vehicle (its system id), what was awaited
or refused, and what is allowed.
"""

from __future__ import annotations

from ..errors import InputError, UavMissionError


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


class FleetInputError(FleetError, InputError):
    """A vehicle failed because of bad input (e.g. a mission file with a bad
    item), not the link: exit code 2."""
