"""Wind: airspeed, ground speed and the crab angle that holds a track.

A fixed-wing autopilot holds an **airspeed**; what the team's schedule needs
is the **ground speed** along each leg.  A UAV flying airspeed ``va`` on a
leg whose unit track vector is ``u`` in a wind ``w`` crabs into the
crosswind so that its ground velocity stays on the track::

    w_along = w · u,  w_cross = w × u  (wind components along and across the leg)
    gs = w_along + sqrt(va² − w_cross²)      (va > |w_cross|, else no heading holds the track)
    va = sqrt((gs − w_along)² + w_cross²)    (the airspeed that gives ground speed gs)

Conventions: the wind *vector* ``(east_m_s, north_m_s)`` points where the air
goes (ENU, like every other vector here); a scenario's ``[wind]`` gives it as
METAR does, ``speed_m_s`` and ``from_deg``, the direction it blows **from**,
degrees clockwise from true north (:meth:`UniformWind.from_metar`): wind
from 270° (a west wind) blows towards +east.  ENU angles elsewhere
(``seg_angle_deg``, approach azimuths) are counter-clockwise from east.

The wind is one constant vector over the area (:class:`UniformWind`); every
user asks it for the components along and across each leg
(:meth:`UniformWind.leg_components`), so a wind field (varying over the
area) can later answer the same question with its mean along each leg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import WindError

__all__ = ["UniformWind", "as_wind", "ground_speed_m_s", "leg_ground_speeds_m_s", "leg_airspeeds_m_s",
           "check_airspeeds"]


@dataclass(frozen=True)
class UniformWind:
    """A wind blowing *towards* ``(east_m_s, north_m_s)``, the same everywhere."""

    east_m_s: float = 0.0
    north_m_s: float = 0.0

    def __post_init__(self):
        for key in ("east_m_s", "north_m_s"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise WindError(f"wind {key} = {v!r}: expected a finite number (m/s)")

    @classmethod
    def from_metar(cls, speed_m_s: float, from_deg: float) -> "UniformWind":
        """The wind of a METAR-style report: ``speed_m_s`` from ``from_deg``
        (clockwise from true north, where it blows from).  From 270° it blows
        towards +east, from 0° (or 360°) towards −north."""
        if isinstance(speed_m_s, bool) or not math.isfinite(speed_m_s) or speed_m_s < 0:
            raise WindError(f"wind speed_m_s = {speed_m_s!r}: allowed is a finite number >= 0")
        if isinstance(from_deg, bool) or not math.isfinite(from_deg) or not 0.0 <= from_deg <= 360.0:
            raise WindError(f"wind from_deg = {from_deg!r}: allowed is 0 to 360 (degrees clockwise from true north, "
                            f"where the wind blows from)")
        b = math.radians(from_deg)
        # Exact zeros on the axes (sin(pi) is 1.2e-16, not 0).
        s = 0.0 if from_deg % 180.0 == 0.0 else math.sin(b)
        c = 0.0 if from_deg % 180.0 == 90.0 else math.cos(b)
        return cls(-speed_m_s * s + 0.0, -speed_m_s * c + 0.0)

    @property
    def speed_m_s(self) -> float:
        return math.hypot(self.east_m_s, self.north_m_s)

    @property
    def from_deg(self) -> float:
        """Where it blows from, degrees clockwise from true north (0 when calm)."""
        if self.calm:
            return 0.0
        return math.degrees(math.atan2(-self.east_m_s, -self.north_m_s)) % 360.0

    @property
    def calm(self) -> bool:
        return self.east_m_s == 0.0 and self.north_m_s == 0.0

    def text(self) -> str:
        """``6.0 m/s from 250°`` (or ``calm``): a tenth of a m/s, what a table has room for."""
        return "calm" if self.calm else f"{self.speed_m_s:.1f} m/s from {self.from_deg:.0f}°"

    def leg_components(self, waypoints_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Wind along and across (to the left, positive) each leg of waypoints
        ``(..., n_wp, 2)``: ``(w_along, w_cross)``, each ``(..., n_leg)``
        (a leg of length 0 gets 0 along and all of the wind across)."""
        d = np.diff(np.asarray(waypoints_m, dtype=float), axis=-2)
        de, dn = d[..., 0], d[..., 1]
        length = np.sqrt(de * de + dn * dn)
        ok = length > 0
        safe = np.where(ok, length, 1.0)
        ue, un = np.where(ok, de / safe, 0.0), np.where(ok, dn / safe, 0.0)
        along = self.east_m_s * ue + self.north_m_s * un
        cross = np.where(ok, self.north_m_s * ue - self.east_m_s * un, self.speed_m_s)
        return along, cross


def as_wind(wind: UniformWind | None) -> UniformWind | None:
    """``None`` for calm air (no wind or a zero one), else the wind."""
    return None if wind is None or wind.calm else wind


def leg_ground_speeds_m_s(airspeed_m_s: np.ndarray, along_m_s: np.ndarray, cross_m_s: np.ndarray) -> np.ndarray:
    """Ground speed ``gs = w_along + sqrt(va² − w_cross²)`` (shapes broadcast);
    NaN where the airspeed is not above the crosswind or the ground speed is
    not positive (:func:`check_airspeeds` says which)."""
    va = np.asarray(airspeed_m_s, dtype=float)
    with np.errstate(invalid="ignore"):
        gs = along_m_s + np.sqrt(va * va - cross_m_s * cross_m_s)
    return np.where((np.abs(cross_m_s) < va) & (gs > 0), gs, np.nan)


def leg_airspeeds_m_s(ground_speed_m_s_: np.ndarray, along_m_s: np.ndarray, cross_m_s: np.ndarray) -> np.ndarray:
    """The airspeed that flies ground speed ``gs`` along a leg:
    ``va = sqrt((gs − w_along)² + w_cross²)``; NaN where ``gs <= w_along``
    (slower than the tailwind alone: the heading would point backwards)."""
    gs = np.asarray(ground_speed_m_s_, dtype=float)
    a = gs - along_m_s
    return np.where(a > 0, np.sqrt(a * a + cross_m_s * cross_m_s), np.nan)


def check_airspeeds(who: str, airspeed_m_s: np.ndarray, along_m_s: np.ndarray, cross_m_s: np.ndarray,
                    wind: UniformWind) -> np.ndarray:
    """The ground speeds ``(n_leg,)`` of airspeeds ``(n_leg,)`` on legs, or a
    :class:`~uavmission.errors.WindError` naming ``who``, the leg, the airspeed
    and the crosswind when a leg cannot be flown in ``wind``."""
    va = np.broadcast_to(np.asarray(airspeed_m_s, dtype=float), np.shape(along_m_s))
    gs = leg_ground_speeds_m_s(va, along_m_s, cross_m_s)
    bad = np.flatnonzero(~np.isfinite(gs))
    if bad.size:
        k = int(bad[0])
        raise WindError(
            f"{who} leg {k + 1} of {gs.size}: airspeed {va[k]:.2f} m/s cannot hold its track in the wind "
            f"{wind.text()} (crosswind {abs(float(cross_m_s[k])):.2f} m/s, headwind {max(0.0, -float(along_m_s[k])):.2f} "
            f"m/s): the airspeed must exceed the crosswind and make headway; allowed airspeeds on this leg are above "
            f"{math.hypot(float(along_m_s[k]) if along_m_s[k] < 0 else 0.0, float(cross_m_s[k])):.2f} m/s")
    return gs


def ground_speed_m_s(airspeed_m_s: np.ndarray, track_rad: np.ndarray, wind: UniformWind | None) -> np.ndarray:
    """Ground speed along a track (direction ``track_rad``, CCW from east) at
    ``airspeed_m_s``: the heading crabs into the crosswind, so
    ``gs = sqrt(v² − w_cross²) + w_along``; calm air (``wind`` None) keeps the
    airspeed.  NaN where the crosswind is not below the airspeed."""
    v = np.asarray(airspeed_m_s, dtype=float)
    if wind is None:
        return v
    ue, un = np.cos(track_rad), np.sin(track_rad)
    along = wind.east_m_s * ue + wind.north_m_s * un
    cross = -wind.east_m_s * un + wind.north_m_s * ue
    with np.errstate(invalid="ignore"):
        return np.where(np.abs(cross) < v, np.sqrt(v * v - cross * cross) + along, np.nan)
