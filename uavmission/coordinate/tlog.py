"""A ``.tlog`` of what the coordinator saw and sent.

The format is the one MAVProxy, QGroundControl and Mission Planner write and
pymavlink's ``mavutil.mavlink_connection("x.tlog")`` reads: each message's
wire bytes preceded by its reception time, microseconds since the Unix epoch,
as a big-endian uint64.  The log is written to a hidden file beside its path
and renamed into place when closed (also after Ctrl-C), so a reader never
sees half a log under the final name.  A run that received nothing from
any vehicle keeps no log, so it never replaces the log of a real flight.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from pathlib import Path

from ..errors import OutputError

__all__ = ["TlogWriter"]


class TlogWriter:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self._tmp, "wb")
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write the log: {exc}") from None
        self._lock = threading.Lock()
        self.messages = 0
        self.received = 0

    def write(self, msg, t_utc_s: float | None = None) -> None:
        """Log one message received from a vehicle."""
        self._write(msg, t_utc_s)
        self.received += 1

    def sent(self, msg) -> None:
        """Log one message as this ground station sent it (packed and signed)."""
        self._write(msg, None)

    def _write(self, msg, t_utc_s: float | None) -> None:
        buf = msg.get_msgbuf()
        if not buf:
            return
        stamp = int(1e6 * (time.time() if t_utc_s is None else t_utc_s))
        with self._lock:
            if self._f.closed:
                return
            self._f.write(struct.pack(">Q", stamp) + bytes(buf))
            self.messages += 1

    def close(self) -> None:
        with self._lock:
            if self._f.closed:
                return
            self._f.close()
        if self.received == 0:
            self._tmp.unlink(missing_ok=True)
            return
        try:
            os.replace(self._tmp, self.path)
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write the log: {exc}") from None

    def discard(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.close()
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
