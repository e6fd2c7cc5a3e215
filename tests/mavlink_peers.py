"""Real MAVLink peers for the link tests, all on loopback (127.0.0.1).

* :class:`MavsdkAutopilot` — MAVSDK (the ctypes ``mavsdk`` 4.x binding) running
  as an autopilot: ``Configuration.create_with_component_type(AUTOPILOT)``
  with its own system id, a ``MissionRawServer`` that accepts uploads and
  serves downloads, and a ``MavlinkDirectServer`` that answers
  MAV_CMD_MISSION_START (MAVSDK's autopilot side does not acknowledge it).
* :class:`PymavlinkVehicle` — a small vehicle written with pymavlink for
  what MAVSDK cannot be made to do: NACK with a chosen MAV_MISSION_RESULT,
  stay silent, request items twice or with the legacy MISSION_REQUEST,
  request an item out of range, check MAVLink 2 signatures.
* :class:`LossyUdpProxy` — forwards UDP datagrams between a ground station
  and vehicles, dropping, duplicating and reordering some of them.
* :func:`import_qgc_plan` — MAVSDK's reading of a QGroundControl ``.plan``
  (``MissionRaw.import_qgroundcontrol_mission_from_string``), as uavmission
  ``MissionItem`` objects.
"""

from __future__ import annotations

import heapq
import json
import logging
import random
import socket
import threading
import time
from dataclasses import dataclass, field

from uavmission.mavenums import MAV_CMD_MISSION_START, MAV_RESULT_ACCEPTED
from uavmission.missions.items import MissionItem, e7_to_deg

log = logging.getLogger("tests.mavlink_peers")

LOOPBACK = "127.0.0.1"


_given_lock = threading.Lock()
_given: set[tuple[int, int]] = set()  # (socket type, port) handed out in this process


def _free_port(kind: int) -> int:
    """A port on loopback that nobody is bound to right now and that this
    process has not handed out before (the kernel may offer a port again as
    soon as the probing socket is closed, before the test binds it)."""
    with _given_lock:
        for _ in range(1000):
            with socket.socket(socket.AF_INET, kind) as s:
                s.bind((LOOPBACK, 0))
                port = s.getsockname()[1]
            if (kind, port) not in _given:
                _given.add((kind, port))
                return port
    raise RuntimeError("no free loopback port found")


def free_udp_port() -> int:
    """A UDP port on loopback that nobody is bound to right now (distinct
    from every port this function returned before)."""
    return _free_port(socket.SOCK_DGRAM)


def free_tcp_port() -> int:
    """A TCP port on loopback, as :func:`free_udp_port`."""
    return _free_port(socket.SOCK_STREAM)


def wait_until(predicate, timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    """Poll ``predicate()`` until it is true (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(step_s)
    return True


_quiet_once = threading.Lock()
_quiet_done = False


def quiet_mavsdk() -> None:
    """Route MAVSDK's own log lines (stderr by default) to Python logging."""
    global _quiet_done
    with _quiet_once:
        if _quiet_done:
            return
        from mavsdk import log_subscribe

        def handler(level, message, file, line):
            log.debug("mavsdk %s: %s", level.name, message)
            return True

        log_subscribe(handler)
        _quiet_done = True


# --------------------------------------------------------------- MAVSDK side

@dataclass
class Upload:
    """A mission a MAVSDK autopilot received: the MissionRawServer result and items."""

    result: str
    items: list  # mavsdk.plugins.mission_raw_server.MissionItem


class MavsdkAutopilot:
    """MAVSDK as an autopilot with system id ``sysid``, listening on ``url``
    (a MAVSDK connection URL such as ``udpin://127.0.0.1:14550``)."""

    def __init__(self, sysid: int, url: str):
        self.sysid = sysid
        self.url = url
        self.uploads: list[Upload] = []
        self.current: list[int] = []  # seq of each current-item change
        self.clears = 0
        self.commands: list[tuple[float, int, list[float]]] = []  # (monotonic, command, params)
        self._event = threading.Condition()
        self._mavsdk = None

    def __enter__(self) -> "MavsdkAutopilot":
        from mavsdk import ComponentType, Configuration, ConnectionResult, Mavsdk
        from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer
        from mavsdk.plugins.mission_raw_server import MissionRawServer

        quiet_mavsdk()
        self._cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        self._cfg.system_id = self.sysid
        self._mavsdk = Mavsdk(self._cfg)
        res = self._mavsdk.add_any_connection(self.url)
        if res != ConnectionResult.SUCCESS:
            self._mavsdk.destroy()
            raise RuntimeError(f"MAVSDK autopilot {self.sysid}: cannot listen on {self.url}: {res.name}")
        self._component = self._mavsdk.server_component()
        self.server = MissionRawServer(self._component)
        self.server.subscribe_incoming_mission(self._on_mission)
        self.server.subscribe_current_item_changed(self._on_current)
        self.server.subscribe_clear_all(self._on_clear)
        self._direct = MavlinkDirectServer(self._component)
        self._direct.subscribe_message("COMMAND_LONG", self._on_command)
        return self

    def __exit__(self, *exc) -> None:
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None

    def _on_mission(self, result, plan, _ud) -> None:
        with self._event:
            self.uploads.append(Upload(result.name, list(plan.mission_items)))
            self._event.notify_all()

    def _on_current(self, item, _ud) -> None:
        with self._event:
            self.current.append(item.seq)
            self._event.notify_all()

    def _on_clear(self, _mission_type, _ud) -> None:
        with self._event:
            self.clears += 1
            self._event.notify_all()

    def _on_command(self, msg, _ud) -> None:
        from mavsdk.plugins.mavlink_direct_server import MavlinkMessage

        f = json.loads(msg.fields_json)
        if f.get("target_system") != self.sysid:
            return
        params = [f[f"param{k}"] for k in range(1, 8)]
        with self._event:
            self.commands.append((time.monotonic(), f["command"], params))
            self._event.notify_all()
        if f["command"] == MAV_CMD_MISSION_START:
            ack = {"command": MAV_CMD_MISSION_START, "result": MAV_RESULT_ACCEPTED, "progress": 0, "result_param2": 0,
                   "target_system": msg.system_id, "target_component": msg.component_id}
            self._direct.send_message(MavlinkMessage(
                message_name="COMMAND_ACK", system_id=self.sysid, component_id=1,
                target_system_id=msg.system_id, target_component_id=msg.component_id,
                fields_json=json.dumps(ack)))

    def wait_for(self, predicate, timeout_s: float = 5.0) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._event:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._event.wait(left)
            return True

    def last_mission(self) -> list[MissionItem]:
        """The last mission uploaded, as uavmission items."""
        return [mavsdk_item_to_mission_item(it) for it in self.uploads[-1].items] if self.uploads else []


def mavsdk_item_to_mission_item(it) -> MissionItem:
    """A MAVSDK MissionRaw(Server) ``MissionItem`` (``x``/``y`` in 1e-7 degrees, ``z`` metres)."""
    return MissionItem(seq=it.seq, command=it.command, frame=it.frame, param1=it.param1, param2=it.param2,
                       param3=it.param3, param4=it.param4, lat_deg=e7_to_deg(it.x), lon_deg=e7_to_deg(it.y),
                       alt_m=it.z, current=it.current, autocontinue=it.autocontinue)


# --------------------------------------------------------------- pymavlink side

@dataclass
class VehicleBehaviour:
    """What a :class:`PymavlinkVehicle` does with an upload.

    ``nack``: (MAV_MISSION_RESULT, at) — answer MISSION_COUNT (``at`` None)
    or item ``at`` with a MISSION_ACK of that result.  ``silent``: answer
    nothing about missions.  ``legacy_requests``: ask with MISSION_REQUEST.
    ``repeat_requests``: ask for every item twice.  ``request_out_of_range``:
    ask for item ``count`` after the last one.  ``drop_item_once``: ignore
    item k the first time it arrives (and do not re-request it: only the
    ground station's resend helps).  ``withhold_request``: do not send the
    first request for item k (it is re-requested after ``item_timeout_s``).
    """

    nack: tuple[int, int | None] | None = None
    silent: bool = False
    legacy_requests: bool = False
    repeat_requests: bool = False
    request_out_of_range: bool = False
    drop_item_once: int | None = None
    withhold_request: int | None = None
    lose_final_ack: bool = False  # the ACCEPTED after the last item is lost; stray items then get MISSION_ERROR


class PymavlinkVehicle:
    """A vehicle written with pymavlink, listening on ``udpin:127.0.0.1:port``.

    It sends heartbeats (autopilot ``autopilot``), accepts uploads as told by
    ``behaviour``, serves downloads of what it holds and records what it got:
    ``items`` (the MISSION_ITEM_INT messages received), ``item_types`` (the
    message types the GCS answered its requests with), ``mission_types``.
    ``signing_key``: 32 bytes; then it signs its messages and rejects
    unsigned or wrongly signed ones, counted in ``rejected``.
    """

    def __init__(self, sysid: int, port: int, *, behaviour: VehicleBehaviour | None = None,
                 signing_key: bytes | None = None, autopilot: int = 3, item_timeout_s: float = 0.5):
        self.sysid = sysid
        self.port = port
        self.behaviour = behaviour or VehicleBehaviour()
        self.signing_key = signing_key
        self.autopilot = autopilot
        self.item_timeout_s = item_timeout_s
        self.mission: list = []  # the MISSION_ITEM_INT messages held (mission type 0)
        self.stored: dict[int, list] = {0: [], 1: [], 2: []}  # per mission type (1: geofence)
        self.items: list = []
        self.item_types: list[str] = []
        self.mission_types: list[int] = []
        self.received_types: list[str] = []
        self.acks_sent: list[int] = []
        self.acks_received: list[int] = []  # MISSION_ACK results from the ground station (15: cancelled)
        self.signed_received = 0
        self._stop = threading.Event()
        self._thread = None
        self._dropped_once = False
        self._withheld = False

    @property
    def rejected(self) -> int:
        """Messages refused for a missing or wrong signature (pymavlink's reject_count)."""
        return self.conn.mav.signing.reject_count

    @property
    def rejected_bad_signature(self) -> int:
        return self.conn.mav.signing.badsig_count

    def __enter__(self) -> "PymavlinkVehicle":
        from uavmission.vehicles.base import loopback_connection

        self.conn = loopback_connection(self.sysid, self.port)
        if self.signing_key is not None:
            s = self.conn.mav.signing
            s.secret_key = self.signing_key
            s.sign_outgoing = True
            s.link_id = 7
            s.timestamp = int((time.time() - 1420070400) * 1e5)
            s.allow_unsigned_callback = lambda mav, msg_id: False
        self._thread = threading.Thread(target=self._run, name=f"fake-vehicle-{self.sysid}", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=3)
        self.conn.close()

    def _send(self, msg) -> None:
        if self.conn.clients:  # udpin: only once a ground station has written to us
            self.conn.mav.send(msg)

    def _run(self) -> None:
        next_hb = 0.0
        state = {"upload": None}
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self._send(self.conn.mav.heartbeat_encode(2, self.autopilot, 0, 0, 4))
                next_hb = now + 0.5
            msg = self.conn.recv_msg()
            if msg is None:
                self.conn.select(0.02)
                self._upload_tick(state)
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            if msg.get_signed():
                self.signed_received += 1
            self.received_types.append(msg.get_type())
            self._handle(msg, state)

    def _request(self, seq: int, mission_type: int, gcs: tuple[int, int]) -> None:
        if self.behaviour.withhold_request == seq and not self._withheld:
            self._withheld = True
            return
        mav = self.conn.mav
        if self.behaviour.legacy_requests:
            m = mav.mission_request_encode(gcs[0], gcs[1], seq, mission_type)
        else:
            m = mav.mission_request_int_encode(gcs[0], gcs[1], seq, mission_type)
        self._send(m)
        if self.behaviour.repeat_requests:
            self._send(m)

    def _upload_tick(self, state) -> None:
        up = state["upload"]
        if up and time.monotonic() > up["deadline"]:  # re-request, as a vehicle does
            up["deadline"] = time.monotonic() + self.item_timeout_s
            up["retries"] += 1
            if up["retries"] > 10:
                state["upload"] = None
                return
            self._request(up["next"], up["type"], up["gcs"])

    def _ack(self, result: int, mission_type: int, gcs) -> None:
        self.acks_sent.append(result)
        self._send(self.conn.mav.mission_ack_encode(gcs[0], gcs[1], result, mission_type))

    def _handle(self, msg, state) -> None:
        t = msg.get_type()
        gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if getattr(msg, "target_system", self.sysid) not in (0, self.sysid):
            return
        b = self.behaviour
        if t in ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
                 "MISSION_CLEAR_ALL"):
            self.mission_types.append(getattr(msg, "mission_type", 0))
        if t == "MISSION_ACK":
            self.acks_received.append(msg.type)
            if msg.type == 15:  # MAV_MISSION_OPERATION_CANCELLED: the transfer is over
                state["upload"] = None
        if b.silent and t.startswith("MISSION"):
            return
        if t == "MISSION_COUNT":
            if b.nack and b.nack[1] is None:
                self._ack(b.nack[0], msg.mission_type, gcs)
                return
            state["upload"] = {"count": msg.count, "next": 0, "items": [], "type": msg.mission_type, "gcs": gcs,
                               "deadline": time.monotonic() + self.item_timeout_s, "retries": 0}
            if msg.count == 0:
                self._store(msg.mission_type, [])
                state["upload"] = None
                self._ack(0, msg.mission_type, gcs)
            else:
                self._request(0, msg.mission_type, gcs)
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = state["upload"]
            self.item_types.append(t)
            if up is None and b.lose_final_ack and self.mission:
                self._ack(1, msg.mission_type, gcs)  # MAV_MISSION_ERROR: no transfer going on
                return
            if up is None or msg.seq != up["next"]:
                return
            if b.drop_item_once == msg.seq and not self._dropped_once:
                self._dropped_once = True
                return
            self.items.append(msg)
            if b.nack and b.nack[1] == msg.seq:
                state["upload"] = None
                self._ack(b.nack[0], up["type"], gcs)
                return
            up["items"].append(msg)
            up["next"] += 1
            up["deadline"] = time.monotonic() + self.item_timeout_s
            up["retries"] = 0
            if up["next"] < up["count"]:
                self._request(up["next"], up["type"], gcs)
            elif b.request_out_of_range:
                self._request(up["count"], up["type"], gcs)
            else:
                self._store(up["type"], up["items"])
                state["upload"] = None
                if not b.lose_final_ack:
                    self._ack(0, up["type"], gcs)
        elif t == "MISSION_REQUEST_LIST":
            held = self.stored.get(msg.mission_type, [])
            self._send(self.conn.mav.mission_count_encode(gcs[0], gcs[1], len(held), msg.mission_type))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            held = self.stored.get(msg.mission_type, [])
            if 0 <= msg.seq < len(held):
                it = held[msg.seq]
                self._send(self.conn.mav.mission_item_int_encode(
                    gcs[0], gcs[1], it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1,
                    it.param2, it.param3, it.param4, it.x, it.y, it.z, it.mission_type))
        elif t == "MISSION_CLEAR_ALL":
            self._store(msg.mission_type, [])
            self._ack(0, msg.mission_type, gcs)

    def _store(self, mission_type: int, items: list) -> None:
        self.stored[mission_type] = items
        if mission_type == 0:
            self.mission = items


# --------------------------------------------------------------- lossy proxy

@dataclass(order=True)
class _Pending:
    due: float
    n: int
    data: bytes = field(compare=False)
    sock: socket.socket = field(compare=False)
    addr: tuple = field(compare=False)


class LossyUdpProxy:
    """A UDP hub between one ground station and several vehicles.

    The ground station sends to ``port`` (``udpout:127.0.0.1:<port>``); each
    datagram goes to every vehicle port (vehicles listen with ``udpin``), and
    what the vehicles send goes back to the ground station.  In both
    directions a datagram is dropped with probability ``drop``, otherwise
    duplicated with ``duplicate`` and held back 2–40 ms with ``reorder`` (so
    later ones overtake it).  Counters: ``dropped``, ``duplicated``,
    ``reordered``, ``forwarded``.
    """

    def __init__(self, vehicle_ports: list[int], *, drop: float = 0.2, duplicate: float = 0.05,
                 reorder: float = 0.1, seed: int = 1):
        self.vehicle_ports = list(vehicle_ports)
        self.drop, self.duplicate, self.reorder = drop, duplicate, reorder
        self._rng = random.Random(seed)
        self.dropped = self.duplicated = self.reordered = self.forwarded = 0
        self._gcs_addr = None
        self._heap: list[_Pending] = []
        self._n = 0
        self._stop = threading.Event()

    def __enter__(self) -> "LossyUdpProxy":
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind((LOOPBACK, 0))
        self.port = self._front.getsockname()[1]
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.bind((LOOPBACK, 0))
        for s in (self._front, self._back):
            s.settimeout(0.005)
        self._thread = threading.Thread(target=self._run, name="lossy-proxy", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        self._front.close()
        self._back.close()

    def _schedule(self, data: bytes, sock, addr) -> None:
        r = self._rng
        if r.random() < self.drop:
            self.dropped += 1
            return
        copies = 2 if r.random() < self.duplicate else 1
        self.duplicated += copies - 1
        for _ in range(copies):
            delay = 0.0
            if r.random() < self.reorder:
                delay = r.uniform(0.002, 0.04)
                self.reordered += 1
            self._n += 1
            heapq.heappush(self._heap, _Pending(time.monotonic() + delay, self._n, data, sock, addr))

    def _run(self) -> None:
        import select

        while not self._stop.is_set():
            timeout = 0.005
            if self._heap:
                timeout = max(0.0, min(timeout, self._heap[0].due - time.monotonic()))
            ready, _, _ = select.select([self._front, self._back], [], [], timeout)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except (BlockingIOError, socket.timeout, ConnectionRefusedError):
                    continue
                if s is self._front:
                    self._gcs_addr = addr
                    for p in self.vehicle_ports:
                        self._schedule(data, self._back, (LOOPBACK, p))
                elif self._gcs_addr is not None:
                    self._schedule(data, self._front, self._gcs_addr)
            now = time.monotonic()
            while self._heap and self._heap[0].due <= now:
                p = heapq.heappop(self._heap)
                try:
                    p.sock.sendto(p.data, p.addr)
                    self.forwarded += 1
                except OSError:
                    pass


# --------------------------------------------------------------- QGC import

def import_qgc_geofence(text: str, *, autopilot: str | None = None, timeout_s: float = 5.0) -> list[MissionItem]:
    """MAVSDK's reading of a ``.plan``'s ``geoFence`` (``MissionImportData.geofence_items``), as items."""
    return _import_qgc(text, autopilot, timeout_s, "geofence_items")


def import_qgc_plan(text: str, *, autopilot: str | None = None, timeout_s: float = 5.0) -> list[MissionItem]:
    """MAVSDK's reading of a QGroundControl ``.plan`` document, as uavmission items.

    Calls ``MissionRaw.import_qgroundcontrol_mission_from_string(text)``.
    MissionRaw needs a ``System``, i.e. a discovered vehicle, so this starts a
    MAVSDK ground station and a pymavlink peer sending HEARTBEATs for the
    time of the call.  What MAVSDK does depends on that vehicle's autopilot:
    ``autopilot="ardupilot"`` (default if the plan's ``firmwareType`` is 3)
    makes MAVSDK insert ``plannedHomePosition`` as item 0 (MAV_CMD 16, frame
    5 = MAV_FRAME_GLOBAL_INT, ``current`` 0, altitude the home's) and mark
    item 1 ``current``; ``"px4"``/``"generic"`` give the plan's items only,
    item 0 ``current``.

    Returns ``MissionItem`` objects with ``seq``, ``command``, ``frame``,
    ``param1..4`` (float32 values, NaN where the plan has null), ``lat_deg``/
    ``lon_deg`` (from MAVSDK's 1e-7 integers), ``alt_m``, ``current`` and
    ``autocontinue``; ``kind``/``leg``/``t_s`` are unset.  Compare with
    ``MissionItem.wire()`` or ``uavmission.missions.items.first_difference``.
    Raises ``mavsdk.plugins.mission_raw.MissionRawError`` if MAVSDK refuses
    the plan (``FAILED_TO_PARSE_QGC_PLAN``).
    """
    return _import_qgc(text, autopilot, timeout_s, "mission_items")


def _import_qgc(text: str, autopilot: str | None, timeout_s: float, part: str) -> list[MissionItem]:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionRaw
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega

    if autopilot is None:
        try:
            fw = json.loads(text).get("mission", {}).get("firmwareType")
        except (ValueError, AttributeError):
            fw = None
        autopilot = "ardupilot" if fw == 3 else "generic"
    mav_autopilot = {"ardupilot": 3, "px4": 12, "generic": 0}[autopilot]
    quiet_mavsdk()
    port = free_udp_port()
    sysid = 42
    peer = mavutil.mavlink_connection(f"udpin:{LOOPBACK}:{port}", source_system=sysid, source_component=1)
    peer.mav = ardupilotmega.MAVLink(peer, srcSystem=sysid, srcComponent=1)
    stop = threading.Event()

    def beat():
        while not stop.is_set():
            if peer.clients:
                peer.mav.heartbeat_send(1, mav_autopilot, 0, 0, 4)
            end = time.monotonic() + 0.1
            while time.monotonic() < end and not stop.is_set():
                if peer.recv_msg() is None:
                    peer.select(0.01)

    t = threading.Thread(target=beat, daemon=True, name="qgc-import-peer")
    t.start()
    gcs = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        gcs.add_any_connection(f"udpout://{LOOPBACK}:{port}")
        deadline = time.monotonic() + timeout_s
        system = None
        while system is None:
            systems = [s for s in gcs.get_systems() if s.get_system_id() == sysid]
            if systems:
                system = systems[0]
            elif time.monotonic() > deadline:
                raise TimeoutError(f"import_qgc_plan: the heartbeat peer was not discovered in {timeout_s} s")
            else:
                time.sleep(0.02)
        data = MissionRaw(system).import_qgroundcontrol_mission_from_string(text)
        return [mavsdk_item_to_mission_item(it) for it in getattr(data, part)]
    finally:
        gcs.destroy()
        stop.set()
        t.join(timeout=2)
        peer.close()
