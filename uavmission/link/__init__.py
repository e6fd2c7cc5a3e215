"""MAVLink link: upload, download and verify missions, and start the team together.

* :mod:`~uavmission.link.endpoints` — ``--connect`` strings
  (:class:`~uavmission.link.endpoints.Endpoint`) and serial-port detection.
* :mod:`~uavmission.link.heartbeat` — this ground station's HEARTBEAT and
  identity, and which HEARTBEATs are vehicles'
  (:class:`~uavmission.link.heartbeat.VehicleInfo`).
* :mod:`~uavmission.link.transport` — the one adapter around pymavlink
  (connections, discovery by HEARTBEAT, :class:`~uavmission.link.transport.Vehicle`).
* :mod:`~uavmission.link.mission_protocol` — the mission protocol (upload,
  download, clear) with the specification's timeouts and retries.
* :mod:`~uavmission.link.signing` — MAVLink 2 signing keys and counters.
* :mod:`~uavmission.link.fleet` — every vehicle at once: upload + verify;
  :mod:`~uavmission.link.verify` — verification under each firmware's
  storage rules.
* :mod:`~uavmission.link.commands`, :mod:`~uavmission.link.modes` — commands,
  modes and what a vehicle's HEARTBEAT says; :mod:`~uavmission.link.start` —
  the coordinated start; :mod:`~uavmission.link.preflight` — the parameters
  that decide whether the mission flies as planned.
* :mod:`~uavmission.link.mavsdk_backend` — the same upload through MAVSDK's
  MissionRaw (``--backend mavsdk``).
"""

from ..errors import (AckLost, CommandRejected, ConnectionStringError, FleetError, LinkError, LinkTimeout,  # noqa: F401
                     MissionProtocolError, MissionTransferError, SelectionError, SerialDeviceError, SigningKeyError,
                     TimingError, VehicleNotFound, VerificationError)
from .fleet import FleetResult, UavMission, load_plan_missions, upload_fleet  # noqa: F401
from .start import StartResult, start_fleet  # noqa: F401
from .mission_protocol import ProtocolTiming, clear_mission, download_mission, upload_mission  # noqa: F401
from .signing import SigningKey, parse_signing_key, passphrase_to_key  # noqa: F401
from .endpoints import Endpoint, parse_connection  # noqa: F401
from .transport import Link, LinkGroup, Match, Vehicle  # noqa: F401
