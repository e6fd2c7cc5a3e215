"""JSBSim 6-DoF flight models for the loopback vehicles (the optional extra ``sim``: ``pip install 'uavmission[sim]'``).

Dynamics nobody here wrote: the ``jsbsim`` wheel's own aircraft
(``jsbsim.get_default_root_dir()``), flown by guidance and control written
in Python after ArduPilot (:mod:`.guidance`), driving JSBSim's control inputs.
What they fly (the mission items, DO_CHANGE_SPEED by item and by command, the
acceptance radius, ArduPlane's pass-the-waypoint rule, the items' altitudes in
their frames, holding out of AUTO) is :class:`~.follow.MissionFollower`'s, as
for the point mass.

* :class:`JsbsimPlane` — the Piper ``J3Cub`` (a 65 hp piston single, 1220 lb;
  JSBSim trims it level from 35 to 80 kt).  Lateral: L1 (``AP_L1_Control::update_waypoint``)
  → bank angle (``atan(a / g)``, at most 30° at 22 m/s rising to 40° from 28 m/s: its elevator,
  ±8°, cannot hold a steeper turn level near its low speeds) → ailerons (a PID on the bank error with roll-rate damping);
  the rudder nulls the sideslip and damps the yaw rate about a coordinated turn's.  Longitudinal: TECS
  (``AP_TECS``, simplified) → throttle and a pitch demand → elevator (a PI with
  pitch-rate damping).  It holds its **true airspeed** (the planner's airspeed;
  near sea level within a few per cent of the indicated one).  Its speed range,
  reported as AIRSPEED_MIN / AIRSPEED_MAX: :data:`J3CUB_SPEED_RANGE_M_S`.
* :class:`JsbsimCopter` — the ``F450`` quadcopter (1.4 kg, four DJI E305 motors).
  Its FCS has body-rate loops (``fcs/ScasEngage`` = 1: aileron, elevator and rudder
  commands are roll, pitch and yaw rates, 0.75 rad/s per unit) and a heave command
  (``fcs/throttle-cmd-norm``).  Here: a position → ground velocity → acceleration →
  tilt → body-rate cascade (ArduCopter's ``AC_PosControl`` shape, without its
  jerk limits), a climb-rate PI on the throttle.  DO_CHANGE_SPEED (either type, as
  ArduCopter's WPNAV) sets the horizontal ground speed; it slows to stop where it
  hovers (a NAV_LOITER, out of AUTO) and flies through waypoints.

**Wind** the plan does not know: ``atmosphere/wind-north-fps`` / ``wind-east-fps``; the J3Cub
starts trimmed in it (crabbed onto its initial course).
**Time**: JSBSim steps at 120 Hz, the controllers at 60 Hz; ``speedup`` (see
:mod:`.follow`) runs it faster than real time — one J3Cub with its controllers runs some 350×
real time on one core, the vehicles of one process some 180 flight seconds per second in all
(their threads share the interpreter), so a team slows below the factor asked when the CPU is
short (``uavmission sim`` warns).
Telemetry: GLOBAL_POSITION_INT, VFR_HUD (true airspeed, throttle), ATTITUDE.
JSBSim's own console output (an F450 file-version note) is kept off stdout.
"""

from __future__ import annotations

import math
import os
import sys
import threading
from dataclasses import dataclass

from .base import SimVehicle
from .follow import MissionFollower, NavTarget
from .guidance import G, L1Settings, Pid, Tecs, TecsSettings, l1_lateral_accel

__all__ = ["J3CUB_SPEED_RANGE_M_S", "F450_SPEED_RANGE_M_S", "JsbsimCopter", "JsbsimPlane", "require_jsbsim"]

FT = 0.3048
#: The J3Cub's airspeeds here: from 1.3 × its 33 kt (17 m/s) stall — it slows a little in the
#: turns — up to what it holds level with throttle to spare (it trims level at 80 kt on 82 %).
J3CUB_SPEED_RANGE_M_S = (22.0, 36.0)
#: The F450's horizontal ground speeds here (its tilt limit keeps it to about this in calm air).
F450_SPEED_RANGE_M_S = (0.5, 12.0)
_LOAD_LOCK = threading.Lock()


def require_jsbsim():
    """The ``jsbsim`` module, or ImportError saying how to install it."""
    try:
        import jsbsim
    except ImportError as exc:  # the optional extra
        raise ImportError("JSBSim vehicles need the jsbsim package: pip install 'uavmission[sim]'") from exc
    return jsbsim


def _quietly(fn):
    """Run ``fn()`` with the process's stdout (fd 1) sent to /dev/null: JSBSim prints its banner and
    file notes there (at loading, whatever its debug level), where a user reads the ``--connect``
    lines.  Only while a model is loaded, in the thread that makes the vehicles, before they print."""
    with _LOAD_LOCK:
        sys.stdout.flush()
        saved = os.dup(1)
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, 1)
            return fn()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            os.close(null)


def _load(model: str):
    jsbsim = require_jsbsim()

    def load():
        jsbsim.FGJSBBase().debug_lvl = 0
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        if not fdm.load_model(model):
            raise RuntimeError(f"JSBSim could not load aircraft {model!r} from {jsbsim.get_default_root_dir()}")
        return fdm

    return _quietly(load)


@dataclass
class _Jsbsim(MissionFollower):
    """What both JSBSim vehicles share: the model, its initial conditions, stepping and state."""

    model = ""
    substep_s = 1.0 / 60.0  # the controllers' rate
    hold: str = "circle"  # an aircraft flying on for minutes would leave the map

    def __post_init__(self) -> None:
        self.fdm = _load(self.model)  # in the creating thread, before anything is printed
        self.fdm_dt = self.fdm.get_delta_t()
        self._debt = 0.0
        self.tas_rate = 0.0

    def _start_model(self, v: SimVehicle, alt_m: float) -> None:
        f = self.fdm
        lat, lon = self._geo(self.e, self.n)
        f["ic/lat-geod-deg"], f["ic/long-gc-deg"] = lat, lon
        f["ic/h-sl-ft"] = alt_m / FT
        # No terrain model: the ground far below, so no gear ever touches it.
        f["ic/terrain-elevation-ft"] = (min(alt_m, v.home[2]) - 1000.0) / FT
        f["ic/psi-true-deg"] = math.degrees(self.heading)
        self._initial_conditions(f)
        f.run_ic()  # silent once loaded (debug level 0): no stdout juggling in the vehicle's thread
        self._after_ic(f)
        # The wind the plan does not know (run_ic and the trim leave the atmosphere calm).
        f["atmosphere/wind-north-fps"] = self.wind_north_m_s / FT
        f["atmosphere/wind-east-fps"] = self.wind_east_m_s / FT
        self._read()

    def _initial_conditions(self, f) -> None:
        pass

    def _after_ic(self, f) -> None:
        pass

    def _run(self, dt: float) -> None:
        """Advance the model ``dt`` seconds in whole JSBSim steps (the remainder carried over)."""
        self._debt += dt
        while self._debt >= 0.5 * self.fdm_dt:
            self.fdm.run()
            self._debt -= self.fdm_dt
        self._read(dt)

    def _read(self, dt: float = 0.0) -> None:
        f = self.fdm
        self.e, self.n = self._enu(f["position/lat-geod-deg"], f["position/long-gc-deg"])
        self.alt_m = f["position/h-sl-meters"]
        self.ground = (f["velocities/v-east-fps"] * FT, f["velocities/v-north-fps"] * FT)
        self.climb_m_s = -f["velocities/v-down-fps"] * FT
        va = f["velocities/vt-fps"] * FT
        if dt > 0:
            self.tas_rate += ((va - self.va) / dt - self.tas_rate) * min(1.0, dt / 0.2)  # filtered
        self.va = va
        self.heading = f["attitude/psi-rad"]

    def attitude(self):
        f = self.fdm
        return (f["attitude/phi-rad"], f["attitude/theta-rad"], f["attitude/psi-rad"], f["velocities/p-rad_sec"],
                f["velocities/q-rad_sec"], f["velocities/r-rad_sec"])

    def throttle_pct(self) -> int:
        return int(round(100 * max(0.0, min(1.0, self.fdm["fcs/throttle-cmd-norm"]))))


@dataclass
class JsbsimPlane(_Jsbsim):
    """The J3Cub flown by L1 and TECS (see the module docstring)."""

    model = "J3Cub"
    airspeed_m_s: float = 25.0
    speed_limits_m_s: tuple[float, float] = J3CUB_SPEED_RANGE_M_S
    roll_max_deg: float = 30.0  # at 22 m/s; 10° more from 28 m/s
    k_load_elevator: float = 0.6
    k_load_throttle: float = 0.3
    k_sideslip: float = 3.0
    l1: L1Settings = L1Settings(period_s=15.0, damping=0.75)
    tecs: TecsSettings = TecsSettings(climb_max_m_s=2.0, sink_max_m_s=3.0, time_const_s=5.0, throttle_trim=0.52,
                                      k_ste_to_thr=1.0 / 250.0, integ_gain=0.2)

    def _initial_conditions(self, f) -> None:
        f["ic/vt-fps"] = self.va / FT
        f["ic/gamma-deg"] = 0.0

    def _after_ic(self, f) -> None:
        f["propulsion/set-running"] = -1  # every engine running
        f["fcs/mixture-cmd-norm"] = 1.0
        f["propulsion/magneto_cmd"] = 3
        try:
            f["simulation/do_simple_trim"] = 1  # level flight at the initial airspeed (in calm air)
        except Exception:  # a trim that does not converge: the controllers take it from there
            pass
        self._into_the_wind(f)
        self.va_cmd = self.va
        self._tecs = Tecs(self.tecs)
        self._roll = Pid(kp=1.5, ki=0.1, kd=0.4, i_max=0.2)
        self._pitch = Pid(kp=6.0, ki=3.0, kd=0.6, i_max=0.4)
        self._elevator_trim = float(f["fcs/elevator-cmd-norm"])

    def _into_the_wind(self, f) -> None:
        """The trimmed flight moved into the wind: JSBSim's trim and run_ic take no wind, and a wind
        set afterwards would hit the aircraft as a gust.  Same attitude and airspeed, the heading
        crabbed so that the ground track keeps the initial course, the ground velocity the air's
        plus the wind's."""
        we, wn = self.wind_east_m_s, self.wind_north_m_s
        if we == 0 and wn == 0:
            return
        va, course = f["velocities/vt-fps"] * FT, self.heading
        cross = we * math.cos(course) - wn * math.sin(course)
        psi = course - math.asin(max(-0.9, min(0.9, cross / max(va, 1.0))))
        f["ic/theta-deg"], f["ic/phi-deg"], f["ic/psi-true-deg"] = f["attitude/theta-deg"], 0.0, math.degrees(psi)
        f["ic/vn-fps"] = (va * math.cos(psi) + wn) / FT
        f["ic/ve-fps"] = (va * math.sin(psi) + we) / FT
        f["ic/vd-fps"] = 0.0
        f.run_ic()
        f["atmosphere/wind-north-fps"] = wn / FT
        f["atmosphere/wind-east-fps"] = we / FT
        f.run()  # one step (1/120 s): JSBSim's derived values (airspeed, sideslip) are those in the wind

    def _set_speed(self, speed_type: int, speed: float) -> None:
        if speed_type == 1:  # ground speed: the airspeed that flies it on the current course, in the wind it meets
            we, wn = self.ground[0] - self.va * math.sin(self.heading), self.ground[1] - self.va * math.cos(self.heading)
            course = math.atan2(*self.ground) if any(self.ground) else self.heading
            along = we * math.sin(course) + wn * math.cos(course)
            cross = we * math.cos(course) - wn * math.sin(course)
            speed = math.hypot(max(speed - along, 0.1), cross)
        self.va_cmd = speed

    def _fly(self, dt: float, target: NavTarget) -> None:
        f = self.fdm
        phi, theta = f["attitude/phi-rad"], f["attitude/theta-rad"]
        p, q, r = f["velocities/p-rad_sec"], f["velocities/q-rad_sec"], f["velocities/r-rad_sec"]
        roll_dem = 0.0
        if target.point is not None:
            prev = None if target.prev is None else (target.prev[1], target.prev[0])
            acc = l1_lateral_accel((self.n, self.e), (self.ground[1], self.ground[0]),
                                   (target.point[1], target.point[0]), prev, self.l1)
            # Steeper when fast: the elevator has the authority for it there (30° at 22 m/s, 40° from 28 m/s).
            lim = math.radians(self.roll_max_deg + 10.0 * max(0.0, min(1.0, (self.va - 22.0) / 6.0)))
            roll_dem = max(-lim, min(lim, math.atan(acc / G)))
        lo, hi = self.speed_limits_m_s
        throttle, pitch_dem = self._tecs.update(dt, self.alt_m, self.climb_m_s, self.va, self.tas_rate,
                                                target.alt_m, max(lo, min(hi, self.va_cmd)))
        f["fcs/aileron-cmd-norm"] = max(-1.0, min(1.0, self._roll.update(roll_dem - phi, dt, -p)))
        # A level turn pitches the body at g/V·sin φ·tan φ (AP_PitchController::_get_coordination_rate_offset):
        # the rate damping leaves that rate alone, and it is fed forward.
        q_turn = G / max(self.va, 5.0) * math.sin(phi) * math.tan(phi)
        elevator = -self._pitch.update(pitch_dem - theta, dt, q_turn - q) - 0.5 * q_turn + self._elevator_trim
        # The load factor 1/cos φ of a level turn: more drag, more throttle (TECS_RLL2THR).
        throttle = min(1.0, throttle + self.k_load_throttle * (1.0 / max(math.cos(phi), 0.5) - 1.0))
        f["fcs/elevator-cmd-norm"] = max(-1.0, min(1.0, elevator))
        # Turn coordination (AP_YawController): the sideslip nulled, and a yaw damper about the body yaw
        # rate of a coordinated turn, g·tan φ/V·cos φ; positive rudder yaws left, positive β is nose left.
        turn_rate = G * math.tan(phi) / max(self.va, 5.0)
        beta = f["aero/beta-rad"]
        rudder = -self.k_sideslip * beta + 1.0 * (r - turn_rate * math.cos(phi))
        f["fcs/rudder-cmd-norm"] = max(-1.0, min(1.0, rudder))
        f["fcs/throttle-cmd-norm"] = throttle
        self._run(dt)


@dataclass
class JsbsimCopter(_Jsbsim):
    """The F450 flown by a position/velocity cascade (see the module docstring)."""

    model = "F450"
    airspeed_m_s: float = 5.0  # here the horizontal ground speed until a DO_CHANGE_SPEED
    speed_limits_m_s: tuple[float, float] = F450_SPEED_RANGE_M_S
    hold_radius_m: float = 0.0  # hovers
    tilt_max_deg: float = 30.0
    accel_max_m_s2: float = 3.0
    climb_max_m_s: float = 2.5
    sink_max_m_s: float = 1.5

    def _initial_conditions(self, f) -> None:
        for k in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/theta-deg", "ic/phi-deg"):
            f[k] = 0.0

    def _after_ic(self, f) -> None:
        f["fcs/ScasEngage"] = 1.0  # the FCS's body-rate loops
        f["propulsion/set-running"] = -1
        self.va_cmd = self.airspeed_m_s
        self._heave = Pid(kp=0.3, ki=0.3, i_max=0.3)
        # AC_PosControl's velocity PI (its integrator holds the drag and the wind)
        self._vel = (Pid(kp=1.5, ki=0.5, i_max=2.0), Pid(kp=1.5, ki=0.5, i_max=2.0))
        self.hover_throttle = 0.42
        self._last_alt_dem: float | None = None

    def _set_speed(self, speed_type: int, speed: float) -> None:
        self.va_cmd = speed  # ArduCopter: both types set WPNAV's horizontal speed

    def _velocity_demand(self, target: NavTarget) -> tuple[float, float]:
        """(east, north) ground velocity: along the leg at the commanded speed with the cross-track
        error closed, slowing to stop at a point it holds."""
        if target.point is None:
            return self.ground
        lo, hi = self.speed_limits_m_s
        speed = max(lo, min(hi, self.va_cmd))
        de, dn = target.point[0] - self.e, target.point[1] - self.n
        dist = math.hypot(de, dn)
        if target.prev is None:  # a point to stop at: the sqrt controller of AC_PosControl
            speed = min(speed, math.sqrt(2.0 * 0.5 * self.accel_max_m_s2 * dist), 0.8 * dist)
            return (speed * de / dist, speed * dn / dist) if dist > 1e-3 else (0.0, 0.0)
        le, ln = target.point[0] - target.prev[0], target.point[1] - target.prev[1]
        length = math.hypot(le, ln)
        if length < 1e-3:
            return (speed * de / max(dist, 1e-3), speed * dn / max(dist, 1e-3))
        ue, un = le / length, ln / length
        xtrack = (self.e - target.prev[0]) * un - (self.n - target.prev[1]) * ue  # right of the leg
        corr = max(-0.7 * speed, min(0.7 * speed, -0.5 * xtrack))
        along = math.sqrt(max(speed * speed - corr * corr, 0.0))
        return (along * ue + corr * un, along * un - corr * ue)

    def _fly(self, dt: float, target: NavTarget) -> None:
        f = self.fdm
        phi, theta, psi = f["attitude/phi-rad"], f["attitude/theta-rad"], f["attitude/psi-rad"]
        ve_dem, vn_dem = self._velocity_demand(target)
        amax = self.accel_max_m_s2
        ae = max(-amax, min(amax, self._vel[0].update(ve_dem - self.ground[0], dt)))
        an = max(-amax, min(amax, self._vel[1].update(vn_dem - self.ground[1], dt)))
        # Body axes (heading psi): forward and right components of the wanted acceleration.
        fwd = an * math.cos(psi) + ae * math.sin(psi)
        right = -an * math.sin(psi) + ae * math.cos(psi)
        lim = math.radians(self.tilt_max_deg)
        pitch_dem = max(-lim, min(lim, -math.atan(fwd / G)))
        roll_dem = max(-lim, min(lim, math.atan(right * math.cos(pitch_dem) / G)))
        f["fcs/aileron-cmd-norm"] = max(-1.0, min(1.0, 4.0 * (roll_dem - phi) / 0.75))
        f["fcs/elevator-cmd-norm"] = max(-1.0, min(1.0, 4.0 * (pitch_dem - theta) / 0.75))
        f["fcs/rudder-cmd-norm"] = max(-1.0, min(1.0, 1.0 * (((-psi + math.pi) % (2 * math.pi)) - math.pi) / 0.75))
        # The altitude demand's own rate (a leg's slope) fed forward, as AC_PosControl's z velocity.
        slope = 0.0 if self._last_alt_dem is None or dt <= 0 else (target.alt_m - self._last_alt_dem) / dt
        self._last_alt_dem = target.alt_m
        climb_dem = max(-self.sink_max_m_s, min(self.climb_max_m_s, max(-3.0, min(3.0, slope))
                                                  + 1.0 * (target.alt_m - self.alt_m)))
        tilt = max(math.cos(phi) * math.cos(theta), 0.5)
        thr = self.hover_throttle / tilt + self._heave.update(climb_dem - self.climb_m_s, dt)
        f["fcs/throttle-cmd-norm"] = max(0.0, min(1.0, thr))
        self._run(dt)
