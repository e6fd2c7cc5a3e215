"""Guidance and control laws for the JSBSim vehicles, in Python, after ArduPilot (simplified).

* :func:`l1_lateral_accel` — ArduPilot's L1 controller,
  ``libraries/AP_L1_Control/AP_L1_Control.cpp``, ``AP_L1_Control::update_waypoint``:
  the L1 distance ``L1 = 1/π · damping · period · groundspeed``, ``K_L1 = 4 · damping²``;
  behind the leg's start by more than 135° (and farther than L1) it flies to the start,
  past the leg's end (by 3 s of ground speed) to the end, else along the leg with
  ``Nu = asin(xtrack / L1, limited to ±45°) + atan2(xtrack velocity, along-track velocity)``;
  the lateral acceleration demand is ``K_L1 · gs² / L1 · sin(Nu)`` (``Nu`` limited to ±90°).
  A leg without a start (the vehicle flies straight at a point) is the "fly to A" branch.
  Vectors are (north, east) as in ``Vector2f`` there, and ``a % b = a.n · b.e − a.e · b.n``.
* :class:`Tecs` — ArduPilot's total energy control, ``libraries/AP_TECS/AP_TECS.cpp``,
  reduced to its core (``_update_speed_demand``, ``_update_height_demand``, ``_update_energies``,
  ``_update_throttle_with_airspeed``, ``_update_pitch``): the demanded height moves at most at
  the climb/sink limits, the demanded speed at most at half the energy rate they stand for
  (``0.5 · g · climb_max / TAS``); the throttle closes the total specific energy
  error (``STE_error / timeconst`` and ``STEdot`` damping, plus an integrator, on top of the trim
  throttle and the STEdot demand's feed-forward); the pitch closes the specific energy balance
  (``SEB = SPE − SKE``, speed weight 1) divided by ``gs · g``, with its own integrator.  No
  underspeed protection, no flare, no airspeed-less mode.
* :class:`Pid` — a PI(D) with a clamped integrator (``AC_PID``-like).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..flight.l1 import L1Settings, l1_lateral_accel

__all__ = ["L1Settings", "Pid", "Tecs", "TecsSettings", "l1_lateral_accel", "G"]

G = 9.80665


@dataclass
class Pid:
    """``out = kp·e + ki·∫e + kd·ė``, the integrator clamped to ±``i_max`` (of output)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    i_max: float = 1.0
    integrator: float = 0.0
    _last: float | None = None

    def update(self, error: float, dt: float, rate: float | None = None) -> float:
        """``rate``: the error's derivative when measured (a gyro), else differenced."""
        if self.ki:
            self.integrator = max(-self.i_max, min(self.i_max, self.integrator + self.ki * error * dt))
        if rate is None:
            rate = 0.0 if self._last is None or dt <= 0 else (error - self._last) / dt
        self._last = error
        return self.kp * error + self.integrator + self.kd * rate


@dataclass(frozen=True)
class TecsSettings:
    """``TECS_CLMB_MAX``, ``TECS_SINK_MAX``, ``TECS_TIME_CONST``, ``TECS_THR_DAMP``, ``TECS_INTEG_GAIN``,
    ``TECS_PTCH_DAMP``, ``TECS_PITCH_MAX/MIN``, the trim throttle and the speed change rate."""

    climb_max_m_s: float = 3.0
    sink_max_m_s: float = 3.0
    time_const_s: float = 5.0
    thr_damp: float = 0.5
    integ_gain: float = 0.1
    pitch_damp: float = 0.0
    pitch_max_rad: float = math.radians(15.0)
    pitch_min_rad: float = math.radians(-12.0)
    throttle_trim: float = 0.55
    accel_max_m_s2: float = 1.0
    k_ste_to_thr: float = 1.0 / 300.0  # throttle per W/kg of total energy rate (the model's power)


@dataclass
class Tecs:
    """Throttle and pitch demands from the height and airspeed demands (see the module docstring)."""

    s: TecsSettings = field(default_factory=TecsSettings)
    hgt_dem_m: float | None = None
    spd_dem_m_s: float | None = None
    thr_integ: float = 0.0
    pitch_integ: float = 0.0

    def update(self, dt: float, hgt_m: float, climb_m_s: float, tas_m_s: float, tas_rate_m_s2: float,
               hgt_target_m: float, spd_target_m_s: float) -> tuple[float, float]:
        """(throttle 0..1, pitch demand rad) for this step."""
        s = self.s
        # _update_height_demand / _update_speed_demand: rate-limited demands and their rates.
        if self.hgt_dem_m is None:
            self.hgt_dem_m, self.spd_dem_m_s = hgt_m, tas_m_s
        step_h = max(-s.sink_max_m_s * dt, min(s.climb_max_m_s * dt, hgt_target_m - self.hgt_dem_m))
        self.hgt_dem_m += step_h
        hgt_rate_dem = step_h / dt if dt > 0 else 0.0
        # the height demand a little ahead of the aircraft, as TECS's height-rate feed-forward does
        hgt_rate_dem += (self.hgt_dem_m - hgt_m) / s.time_const_s
        hgt_rate_dem = max(-s.sink_max_m_s, min(s.climb_max_m_s, hgt_rate_dem))
        # _update_speed_demand: the speed changes no faster than half the energy rate the climb and
        # sink limits stand for allows (velRateMax = 0.5 STEdot_max / TAS), so the throttle can
        # follow without the pitch loop trading height for it.
        tas = max(tas_m_s, 3.0)
        up = min(s.accel_max_m_s2, 0.5 * G * s.climb_max_m_s / tas)
        down = min(s.accel_max_m_s2, 0.5 * G * s.sink_max_m_s / tas)
        step_v = max(-down * dt, min(up * dt, spd_target_m_s - self.spd_dem_m_s))
        self.spd_dem_m_s += step_v
        spd_rate_dem = (self.spd_dem_m_s - tas_m_s) / s.time_const_s + (step_v / dt if dt > 0 else 0.0)
        spd_rate_dem = max(-down, min(up, spd_rate_dem))
        # _update_energies: specific potential and kinetic energies and their rates.
        spe_err = G * (self.hgt_dem_m - hgt_m)
        ske_err = 0.5 * (self.spd_dem_m_s ** 2 - tas_m_s ** 2)
        spedot_dem, skedot_dem = G * hgt_rate_dem, tas_m_s * spd_rate_dem
        spedot, skedot = G * climb_m_s, tas_m_s * tas_rate_m_s2
        # _update_throttle_with_airspeed
        ste_err = spe_err + ske_err
        stedot_dem = spedot_dem + skedot_dem
        stedot_err = stedot_dem - (spedot + skedot)
        ff = s.throttle_trim + s.k_ste_to_thr * stedot_dem
        raw = ff + s.k_ste_to_thr * (ste_err / s.time_const_s + s.thr_damp * stedot_err)
        self.thr_integ = max(-0.3, min(0.3, self.thr_integ + s.k_ste_to_thr * ste_err * s.integ_gain * dt))
        throttle = raw + self.thr_integ
        if not 0.0 < throttle < 1.0:  # anti-windup: the integrator does not push past a stop
            self.thr_integ -= s.k_ste_to_thr * ste_err * s.integ_gain * dt
        throttle = max(0.0, min(1.0, throttle))
        # _update_pitch: the energy balance (speed weight 1: SEB = SPE − SKE)
        seb_err = spe_err - ske_err
        sebdot_dem = spedot_dem - skedot_dem
        sebdot_err = sebdot_dem - (spedot - skedot)
        gain_inv = max(tas_m_s, 1.0) * G
        self.pitch_integ += seb_err * s.integ_gain * dt
        lim = gain_inv * max(s.pitch_max_rad, -s.pitch_min_rad)
        self.pitch_integ = max(-lim, min(lim, self.pitch_integ))
        pitch_dem = (seb_err / s.time_const_s + sebdot_dem + self.pitch_integ + s.pitch_damp * sebdot_err) / gain_inv
        return throttle, max(s.pitch_min_rad, min(s.pitch_max_rad, pitch_dem))
