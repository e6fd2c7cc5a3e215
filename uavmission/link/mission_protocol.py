"""The MAVLink mission protocol, ground-station side.

Upload (https://mavlink.io/en/services/mission.html)::

    GCS  MISSION_COUNT(n)            ──►
         ◄── MISSION_REQUEST_INT(0)       (or the legacy MISSION_REQUEST)
    GCS  MISSION_ITEM_INT(0)         ──►
         ...
         ◄── MISSION_REQUEST_INT(n-1)
    GCS  MISSION_ITEM_INT(n-1)       ──►
         ◄── MISSION_ACK(MAV_MISSION_ACCEPTED)

Download: MISSION_REQUEST_LIST → MISSION_COUNT, then MISSION_REQUEST_INT /
MISSION_ITEM_INT per item and a final MISSION_ACK from the GCS.  Clear:
MISSION_CLEAR_ALL → MISSION_ACK.  ``mission_type`` is set in every message.

Timeouts and retries follow the specification's recommendation
(:class:`ProtocolTiming`: 1.5 s for a reply to MISSION_COUNT,
MISSION_REQUEST_LIST or MISSION_CLEAR_ALL, 0.25 s for a mission item, 5
retries), all configurable:

* the GCS resends MISSION_COUNT, MISSION_REQUEST_LIST, MISSION_CLEAR_ALL and,
  in a download, each MISSION_REQUEST_INT when its reply does not come in
  time, up to ``retries`` times;
* in an upload the GCS answers every request, a repeated one again (its
  reply was lost).  When no new request comes within ``item_timeout_s`` of
  an item, the GCS resends that item, as the specification says, up to
  ``retries`` times; then it stops resending (MAVSDK's MissionRawServer
  restarts its item timer on every incoming item, so endless resends would
  keep it from ever re-requesting) and waits for the vehicle's own
  re-requests, ``request_wait_s`` (8 s) after the item in all: ArduPilot
  re-requests at most about once a second and gives up after 8 s, MAVSDK
  asks five times 0.5 s apart.  A MAV_MISSION_INVALID_SEQUENCE NACK during
  an upload (a duplicated or late item reached the vehicle) is not fatal; a
  request for an item outside the mission is a protocol error;
* in a download an item received out of sequence is dropped and the expected
  one requested again; a late MISSION_ACK of an earlier transfer is ignored;
* beyond the specification, a transfer that timed out is started again from
  the beginning, up to ``attempts`` transfers (vehicles give up after their
  own retries, and may keep a partial mission: ArduPilot, MAVSDK);
* a transfer that the GCS abandons — a timeout before the next attempt or
  the last, a protocol error, a cancellation (Ctrl-C) — is cancelled on the
  vehicle with MISSION_ACK(MAV_MISSION_OPERATION_CANCELLED), so the vehicle
  does not sit in the transfer until its own timeout.

Legacy MISSION_REQUEST is answered with MISSION_ITEM_INT, as the
specification asks.

Every MAV_MISSION_RESULT in a MISSION_ACK maps to a message naming the
vehicle (:func:`mission_result_message`).  MAVLink has no way to ask a
vehicle how many items it can store, so MAV_MISSION_NO_SPACE says how many
the mission has and that the vehicle refused them.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from ..mavenums import (MAV_MISSION_ACCEPTED, MAV_MISSION_OPERATION_CANCELLED, MAV_MISSION_TYPE_FENCE,
                        MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY, enum_name)
from ..missions.items import MissionItem, command_name, e7_to_deg, wire_problem
from ..errors import AckLost, LinkTimeout, MissionError, MissionProtocolError, MissionTransferError, TimingError
from .transport import Match, Vehicle

log = logging.getLogger(__name__)

MISSION_TYPE_NAMES = {MAV_MISSION_TYPE_MISSION: "mission", MAV_MISSION_TYPE_FENCE: "geofence",
                      MAV_MISSION_TYPE_RALLY: "rally points"}


def mission_result_name(result: int) -> str:
    """``MAV_MISSION_RESULT`` value → its name (``MAV_MISSION_DENIED``)."""
    return enum_name("MAV_MISSION_RESULT", result)


ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True)
class ProtocolTiming:
    """Timeouts and retries of the mission protocol (defaults: the specification's)."""

    timeout_s: float = 1.5  # reply to MISSION_COUNT / MISSION_REQUEST_LIST / MISSION_CLEAR_ALL / a command
    item_timeout_s: float = 0.25  # reply to a mission item or an item request
    retries: int = 5  # resends after the first try, without progress
    # How long an upload waits, after sending an item, for the vehicle's next
    # request (its own re-requests included): ArduPilot re-requests at most
    # about once a second and gives up after 8 s.
    request_wait_s: float = 8.0
    # Beyond the specification: a transfer that timed out (e.g. the vehicle
    # gave up re-requesting an item over a lossy link) is started again from
    # MISSION_COUNT / MISSION_REQUEST_LIST, up to this many transfers in all.
    attempts: int = 3

    def __post_init__(self):
        for name in ("timeout_s", "item_timeout_s", "request_wait_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= 600):
                raise TimingError(f"{name} = {v!r}: allowed is 0 < {name} <= 600 s")
        if not (isinstance(self.retries, int) and 0 <= self.retries <= 100):
            raise TimingError(f"retries = {self.retries!r}: allowed is an integer 0..100")
        if not (isinstance(self.attempts, int) and 1 <= self.attempts <= 20):
            raise TimingError(f"attempts = {self.attempts!r}: allowed is an integer 1..20")

    @property
    def upload_item_wait_s(self) -> float:
        """How long an upload waits for the vehicle's next request after an
        item, resends of the item included: ``request_wait_s``, and at least
        the time of ``retries`` resends ``item_timeout_s`` apart."""
        return max(self.request_wait_s, self.timeout_s, self.item_timeout_s * (self.retries + 1))

    def worst_case_s(self, n_items: int) -> float:
        """An upper bound of one transfer's duration when every wait times
        out just before its last retry (bounds one attempt)."""
        tries = self.retries + 1
        return tries * (self.timeout_s + max(n_items, 1) * self.upload_item_wait_s) + self.timeout_s


@dataclass(frozen=True)
class TransferStats:
    """What a transfer took: items, seconds, resends and repeated requests answered."""

    items: int
    time_s: float
    resends: int = 0
    repeated_requests: int = 0


# ----------------------------------------------------------------- messages

def _item_label(items: Sequence[MissionItem], seq: int | None) -> str:
    if seq is None or not 0 <= seq < len(items):
        return ""
    it = items[seq]
    return f" item {seq} ({command_name(it.command)}, frame {it.frame})"


def mission_result_message(result: int, sysid: int, *, n_items: int | None = None,
                           items: Sequence[MissionItem] = (), seq: int | None = None,
                           operation: str = "upload") -> str:
    """A clear message for a MAV_MISSION_RESULT the vehicle answered with.

    ``seq``: the last item sent (most vehicles NACK the item they refuse);
    ``items``: the mission, to quote the refused value.
    """
    name = mission_result_name(result)
    v = f"vehicle {sysid}"
    where = _item_label(items, seq)
    n = n_items if n_items is not None else len(items)
    if result == 0:
        return f"{v} accepted the {operation} ({name})"
    if result == 1:
        return (f"{v} refused the {operation} with a generic error ({name}): it does not accept mission "
                f"commands right now (busy, armed in a mode that forbids it, or a storage failure)")
    if result == 2:
        return f"{v} does not support the coordinate frame of{where or ' an item'} ({name})"
    if result == 3:
        return f"{v} does not support the command of{where or ' an item'} ({name})"
    if result == 4:
        return (f"{v} has no room for the mission: it refused {n} items for lack of space ({name}; the vehicle "
                f"does not report how many items it can store); shorten the mission or free storage")
    if result == 5:
        return f"{v} found an invalid parameter value in{where or ' an item'} ({name})"
    if 6 <= result <= 12:
        k = result - 5
        pname = ["param1", "param2", "param3", "param4", "x (param5, latitude)", "y (param6, longitude)",
                 "z (param7, altitude)"][k - 1]
        value = ""
        if seq is not None and 0 <= seq < len(items):
            it = items[seq]
            raw = [it.param1, it.param2, it.param3, it.param4, it.lat_deg, it.lon_deg, it.alt_m][k - 1]
            value = f" = {raw:g}"
        return f"{v} refused {pname}{value} of{where or ' an item'} as invalid ({name})"
    if result == 13:
        return (f"{v} received the items out of sequence and gave up ({name}); the link loses or reorders "
                f"messages: retry, or raise --timeout/--retries")
    if result == 14:
        return (f"{v} does not accept missions from this ground station ({name}): check its GCS system id "
                f"setting (e.g. ArduPilot's SYSID_MYGCS) and MAVLink 2 signing")
    if result == 15:
        return f"{v} cancelled the {operation} ({name})"
    return f"{v} refused the {operation} with an unknown result code {result} ({name})"


def item_message(vehicle: Vehicle, it: MissionItem, mission_type: int = MAV_MISSION_TYPE_MISSION):
    """The MISSION_ITEM_INT carrying ``it`` to ``vehicle``."""
    return vehicle.mav.mission_item_int_encode(
        vehicle.sysid, vehicle.compid, it.seq, it.frame, it.command, it.current, it.autocontinue,
        float(it.param1), float(it.param2), float(it.param3), float(it.param4), it.x, it.y, float(it.alt_m),
        mission_type)


def item_from_message(msg) -> MissionItem:
    """A MISSION_ITEM_INT (or legacy MISSION_ITEM, float lat/lon) as a MissionItem."""
    if msg.get_type() == "MISSION_ITEM":
        lat, lon = float(msg.x), float(msg.y)
        if msg.frame != 2:  # positions in degrees; snap to the 1e-7 grid MISSION_ITEM_INT uses
            lat, lon = round(lat * 1e7) / 1e7, round(lon * 1e7) / 1e7
    else:
        lat, lon = e7_to_deg(msg.x), e7_to_deg(msg.y)
    return MissionItem(seq=msg.seq, command=msg.command, frame=msg.frame, param1=msg.param1, param2=msg.param2,
                       param3=msg.param3, param4=msg.param4, lat_deg=lat, lon_deg=lon, alt_m=msg.z,
                       current=msg.current, autocontinue=msg.autocontinue)


def _type_of(msg) -> int:
    return getattr(msg, "mission_type", 0) or 0


# ----------------------------------------------------------------- upload

def send_cancel(vehicle: Vehicle, mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
    """Tell the vehicle the transfer is over: MISSION_ACK(MAV_MISSION_OPERATION_CANCELLED).

    Best effort, also on a cancelled link (its connection is still open);
    a link that is lost or closed cannot send it any more."""
    try:
        vehicle.send(vehicle.mav.mission_ack_encode(vehicle.sysid, vehicle.compid, MAV_MISSION_OPERATION_CANCELLED,
                                                    mission_type), even_if_cancelled=True)
        log.debug("vehicle %d: transfer cancelled (MISSION_ACK OPERATION_CANCELLED sent)", vehicle.sysid)
    except Exception as exc:  # the link is gone: nothing to tell the vehicle with
        log.debug("vehicle %d: cannot send the cancelling MISSION_ACK: %s", vehicle.sysid, exc)


def _cancelling(run, vehicle: Vehicle, mission_type: int):
    """``run()``; if it ends with an exception other than the vehicle's own
    MISSION_ACK (which ended the transfer on its side), cancel the transfer
    on the vehicle before the exception goes on."""
    try:
        return run()
    except (MissionTransferError, MissionProtocolError):
        raise  # the vehicle ended it, or the protocol error already cancelled it
    except BaseException:
        send_cancel(vehicle, mission_type)
        raise


def _attempts(run, timing: ProtocolTiming, what: str, sysid: int):
    """``run()`` up to ``timing.attempts`` times while it times out."""
    for k in range(1, timing.attempts + 1):
        try:
            return run()
        except AckLost:
            raise
        except LinkTimeout as exc:
            if k == timing.attempts:
                if timing.attempts == 1:
                    raise
                raise LinkTimeout(f"{exc}; gave up the {what} after {timing.attempts} attempts", sysid=exc.sysid,
                                  awaited=exc.awaited, timeout_s=exc.timeout_s) from None
            log.warning("vehicle %d: %s attempt %d of %d failed (%s); starting it again", sysid, what, k,
                        timing.attempts, exc)


def upload_mission(vehicle: Vehicle, items: Sequence[MissionItem], *, timing: ProtocolTiming = ProtocolTiming(),
                   mission_type: int = MAV_MISSION_TYPE_MISSION, progress: ProgressFn | None = None) -> TransferStats:
    """Upload ``items`` (``items[i].seq == i``) to ``vehicle``.

    Raises :class:`MissionTransferError` on a NACK,
    :class:`MissionProtocolError` on a request outside the mission,
    :class:`LinkTimeout` if the vehicle stops answering (after
    ``timing.attempts`` transfers), and :class:`AckLost` if only the final
    MISSION_ACK never came.
    """
    items = list(items)
    n = len(items)
    for i, it in enumerate(items):
        if it.seq != i:
            raise MissionError(f"mission item {i} has seq {it.seq}; items must be numbered 0..{n - 1}")
        problem = wire_problem(it)
        if problem is not None:  # before the first byte: not a struct.error after MISSION_COUNT
            raise MissionError(f"vehicle {vehicle.sysid}: mission item {i} ({command_name(it.command)}): {problem}; "
                               f"nothing was sent")
    return _attempts(lambda: _cancelling(lambda: _upload_once(vehicle, items, timing, mission_type, progress),
                                         vehicle, mission_type), timing, "upload", vehicle.sysid)


# Replies of the vehicle during an upload.
_UPLOAD_REPLIES = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")


def _upload_once(vehicle: Vehicle, items: list[MissionItem], timing: ProtocolTiming, mission_type: int,
                 progress: ProgressFn | None) -> TransferStats:
    """One upload transfer: MISSION_COUNT, then one :meth:`_Upload.on_reply`
    or :meth:`_Upload.on_timeout` step per wait until the final MISSION_ACK."""
    up = _Upload(vehicle, items, timing, mission_type, progress)
    vehicle.drain()
    up.count_msg = vehicle.mav.mission_count_encode(up.sysid, vehicle.compid, up.n, mission_type)
    vehicle.send(up.count_msg)
    log.debug("vehicle %d: MISSION_COUNT %d (%s)", up.sysid, up.n,
              MISSION_TYPE_NAMES.get(mission_type, str(mission_type)))
    where = lambda m: _type_of(m) == mission_type  # noqa: E731
    if progress:
        progress(0, up.n)
    while True:
        up.check_deadline()
        wait_s, awaited = up.next_wait()
        try:
            msg = vehicle.recv(Match(_UPLOAD_REPLIES, where, awaited), wait_s)
        except LinkTimeout as exc:
            up.on_timeout(exc, wait_s, awaited)
            continue
        stats = up.on_reply(msg)
        if stats is not None:
            return stats


@dataclass
class _Upload:
    """The state of one upload transfer, GCS side, and its steps."""

    vehicle: Vehicle
    items: list[MissionItem]
    timing: ProtocolTiming
    mission_type: int
    progress: ProgressFn | None
    t0: float = field(default_factory=time.monotonic)
    count_msg: Any = None  # the MISSION_COUNT sent (and resent)
    highest: int = -1  # highest item requested (and sent) so far; what a timeout resends
    tries: int = 0  # timeouts without progress
    resends: int = 0
    repeats: int = 0  # repeated requests answered
    item_sent_at: float = 0.0  # when items[highest] was last sent on a new request
    item_resends: int = 0  # resends of items[highest] since then
    out_of_sequence: int = 0  # MAV_MISSION_INVALID_SEQUENCE NACKs: a duplicate or late item, not fatal
    deadline: float = field(init=False)  # the end of the worst case of one transfer

    def __post_init__(self):
        self.item_sent_at = self.t0
        self.deadline = self.t0 + self.timing.worst_case_s(self.n)

    @property
    def n(self) -> int:
        return len(self.items)

    @property
    def sysid(self) -> int:
        return self.vehicle.sysid

    def _send_item(self, seq: int) -> None:
        self.vehicle.send(item_message(self.vehicle, self.items[seq], self.mission_type))

    def check_deadline(self) -> None:
        """Progress without end (the vehicle keeps asking for items it was
        sent) ends at the worst case of a transfer."""
        if time.monotonic() > self.deadline:
            worst = self.timing.worst_case_s(self.n)
            raise LinkTimeout(f"vehicle {self.sysid}: the upload of {self.n} items did not finish within "
                              f"{worst:.1f} s ({self.repeats} repeated requests answered, the highest "
                              f"item requested was {self.highest}) on {self.vehicle.link.name}",
                              sysid=self.sysid, awaited="the end of the upload", timeout_s=worst)

    def next_wait(self) -> tuple[float, str]:
        """How long to wait for the next reply, and what it is."""
        t, n = self.timing, self.n
        if self.highest < 0:
            return t.timeout_s, ("MISSION_REQUEST_INT for item 0" if n else "MISSION_ACK")
        # Resend the item after item_timeout_s (the specification), at most
        # `retries` times; then only wait for the vehicle's own re-requests
        # (endless resends keep MAVSDK from re-requesting), upload_item_wait_s
        # after the item in all.
        left = self.item_sent_at + t.upload_item_wait_s - time.monotonic()
        wait_s = max(0.0, min(t.item_timeout_s, left) if self.item_resends < t.retries else left)
        awaited = (f"MISSION_ACK after the last item ({n - 1})" if self.highest == n - 1
                   else f"MISSION_REQUEST_INT for item {self.highest + 1}")
        return wait_s, awaited

    def on_timeout(self, exc: LinkTimeout, wait_s: float, awaited: str) -> None:
        """No reply in ``wait_s``: resend the item or MISSION_COUNT, or give up."""
        t = self.timing
        if self.highest >= 0 and time.monotonic() < self.item_sent_at + t.upload_item_wait_s:
            if self.item_resends < t.retries:
                self.item_resends += 1
                self.resends += 1
                log.debug("%s; resending item %d", exc, self.highest)
                self._send_item(self.highest)
            return
        self.tries += 1
        total = time.monotonic() - self.t0
        if self.highest < 0 and self.tries <= t.retries:
            log.debug("%s; resending MISSION_COUNT", exc)
            self.vehicle.send(self.count_msg)
            self.resends += 1
            return
        raise self._gave_up(awaited, wait_s, total) from None

    def _gave_up(self, awaited: str, wait_s: float, total: float) -> LinkTimeout:
        t, sysid, n = self.timing, self.sysid, self.n
        if self.highest < 0:
            text = (f"vehicle {sysid}: no {awaited} within {wait_s:g} s, {t.retries + 1} times "
                    f"({t.retries} resends of MISSION_COUNT; {total:.1f} s in all)")
        else:
            text = (f"vehicle {sysid}: no {awaited} within {t.upload_item_wait_s:g} s of item {self.highest} "
                    f"({self.item_resends} resends of it; {total:.1f} s into the upload)")
        text += f" on {self.vehicle.link.name}{self.vehicle.link.signing_hint()}"
        if self.out_of_sequence:
            text += f"; before that it answered {self.out_of_sequence} times: " + mission_result_message(13, sysid)
        cls = AckLost if (n and self.highest == n - 1) else LinkTimeout
        return cls(text, sysid=sysid, awaited=awaited, timeout_s=total)

    def on_reply(self, msg) -> TransferStats | None:
        """A request or MISSION_ACK from the vehicle; the stats once the upload is accepted."""
        if msg.get_type() == "MISSION_ACK":
            return self._on_ack(msg)
        self._on_request(msg)
        return None

    def _on_ack(self, msg) -> TransferStats | None:
        sysid, n = self.sysid, self.n
        if msg.type == MAV_MISSION_ACCEPTED:
            if n == 0 or self.highest == n - 1:
                if self.progress:
                    self.progress(n, n)
                return TransferStats(n, time.monotonic() - self.t0, self.resends, self.repeats)
            log.debug("vehicle %d: MISSION_ACK ACCEPTED before item %d was requested: stale, ignored",
                      sysid, n - 1)
            return None
        if n and self.highest == n - 1 and self.item_resends > 0:
            # We resent the last item because its ACK did not come: a
            # vehicle that had finished may answer the stray copy with an
            # error.  Whether the mission landed only a download can tell.
            raise AckLost(f"vehicle {sysid}: after the last item ({n - 1}) was resent it answered "
                          f"{mission_result_name(msg.type)}; its ACCEPTED may have been lost",
                          sysid=sysid, awaited="MISSION_ACK", timeout_s=time.monotonic() - self.t0)
        if msg.type == 13 and self.highest >= 0:
            # A duplicated or late item reached the vehicle; it asks again for what it needs.
            self.out_of_sequence += 1
            log.debug("vehicle %d: MAV_MISSION_INVALID_SEQUENCE (a duplicate item); waiting on", sysid)
            return None
        raise MissionTransferError(
            mission_result_message(msg.type, sysid, n_items=n, items=self.items,
                                   seq=self.highest if self.highest >= 0 else None),
            sysid=sysid, result=msg.type, result_name=mission_result_name(msg.type))

    def _on_request(self, msg) -> None:
        """A MISSION_REQUEST_INT (or legacy MISSION_REQUEST): send the item asked for."""
        sysid, n, seq = self.sysid, self.n, msg.seq
        if not 0 <= seq < n:
            self.vehicle.send(self.vehicle.mav.mission_ack_encode(sysid, self.vehicle.compid,
                                                                  MAV_MISSION_OPERATION_CANCELLED, self.mission_type))
            raise MissionProtocolError(
                f"vehicle {sysid} requested item {seq} ({msg.get_type()}), but the mission has {n} items "
                f"(0..{n - 1}); the upload was cancelled", sysid=sysid)
        if seq <= self.highest:
            self.repeats += 1
            log.debug("vehicle %d: item %d requested again (%s)", sysid, seq, msg.get_type())
            if seq == self.highest:  # the vehicle is there and its own timer restarted: so does ours
                self.item_sent_at, self.item_resends = time.monotonic(), 0
        else:
            if seq > self.highest + 1:
                log.debug("vehicle %d: item %d requested after item %d", sysid, seq, self.highest)
            self.highest = seq
            self.tries = 0
            self.item_sent_at, self.item_resends = time.monotonic(), 0
            if self.progress:
                self.progress(seq, n)
        self._send_item(seq)


# ----------------------------------------------------------------- download

def download_mission(vehicle: Vehicle, *, timing: ProtocolTiming = ProtocolTiming(),
                     mission_type: int = MAV_MISSION_TYPE_MISSION,
                     progress: ProgressFn | None = None) -> tuple[list[MissionItem], TransferStats]:
    """Download the vehicle's mission: the items (``seq`` 0..n-1) and stats.

    Raises :class:`MissionTransferError` if the vehicle answers with an
    error and :class:`LinkTimeout` if it stops answering (after
    ``timing.attempts`` transfers)."""
    return _attempts(lambda: _cancelling(lambda: _download_once(vehicle, timing, mission_type, progress),
                                         vehicle, mission_type), timing, "download", vehicle.sysid)


# In a download, a MISSION_ACK ACCEPTED or INVALID_SEQUENCE is a late copy
# of an earlier upload's, not an answer to the GCS's request.
_STALE_ACKS = (MAV_MISSION_ACCEPTED, 13)


def _download_once(vehicle: Vehicle, timing: ProtocolTiming, mission_type: int,
                   progress: ProgressFn | None) -> tuple[list[MissionItem], TransferStats]:
    sysid = vehicle.sysid
    t0 = time.monotonic()
    vehicle.drain()
    resends = 0
    req_list = vehicle.mav.mission_request_list_encode(sysid, vehicle.compid, mission_type)
    vehicle.send(req_list)
    count_match = Match(("MISSION_COUNT", "MISSION_ACK"), where=lambda m: _type_of(m) == mission_type and not (
        m.get_type() == "MISSION_ACK" and m.type in _STALE_ACKS),
        what="MISSION_COUNT (reply to MISSION_REQUEST_LIST)")
    msg, r = _recv_retrying(vehicle, count_match, timing.timeout_s, timing.retries, req_list, t0)
    resends += r
    if msg.get_type() == "MISSION_ACK":
        raise MissionTransferError(mission_result_message(msg.type, sysid, operation="download"), sysid=sysid,
                                   result=msg.type, result_name=mission_result_name(msg.type))
    n = msg.count
    if progress:
        progress(0, n)
    items: list[MissionItem] = []
    for seq in range(n):
        req = vehicle.mav.mission_request_int_encode(sysid, vehicle.compid, seq, mission_type)
        vehicle.send(req)
        m = Match(("MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"),
                  where=lambda x, seq=seq: _type_of(x) == mission_type and (
                      x.type not in _STALE_ACKS if x.get_type() == "MISSION_ACK" else x.seq == seq),
                  what=f"MISSION_ITEM_INT for item {seq} of {n}")
        got, r = _recv_retrying(vehicle, m, timing.item_timeout_s, timing.retries, req, t0)
        resends += r
        if got.get_type() == "MISSION_ACK":
            raise MissionTransferError(mission_result_message(got.type, sysid, seq=seq, operation="download"),
                                       sysid=sysid, result=got.type,
                                       result_name=mission_result_name(got.type))
        items.append(item_from_message(got))
        if progress:
            progress(seq + 1, n)
    vehicle.send(vehicle.mav.mission_ack_encode(sysid, vehicle.compid, MAV_MISSION_ACCEPTED, mission_type))
    return items, TransferStats(n, time.monotonic() - t0, resends)


def _recv_retrying(vehicle: Vehicle, match: Match, wait_s: float, retries: int, resend, t0: float):
    """Wait for ``match``, sending ``resend`` again on each timeout."""
    for attempt in range(retries + 1):
        try:
            return vehicle.recv(match, wait_s), attempt
        except LinkTimeout:
            if attempt == retries:
                break
            vehicle.send(resend)
    total = time.monotonic() - t0
    raise LinkTimeout(f"vehicle {vehicle.sysid}: no {match.describe()} within {wait_s:g} s, {retries + 1} times "
                      f"({retries} resends; {total:.1f} s in all) on {vehicle.link.name}"
                      f"{vehicle.link.signing_hint()}",
                      sysid=vehicle.sysid, awaited=match.describe(), timeout_s=total)


# ----------------------------------------------------------------- clear

def clear_mission(vehicle: Vehicle, *, timing: ProtocolTiming = ProtocolTiming(),
                  mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
    """MISSION_CLEAR_ALL, acknowledged by the vehicle."""
    t0 = time.monotonic()
    vehicle.drain()
    msg = vehicle.mav.mission_clear_all_encode(vehicle.sysid, vehicle.compid, mission_type)
    vehicle.send(msg)
    ack, _ = _recv_retrying(vehicle, Match(("MISSION_ACK",), where=lambda m: _type_of(m) == mission_type,
                                           what="MISSION_ACK (reply to MISSION_CLEAR_ALL)"),
                            timing.timeout_s, timing.retries, msg, t0)
    if ack.type != MAV_MISSION_ACCEPTED:
        raise MissionTransferError(mission_result_message(ack.type, vehicle.sysid, operation="clear"),
                                   sysid=vehicle.sysid, result=ack.type,
                                   result_name=mission_result_name(ack.type))
