"""Monte Carlo robustness sweeps: how likely a plan is to hold in the real air.

``uavmission sweep PLAN_DIR`` flies the exported missions many times in fast
time, in closed loop, each run in conditions drawn from ranges
(:mod:`.config`, :mod:`.draws`): wind (constant or gusting), start skew,
airspeed tracking error and response, acceptance radius and turn rate, with
and without the live coordinator's control law (:mod:`.law`, the same law as
:mod:`uavmission.coordinate.schedule`).  The flights are vectorised across
runs (:mod:`.fly`, arrays ``(n_runs, n_uav)``), batched per task and flown in
this process or on Dask (:mod:`.run`); :mod:`.output` writes
``sweep.parquet`` (or ``sweep.csv``), ``sweep.json`` and ``sweep.png``.
"""

from .config import SweepConfig, load_config
from .run import SweepResult, run_sweep, summarise, wilson
from .team import Team, load_team

__all__ = ["SweepConfig", "load_config", "SweepResult", "run_sweep", "summarise", "wilson", "Team", "load_team"]
