"""``uavmission upload / download / start`` against real MAVLink peers on loopback.

The vehicles are MAVSDK autopilots (``mavsdk`` 4.x, ``MissionRawServer``),
one per system id, and for what MAVSDK cannot be made to do (NACK, stay
silent, ask twice, check signatures) small pymavlink vehicles
(``tests/mavlink_peers.py``).  What lands is checked on the vehicle side too,
not only by the ground station's own download.
"""

from __future__ import annotations

import hashlib
import json
import time
import warnings
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from mavlink_peers import (LossyUdpProxy, MavsdkAutopilot, PymavlinkVehicle, VehicleBehaviour, free_tcp_port,
                           free_udp_port, import_qgc_plan)
from uavmission.cli.main import cli
from uavmission.errors import InputError, UavMissionError
from uavmission.formats import read_mission_file, read_plan, read_waypoints
from uavmission.link import (ConnectionStringError, LinkTimeout, ProtocolTiming, SerialDeviceError, parse_connection,
                             parse_signing_key, passphrase_to_key)
from uavmission.link.mission_protocol import MISSION_RESULT_NAMES, mission_result_message
from uavmission.link.transport import Link, Match
from uavmission.mission import first_difference
from uavmission.output import write_plan_dir
from uavmission.planner import plan
from uavmission.scenario import load_scenario, resolve

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
LOCAL = "127.0.0.1"


def invoke(*args) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def as_json(r: Result) -> dict:
    assert r.stdout.strip(), f"no stdout (exit {r.exit_code}):\n{r.stderr}"
    return json.loads(r.stdout)


def assert_exit(r: Result, code: int) -> None:
    assert r.exit_code == code, f"exit {r.exit_code}, expected {code}\nstdout:\n{r.stdout}\nstderr:\n{r.stderr}"
    assert isinstance(r.exception, SystemExit) or (code == 0 and r.exception is None), repr(r.exception)
    assert "Traceback" not in r.stderr


def uav_items(plan_dir: Path, name: str):
    doc = json.loads((plan_dir / "plan.json").read_text())
    u = next(u for u in doc["missions"]["uavs"] if u["name"] == name)
    return read_mission_file(plan_dir / u["files"]["plan"], autopilot=u["autopilot"]).items


def assert_vehicle_holds(peer: MavsdkAutopilot, items) -> None:
    """The vehicle side received exactly ``items`` (what MAVSDK's server stored)."""
    assert peer.wait_for(lambda p: p.uploads, 2.0), f"vehicle {peer.sysid} got no mission"
    assert peer.uploads[-1].result == "SUCCESS", peer.uploads[-1].result
    diff = first_difference(items, peer.last_mission())
    assert diff is None, f"vehicle {peer.sysid}: {diff}"


@contextmanager
def mavsdk_autopilots(urls: list[str], first_sysid: int = 1):
    with ExitStack() as stack:
        yield [stack.enter_context(MavsdkAutopilot(first_sysid + k, url)) for k, url in enumerate(urls)]


@pytest.fixture(scope="module")
def paper_plans(tmp_path_factory) -> dict[int, Path]:
    """Plan directories of the four paper cases (full runs, ~1 s each)."""
    out = {}
    for k in (1, 2, 3, 4):
        sc = resolve(load_scenario(MISSIONS / f"paper-case{k}.toml"))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = plan(sc)
        d = tmp_path_factory.mktemp(f"paper-case{k}") / "plan"
        write_plan_dir(p, d, images=False)
        out[k] = d
    return out


@pytest.fixture
def case1(paper_plans) -> Path:
    return paper_plans[1]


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
        for k, plan_dir in paper_plans.items():
            r = invoke("upload", plan_dir, "--connect", f"udpin:{LOCAL}:{port}", "--json")
            assert_exit(r, 0)
            out = as_json(r)
            assert out["ok"] is True
            assert [v["uav"] for v in out["vehicles"]] == ["uav1", "uav2", "uav3"]
            for v, peer in zip(out["vehicles"], peers):
                assert v["verified"] and v["error"] is None and v["sysid"] == peer.sysid
                items = uav_items(plan_dir, v["uav"])
                assert v["items"] == len(items) == 11
                assert_vehicle_holds(peer, items)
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
        assert (uav, sysid, items, verified, link) == ("uav2", "2", "11", "yes", connect[3])
        assert "1 of 1 vehicles hold their planned mission" in r.stdout
        assert not peers[0].uploads and not peers[2].uploads
        assert_vehicle_holds(peers[1], uav_items(case1, "uav2"))


def test_lossy_link_uploads_land_intact(case1):
    """Through a hub dropping 20 % of datagrams both ways, duplicating and
    reordering some, all three uploads land and are verified."""
    ports = [free_udp_port() for _ in range(3)]
    with mavsdk_autopilots([f"udpin://{LOCAL}:{p}" for p in ports]) as peers, \
            LossyUdpProxy(ports, drop=0.2, duplicate=0.05, reorder=0.1, seed=7) as proxy:
        timing = ProtocolTiming(retries=8)  # patience for MAVSDK's 5 requests 0.5 s apart
        t0 = time.monotonic()
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{proxy.port}", "--retries", timing.retries,
                   "--json")
        elapsed = time.monotonic() - t0
        assert_exit(r, 0)
        for row, peer in zip(as_json(r)["vehicles"], peers):
            assert row["verified"], row
            assert_vehicle_holds(peer, uav_items(case1, row["uav"]))
        assert proxy.dropped > 20 and proxy.duplicated > 0 and proxy.reordered > 0
        bound = 5.0 + 2 * timing.attempts * timing.worst_case_s(11)  # discovery + upload and download, all attempts
        assert elapsed < bound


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
    (4, None, ["vehicle 2 has no room for the mission", "refused 11 items", "MAV_MISSION_NO_SPACE"]),
    (8, 10, ["vehicle 2 refused param3 = 60 of item 10 (NAV_LOITER_UNLIM", "MAV_MISSION_INVALID_PARAM3"]),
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
        assert MISSION_RESULT_NAMES[code] == mav.enums["MAV_MISSION_RESULT"][code].name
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
        assert len(v.item_types) >= 2 * 11
        assert set(v.mission_types) == {0}
        assert first_difference(uav_items(case1, "uav2"), [_item(m) for m in v.mission]) is None


def _item(msg):
    from uavmission.link.mission_protocol import item_from_message

    return item_from_message(msg)


def test_request_out_of_range_is_an_error(case1):
    port = free_udp_port()
    with PymavlinkVehicle(2, port, behaviour=VehicleBehaviour(request_out_of_range=True)):
        r = invoke("upload", case1, "--connect", f"udpout:{LOCAL}:{port}", "--only", "uav2")
    assert_exit(r, 1)
    assert "vehicle 2 requested item 11" in r.stderr and "the mission has 11 items (0..10)" in r.stderr


# ------------------------------------------------------------------ signing

PASSPHRASE = "correct horse battery staple"


def test_signing_key_is_mavproxys_passphrase_hash_or_hex():
    assert passphrase_to_key(PASSPHRASE) == hashlib.sha256(PASSPHRASE.encode("ascii")).digest()
    k = parse_signing_key(PASSPHRASE)
    assert k.key == passphrase_to_key(PASSPHRASE) and k.source == "passphrase"
    hexkey = "00ff" * 16
    h = parse_signing_key(hexkey)
    assert h.key == bytes.fromhex(hexkey) and h.source == "hex"
    assert hexkey not in repr(h) and PASSPHRASE not in repr(k)
    with pytest.raises(InputError, match="empty"):
        parse_signing_key("  ")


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
                   "--signing-key", "not the passphrase", "--discover-timeout", 1.0, "--json")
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
        assert as_json(r)["items"] == 11
        r = invoke("download", "--connect", connect[3], "--sysid", 2, "-o", got_wp, "--profile", "arduplane")
        assert_exit(r, 0)
        assert "vehicle 2: 11 items written to" in r.stdout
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
            assert peer.current[-1] == 2  # the first leg's DO_CHANGE_SPEED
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
        assert_exit(invoke("upload", paper_plans[1], *connect, "-q"), 0)
        r = invoke("start", paper_plans[2], *connect, "--json")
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
    r = invoke("upload", paper_plans[1], "--connect", "udpout:127.0.0.1:14550", "--only", "uav9")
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
    assert len(got) == len(ours.items) == 11
    assert got[0].command == 16 and got[0].frame == 5  # MAV_FRAME_GLOBAL_INT, ours is 0 (GLOBAL)
    assert (got[0].lat_deg, got[0].lon_deg, got[0].alt_m) == pytest.approx(ours.home)
    assert first_difference(ours.items, got, skip_seq0=True) is None
    generic = import_qgc_plan(text, autopilot="generic")
    assert first_difference(ours.items[1:], generic) is None
