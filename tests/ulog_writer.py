"""A small PX4 ULog writer for the tests, to the documented file format
(https://docs.px4.io/main/en/dev_log/ulog_file_format.html): the 16-byte header
(magic ``ULog\\x01\\x12\\x35``, version 1, uint64 start time in µs), then messages
of a 3-byte header (uint16 ``msg_size`` of the payload, uint8 ``msg_type``):
'B' flag bits (first), 'F' formats, 'I' info, 'P' initial parameters, then the
data section: 'A' add-logged (subscriptions), 'D' data and 'S' sync.

The topics are PX4's message definitions, field names and types as in PX4-Autopilot's
``msg/`` (uORB types → ULog types: float32 → float, float64 → double, …):

* ``VEHICLE_GLOBAL_POSITION``: ``msg/versioned/VehicleGlobalPosition.msg`` (PX4 main);
* ``VEHICLE_GLOBAL_POSITION_V1_10``: the older ``msg/vehicle_global_position.msg``, with
  ``time_utc_usec`` and ``vel_n``/``vel_e``/``vel_d`` (removed in later releases);
* ``SENSOR_GPS``: ``msg/SensorGps.msg`` (``# TOPICS sensor_gps vehicle_gps_position``);
* ``AIRSPEED_VALIDATED``: ``msg/AirspeedValidated.msg``;
* ``MISSION_RESULT``: ``msg/MissionResult.msg``.

As PX4's uORB generator does, the fields of a logged format are ordered by size (largest
first, stable), padded to 8 bytes with ``uint8_t[k] _padding0``; a data message leaves the
trailing padding out (the format document allows it, pyulog expects it).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
SYNC_MAGIC = bytes([0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12])

# uORB type: (ULog type, struct code, size)
_TYPES = {
    "uint64": ("uint64_t", "Q", 8), "int64": ("int64_t", "q", 8), "float64": ("double", "d", 8),
    "uint32": ("uint32_t", "I", 4), "int32": ("int32_t", "i", 4), "float32": ("float", "f", 4),
    "uint16": ("uint16_t", "H", 2), "int16": ("int16_t", "h", 2),
    "uint8": ("uint8_t", "B", 1), "int8": ("int8_t", "b", 1), "bool": ("bool", "?", 1),
}


@dataclass(frozen=True)
class Topic:
    name: str
    fields: tuple[tuple[str, str], ...]  # (uORB type, name) in the .msg's order

    def logged(self) -> list[tuple[str, str]]:
        return sorted(self.fields, key=lambda f: _TYPES[f[0]][2], reverse=True)

    def format_text(self) -> str:
        fs = self.logged()
        size = sum(_TYPES[t][2] for t, _ in fs)
        text = "".join(f"{_TYPES[t][0]} {n};" for t, n in fs)
        if size % 8:
            text += f"uint8_t[{8 - size % 8}] _padding0;"
        return f"{self.name}:{text}"

    def pack(self, row: dict) -> bytes:
        fs = self.logged()
        code = "<" + "".join(_TYPES[t][1] for t, _ in fs)
        vals = []
        for t, n in fs:
            v = row.get(n, 0)
            vals.append(bool(v) if t == "bool" else (float(v) if t.startswith("float") else int(v)))
        return struct.pack(code, *vals)


def _topic(name: str, spec: str) -> Topic:
    return Topic(name, tuple(tuple(f.split()) for f in spec.strip().splitlines()))


VEHICLE_GLOBAL_POSITION = _topic("vehicle_global_position", """
uint64 timestamp
uint64 timestamp_sample
float64 lat
float64 lon
float32 alt
float32 alt_ellipsoid
bool lat_lon_valid
bool alt_valid
float32 delta_alt
float32 delta_terrain
uint8 lat_lon_reset_counter
uint8 alt_reset_counter
uint8 terrain_reset_counter
float32 eph
float32 epv
float32 terrain_alt
bool terrain_alt_valid
bool dead_reckoning
""")

VEHICLE_GLOBAL_POSITION_V1_10 = _topic("vehicle_global_position", """
uint64 timestamp
uint64 time_utc_usec
float64 lat
float64 lon
float32 alt
float32 vel_n
float32 vel_e
float32 vel_d
float32 yaw
float32 eph
float32 epv
float32 terrain_alt
bool terrain_alt_valid
bool dead_reckoning
float32 pressure_alt
""")


def sensor_gps(name: str = "vehicle_gps_position") -> Topic:
    return _topic(name, """
uint64 timestamp
uint64 timestamp_sample
uint32 device_id
float64 latitude_deg
float64 longitude_deg
float64 altitude_msl_m
float64 altitude_ellipsoid_m
float32 s_variance_m_s
float32 c_variance_rad
uint8 fix_type
float32 eph
float32 epv
float32 hdop
float32 vdop
int32 noise_per_ms
uint16 automatic_gain_control
uint8 jamming_state
int32 jamming_indicator
uint8 spoofing_state
uint8 authentication_state
float32 vel_m_s
float32 vel_n_m_s
float32 vel_e_m_s
float32 vel_d_m_s
float32 cog_rad
bool vel_ned_valid
int32 timestamp_time_relative
uint64 time_utc_usec
uint8 satellites_used
uint32 system_error
float32 heading
float32 heading_offset
float32 heading_accuracy
float32 rtcm_injection_rate
uint8 selected_rtcm_instance
bool rtcm_crc_failed
uint8 rtcm_msg_used
float32 antenna_offset_x
float32 antenna_offset_y
float32 antenna_offset_z
""")


SENSOR_GPS = sensor_gps()

AIRSPEED_VALIDATED = _topic("airspeed_validated", """
uint64 timestamp
float32 indicated_airspeed_m_s
float32 calibrated_airspeed_m_s
float32 true_airspeed_m_s
float32 calibrated_ground_minus_wind_m_s
float32 cal_airspeed_synth_m_s
int8 airspeed_source
float32 airspeed_derivative_filtered
float32 throttle_filtered
float32 pitch_filtered
""")

MISSION_RESULT = _topic("mission_result", """
uint64 timestamp
uint16 mission_update_counter
uint16 geofence_update_counter
uint64 home_position_counter
int32 seq_reached
uint16 seq_current
uint16 seq_total
bool valid
bool warning
bool finished
bool failure
bool item_do_jump_changed
uint16 item_changed_index
uint16 item_do_jump_remaining
uint8 execution_mode
""")


def _msg(typ: str, payload: bytes) -> bytes:
    assert len(payload) < 65536
    return struct.pack("<HB", len(payload), ord(typ)) + payload


def _key_value(ulog_type: str, name: str, value: bytes) -> bytes:
    key = f"{ulog_type} {name}".encode()
    return bytes([len(key)]) + key + value


def ulog_bytes(*, start_us: int, topics: list[tuple[Topic, dict[str, np.ndarray]]],
               info: dict[str, str] | None = None, params: dict[str, int | float] | None = None,
               sync_every: int = 50) -> bytes:
    """A ULog file's bytes: ``topics`` are (topic, rows) with rows ``{field: (n,) values}``
    (``timestamp`` required; a scalar holds for every row; missing fields are 0); the data messages of all topics in time
    order, a sync message every ``sync_every`` of them.  ``params``: int → int32_t, float → float."""
    out = [MAGIC, b"\x01", struct.pack("<Q", start_us)]
    out.append(_msg("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0)))
    for topic, _ in topics:
        out.append(_msg("F", topic.format_text().encode()))
    for k, v in (info or {}).items():
        b = v.encode()
        out.append(_msg("I", _key_value(f"char[{len(b)}]", k, b)))
    for k, v in (params or {}).items():
        if isinstance(v, int):
            out.append(_msg("P", _key_value("int32_t", k, struct.pack("<i", v))))
        else:
            out.append(_msg("P", _key_value("float", k, struct.pack("<f", v))))
    data: list[tuple[int, int, bytes]] = []
    for msg_id, (topic, rows) in enumerate(topics):
        out.append(_msg("A", struct.pack("<BH", 0, msg_id) + topic.name.encode()))
        n = len(rows["timestamp"])
        full = _logged_size(topic)
        for i in range(n):
            packed = topic.pack({k: (v[i] if np.ndim(v) else v) for k, v in rows.items()})
            data.append((int(rows["timestamp"][i]), msg_id, _msg("D", struct.pack("<H", msg_id) + packed[:full])))
    data.sort(key=lambda x: (x[0], x[1]))
    for i, (_, _, b) in enumerate(data):
        if sync_every and i % sync_every == 0:
            out.append(_msg("S", SYNC_MAGIC))
        out.append(b)
    return b"".join(out)


def _logged_size(topic: Topic) -> int:
    return sum(_TYPES[t][2] for t, _ in topic.fields)


def write_ulog(path: Path, **kw) -> Path:
    path.write_bytes(ulog_bytes(**kw))
    return path
