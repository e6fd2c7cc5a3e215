"""What a sweep draws from, and how it runs: :class:`SweepConfig`.

Read from the ``[sweep]`` table of a TOML file of its own (``--config
sweep.toml``; the scenario's schema refuses unknown tables) and the command
line (an option wins over the file).  Every value is checked here, where it enters
(:class:`~uavmission.errors.SweepInputError` naming the file, the key, the
value and what is allowed).

A *range* is a number (constant) or ``[lo, hi]`` (uniform, drawn per run or
per UAV as each key says); on the command line ``LO:HI`` or a number.

```toml
[sweep]
runs = 2000              # team flights per mode
seed = 0                 # one seed drives every random stream
batch_runs = 1000        # runs per task; with the seed it fixes the draws (uavmission.sweep.draws)
step_s = 0.1             # fast-time integration step
coordinator = "both"     # "on", "off" or "both" (the same draws flown twice)
[sweep.wind]             # per run
speed_m_s = [0, 8]
from_deg = [0, 360]      # METAR: clockwise from north, where it blows from
gust_sigma_m_s = 0       # gusts: a first-order Gauss-Markov vector added to the mean
gust_tau_s = 10          # their correlation time
[sweep.start]
skew_s = [0, 2]          # per UAV: it leaves its start this late against the team's start
[sweep.airspeed]
bias_sigma_m_s = 0.3     # per UAV: tracking error, N(0, sigma) added to the commanded airspeed
response_s = [1, 2]      # per UAV: the first-order lag of the airspeed (PointMass's airspeed_tau_s)
[sweep.profile.arduplane]   # per vehicle profile (the manifest's), per UAV
acceptance_radius_m = 90    # default: the profile's (plan.json missions.profile)
turn_rate_deg_s = [20, 30]  # default: 25 fixed wing, 90 multicopter
[sweep.loop]             # the live coordinator's loop (coordinate.live.CoordinatorSettings)
tick_s = 0.2             # its loop period; it also reads the telemetry at this rate
period_s = 1.0           # at most one speed command per UAV per period (a new leg: at once)
min_change_m_s = 0.1     # smaller changes are not sent
```
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..errors import SweepInputError
from ..scenario import read_toml

__all__ = ["Range", "ProfileDraws", "SweepConfig", "load_config", "parse_range", "MODES"]

MODES = ("on", "off", "both")
#: Most runs one sweep may ask for (bounded where it enters: the results table is this many rows).
MAX_RUNS = 1_000_000


@dataclass(frozen=True)
class Range:
    """A value drawn uniformly from ``[lo, hi]`` (constant when equal)."""

    lo: float
    hi: float

    @property
    def constant(self) -> bool:
        return self.lo == self.hi

    def text(self) -> str:
        return f"{self.lo:g}" if self.constant else f"{self.lo:g}..{self.hi:g}"

    def as_json(self) -> float | list[float]:
        return self.lo if self.constant else [self.lo, self.hi]


@dataclass(frozen=True)
class ProfileDraws:
    """Per-UAV draws of one vehicle profile (``None``: the profile's own value)."""

    acceptance_radius_m: Range | None = None
    turn_rate_deg_s: Range | None = None


@dataclass(frozen=True)
class SweepConfig:
    runs: int = 2000
    seed: int = 0
    batch_runs: int = 1000
    step_s: float = 0.1
    coordinator: str = "both"
    wind_speed_m_s: Range = Range(0.0, 8.0)
    wind_from_deg: Range = Range(0.0, 360.0)
    gust_sigma_m_s: Range = Range(0.0, 0.0)
    gust_tau_s: float = 10.0
    start_skew_s: Range = Range(0.0, 2.0)
    airspeed_bias_sigma_m_s: float = 0.3
    airspeed_response_s: Range = Range(1.0, 2.0)
    profiles: dict[str, ProfileDraws] = field(default_factory=dict)
    tick_s: float = 0.2
    period_s: float = 1.0          # coordinate.live.CoordinatorSettings' (tests/test_sweep.py holds them equal)
    min_change_m_s: float = 0.1

    @property
    def modes(self) -> tuple[bool, ...]:
        """The coordinator modes flown: ``(True,)``, ``(False,)`` or ``(False, True)``."""
        return {"on": (True,), "off": (False,), "both": (False, True)}[self.coordinator]

    def profile(self, name: str) -> ProfileDraws:
        return self.profiles.get(name, ProfileDraws())

    def as_json(self) -> dict[str, Any]:
        return {
            "runs": self.runs, "seed": self.seed, "batch_runs": self.batch_runs, "step_s": self.step_s,
            "coordinator": self.coordinator,
            "wind": {"speed_m_s": self.wind_speed_m_s.as_json(), "from_deg": self.wind_from_deg.as_json(),
                     "gust_sigma_m_s": self.gust_sigma_m_s.as_json(), "gust_tau_s": self.gust_tau_s},
            "start": {"skew_s": self.start_skew_s.as_json()},
            "airspeed": {"bias_sigma_m_s": self.airspeed_bias_sigma_m_s,
                         "response_s": self.airspeed_response_s.as_json()},
            "profile": {k: {kk: getattr(v, kk).as_json() for kk in ("acceptance_radius_m", "turn_rate_deg_s")
                            if getattr(v, kk) is not None} for k, v in self.profiles.items()},
            "loop": {"tick_s": self.tick_s, "period_s": self.period_s, "min_change_m_s": self.min_change_m_s},
        }


# key → (lowest, highest) allowed; the ranges' bounds
_RANGES = {
    "wind.speed_m_s": (0.0, 40.0), "wind.from_deg": (0.0, 360.0), "wind.gust_sigma_m_s": (0.0, 20.0),
    "start.skew_s": (-600.0, 600.0), "airspeed.response_s": (0.01, 60.0),
    "acceptance_radius_m": (0.0, 5000.0), "turn_rate_deg_s": (0.5, 720.0),
}
_NUMBERS = {"step_s": (0.001, 5.0), "wind.gust_tau_s": (0.1, 3600.0), "airspeed.bias_sigma_m_s": (0.0, 20.0),
            "loop.tick_s": (0.01, 60.0), "loop.period_s": (0.0, 600.0), "loop.min_change_m_s": (0.0, 50.0)}
_INTS = {"runs": (1, MAX_RUNS), "seed": (0, 2**63 - 1), "batch_runs": (1, 100_000)}
_FIELD = {"runs": "runs", "seed": "seed", "batch_runs": "batch_runs", "step_s": "step_s",
          "wind.speed_m_s": "wind_speed_m_s", "wind.from_deg": "wind_from_deg",
          "wind.gust_sigma_m_s": "gust_sigma_m_s", "wind.gust_tau_s": "gust_tau_s", "start.skew_s": "start_skew_s",
          "airspeed.bias_sigma_m_s": "airspeed_bias_sigma_m_s", "airspeed.response_s": "airspeed_response_s",
          "loop.tick_s": "tick_s", "loop.period_s": "period_s", "loop.min_change_m_s": "min_change_m_s"}
_TABLES = {"wind": ("speed_m_s", "from_deg", "gust_sigma_m_s", "gust_tau_s"), "start": ("skew_s",),
           "airspeed": ("bias_sigma_m_s", "response_s"), "loop": ("tick_s", "period_s", "min_change_m_s")}


def _number(where: str, key: str, v: Any, lo: float, hi: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise SweepInputError(f"{where}: {key} = {v!r}; allowed is a number from {lo:g} to {hi:g}")
    return float(v)


def _range(where: str, key: str, v: Any) -> Range:
    lo, hi = _RANGES[key.rsplit(".", 1)[-1] if key.startswith("profile.") else key]
    if isinstance(v, (list, tuple)):
        if len(v) != 2:
            raise SweepInputError(f"{where}: {key} = {v!r}; allowed is a number or [lo, hi] (two numbers)")
        a, b = (_number(where, key, x, lo, hi) for x in v)
        if a > b:
            raise SweepInputError(f"{where}: {key} = {v!r}; lo must not exceed hi")
        return Range(a, b)
    x = _number(where, key, v, lo, hi)
    return Range(x, x)


def parse_range(option: str, text: str, key: str) -> Range:
    """``LO:HI`` or a number, from the command line option ``option``."""
    parts = str(text).split(":")
    try:
        values = [float(p) for p in parts]
        if len(values) not in (1, 2):
            raise ValueError
    except ValueError:
        raise SweepInputError(f"{option} {text!r}: expected a number or LO:HI (e.g. 0:8)") from None
    return _range(option, key, values if len(values) == 2 else values[0])


def _set(where: str, key: str, v: Any, into: dict[str, Any]) -> None:
    if key in _INTS:
        lo, hi = _INTS[key]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise SweepInputError(f"{where}: {key} = {v!r}; allowed is a whole number from {lo} to {hi}")
        into[_FIELD[key]] = v
    elif key in _NUMBERS:
        into[_FIELD[key]] = _number(where, key, v, *_NUMBERS[key])
    elif key == "coordinator":
        if v not in MODES:
            raise SweepInputError(f"{where}: coordinator = {v!r}; allowed are {', '.join(map(repr, MODES))}")
        into["coordinator"] = v
    else:
        into[_FIELD[key]] = _range(where, key, v)


def _profiles(where: str, table: Any) -> dict[str, ProfileDraws]:
    if not isinstance(table, dict):
        raise SweepInputError(f"{where}: profile must be a table of vehicle profiles ([sweep.profile.NAME])")
    out = {}
    for name, keys in table.items():
        if not isinstance(keys, dict):
            raise SweepInputError(f"{where}: profile.{name} must be a table")
        unknown = set(keys) - {"acceptance_radius_m", "turn_rate_deg_s"}
        if unknown:
            raise SweepInputError(f"{where}: profile.{name}.{sorted(unknown)[0]} is not a key; allowed are "
                                  f"acceptance_radius_m, turn_rate_deg_s")
        out[name] = ProfileDraws(**{k: _range(where, f"profile.{name}.{k}", v) for k, v in keys.items()})
    return out


def config_from_table(table: dict[str, Any], where: str, base: SweepConfig = SweepConfig()) -> SweepConfig:
    """``base`` with the keys of a ``[sweep]`` table (``where`` names it in errors)."""
    values: dict[str, Any] = {}
    for key, v in table.items():
        if key in _TABLES:
            if not isinstance(v, dict):
                raise SweepInputError(f"{where}: {key} must be a table ([sweep.{key}])")
            for sub, sv in v.items():
                if sub not in _TABLES[key]:
                    raise SweepInputError(f"{where}: {key}.{sub} is not a key; allowed in [sweep.{key}] are "
                                          f"{', '.join(_TABLES[key])}")
                _set(where, f"{key}.{sub}", sv, values)
        elif key == "profile":
            values["profiles"] = _profiles(where, v)
        elif key in _INTS or key in _NUMBERS or key == "coordinator":
            _set(where, key, v, values)
        else:
            allowed = ", ".join([*_INTS, "step_s", "coordinator", *_TABLES, "profile"])
            raise SweepInputError(f"{where}: {key} is not a key of [sweep]; allowed are {allowed}")
    return check(replace(base, **values), where)


def check(cfg: SweepConfig, where: str) -> SweepConfig:
    """What single values cannot say: the coordinator's loop is a whole number of steps."""
    ratio = cfg.tick_s / cfg.step_s
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise SweepInputError(f"{where}: loop.tick_s = {cfg.tick_s:g} s; allowed is a whole multiple of "
                              f"step_s = {cfg.step_s:g} s")
    return cfg


def load_config(path: Path | None) -> SweepConfig:
    """The ``[sweep]`` table of ``path`` (the defaults when None)."""
    if path is None:
        return SweepConfig()
    where = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepInputError(f"{where}: cannot read the sweep configuration: {exc}") from None
    raw = read_toml(text, where, error=SweepInputError, deep="a sweep configuration has tables of tables at most",
                    allowed="a sweep configuration's keys are at most three levels deep (e.g. sweep.wind.speed_m_s)")
    table = raw.get("sweep")
    if not isinstance(table, dict):
        raise SweepInputError(f"{where}: no [sweep] table (see `uavmission sweep --help` for its keys)")
    return config_from_table(table, f"{where}: [sweep]")
