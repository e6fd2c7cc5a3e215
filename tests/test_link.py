"""``uavmission upload / download / start`` against real MAVLink peers on loopback.

The vehicles are MAVSDK autopilots (``mavsdk`` 4.x, ``MissionRawServer``),
one per system id, and for what MAVSDK cannot be made to do (NACK, stay
silent, ask twice, check signatures) small pymavlink vehicles
(``tests/mavlink_peers.py``).  What lands is checked on the vehicle side too,
not only by the ground station's own download.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest

from cli_helpers import as_json, assert_exit, invoke
from mavlink_peers import (LossyUdpProxy, MavsdkAutopilot, PymavlinkVehicle, VehicleBehaviour, free_tcp_port,
                           free_udp_port, import_qgc_plan, wait_until)
from uavmission.errors import InputError, UavMissionError
from uavmission.missions.formats import read_mission_file, read_plan, read_waypoints
from uavmission.link import ProtocolTiming, parse_connection, parse_signing_key, passphrase_to_key
from uavmission.errors import ConnectionStringError, LinkTimeout, SerialDeviceError
from uavmission.link.mission_protocol import mission_result_message
from uavmission.link.transport import Link, Match
from uavmission.missions.items import first_difference
from uavmission.pipeline import write_plan_dir
from uavmission.planner.run import plan
from uavmission.scenario import load_scenario, resolve

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
LOCAL = "127.0.0.1"


def uav_items(plan_dir: Path, name: str):
    doc = json.loads((plan_dir / "plan.json").read_text())
    u = next(u for u in doc["missions"]["uavs"] if u["name"] == name)
    return read_mission_file(plan_dir / u["files"]["plan"], autopilot=u["autopilot"]).items


def assert_vehicle_holds(peer: MavsdkAutopilot, items, k: int = 1) -> None:
    """The vehicle side received exactly ``items`` (what MAVSDK's server
    stored) with its ``k``-th upload."""
    assert peer.wait_for(lambda p: len(p.uploads) >= k, 5.0), \
        f"vehicle {peer.sysid} got {len(peer.uploads)} missions, not {k}"
    assert peer.uploads[-1].result == "SUCCESS", peer.uploads[-1].result
    diff = first_difference(items, peer.last_mission())
    assert diff is None, f"vehicle {peer.sysid}: {diff}"


@contextmanager
def mavsdk_autopilots(urls: list[str], first_sysid: int = 1):
    with ExitStack() as stack:
        yield [stack.enter_context(MavsdkAutopilot(first_sysid + k, url)) for k, url in enumerate(urls)]


# paper_plans (conftest.py): the four paper cases planned once per session
# (full runs, ~1 s each); ``paper_plans[k].dir`` is a plan directory.


@pytest.fixture
def case1(paper_plans) -> Path:
    return paper_plans[1].dir


def udp_trio():
    """Three MAVSDK autopilots (sysid 1..3) listening on their own UDP ports,
    and the --connect options reaching them."""
    ports = [free_udp_port() for _ in range(3)]
    connect = [a for p in ports for a in ("--connect", f"udpout:{LOCAL}:{p}")]
    return mavsdk_autopilots([f"udpin://{LOCAL}:{p}" for p in ports]), connect


# ------------------------------------------------------------------ upload

def test_paper_cases_land_on_three_autopilots_over_one_link(paper_plans):
    """Every item of every paper case lands: the GCS's download agrees and
    so does what each MAVSDK autopilot stored."""
    port = free_udp_port()
    with mavsdk_autopilots([f"udpout://{LOCAL}:{port}"] * 3) as peers:
        for k, (_, plan_dir) in paper_plans.items():  # the k-th upload to each vehicle
            r = invoke("upload", plan_dir, "--connect", f"udpin:{LOCAL}:{port}", "--json")
            assert_exit(r, 0)
            out = as_json(r)
            assert out["ok"] is True
            assert [v["uav"] for v in out["vehicles"]] == ["uav1", "uav2", "uav3"]
            for v, peer in zip(out["vehicles"], peers):
                assert v["verified"] and v["error"] is None and v["sysid"] == peer.sysid
                items = uav_items(plan_dir, v["uav"])
                assert v["items"] == len(items) == 12
                assert_vehicle_holds(peer, items, k)
            assert all(len(p.uploads) == k for p in peers)


def test_several_links_udp_tcp_and_clear(case1):
    """uav1 over tcp, uav2 over udpout, uav3 over udpin, one command; --clear
    clears each vehicle first."""
    tcp, udp_v, udp_gcs = free_tcp_port(), free_udp_port(), free_udp_port()
    urls = [f"tcpin://{LOCAL}:{tcp}", f"udpin://{LOCAL}:{udp_v}", f"udpout://{LOCAL}:{udp_gcs}"]
    with mavsdk_autopilots(urls) as peers:
        r = invoke("upload", case1, "--connect", f"tcp:{LOCAL}:{tcp}", "--connect", f"udpout:{LOCAL}:{udp_v}",
                   "--connect", f"udpin:{LOCAL}:{udp_gcs}", "--clear", "--json")
        assert_exit(r, 0)
        rows = as_json(r)["vehicles"]
        assert [row["link"] for row in rows] == [f"tcp:{LOCAL}:{tcp}", f"udpout:{LOCAL}:{udp_v}",
                                                 f"udpin:{LOCAL}:{udp_gcs}"]
        for row, peer in zip(rows, peers):
            assert row["verified"]
            assert peer.clears == 1
            assert_vehicle_holds(peer, uav_items(case1, row["uav"]))


def test_table_and_only(case1):
    trio, connect = udp_trio()
    with trio as peers:
        r = invoke("upload", case1, *connect, "--only", "uav2")
        assert_exit(r, 0)
        lines = r.stdout.splitlines()
        assert lines[0].split() == ["uav", "sysid", "items", "time_s", "verified", "link"]
        uav, sysid, items, _time_s, verified, link = lines[1].split()
        assert (uav, sysid, items, verified, link) == ("uav2", "2", "12", "yes", connect[3])
        assert "1 of 1 vehicles hold their planned mission" in r.stdout
        assert not peers[0].uploads and not peers[2].uploads
        assert_vehicle_holds(peers[1], uav_items(case1, "uav2"))


def test_lossy_link_uploads_land_intact(case1):
    """Through a hub dropping 20 % of datagrams both ways, duplicating and
    reordering some, all three uploads land and are verified."""
    ports = [free_udp_port() for _ in range(3)]
    with mavsdk_autopilots([f"udpin://{LOCAL}:{p}" for p in ports]) as peers, \
            LossyUdpProxy(ports, drop=0.2, duplicate=0.05, reorder=0.1, seed=7) as proxy:
        t0 = time.monotonic()
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{proxy.port}", "--json")  # default timing
        elapsed = time.monotonic() - t0
        assert_exit(r, 0)
        for row, peer in zip(as_json(r)["vehicles"], peers):
            assert row["verified"], row
            assert_vehicle_holds(peer, uav_items(case1, row["uav"]))
        assert proxy.dropped > 20 and proxy.duplicated > 0 and proxy.reordered > 0
        # ~10 s as a rule; 60 s allows a few whole 8 s waits for a vehicle's
        # lost re-requests, but not a transfer that gives up and starts over
        # again and again (worst_case_s(11) is several minutes).
        assert elapsed < 60.0


def test_silent_vehicle_times_out_naming_it_and_others_still_land(case1):
    """uav2's vehicle heartbeats but never answers: its row says so within
    the configured time; uav1 and uav3 land anyway; exit code 1."""
    p1, p2, p3 = free_udp_port(), free_udp_port(), free_udp_port()
    with MavsdkAutopilot(1, f"udpin://{LOCAL}:{p1}") as a1, MavsdkAutopilot(3, f"udpin://{LOCAL}:{p3}") as a3, \
            PymavlinkVehicle(2, p2, behaviour=VehicleBehaviour(silent=True)) as silent:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{p1}", "--connect", f"udpout:{LOCAL}:{p2}",
                   "--connect", f"udpout:{LOCAL}:{p3}", "--timeout", 0.3, "--retries", 2, "--attempts", 1, "--json")
        assert_exit(r, 1)
        rows = {row["uav"]: row for row in as_json(r)["vehicles"]}
        assert rows["uav1"]["verified"] and rows["uav3"]["verified"]
        bad = rows["uav2"]
        assert not bad["verified"]
        assert "vehicle 2" in bad["error"] and "MISSION_REQUEST_INT for item 0" in bad["error"]
        assert "3 times" in bad["error"]
        assert 0.85 <= bad["time_s"] < 0.9 + 1.0  # 3 waits of 0.3 s
        assert "uav2: vehicle 2" in r.stderr
        assert silent.mission_types.count(0) == 3  # MISSION_COUNT and two resends, mission_type set
        assert_vehicle_holds(a1, uav_items(case1, "uav1"))
        assert_vehicle_holds(a3, uav_items(case1, "uav3"))


def test_absent_vehicle_is_named(case1):
    trio, connect = udp_trio()
    with trio:
        r = invoke("upload", case1, *connect[:4], "--discover-timeout", 1.5, "--json")  # uav3's link left out
    assert_exit(r, 1)
    row = as_json(r)["vehicles"][2]
    assert not row["verified"]
    assert "vehicle 3: no HEARTBEAT from system 3 within 1.5 s" in row["error"]
    assert "heard systems 1, 2" in row["error"]


def test_recv_timeout_raises_naming_what_and_whom():
    port = free_udp_port()
    with PymavlinkVehicle(7, port, behaviour=VehicleBehaviour(silent=True)), Link(f"udpout:{LOCAL}:{port}") as link:
        info = link.wait_vehicle(7, 3.0)
        assert info is not None and info.autopilot_name == "ardupilot"
        v = link.vehicle(info)
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout) as ei:
            v.recv(Match(("MISSION_ACK",), what="MISSION_ACK for the test"), 0.3)
        assert 0.29 <= time.monotonic() - t0 < 1.0
    e = ei.value
    assert isinstance(e, TimeoutError) and isinstance(e, UavMissionError)
    assert e.sysid == 7 and e.awaited == "MISSION_ACK for the test"
    assert str(e).startswith("vehicle 7: no MISSION_ACK for the test within 0.3 s")


@pytest.mark.parametrize("code, at, fragments", [
    (4, None, ["vehicle 2 has no room for the mission", "refused 12 items", "MAV_MISSION_NO_SPACE"]),
    (8, 11, ["vehicle 2 refused param3 = 60 of item 11 (NAV_LOITER_UNLIM", "MAV_MISSION_INVALID_PARAM3"]),
    (3, 2, ["vehicle 2 does not support the command of item 2 (DO_CHANGE_SPEED", "MAV_MISSION_UNSUPPORTED"]),
    (14, None, ["vehicle 2 does not accept missions from this ground station", "MAV_MISSION_DENIED"]),
    (1, 5, ["vehicle 2 refused the upload with a generic error", "MAV_MISSION_ERROR"]),
])
def test_nack_gives_the_mapped_message(case1, code, at, fragments):
    port = free_udp_port()
    with PymavlinkVehicle(2, port, behaviour=VehicleBehaviour(nack=(code, at))) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2")
    assert_exit(r, 1)
    for f in fragments:
        assert f in r.stderr, f"{f!r} not in {r.stderr}"
    assert v.acks_sent == [code]


def test_every_mission_result_has_its_own_message():
    from pymavlink.dialects.v20 import ardupilotmega as mav

    codes = [k for k, e in mav.enums["MAV_MISSION_RESULT"].items() if not e.name.endswith("ENUM_END")]
    assert codes == list(range(16))
    msgs = {}
    for code in codes:
        text = mission_result_message(code, 7, n_items=11)
        assert text.startswith("vehicle 7 ")
        assert mav.enums["MAV_MISSION_RESULT"][code].name in text
        msgs[code] = text
    assert len(set(msgs.values())) == len(codes)
    assert "refused 11 items" in msgs[4]
    assert "unknown result code 99" in mission_result_message(99, 7)


def test_legacy_and_repeated_requests_are_answered_with_mission_item_int(case1):
    port = free_udp_port()
    b = VehicleBehaviour(legacy_requests=True, repeat_requests=True)
    with PymavlinkVehicle(2, port, behaviour=b) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2", "--json")
        assert_exit(r, 0)
        assert as_json(r)["vehicles"][0]["verified"]
        # Every MISSION_REQUEST was answered, twice each, and only with MISSION_ITEM_INT.
        assert set(v.item_types) == {"MISSION_ITEM_INT"}
        assert len(v.item_types) >= 2 * 12
        assert set(v.mission_types) == {0, 1}  # the mission, then its geofence (an ArduPilot vehicle)
        assert first_difference(uav_items(case1, "uav2"), [_item(m) for m in v.mission]) is None


def test_an_error_answering_a_resent_last_item_is_settled_by_the_download(case1):
    """The final ACCEPTED is lost; the resent last item meets a vehicle that
    has finished and answers MAV_MISSION_ERROR: the mission is there, and
    the verifying download says so."""
    port = free_udp_port()
    with PymavlinkVehicle(2, port, behaviour=VehicleBehaviour(lose_final_ack=True)) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2", "--json")
        assert_exit(r, 0)
        assert as_json(r)["vehicles"][0]["verified"]
        assert first_difference(uav_items(case1, "uav2"), [_item(m) for m in v.mission]) is None


def _item(msg):
    from uavmission.link.mission_protocol import item_from_message

    return item_from_message(msg)


def test_request_out_of_range_is_an_error(case1):
    port = free_udp_port()
    with PymavlinkVehicle(2, port, behaviour=VehicleBehaviour(request_out_of_range=True)):
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2")
    assert_exit(r, 1)
    assert "vehicle 2 requested item 12" in r.stderr and "the mission has 12 items (0..11)" in r.stderr


# ------------------------------------------------------------------ signing

PASSPHRASE = "correct-horse-battery-staple"
# hashlib.sha256(b"correct-horse-battery-staple").hexdigest(), computed once:
# what MAVProxy's `signing setup correct-horse-battery-staple` sets up.
PASSPHRASE_KEY_HEX = "87cbebfeebc05f7c54ac9336c4b4bbec831227a641951a4bde7edd56020f8590"


def test_signing_key_is_mavproxys_passphrase_hash_or_hex():
    assert passphrase_to_key(PASSPHRASE).hex() == PASSPHRASE_KEY_HEX
    assert parse_signing_key(f"  {PASSPHRASE}\n").key.hex() == PASSPHRASE_KEY_HEX  # surrounding blanks: as MAVProxy
    k = parse_signing_key(PASSPHRASE)
    assert k.key == passphrase_to_key(PASSPHRASE) and k.source == "passphrase"
    hexkey = "00ff" * 16
    h = parse_signing_key(hexkey)
    assert h.key == bytes.fromhex(hexkey) and h.source == "hex"
    assert hexkey not in repr(h) and PASSPHRASE not in repr(k)
    with pytest.raises(InputError, match="empty"):
        parse_signing_key("  ")


@pytest.mark.parametrize("passphrase, fragment", [
    ("correct horse", "only the first word"),
    ("pässwort", "non-ASCII"),
])
def test_passphrase_mavproxy_cannot_take_is_refused_exit_2(case1, passphrase, fragment):
    with pytest.raises(InputError, match=fragment):
        parse_signing_key(passphrase)
    r = invoke("upload", case1, "--connect", "udpout:127.0.0.1:14550", "--signing-key", passphrase)
    assert_exit(r, 2)
    assert fragment in r.stderr and "MAVProxy" in r.stderr


def test_forged_future_timestamp_does_not_lock_out_and_replays_are_counted():
    """pymavlink's own check would store a forged message's far-future
    timestamp for the stream before failing its signature, and reject the
    real vehicle from then on; the link checks the signature first."""
    from pymavlink.dialects.v20 import ardupilotmega

    from uavmission.link.signing import signing_timestamp

    def encoder(key: bytes, timestamp: int):
        mav = ardupilotmega.MAVLink(None, srcSystem=9, srcComponent=1)
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.link_id, mav.signing.timestamp = 3, timestamp
        return mav

    key = parse_signing_key(PASSPHRASE)
    forger = encoder(b"\x01" * 32, signing_timestamp() + 10 ** 12)  # wrong key, ~4 months ahead
    real = encoder(key.key, signing_timestamp())
    port = free_udp_port()
    with Link(f"udpin:{LOCAL}:{port}", signing=key) as link, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(forger.heartbeat_encode(2, 3, 0, 0, 4).pack(forger), (LOCAL, port))
        assert wait_until(lambda: link.signing_stats().rejected_bad_signature == 1, 3.0)
        beats = [real.heartbeat_encode(2, 3, 0, 0, 4).pack(real) for _ in range(3)]
        for b in beats:
            s.sendto(b, (LOCAL, port))
        assert link.wait_vehicle(9, 3.0) is not None, link.signing_stats()
        assert wait_until(lambda: link.signing_stats().accepted_signed == 3, 3.0), link.signing_stats()
        s.sendto(beats[1], (LOCAL, port))  # a replay
        assert wait_until(lambda: link.signing_stats().rejected_replay == 1, 3.0), link.signing_stats()
        st = link.signing_stats()
        assert (st.accepted_signed, st.rejected_bad_signature, st.rejected_unsigned) == (3, 1, 0)


def test_signed_upload_lands_and_every_message_is_signed(case1):
    port = free_udp_port()
    with PymavlinkVehicle(2, port, signing_key=passphrase_to_key(PASSPHRASE)) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2",
                   "--signing-key", PASSPHRASE, "--json")
        assert_exit(r, 0)
        out = as_json(r)
        assert out["vehicles"][0]["verified"]
        assert v.rejected == 0
        assert v.signed_received == len(v.received_types) > 11  # heartbeats, count, items, download
        stats = out["signing"][f"udpout:{LOCAL}:{port}"]
        assert stats["accepted_signed"] > 11 and stats["rejected_unsigned"] == 0
        assert first_difference(uav_items(case1, "uav2"), [_item(m) for m in v.mission]) is None


def test_unsigned_client_is_rejected_by_the_signed_vehicle(case1):
    port = free_udp_port()
    with PymavlinkVehicle(2, port, signing_key=passphrase_to_key(PASSPHRASE)) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2", "--timeout", 0.3,
                   "--retries", 1, "--attempts", 1)
        assert_exit(r, 1)
        assert "vehicle 2: no MISSION_REQUEST_INT for item 0" in r.stderr
        assert v.rejected >= 3  # heartbeat(s), MISSION_COUNT and its resend
        assert not v.items and v.mission == []


def test_wrong_key_both_ways_is_counted(case1):
    port = free_udp_port()
    with PymavlinkVehicle(2, port, signing_key=passphrase_to_key(PASSPHRASE)) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2",
                   "--signing-key", "not-the-passphrase", "--discover-timeout", 1.0, "--json")
        assert_exit(r, 1)
        row = as_json(r)["vehicles"][0]
        assert "no HEARTBEAT from system 2" in row["error"]
        assert "wrongly signed" in row["error"]
        assert as_json(r)["signing"][f"udpout:{LOCAL}:{port}"]["rejected_bad_signature"] >= 1
        assert v.rejected_bad_signature >= 1 and not v.items


def test_signed_gcs_rejects_an_unsigned_vehicle(case1):
    port = free_udp_port()
    with PymavlinkVehicle(2, port):
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2",
                   "--signing-key", PASSPHRASE, "--discover-timeout", 1.0, "--json")
    assert_exit(r, 1)
    out = as_json(r)
    assert out["signing"][f"udpout:{LOCAL}:{port}"]["rejected_unsigned"] >= 1
    assert "unsigned" in out["vehicles"][0]["error"]


# ------------------------------------------------------------------ download, start, backend

def test_download_writes_plan_and_waypoints_that_read_back(case1, tmp_path):
    trio, connect = udp_trio()
    with trio:
        assert_exit(invoke("upload", case1, *connect, "-q"), 0)
        got_plan, got_wp = tmp_path / "got.plan", tmp_path / "got.waypoints"
        r = invoke("download", "--connect", connect[3], "--sysid", 2, "-o", got_plan, "--profile", "arduplane",
                   "--json")
        assert_exit(r, 0)
        assert as_json(r)["items"] == 12
        r = invoke("download", "--connect", connect[3], "--sysid", 2, "-o", got_wp, "--profile", "arduplane")
        assert_exit(r, 0)
        assert "vehicle 2: 12 items written to" in r.stdout
        # MAVSDK's autopilot says MAV_AUTOPILOT_GENERIC: without --profile the format is undecided.
        r = invoke("download", "--connect", connect[3], "--sysid", 2, "-o", tmp_path / "x.plan")
        assert_exit(r, 2)
        assert "vehicle 2 reports generic" in r.stderr and "--profile" in r.stderr
    want = read_plan(case1 / "uav2.plan")
    for got in (read_plan(got_plan), read_waypoints(got_wp)):
        assert first_difference(want.items, got.items) is None
        assert got.home == pytest.approx(want.home)
    assert read_plan(got_plan).autopilot == "ardupilot"
    assert not (tmp_path / "x.plan").exists()


def test_start_sets_the_first_coordinated_item_and_starts_all_together(case1):
    trio, connect = udp_trio()
    with trio as peers:
        assert_exit(invoke("upload", case1, *connect, "-q"), 0)
        r = invoke("start", case1, *connect, "--json")
        assert_exit(r, 0)
        out = as_json(r)
        assert out["ok"] and out["commanded"]
        assert out["sent_skew_ms"] is not None and out["sent_skew_ms"] >= 0
        assert out["ack_skew_ms"] is not None and out["ack_skew_ms"] >= 0
        for row, peer in zip(out["vehicles"], peers):
            assert row["result"] == "ACCEPTED" and row["start_seq"] == 2 and row["attempts"] == 1
            assert row["ack_ms"] >= row["sent_ms"]
            # the first leg's DO_CHANGE_SPEED (MAVSDK's callback may come after the ack)
            assert peer.wait_for(lambda p: p.current and p.current[-1] == 2, 5.0), peer.current
            starts = [c for c in peer.commands if c[1] == 300]
            assert len(starts) == 1 and starts[0][2][:2] == [0.0, 0.0]  # ArduPilot: first/last item 0
        t = [next(c[0] for c in p.commands if c[1] == 300) for p in peers]
        assert max(t) - min(t) < 0.5  # the same instant, loosely: within the lead time
        r = invoke("start", case1, *connect)
        assert_exit(r, 0)
        assert "MAV_CMD_MISSION_START sent to 3 vehicles within" in r.stdout


def test_start_refuses_when_a_vehicle_holds_another_mission(paper_plans):
    trio, connect = udp_trio()
    with trio as peers:
        assert_exit(invoke("upload", paper_plans[1].dir, *connect, "-q"), 0)
        r = invoke("start", paper_plans[2].dir, *connect, "--json")
        assert_exit(r, 1)
        out = as_json(r)
        assert not out["commanded"]
        assert "no vehicle was started" in r.stderr and "holds another mission" in r.stderr
        assert all(c[1] != 300 for p in peers for c in p.commands)


def test_backend_mavsdk_uploads_and_verifies(case1):
    trio, connect = udp_trio()
    with trio as peers:
        r = invoke("upload", case1, *connect, "--backend", "mavsdk", "--json")
        assert_exit(r, 0)
        out = as_json(r)
        assert out["backend"] == "mavsdk" and out["ok"]
        for row, peer in zip(out["vehicles"], peers):
            assert row["verified"]
            assert_vehicle_holds(peer, uav_items(case1, row["uav"]))
        r = invoke("upload", case1, *connect, "--backend", "mavsdk", "--signing-key", PASSPHRASE)
        assert_exit(r, 2)
        assert "not available with --backend mavsdk" in r.stderr


def test_backend_mavsdk_names_an_absent_vehicle(case1):
    port = free_udp_port()
    with MavsdkAutopilot(1, f"udpin://{LOCAL}:{port}"):
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--backend", "mavsdk",
                   "--discover-timeout", 1.0, "--only", "uav1,uav2", "--json")
    assert_exit(r, 1)
    rows = as_json(r)["vehicles"]
    assert rows[0]["verified"] and not rows[1]["verified"]
    assert "vehicle 2: MAVSDK found no system 2" in rows[1]["error"]


# ------------------------------------------------------------------ bad input, runtime failure

@pytest.mark.parametrize("conn, fragments", [
    ("udp-out:127.0.0.1:14550", ["unknown connection string", "udpin:HOST:PORT", "tcp:HOST:PORT"]),
    ("127.0.0.1:14550", ["say udpin:127.0.0.1:14550 to listen or udpout:127.0.0.1:14550 to send"]),
    ("udpout:127.0.0.1:99999", ["port '99999' is not a number 1..65535"]),
    ("/dev/ttyNOPE0:57600", ["no serial device /dev/ttyNOPE0", "plugged in"]),
    ("/dev/ttyNOPE0:fast", ["baud rate 'fast' is not a positive integer"]),
    ("COM7:57600", ["no serial port COM7"]),
])
def test_bad_connection_string_is_exit_2(case1, conn, fragments):
    r = invoke("upload", case1, "--connect", conn)
    assert_exit(r, 2)
    assert r.stdout == ""
    for f in fragments:
        assert f in r.stderr, f"{f!r} not in {r.stderr}"


def test_plan_dir_without_missions_is_exit_2(paper_plans, tmp_path):
    sc = resolve(load_scenario(MISSIONS / "paper-case1.toml"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        p = plan(sc, generations=5)
    d = tmp_path / "bare"
    write_plan_dir(p, d, images=False, missions=False)
    for cmd in ("upload", "start"):
        r = invoke(cmd, d, "--connect", "udpout:127.0.0.1:14550")
        assert_exit(r, 2)
        assert "the plan has no missions" in r.stderr and f"uavmission export {d}" in r.stderr
    r = invoke("upload", tmp_path / "nothing-here", "--connect", "udpout:127.0.0.1:14550")
    assert_exit(r, 2)
    assert "no such plan directory" in r.stderr
    r = invoke("upload", paper_plans[1].dir, "--connect", "udpout:127.0.0.1:14550", "--only", "uav9")
    assert_exit(r, 2)
    assert "--only uav9: no such UAV" in r.stderr and "uav1 (sysid 1)" in r.stderr


def test_refused_tcp_connection_is_exit_1(case1):
    port = free_tcp_port()  # nobody listens
    r = invoke("upload", case1, "--connect", f"tcp:{LOCAL}:{port}")
    assert_exit(r, 1)
    assert f"tcp:{LOCAL}:{port}: cannot open the connection" in r.stderr


@pytest.mark.parametrize("text, kind, mavsdk_url", [
    ("udpin:0.0.0.0:14550", "udpin", "udpin://0.0.0.0:14550"),
    ("udp:127.0.0.1:14550", "udpin", "udpin://127.0.0.1:14550"),
    ("udpout:10.0.0.2:14551", "udpout", "udpout://10.0.0.2:14551"),
    ("tcp:127.0.0.1:5760", "tcp", "tcpout://127.0.0.1:5760"),
    ("tcpin:0.0.0.0:5760", "tcpin", "tcpin://0.0.0.0:5760"),
])
def test_connection_strings(text, kind, mavsdk_url):
    ep = parse_connection(text)
    assert ep.kind == kind and ep.mavsdk_url == mavsdk_url and str(ep) == text


def test_connection_errors_are_input_errors():
    with pytest.raises(ConnectionStringError) as ei:
        parse_connection("bogus")
    assert isinstance(ei.value, ValueError) and isinstance(ei.value, InputError)
    with pytest.raises(SerialDeviceError) as ei:
        parse_connection("/dev/ttyNOPE1")
    assert isinstance(ei.value, FileNotFoundError) and isinstance(ei.value, InputError)


# ------------------------------------------------------------------ MAVSDK's reading of the .plan files

def test_import_qgc_plan_reads_our_plan_files_as_we_do(case1):
    """MAVSDK's QGroundControl importer and uavmission's reader agree on
    every item of the exported .plan (MAVSDK adds ArduPilot's home itself)."""
    text = (case1 / "uav1.plan").read_text()
    ours = read_plan(case1 / "uav1.plan")
    got = import_qgc_plan(text)  # firmwareType 3: ArduPilot, home inserted as item 0
    assert len(got) == len(ours.items) == 12
    assert got[0].command == 16 and got[0].frame == 5  # MAV_FRAME_GLOBAL_INT, ours is 0 (GLOBAL)
    assert (got[0].lat_deg, got[0].lon_deg, got[0].alt_m) == pytest.approx(ours.home)
    assert first_difference(ours.items, got, skip_seq0=True) is None
    generic = import_qgc_plan(text, autopilot="generic")
    assert first_difference(ours.items[1:], generic) is None


# ------------------------------------------------------------------ resends and waits

def test_lost_item_is_resent_by_the_ground_station(case1):
    """The vehicle loses item 4 and would not ask again for 30 s: the GCS
    resends it after --item-timeout, as the specification says."""
    port = free_udp_port()
    b = VehicleBehaviour(drop_item_once=4)
    with PymavlinkVehicle(2, port, behaviour=b, item_timeout_s=30.0) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2", "--attempts", 1,
                   "--json")
        assert_exit(r, 0)
        row = as_json(r)["vehicles"][0]
        assert row["verified"] and row["resends"] >= 1
        assert [m.seq for m in v.items if m.mission_type == 0] == list(range(12))


def test_upload_waits_for_a_vehicle_that_re_requests_slowly(case1):
    """The vehicle's request for item 5 is lost and it asks again only after
    2 s (ArduPilot re-requests about once a second, up to 8 s): longer than
    the 1.5 s the upload used to wait, within the 8 s it waits now."""
    port = free_udp_port()
    b = VehicleBehaviour(withhold_request=5)
    with PymavlinkVehicle(2, port, behaviour=b, item_timeout_s=2.0) as v:
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2", "--attempts", 1,
                   "--json")
        assert_exit(r, 0)
        assert as_json(r)["vehicles"][0]["verified"]
        assert [m.seq for m in v.items if m.mission_type == 0] == list(range(12))
    assert ProtocolTiming().upload_item_wait_s >= 8.0


# ------------------------------------------------------------------ cancelling (Ctrl-C)

def test_interrupt_in_one_upload_cancels_every_transfer_at_once(case1):
    """A KeyboardInterrupt in uav1's progress callback ends upload_fleet at
    once, not after the silent uav2's timeouts (3 × 6 × 1.5 s with the
    default timing); both vehicles are sent MISSION_ACK(OPERATION_CANCELLED)."""
    from uavmission.link.fleet import load_plan_missions, upload_fleet
    from uavmission.link.transport import LinkGroup

    p1, p2 = free_udp_port(), free_udp_port()
    missions = load_plan_missions(case1, only=["uav1", "uav2"])

    def progress(uav, stage, done, total):
        if uav == "uav1" and stage == "upload" and done >= 3:
            assert wait_until(lambda: v2.mission_types, 10.0)  # uav2's upload is under way too
            raise KeyboardInterrupt

    with PymavlinkVehicle(1, p1) as v1, PymavlinkVehicle(2, p2, behaviour=VehicleBehaviour(silent=True)) as v2:
        with LinkGroup.open([f"udpout:{LOCAL}:{p1}", f"udpout:{LOCAL}:{p2}"]) as group:
            t0 = time.monotonic()
            with pytest.raises(KeyboardInterrupt):
                upload_fleet(group, missions, progress=progress)
            elapsed = time.monotonic() - t0
            assert wait_until(lambda: 15 in v1.acks_received and 15 in v2.acks_received, 3.0), \
                (v1.acks_received, v2.acks_received)
    assert elapsed < 10.0  # the silent vehicle alone would hold it for 27 s
    assert len(v1.items) < 12 and v1.mission == []  # uav1's upload was cut short


def test_ctrl_c_during_upload_exits_130_promptly_and_cancels(case1):
    """SIGINT into an upload to a silent vehicle (once its MISSION_COUNT
    arrived): exit code 130 at once (not after the 27 s of timeouts), and the
    vehicle is told the transfer is cancelled."""
    port = free_udp_port()
    main = threading.main_thread().ident
    with PymavlinkVehicle(2, port, behaviour=VehicleBehaviour(silent=True)) as v:
        sent = []

        def interrupt():
            if wait_until(lambda: v.mission_types, 10.0):
                sent.append(time.monotonic())
                signal.pthread_kill(main, signal.SIGINT)

        timer = threading.Thread(target=interrupt, daemon=True)
        timer.start()
        try:
            r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2", "-q")
        finally:
            timer.join()
        assert sent, "the upload never began"
        elapsed = time.monotonic() - sent[0]
        assert r.exit_code == 130, (r.exit_code, r.stderr)
        assert "interrupted" in r.stderr
        assert wait_until(lambda: 15 in v.acks_received, 3.0), v.acks_received
    assert elapsed < 10.0


def test_closing_a_link_wakes_its_waiters():
    port = free_udp_port()
    with PymavlinkVehicle(7, port, behaviour=VehicleBehaviour(silent=True)):
        link = Link(f"udpout:{LOCAL}:{port}").open()
        try:
            v = link.vehicle(link.wait_vehicle(7, 3.0))
            got = []

            def wait():
                try:
                    v.recv(Match(("MISSION_ACK",)), 60.0)
                except Exception as exc:  # noqa: BLE001 - what the waiter sees
                    got.append(exc)

            th = threading.Thread(target=wait)
            th.start()
            time.sleep(0.1)
        finally:
            link.close()
        th.join(timeout=10.0)
        assert not th.is_alive(), "the waiter was not woken by close()"
    assert got and isinstance(got[0], UavMissionError) and "closed" in str(got[0])


# ------------------------------------------------------------------ failed links

def test_tcpin_peer_disconnect_fails_the_link():
    """A peer that connects to a tcpin link and hangs up is detected (pymavlink
    returns b'' at EOF without saying so); waiters are woken with the error."""
    from pymavlink.dialects.v20 import ardupilotmega

    port = free_tcp_port()
    with Link(f"tcpin:{LOCAL}:{port}") as link:
        mav = ardupilotmega.MAVLink(None, srcSystem=4, srcComponent=1)
        with socket.create_connection((LOCAL, port), timeout=3.0) as s:
            s.sendall(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav))
            assert link.wait_vehicle(4, 3.0) is not None
            v = link.vehicle(4)
        # the peer has hung up
        assert wait_until(lambda: link.error is not None, 5.0), "EOF not detected"
        assert "connection closed by the other side" in str(link.error)
        with pytest.raises(UavMissionError, match="closed by the other side"):
            v.recv(Match(("MISSION_ACK",)), 5.0)
        reader = [t for t in threading.enumerate() if t.name.startswith("uavmission-link-reader") and
                  f"tcpin:{LOCAL}:{port}" in t.name]
        assert all(wait_until(lambda t=t: not t.is_alive(), 3.0) for t in reader)  # not spinning on


def _hang_up_after_first_bytes(server: socket.socket, done: threading.Event) -> None:
    conn, _ = server.accept()
    conn.recv(100)  # the link's first heartbeat
    conn.close()
    done.set()


def test_a_failed_first_link_does_not_hide_a_vehicle_on_the_second(case1):
    from uavmission.link.fleet import load_plan_missions, upload_fleet
    from uavmission.link.transport import LinkGroup

    udp = free_udp_port()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server, \
            MavsdkAutopilot(2, f"udpin://{LOCAL}:{udp}") as peer:
        server.bind((LOCAL, 0))
        server.listen(1)
        tcp = server.getsockname()[1]
        hung_up = threading.Event()
        threading.Thread(target=_hang_up_after_first_bytes, args=(server, hung_up), daemon=True).start()
        with LinkGroup.open([f"tcp:{LOCAL}:{tcp}", f"udpout:{LOCAL}:{udp}"]) as group:
            assert hung_up.wait(3.0)
            assert wait_until(lambda: group.links[0].error is not None, 5.0)
            result = upload_fleet(group, load_plan_missions(case1, only=["uav2"]))
            assert result.ok, result.rows
            assert result.rows[0].link == f"udpout:{LOCAL}:{udp}"
            assert_vehicle_holds(peer, uav_items(case1, "uav2"))
            # Every link failed: an error at once naming the links and why.
            group.links[1].close()
            t0 = time.monotonic()
            with pytest.raises(UavMissionError) as ei:
                group.vehicle(2, 30.0)
            assert time.monotonic() - t0 < 5.0
            text = str(ei.value)
            assert "vehicle 2: cannot be reached, every link failed" in text
            assert f"tcp:{LOCAL}:{tcp}: connection closed by the other side" in text
            assert f"udpout:{LOCAL}:{udp}: the link was closed" in text


def test_open_closes_the_socket_when_the_first_heartbeat_fails(monkeypatch):
    from uavmission.errors import LinkError

    def boom(self):
        raise LinkError("test: cannot send")

    monkeypatch.setattr(Link, "_send_heartbeat", boom)
    port = free_udp_port()
    with pytest.raises(LinkError, match="cannot send"):
        Link(f"udpin:{LOCAL}:{port}").open()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOCAL, port))  # EADDRINUSE if the link's socket leaked


# ------------------------------------------------------------------ files, imports, bad input

def test_download_output_is_written_atomically(tmp_path, monkeypatch):
    from uavmission.cli.download import write_text_atomically

    out = tmp_path / "got.plan"
    write_text_atomically(out, "first")
    mask = os.umask(0)
    os.umask(mask)
    assert out.read_text() == "first" and (out.stat().st_mode & 0o777) == 0o666 & ~mask
    assert sorted(q.name for q in tmp_path.iterdir()) == ["got.plan"]

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_text_atomically(out, "second")
    assert out.read_text() == "first"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["got.plan"]  # no temporary file left


def test_cli_modules_import_on_their_own():
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    for args in (["-m", "uavmission.cli.main", "--help"], ["-c", "import uavmission.cli.upload"],
                 ["-c", "import uavmission.cli.download, uavmission.cli.start"]):
        r = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=60)
        assert r.returncode == 0, (args, r.stderr)
    assert "upload" in subprocess.run([sys.executable, "-m", "uavmission.cli.main", "--help"], capture_output=True,
                                      text=True, env=env, timeout=60).stdout


def test_manifest_files_not_an_object_is_exit_2(case1, tmp_path):
    d = tmp_path / "plan"
    shutil.copytree(case1, d)
    doc = json.loads((d / "plan.json").read_text())
    doc["missions"]["uavs"][1]["files"] = "uav2.plan"
    (d / "plan.json").write_text(json.dumps(doc))
    r = invoke("upload", d, "--connect", "udpout:127.0.0.1:14550")
    assert_exit(r, 2)
    assert "missions.uavs[1].files = 'uav2.plan': expected an object" in r.stderr


def test_a_bad_mission_in_a_row_is_bad_input(case1):
    """A mission that cannot be sent (items out of order) is that row's error,
    marked bad input: the command's exit code is 2."""
    import dataclasses

    from uavmission.link.fleet import load_plan_missions, upload_fleet
    from uavmission.link.transport import LinkGroup

    m = load_plan_missions(case1, only=["uav2"])[0]
    items = list(m.items)
    items[3], items[4] = items[4], items[3]
    bad = dataclasses.replace(m, items=tuple(items))
    port = free_udp_port()
    with PymavlinkVehicle(2, port), LinkGroup.open([f"udpout:{LOCAL}:{port}"]) as group:
        result = upload_fleet(group, [bad])
    row = result.rows[0]
    assert not row.verified and row.bad_input and result.bad_input
    assert "vehicle 2" in row.error and "items must be numbered" in row.error


# ------------------------------------------------------------------ hardening: checked before the first byte

@pytest.mark.parametrize("change, fragment", [
    (dict(command=70000), "command 70000 does not fit MAVLink's uint16 (0..65535)"),
    (dict(param2=1e39), "param2 1e+39 does not fit MAVLink's float32"),
    (dict(frame=300), "frame 300 does not fit MAVLink's uint8 (0..255)"),
])
def test_an_item_that_does_not_fit_the_wire_is_refused_before_mission_count(case1, change, fragment):
    import dataclasses

    from uavmission.link.fleet import load_plan_missions, upload_fleet
    from uavmission.link.transport import LinkGroup

    m = load_plan_missions(case1, only=["uav2"])[0]
    items = list(m.items)
    items[4] = dataclasses.replace(items[4], **change)
    port = free_udp_port()
    with PymavlinkVehicle(2, port) as v, LinkGroup.open([f"udpout:{LOCAL}:{port}"]) as group:
        result = upload_fleet(group, [dataclasses.replace(m, items=tuple(items))])
        row = result.rows[0]
        assert not row.verified and row.bad_input
        assert "mission item 4" in row.error and fragment in row.error and "nothing was sent" in row.error
        assert "MISSION_COUNT" not in v.received_types


@pytest.mark.parametrize("option, value, fragment", [
    ("--discover-timeout", "nan", "not a finite number"), ("--item-timeout", "nan", "not a finite number"),
    ("--lead", "nan", "not a finite number"), ("--timeout", "inf", "not in the range"),
    ("--confirm-timeout", "nan", "not a finite number")])
def test_a_numeric_option_must_be_finite(case1, option, value, fragment):
    cmd = "start" if option in ("--lead", "--confirm-timeout") else "upload"
    r = invoke(cmd, case1, "--connect", "udpout:127.0.0.1:14550", option, value)
    assert_exit(r, 2)
    assert f"Invalid value for '{option}'" in r.stderr and fragment in r.stderr


def test_a_host_name_that_does_not_resolve_says_so(case1, monkeypatch):
    import socket as socket_module

    real = socket_module.getaddrinfo

    def fake(host, *args, **kw):
        if host == "gcs-radio.invalid":
            raise socket_module.gaierror(socket_module.EAI_NONAME, "Name or service not known")
        return real(host, *args, **kw)

    monkeypatch.setattr(socket_module, "getaddrinfo", fake)
    r = invoke("upload", case1, "--connect", "udpout:gcs-radio.invalid:14550", "--discover-timeout", 0.5)
    assert_exit(r, 2)
    assert "cannot resolve the host name 'gcs-radio.invalid' (DNS: Name or service not known)" in r.stderr
    assert "HEARTBEAT" not in r.stderr


def test_upload_refuses_a_plan_file_swapped_in_from_another_uav(case1, tmp_path):
    d = tmp_path / "plan"
    shutil.copytree(case1, d)
    shutil.copy(d / "uav1.plan", d / "uav2.plan")
    r = invoke("upload", d, "--connect", "udpout:127.0.0.1:14550")
    assert_exit(r, 2)
    assert "uav2.plan: its home" in r.stderr and "is not uav2's" in r.stderr
    assert "it is uav1's mission (copied over?)" in r.stderr
