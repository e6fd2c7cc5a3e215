"""``--connect`` strings: parsing them into an :class:`Endpoint`, and serial-port detection.

The forms are the ones pymavlink (and MAVProxy) write: ``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` and a serial
device with an optional baud rate (``/dev/ttyUSB0:57600``, ``COM3:57600``).
An :class:`Endpoint` gives the device string for pymavlink's
``mavlink_connection`` and the same connection as a MAVSDK URL.  Nothing is
opened here; a serial device that does not exist is reported at once, with
the devices that are present.
"""

from __future__ import annotations

import glob
import os
import re
import sys
from dataclasses import dataclass

from ..errors import ConnectionStringError, SerialDeviceError

DEFAULT_BAUD = 57600  # SiK telemetry radios

CONNECTION_FORMS = ("udpin:HOST:PORT (listen)", "udpout:HOST:PORT (send to)", "tcp:HOST:PORT (connect)",
                    "tcpin:HOST:PORT (listen)", "a serial device with an optional baud rate, "
                    "/dev/ttyUSB0:57600 or COM3:57600")
_SERIAL_RE = re.compile(r"(?P<dev>/dev/[^,:]+|COM\d+)(?:[:,](?P<baud>\S+))?$", re.IGNORECASE)


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``--connect`` string."""

    text: str
    kind: str  # "udpin", "udpout", "tcp", "tcpin", "serial"
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None

    @property
    def pymavlink_device(self) -> str:
        """The device string for ``mavutil.mavlink_connection``."""
        if self.kind == "serial":
            return str(self.device)
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        """The same connection as a MAVSDK connection URL."""
        if self.kind == "serial":
            return f"serial://{self.device}:{self.baud}"
        scheme = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}[self.kind]
        return f"{scheme}://{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.text


def parse_connection(text: str) -> Endpoint:
    """Parse a connection string the way pymavlink (and MAVProxy) write them.

    ``udp:`` is accepted as pymavlink's old spelling of ``udpin:``.  A serial
    device without a baud rate runs at 57600 baud.  A serial device that does
    not exist raises :class:`SerialDeviceError`.
    """
    s = (text or "").strip()
    allowed = "; ".join(CONNECTION_FORMS)
    m = re.fullmatch(r"(?P<kind>udpin|udpout|udp|tcp|tcpin):(?P<host>[^:]*):(?P<port>[^:]*)", s)
    if m:
        kind = "udpin" if m["kind"] == "udp" else m["kind"]
        host, port_s = m["host"], m["port"]
        if not host:
            raise ConnectionStringError(f"--connect {text!r}: the host is missing (e.g. {kind}:127.0.0.1:14550)")
        if not port_s.isdigit() or not 1 <= int(port_s) <= 65535:
            raise ConnectionStringError(f"--connect {text!r}: port {port_s!r} is not a number 1..65535")
        return Endpoint(s, kind, host=host, port=int(port_s))
    m = _SERIAL_RE.fullmatch(s)
    if m:
        baud_s = m["baud"]
        if baud_s is not None and (not baud_s.isdigit() or int(baud_s) <= 0):
            raise ConnectionStringError(f"--connect {text!r}: baud rate {baud_s!r} is not a positive integer")
        dev = m["dev"]
        if not dev.startswith("/dev/") and not _com_port_exists(dev):
            raise SerialDeviceError(f"--connect {text!r}: no serial port {dev.upper()} "
                                    f"({_com_ports_present()}; is the radio or autopilot plugged in?)")
        if dev.startswith("/dev/") and not os.path.exists(dev):
            present = sorted(glob.glob("/dev/ttyUSB*") + glob.glob("/dev/ttyACM*") + glob.glob("/dev/serial/by-id/*"))
            raise SerialDeviceError(f"--connect {text!r}: no serial device {dev} "
                                    f"({'present: ' + ', '.join(present) if present else 'no USB serial device is present'};"
                                    f" is the radio or autopilot plugged in?)")
        return Endpoint(s, "serial", device=dev, baud=int(baud_s) if baud_s else DEFAULT_BAUD)
    hint = ""
    if re.fullmatch(r"[\w.-]+:\d+", s):
        hint = f" (say udpin:{s} to listen or udpout:{s} to send)"
    raise ConnectionStringError(f"--connect {text!r}: unknown connection string{hint}; allowed are {allowed}")


def _com_port_exists(dev: str) -> bool:
    """Whether a Windows COMx port exists (never on other systems)."""
    if sys.platform != "win32":
        return False
    try:
        from serial.tools import list_ports
    except ImportError:  # no pyserial: let opening the port tell
        return True
    return any(p.device.upper() == dev.upper() for p in list_ports.comports())


def _com_ports_present() -> str:
    if sys.platform != "win32":
        return "COM ports exist only on Windows; here serial devices are /dev/tty*"
    try:
        from serial.tools import list_ports

        names = sorted(p.device for p in list_ports.comports())
    except ImportError:
        names = []
    return "present: " + ", ".join(names) if names else "no serial port is present"
