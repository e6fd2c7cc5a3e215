"""The MAVLink transport: one small adapter around pymavlink's ``mavlink_connection``.

A :class:`Link` is one connection (``udpin:``, ``udpout:``, ``tcp:``,
``tcpin:`` or a serial device: an :class:`~uavmission.link.endpoints.Endpoint`,
parsed from the ``--connect`` string by
:func:`~uavmission.link.endpoints.parse_connection`) speaking MAVLink 2 as a ground station
(system 255, component 190 = MAV_COMP_ID_MISSIONPLANNER by default).  It
owns two threads: a reader that parses every message and hands it to the
vehicles listening on the link, and a heartbeat sender (1 Hz), so that
vehicles see a live GCS.  Vehicles are discovered by their HEARTBEAT
(:mod:`~uavmission.link.heartbeat` tells vehicles from other senders) and
addressed by system id: :meth:`LinkGroup.vehicle` waits until a system id
shows up on any of several links.

A :class:`Vehicle` is the handle the protocols use: :meth:`Vehicle.send`
and :meth:`Vehicle.recv`, which waits for a message matching a
:class:`Match` and raises :class:`~uavmission.errors.LinkTimeout`
(never returns None) saying what was awaited from which system id.

No global state: pymavlink selects its dialect and MAVLink version through
module globals and environment variables, so each link is given its own
MAVLink 2 ``ardupilotmega`` (a superset of ``common``) parser/encoder
instead; all clocks are ``time.monotonic()``.
"""

from __future__ import annotations

import logging
import select
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable

from ..errors import ConnectionStringError, LinkCancelled, LinkError, LinkTimeout, VehicleNotFound
from .endpoints import Endpoint, parse_connection
from .inbox import Match, _Inbox, fresh  # noqa: F401  (Match and fresh: re-exported)
from .heartbeat import (GCS_COMPONENT_ID, GCS_SYSTEM_ID, HEARTBEAT_PERIOD_S, VehicleInfo, gcs_heartbeat,
                        is_vehicle_heartbeat)
from .signing import LinkSigning, SigningKey, SigningStats

log = logging.getLogger(__name__)

class Link:
    """One MAVLink 2 connection as a ground station.

    Use as a context manager, or call :meth:`open` and :meth:`close`.
    ``signing``: a :class:`~uavmission.link.signing.SigningKey` to sign
    outgoing and check incoming messages with; ``link_id`` goes into the
    signature.
    """

    def __init__(self, endpoint: Endpoint | str, *, source_system: int = GCS_SYSTEM_ID,
                 source_component: int = GCS_COMPONENT_ID, signing: SigningKey | None = None, link_id: int = 0,
                 heartbeat_period_s: float = HEARTBEAT_PERIOD_S):
        self.endpoint = parse_connection(endpoint) if isinstance(endpoint, str) else endpoint
        self.name = self.endpoint.text
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self._signing = LinkSigning(signing, link_id) if signing is not None else None
        self._conn = None
        self.mav = None  # the MAVLink encoder: use its *_encode methods
        self._send_lock = threading.Lock()
        self._send_listeners: list[Callable[[Any], None]] = []
        self._lock = threading.Lock()
        self._seen = threading.Condition(self._lock)
        self._vehicles: dict[int, VehicleInfo] = {}
        self._inboxes: dict[int, list[_Inbox]] = {}
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._error: LinkError | None = None
        self._watchers: list[Callable[[], None]] = []
        self.messages_received = 0
        self.bad_data = 0

    # ------------------------------------------------------------ lifetime

    def open(self) -> "Link":
        from pymavlink import mavutil
        from pymavlink.dialects.v20 import ardupilotmega

        ep = self.endpoint
        _resolve(ep)
        kwargs: dict[str, Any] = dict(source_system=self.source_system, source_component=self.source_component)
        if ep.kind == "serial":
            kwargs["baud"] = ep.baud
        if ep.kind == "tcp":
            kwargs["retries"] = 1  # one attempt, no sleeping and printing
        try:
            conn = mavutil.mavlink_connection(ep.pymavlink_device, **kwargs)
        except ModuleNotFoundError as exc:
            raise LinkError(f"{self.name}: cannot open the serial device: {exc} (install pyserial)") from None
        except (OSError, ValueError) as exc:
            raise LinkError(f"{self.name}: cannot open the connection: {exc}") from None
        except Exception as exc:  # serial.SerialException is not an OSError subclass everywhere
            raise LinkError(f"{self.name}: cannot open the connection: {exc}") from None
        try:
            # Our own MAVLink 2 parser/encoder instead of pymavlink's module-level dialect.
            mav = ardupilotmega.MAVLink(conn, srcSystem=self.source_system, srcComponent=self.source_component)
            mav.robust_parsing = True
            conn.mav = mav
            conn.WIRE_PROTOCOL_VERSION = "2.0"
            conn.first_byte = False  # no switching of versions behind our back
            if ep.kind in ("tcp", "tcpin"):
                # pymavlink prints and reconnects on EOF/reset; a lost link is an error here.
                conn.handle_eof = self._disconnected
                conn.handle_disconnect = self._disconnected
            if ep.kind == "tcpin":
                _detect_tcpin_eof(conn)
            if self._signing is not None:
                self._signing.install(mav)
            self._conn = conn
            self.mav = mav
            self._send_heartbeat()  # a udpout peer learns our address from it
        except BaseException:
            self._conn = None
            try:
                conn.close()
            except Exception:  # pragma: no cover - closing what could not be used
                pass
            raise
        for target, name in ((self._read_loop, "reader"), (self._heartbeat_loop, "heartbeat")):
            t = threading.Thread(target=target, name=f"uavmission-link-{name} {self.name}", daemon=True)
            t.start()
            self._threads.append(t)
        log.debug("%s: open as system %d component %d%s", self.name, self.source_system, self.source_component,
                  " (signing)" if self._signing else "")
        return self

    def cancel(self, reason: str = "cancelled") -> None:
        """Fail the link: every wait on it (a vehicle's messages, discovery)
        raises :class:`LinkCancelled` at once.  The connection stays open, so
        that the transfers can still tell their vehicles they are cancelled."""
        self._fail(LinkCancelled(f"{self.name}: {reason}"))

    @property
    def error(self) -> LinkError | None:
        """Why the link failed (lost, closed, cancelled), or None."""
        return self._error

    def add_send_listener(self, fn: Callable[[Any], None]) -> None:
        """``fn(msg)`` after each send, under the send lock, packed and signed as it went out (a log)."""
        with self._send_lock:
            self._send_listeners += [] if fn in self._send_listeners else [fn]

    def add_watcher(self, fn: Callable[[], None]) -> None:
        """Call ``fn()`` (from the reader thread) when a vehicle is found or the link fails."""
        with self._lock:
            if fn not in self._watchers:
                self._watchers.append(fn)

    def _notify(self) -> None:
        with self._lock:
            watchers = list(self._watchers)
        for fn in watchers:
            fn()

    def close(self) -> None:
        self._fail(LinkError(f"{self.name}: the link was closed"))
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            try:
                self._conn.close()
            except Exception:  # pragma: no cover - closing a dead socket
                pass
            self._conn = None

    def __enter__(self) -> "Link":
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------ sending

    def send(self, msg, *, even_if_cancelled: bool = False) -> None:
        """Send one pymavlink message (made with ``link.mav.<name>_encode``).

        A failed link refuses to send; ``even_if_cancelled``: unless it was
        only cancelled (the connection is still there, e.g. to send a
        MISSION_ACK that cancels a transfer)."""
        err = self._error
        if err is not None and not (even_if_cancelled and isinstance(err, LinkCancelled)):
            raise fresh(err)
        if self._conn is None:
            raise LinkError(f"{self.name}: the link is not open")
        with self._send_lock:
            try:
                self.mav.send(msg)
                for fn in self._send_listeners:
                    fn(msg)
            except _Disconnected:
                self._fail(LinkError(f"{self.name}: connection closed by the other side"))
                raise fresh(self._error) from None
            except OSError as exc:
                raise LinkError(f"{self.name}: cannot send {msg.get_type()}: {exc}") from None

    def _send_heartbeat(self) -> None:
        self.send(gcs_heartbeat(self.mav))

    def _heartbeat_loop(self) -> None:
        while not self._stop.wait(self.heartbeat_period_s):
            try:
                self._send_heartbeat()
            except LinkError:
                return

    # ------------------------------------------------------------ receiving

    def _disconnected(self, *args) -> None:
        raise _Disconnected()

    def _fail(self, error: LinkError) -> None:
        with self._lock:
            first = self._error is None
            if first:
                self._error = error
            inboxes = [i for lst in self._inboxes.values() for i in lst]
            self._seen.notify_all()
        for i in inboxes:
            i.fail(self._error)
        if first:
            self._notify()

    def _read_loop(self) -> None:
        conn = self._conn
        while not self._stop.is_set():
            try:
                # Under the send lock: pymavlink's udpin adds new peers to the
                # set that its write() iterates over (non-blocking, so brief).
                with self._send_lock:
                    msg = conn.recv_msg()
            except _Disconnected:
                self._fail(LinkError(f"{self.name}: connection closed by the other side"))
                return
            except Exception as exc:
                if not self._stop.is_set():
                    self._fail(LinkError(f"{self.name}: connection lost: {exc}"))
                return
            if msg is None:
                conn.select(0.05)
                continue
            try:
                self._dispatch(msg)
            except Exception as exc:  # a bug must fail the link, not end the reader silently
                log.debug("%s: error handling %s", self.name, msg.get_type(), exc_info=True)
                self._fail(LinkError(f"{self.name}: internal error handling {msg.get_type()}: {exc!r}"))
                return

    def _dispatch(self, msg) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            self.bad_data += 1
            return
        self.messages_received += 1
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if sysid == self.source_system and compid == self.source_component:
            return  # our own echo
        if mtype == "HEARTBEAT":
            self._note_heartbeat(msg, sysid, compid)
        ts, tc = getattr(msg, "target_system", None), getattr(msg, "target_component", None)
        if ts not in (None, 0, self.source_system):
            return  # meant for another ground station
        if mtype != "COMMAND_ACK" and tc not in (None, 0, self.source_component):
            return
        with self._lock:
            inboxes = list(self._inboxes.get(sysid, ()))
        for i in inboxes:
            if i.compid is None or i.compid == compid:
                i.offer(msg)

    def _note_heartbeat(self, msg, sysid: int, compid: int) -> None:
        if not is_vehicle_heartbeat(msg, compid):
            return  # another ground station, a gimbal, a camera, a companion computer, a radio...
        found = False
        with self._lock:
            old = self._vehicles.get(sysid)
            # Keep the autopilot component (1) if the system has several.
            if old is None or (old.compid != 1 and compid == 1):
                self._vehicles[sysid] = VehicleInfo(sysid, compid, msg.autopilot, msg.type, self.name)
                log.debug("%s: vehicle %d (component %d, %s) found", self.name, sysid, compid,
                          self._vehicles[sysid].autopilot_name)
                self._seen.notify_all()
                found = True
        if found:
            self._notify()

    # ------------------------------------------------------------ vehicles

    def vehicles(self) -> dict[int, VehicleInfo]:
        with self._lock:
            return dict(self._vehicles)

    def wait_vehicle(self, sysid: int, timeout_s: float) -> VehicleInfo | None:
        deadline = time.monotonic() + timeout_s
        with self._seen:
            while sysid not in self._vehicles:
                if self._error is not None:
                    raise fresh(self._error)
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._seen.wait(left)
            return self._vehicles[sysid]

    def vehicle(self, info: VehicleInfo | int) -> "Vehicle":
        """A handle for the vehicle (listening starts now)."""
        if isinstance(info, int):
            info = self.vehicles().get(info) or VehicleInfo(info, 1, 0, 0, self.name)
        inbox = _Inbox(info.sysid, info.compid)
        with self._lock:
            self._inboxes.setdefault(info.sysid, []).append(inbox)
            if self._error is not None:
                inbox.fail(self._error)
        return Vehicle(self, info, inbox)

    def _release(self, inbox: _Inbox) -> None:
        with self._lock:
            lst = self._inboxes.get(inbox.sysid, [])
            if inbox in lst:
                lst.remove(inbox)

    def signing_stats(self) -> SigningStats | None:
        return self._signing.stats() if self._signing is not None else None

    def signing_hint(self) -> str:
        """A note for timeout messages when signing kept messages out."""
        st = self.signing_stats()
        if st is not None and st.rejected:
            return (f"; signing on {self.name} rejected {st.rejected_unsigned} unsigned, "
                    f"{st.rejected_bad_signature} wrongly signed and {st.rejected_replay} replayed messages "
                    f"(is the vehicle set up with the same key?)")
        return ""


class _Disconnected(Exception):
    pass


def _resolve(ep: Endpoint) -> None:
    """Resolve a network endpoint's host name first: pymavlink's udpout would
    drop every datagram to a name that does not resolve without a word (and
    the failure would look like a silent vehicle)."""
    if ep.kind == "serial" or not ep.host:
        return
    try:
        socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM if ep.kind.startswith("udp") else 0)
    except socket.gaierror as exc:
        raise ConnectionStringError(f"--connect {ep.text!r}: cannot resolve the host name {ep.host!r} (DNS: "
                                    f"{exc.strerror}); check the name, or give an IP address") from None
    except UnicodeError:
        raise ConnectionStringError(f"--connect {ep.text!r}: {ep.host!r} is not a valid host name") from None


def _detect_tcpin_eof(conn) -> None:
    """Make pymavlink's ``tcpin`` connection report a peer that hung up.

    Its ``recv`` returns an empty string at EOF without calling
    ``handle_eof`` (and drops the socket on a reset), so the reader would
    spin on a readable, empty socket.  Readable but empty is EOF: raise the
    disconnect."""
    recv = conn.recv

    def recv_detecting_eof(n=None):
        port = conn.port
        if port is None:  # not connected yet: pymavlink accepts
            return recv(n)
        try:
            readable = bool(select.select([port], [], [], 0)[0])
        except (OSError, ValueError):  # closed under us
            raise _Disconnected() from None
        data = recv(n)
        if conn.port is not port or (readable and not data):
            raise _Disconnected()
        return data

    conn.recv = recv_detecting_eof


class Vehicle:
    """One vehicle on one link: send to it, wait for its messages."""

    def __init__(self, link: Link, info: VehicleInfo, inbox: _Inbox):
        self.link = link
        self.info = info
        self._inbox = inbox

    @property
    def sysid(self) -> int:
        return self.info.sysid

    @property
    def compid(self) -> int:
        return self.info.compid

    @property
    def mav(self):
        """The encoder: ``vehicle.mav.mission_count_encode(...)``."""
        return self.link.mav

    def send(self, msg, *, even_if_cancelled: bool = False) -> None:
        self.link.send(msg, even_if_cancelled=even_if_cancelled)

    def recv(self, match: Match, timeout_s: float):
        """The next message from this vehicle matching ``match``; raises
        :class:`LinkTimeout` naming the vehicle and what was awaited."""
        return self.recv_timed(match, timeout_s)[1]

    def recv_timed(self, match: Match, timeout_s: float):
        """Like :meth:`recv`, with the message's arrival time (monotonic)."""
        got = self._inbox.get(match, time.monotonic() + max(0.0, timeout_s))
        if got is None:
            raise LinkTimeout(f"vehicle {self.sysid}: no {match.describe()} within {timeout_s:g} s on "
                              f"{self.link.name}{self.link.signing_hint()}",
                              sysid=self.sysid, awaited=match.describe(), timeout_s=timeout_s)
        return got

    def drain(self) -> int:
        """Forget the messages received so far (before a new operation)."""
        return self._inbox.drain()

    def sleep_until(self, t: float) -> None:
        """Sleep until the monotonic instant ``t`` (to within a millisecond or
        two); raises the link's error at once if it fails or is cancelled."""
        self._inbox.wait_failure(t - 0.01)
        while True:
            left = t - time.monotonic()
            if left <= 0:
                return
            time.sleep(left - 0.002 if left > 0.004 else 0)

    def close(self) -> None:
        self.link._release(self._inbox)

    def __repr__(self) -> str:
        return f"<Vehicle {self.sysid} component {self.compid} ({self.info.autopilot_name}) on {self.link.name}>"


@dataclass
class LinkGroup:
    """Several links at once; vehicles are looked up by system id on all of them."""

    links: list[Link] = field(default_factory=list)
    _cv: threading.Condition = field(default_factory=threading.Condition, repr=False, compare=False)

    @classmethod
    def open(cls, endpoints: Iterable[Endpoint | str], *, signing: SigningKey | None = None,
             source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
             heartbeat_period_s: float = HEARTBEAT_PERIOD_S) -> "LinkGroup":
        group = cls()
        try:
            for k, ep in enumerate(endpoints):
                group.links.append(Link(ep, source_system=source_system, source_component=source_component,
                                        signing=signing, link_id=k,
                                        heartbeat_period_s=heartbeat_period_s).open())
        except BaseException:
            group.close()
            raise
        if not group.links:
            raise ConnectionStringError("no --connect given; say where the vehicles are, e.g. "
                                        "--connect udpout:127.0.0.1:14550")
        return group

    def close(self) -> None:
        for link in self.links:
            link.close()

    def cancel(self, reason: str = "cancelled") -> None:
        """Cancel every link (see :meth:`Link.cancel`): all waits end at once."""
        for link in self.links:
            link.cancel(reason)

    def _poke(self) -> None:
        with self._cv:
            self._cv.notify_all()

    def __enter__(self) -> "LinkGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def vehicle(self, sysid: int, timeout_s: float) -> Vehicle:
        """The vehicle with this system id, on the first link it is heard on;
        raises :class:`VehicleNotFound` if no HEARTBEAT comes in ``timeout_s``
        on any link that still works, and :class:`LinkError` at once if every
        link has failed (a failed link is skipped while others work)."""
        deadline = time.monotonic() + timeout_s
        for link in self.links:
            link.add_watcher(self._poke)
        with self._cv:
            while True:
                live = [link for link in self.links if link.error is None]
                for link in live:
                    info = link.vehicles().get(sysid)
                    if info is not None:
                        return link.vehicle(info)
                if not live:
                    cancelled = [link.error for link in self.links if isinstance(link.error, LinkCancelled)]
                    if cancelled:
                        raise fresh(cancelled[0])
                    errors = "; ".join(f"{link.error}" for link in self.links)
                    raise LinkError(f"vehicle {sysid}: cannot be reached, every link failed: {errors}",
                                    sysid=sysid)
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                # Woken when a vehicle is found or a link fails; the bound is a safety net.
                self._cv.wait(min(left, 0.25))
        failed = "".join(f"; {link.error}" for link in self.links if link.error is not None)
        heard = sorted({s for link in self.links for s in link.vehicles()})
        names = ", ".join(link.name for link in self.links)
        hints = "".join(link.signing_hint() for link in self.links)
        raise VehicleNotFound(
            f"vehicle {sysid}: no HEARTBEAT from system {sysid} within {timeout_s:g} s on {names} "
            f"({'heard systems ' + ', '.join(map(str, heard)) if heard else 'no vehicle heard at all'}){hints}"
            f"{failed}",
            sysid=sysid, awaited="HEARTBEAT", timeout_s=timeout_s)
