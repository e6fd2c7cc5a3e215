"""The one flight model (pure numpy): paths, speed laws, positions at any
time, leg times and the columnar timeline with its CSV.

* :mod:`.model`: :class:`Flight` (ramp and constant speed laws, wind as
  ground speed along each leg), :func:`ramp_times_s`, :func:`mean_leg_speeds`;
* :mod:`.timeline`: :class:`Timeline`, ``timeline.csv`` in and out,
  :func:`pair_separations`;
* :mod:`.turns`: the turn-rate-limited re-flight of mission legs;
* :mod:`.wind`: :class:`UniformWind` (METAR ``from_deg`` ↔ ENU vector),
  airspeed ↔ ground speed along a leg.
"""

from .model import (Flight, leg_lengths_m, mean_leg_speeds, ramp_durations_s,  # noqa: F401
                    ramp_ground_speeds_m_s, ramp_times_s)
from .wind import (UniformWind, as_wind, check_airspeeds, ground_speed_m_s, leg_airspeeds_m_s,  # noqa: F401
                   leg_ground_speeds_m_s)
from .timeline import (TIMELINE_COLUMNS, PairSeparation, Timeline, interp_track, pair_separations,  # noqa: F401
                       read_timeline_csv)
