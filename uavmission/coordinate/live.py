"""The live coordinator: keep a flying team on its common arrival time.

Run after ``uavmission start``.  For every UAV of the plan a reader thread
takes its telemetry (GLOBAL_POSITION_INT, MISSION_CURRENT,
MISSION_ITEM_REACHED, VFR_HUD) from its own inbox on the link; the main
loop, a few times a second:

1. places each UAV on its schedule (:meth:`UavSchedule.progress`) and
   estimates the wind it meets (:class:`WindEstimator`);
2. chooses the common arrival time: the planned one, moved only as far as a
   UAV that cannot make it needs (every UAV's window of reachable arrivals
   at its speed limits; the team is kept as close as it can be);
3. sends each UAV the MAV_CMD_DO_CHANGE_SPEED that flies it there
   (:meth:`UavSchedule.command`): at once when it starts a new leg (ArduPilot
   takes the mission's own DO_CHANGE_SPEED again at each one), otherwise at
   most once per ``period_s`` and only for a change of at least
   ``min_change_m_s``; each command goes out from a per-UAV worker as a
   COMMAND_LONG and waits for its COMMAND_ACK, so a silent vehicle never
   holds up the others.

Each UAV's speed limits are the plan's, narrowed to those the vehicle itself
reports (its firmware's parameters, read once at the start).  A UAV that
reports nothing for ``lost_after_s`` is named and left; the others
go on.  A UAV's arrival is its closest approach to the target point, from
its GLOBAL_POSITION_INT (interpolated between reports); the moment it
reports the target reached (MISSION_ITEM_REACHED of the target item, or a
current item past it), up to its acceptance radius earlier, is kept beside
it.  The loop ends when every UAV still heard has arrived, on
``deadline_s``, or on Ctrl-C.  Everything seen and sent is logged to a
``.tlog`` (:mod:`.tlog`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import LinkError, LinkTimeout
from ..flight import UniformWind
from ..frame import EnuFrame
from ..link.commands import command_long
from ..link.mission_protocol import ProtocolTiming
from ..link.preflight import vehicle_speed_limits
from ..link.transport import LinkGroup, Match, Vehicle
from ..mavenums import MAV_CMD_DO_CHANGE_SPEED, MAV_RESULT_ACCEPTED, enum_name
from .schedule import SpeedCommand, UavSchedule, WindEstimator
from .tlog import TlogWriter

log = logging.getLogger("uavmission.coordinate")

__all__ = ["CoordinatorSettings", "UavState", "CoordinationResult", "coordinate"]

TELEMETRY = ("GLOBAL_POSITION_INT", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "VFR_HUD", "HEARTBEAT")


@dataclass(frozen=True)
class CoordinatorSettings:
    period_s: float = 1.0          # at most one speed command per UAV per period (a new leg: at once)
    min_change_m_s: float = 0.1    # smaller changes are not sent
    lost_after_s: float = 5.0      # no telemetry for this long: the vehicle is lost
    discover_timeout_s: float = 10.0
    deadline_s: float | None = None  # plan time at which to give up (default: arrival + max(60 s, 50 %))
    command_timeout_s: float = 0.5
    command_retries: int = 2


@dataclass
class UavState:
    """What the coordinator knows of one UAV (updated by its reader thread)."""

    schedule: UavSchedule
    wind: WindEstimator
    watched_since: float | None = None  # monotonic: when its telemetry reader started
    last_heard: float | None = None     # monotonic
    east_m: float | None = None
    north_m: float | None = None
    current_seq: int | None = None
    airspeed_m_s: float = math.nan
    arrived_s: float | None = None      # plan time of the closest approach to the target point
    reached_s: float | None = None      # plan time the vehicle reported the target reached
    closest: tuple[float, float] | None = None      # (distance m, plan time) of the best approach so far
    last_fix: tuple[float, float, float] | None = None  # (plan time, east m, north m) of the last position
    lost: bool = False
    leg_commanded: int | None = None
    last_command: SpeedCommand | None = None
    last_sent_m_s: float | None = None
    last_sent_at: float = -math.inf
    commands: int = 0
    rejected: int = 0
    warned_saturated: bool = False
    in_flight: bool = False             # a command waits for its ACK
    waypoint_times_s: dict[int, float] = field(default_factory=dict)

    @property
    def leg(self) -> int | None:
        return None if self.current_seq is None else self.schedule.leg_of_seq(self.current_seq)


@dataclass(frozen=True)
class CoordinationResult:
    """``arrivals_s``: plan time of each UAV's closest approach to the target point (from its
    GLOBAL_POSITION_INT), what ``spread_s`` is taken over; ``reached_s``: when each reported the
    target reached (MISSION_ITEM_REACHED, up to its acceptance radius early)."""

    arrivals_s: dict[str, float | None]
    reached_s: dict[str, float | None]
    spread_s: float | None
    speed_commands: int
    lost: tuple[str, ...]
    saturated: tuple[str, ...]
    waypoint_times_s: dict[str, dict[int, float]]

    def as_dict(self) -> dict:
        return {"arrivals_s": self.arrivals_s, "reached_s": self.reached_s, "spread_s": self.spread_s,
                "speed_commands": self.speed_commands,
                "lost": list(self.lost), "saturated": list(self.saturated)}


class _Clock:
    """Plan time: seconds since the team's common start."""

    def __init__(self, started_at_utc: float | None):
        self.mono0 = time.monotonic()
        self.utc0 = time.time()
        self.offset_s = None if started_at_utc is None else self.utc0 - started_at_utc

    def now(self, mono: float | None = None) -> float | None:
        if self.offset_s is None:
            return None
        return self.offset_s + ((time.monotonic() if mono is None else mono) - self.mono0)


def _reader(vehicle: Vehicle, state: UavState, lock: threading.Lock, frame: EnuFrame, clock: _Clock,
            tlog: TlogWriter | None, stop: threading.Event) -> None:
    match = Match(TELEMETRY)
    while not stop.is_set():
        try:
            t, msg = vehicle.recv_timed(match, 0.3)
        except LinkTimeout:
            continue
        except LinkError as exc:
            log.warning("%s: %s", state.schedule.name, exc)
            return
        if tlog is not None:
            tlog.write(msg)
        with lock:
            _absorb(state, msg, t, frame, clock)


def _absorb(state: UavState, msg, t: float, frame: EnuFrame, clock: _Clock) -> None:
    kind = msg.get_type()
    state.last_heard = t
    if kind == "GLOBAL_POSITION_INT":
        e, n = frame.horizontal_to_enu(msg.lat * 1e-7, msg.lon * 1e-7)
        state.east_m, state.north_m = float(e), float(n)
        if math.isfinite(state.airspeed_m_s) and msg.hdg != 65535:
            state.wind.update(t, msg.vy / 100.0, msg.vx / 100.0, state.airspeed_m_s, msg.hdg / 100.0)
        _track_approach(state, clock.now(t))
    elif kind == "VFR_HUD":
        state.airspeed_m_s = float(msg.airspeed)
    elif kind == "MISSION_CURRENT":
        state.current_seq = int(msg.seq)
        if state.reached_s is None and state.current_seq > state.schedule.target_seq():
            state.reached_s = clock.now(t)
    elif kind == "MISSION_ITEM_REACHED":
        # The next leg begins now; MISSION_CURRENT, streamed at about 1 Hz, may say so only later.
        state.current_seq = max(state.current_seq or 0, int(msg.seq) + 1)
        k = state.schedule.waypoint_of_seq(int(msg.seq))
        now = clock.now(t)
        if k is not None and now is not None:
            state.waypoint_times_s.setdefault(k, now)
        if int(msg.seq) == state.schedule.target_seq() and state.reached_s is None:
            state.reached_s = now


#: The closest approach is taken once the vehicle is this much farther from the target again.
_RECEDE_M = 10.0


def _track_approach(state: UavState, now: float | None) -> None:
    """Follow the distance to the target point on the final leg and past it; the arrival is the
    closest approach, interpolated on the straight line between two position reports (the
    vehicle is taken to fly straight between them)."""
    if now is None or state.arrived_s is not None or state.east_m is None:
        return
    fix, prev = (now, state.east_m, state.north_m), state.last_fix
    state.last_fix = fix
    leg = state.leg
    if prev is None or leg is None or leg < state.schedule.n_leg - 1:
        return
    tx, ty = (float(v) for v in state.schedule.points_m[-1])
    ax, ay, bx, by = prev[1], prev[2], fix[1], fix[2]
    dx, dy = bx - ax, by - ay
    ll = dx * dx + dy * dy
    f = 0.0 if ll <= 0 else min(max(((tx - ax) * dx + (ty - ay) * dy) / ll, 0.0), 1.0)
    d = math.hypot(ax + f * dx - tx, ay + f * dy - ty)
    if state.closest is None or d < state.closest[0]:
        state.closest = (d, prev[0] + f * (fix[0] - prev[0]))
    d_now = math.hypot(bx - tx, by - ty)
    sch = state.schedule
    # Receding after the target was reached (or after passing within its acceptance radius) ...
    near = state.reached_s is not None or state.closest[0] <= max(sch.acceptance_radius_m, 30.0)
    # ... or, reached, still circling it (a loiter inside the acceptance radius never recedes).
    wait_s = 2.0 * (sch.acceptance_radius_m + _RECEDE_M) / float(sch.leg_ground_speeds_m_s[-1]) + 5.0
    settled = state.reached_s is not None and now > state.reached_s + wait_s
    if (near and d_now > state.closest[0] + _RECEDE_M) or settled:
        state.arrived_s = state.closest[1]


def _window(s: UavState, t_now: float) -> tuple[float, float]:
    """Earliest and latest arrival (plan time) this UAV can still make."""
    return s.schedule.window(t_now, s.east_m, s.north_m, s.leg, s.wind.wind())


def _common_arrival(states: list[UavState], t_now: float) -> float:
    """The planned arrival, moved only as far as the UAVs' reachable windows need."""
    # The plan's common arrival, at the acceptance circles the vehicles report it on.
    planned = float(np.mean([s.schedule.reported_arrival_s() for s in states]))
    active = [s for s in states if s.arrived_s is None and not s.lost and s.east_m is not None and s.leg is not None]
    if not active:
        return planned
    wins = [_window(s, t_now) for s in active]
    lo = max(w[0] for w in wins)
    hi = min(w[1] for w in wins)
    if lo <= hi:
        return min(max(planned, lo), hi)
    return 0.5 * (lo + hi)  # no common time: the middle halves the worst miss


class _Commander:
    """One worker thread per UAV: sends its speed commands and waits for the ACKs."""

    def __init__(self, vehicle: Vehicle, state: UavState, lock: threading.Lock, settings: CoordinatorSettings,
                 tlog: TlogWriter | None):
        self.vehicle, self.state, self.lock, self.settings, self.tlog = vehicle, state, lock, settings, tlog
        self.q: queue.Queue = queue.Queue()
        self.thread = threading.Thread(target=self._run, name=f"coordinate-{state.schedule.name}", daemon=True)
        self.thread.start()

    def submit(self, cmd: SpeedCommand) -> None:
        self.q.put(cmd)

    def close(self) -> None:
        self.q.put(None)
        self.thread.join(timeout=5.0)

    def _run(self) -> None:
        timing = ProtocolTiming(timeout_s=self.settings.command_timeout_s, retries=self.settings.command_retries)
        sch = self.state.schedule
        while True:
            cmd = self.q.get()
            if cmd is None:
                return
            params = [float(sch.speed_type), float(cmd.speed_m_s), -1.0, 0.0]
            self.vehicle.drain()  # a late ACK of the previous command is not this one's
            try:
                outcome = command_long(self.vehicle, MAV_CMD_DO_CHANGE_SPEED, params, timing=timing,
                                       what=f"DO_CHANGE_SPEED {cmd.speed_m_s:.2f} m/s to {sch.name}")
                result = outcome.result
            except LinkError as exc:
                log.warning("%s: %s", sch.name, exc)
                result = None
            with self.lock:
                self.state.in_flight = False
                if result == MAV_RESULT_ACCEPTED:
                    self.state.commands += 1
                elif result is not None:
                    self.state.rejected += 1
                    log.warning("%s: DO_CHANGE_SPEED %.2f m/s was %s", sch.name, cmd.speed_m_s,
                                enum_name("MAV_RESULT", result))


def _decide(s: UavState, t_now: float, mono: float, T: float, settings: CoordinatorSettings) -> SpeedCommand | None:
    """The command to send this UAV now, or None."""
    if s.in_flight or s.arrived_s is not None or s.lost or s.east_m is None or s.leg is None:
        return None
    if s.leg >= s.schedule.n_leg:
        # Past the target item.  With a run-out the vehicle, which took the target as reached up to
        # its acceptance radius early, is still on its way over it: kept on time until it is there.
        if s.schedule.run_out_m <= 0 or s.schedule.progress(s.east_m, s.north_m, s.schedule.n_leg - 1)[0] >= 1.0:
            return None
    cmd = s.schedule.command(t_now, s.east_m, s.north_m, s.leg, s.wind.wind(), arrival_s=T)
    s.last_command = cmd
    new_leg = s.leg_commanded != s.leg
    due = mono - s.last_sent_at >= settings.period_s
    changed = s.last_sent_m_s is None or abs(cmd.speed_m_s - s.last_sent_m_s) >= settings.min_change_m_s
    if not (new_leg or (due and changed)):
        return None
    if cmd.saturated and not s.warned_saturated:
        s.warned_saturated = True
        early, late = s.schedule.window(t_now, s.east_m, s.north_m, s.leg, s.wind.wind())
        log.warning("%s cannot keep the common arrival at %.1f s: within its %s limits %g..%g m/s, in the wind it "
                    "meets (%s), it can arrive between %.1f and %.1f s; it flies at the limit and the others are "
                    "kept as close as they can", s.schedule.name, T, "airspeed" if s.schedule.airspeed else "speed",
                    s.schedule.speed_min_m_s, s.schedule.speed_max_m_s,
                    "calm" if s.wind.wind() is None else s.wind.wind().text(), early, late)
    s.leg_commanded = s.leg
    s.last_sent_m_s = cmd.speed_m_s
    s.last_sent_at = mono
    s.in_flight = True
    return cmd


def _infer_start(states: list[UavState], clock: _Clock) -> None:
    """Without a start time: the team started when, by their progress, the UAVs say it did (the median)."""
    started = []
    for s in states:
        if s.east_m is None or s.leg is None or s.leg >= s.schedule.n_leg:
            continue
        _, t_plan = s.schedule.progress(s.east_m, s.north_m, s.leg)
        started.append(time.monotonic() - t_plan)
    if len(started) * 2 > len(states):  # most of the team is on its way
        mono_start = float(np.median(started))
        clock.offset_s = clock.mono0 - mono_start
        log.info("start inferred from the UAVs' progress: %.1f s ago", time.monotonic() - mono_start)


def _own_limits(s: UavState, vehicle: Vehicle, settings: CoordinatorSettings) -> None:
    """Narrow the schedule's speed limits (the export profile's) to those the
    vehicle reports: a command outside them would only be refused (ArduPlane
    ignores an airspeed outside AIRSPEED_MIN..AIRSPEED_MAX)."""
    sch = s.schedule
    try:
        lo, hi = vehicle_speed_limits(vehicle, timing=ProtocolTiming(timeout_s=settings.command_timeout_s))
    except LinkError as exc:
        log.warning("%s: its speed limits were not read (%s); using the plan's %g..%g m/s", sch.name, exc,
                    sch.speed_min_m_s, sch.speed_max_m_s)
        return
    new_lo = sch.speed_min_m_s if lo is None else max(sch.speed_min_m_s, lo)
    new_hi = sch.speed_max_m_s if hi is None else min(sch.speed_max_m_s, hi)
    if new_lo > new_hi:
        log.warning("%s reports speed limits %s..%s m/s outside the plan's %g..%g m/s; keeping the plan's", sch.name,
                    lo, hi, sch.speed_min_m_s, sch.speed_max_m_s)
        return
    if (new_lo, new_hi) != (sch.speed_min_m_s, sch.speed_max_m_s):
        log.info("%s: speeds within %g..%g m/s, as the vehicle reports", sch.name, new_lo, new_hi)
        s.schedule = dataclasses.replace(sch, speed_min_m_s=new_lo, speed_max_m_s=new_hi)


def coordinate(group: LinkGroup, schedules: list[UavSchedule], frame: EnuFrame, *, planned_wind: UniformWind | None,
               settings: CoordinatorSettings = CoordinatorSettings(), started_at_utc: float | None = None,
               tlog: TlogWriter | None = None, on_tick: Callable[[list[UavState], float | None], None] | None = None,
               stop: threading.Event | None = None) -> CoordinationResult:
    """Coordinate ``schedules`` on the vehicles of ``group`` until every UAV
    has arrived (see the module docstring)."""
    stop = stop or threading.Event()
    lock = threading.Lock()
    clock = _Clock(started_at_utc)
    states = [UavState(sch, WindEstimator(planned_wind)) for sch in schedules]
    readers, commanders, watched = [], {}, []
    deadline = settings.deadline_s
    if deadline is None:
        arrival = max(s.arrival_s for s in schedules)
        deadline = arrival + max(60.0, 0.5 * arrival)
    try:
        for s in states:
            try:
                v_read = group.vehicle(s.schedule.sysid, settings.discover_timeout_s)
            except LinkError as exc:
                log.error("%s (system %d) is lost: %s", s.schedule.name, s.schedule.sysid, exc)
                s.lost = True
                continue
            v_cmd = v_read.link.vehicle(v_read.info)
            s.watched_since = time.monotonic()
            if tlog is not None:
                v_read.link.add_send_listener(tlog.sent)  # what goes out, as sent (signed, retries too)
            # Telemetry first: the log (and the arrival) should miss as little of the flight as it can.
            th = threading.Thread(target=_reader, args=(v_read, s, lock, frame, clock, tlog, stop), daemon=True,
                                  name=f"telemetry-{s.schedule.name}")
            th.start()
            readers.append((th, v_read, v_cmd))
            watched.append((s, v_cmd))
        for s, v_cmd in watched:
            _own_limits(s, v_cmd, settings)
            commanders[s.schedule.name] = _Commander(v_cmd, s, lock, settings, tlog)
        _loop(states, lock, clock, settings, commanders, deadline, on_tick, stop)
    finally:
        stop.set()
        for c in commanders.values():
            c.close()
        for th, v_read, v_cmd in readers:
            th.join(timeout=2.0)
            v_read.close()
            v_cmd.close()
    return _result(states)


def _loop(states, lock, clock, settings, commanders, deadline, on_tick, stop) -> None:
    while not stop.is_set():
        mono = time.monotonic()
        with lock:
            if clock.offset_s is None:
                _infer_start(states, clock)
            t_now = clock.now(mono)
            for s in states:
                heard = s.last_heard if s.last_heard is not None else s.watched_since
                if not s.lost and s.arrived_s is None and heard is not None and mono - heard > settings.lost_after_s:
                    s.lost = True
                    log.error("%s (system %d) is lost: no telemetry for %g s; coordinating the others",
                              s.schedule.name, s.schedule.sysid, settings.lost_after_s)
            sends = []
            if t_now is not None:
                T = _common_arrival(states, t_now)
                for s in states:
                    cmd = _decide(s, t_now, mono, T, settings)
                    if cmd is not None:
                        sends.append((s, cmd))
            done = all(s.lost or s.arrived_s is not None for s in states)
        for s, cmd in sends:
            commanders[s.schedule.name].submit(cmd)
        if on_tick is not None:
            on_tick(states, t_now)
        if done:
            return
        if t_now is not None and t_now > deadline:
            log.error("coordination stopped at plan time %.0f s: not every UAV arrived", t_now)
            return
        stop.wait(0.2)


def _result(states: list[UavState]) -> CoordinationResult:
    arrivals = {s.schedule.name: (None if s.arrived_s is None else round(s.arrived_s, 3)) for s in states}
    reached = {s.schedule.name: (None if s.reached_s is None else round(s.reached_s, 3)) for s in states}
    got = [v for v in arrivals.values() if v is not None]
    spread = round(max(got) - min(got), 3) if len(got) >= 1 else None
    return CoordinationResult(
        arrivals_s=arrivals, reached_s=reached, spread_s=spread, speed_commands=sum(s.commands for s in states),
        lost=tuple(s.schedule.name for s in states if s.lost),
        saturated=tuple(s.schedule.name for s in states if s.warned_saturated),
        waypoint_times_s={s.schedule.name: dict(s.waypoint_times_s) for s in states})
