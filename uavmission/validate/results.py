"""The report of ``validate``: :class:`ValidationReport`, made of one
:class:`UavReport` per UAV (its :class:`CheckResult` per check and its
waypoint times ``(n_wp,)``), the fleet's results and the pairs'
:class:`PairSeparation` (arrays ``(n,)`` on the separation grid, the
flight model's :class:`uavmission.flight.PairSeparation`); every
result says where and when its worst value happened (:class:`Where`).
:data:`CHECKS` names the checks in report order.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..flight import PairSeparation
from .logs import Alignment
from .plan import Thresholds, ValidationPlan
from ..flight import Timeline

__all__ = ["CHECKS", "Where", "CheckResult", "UavReport", "PairSeparation", "ValidationReport"]


CHECKS = ("timing", "cross_track", "altitude", "terrain", "speed", "coverage", "arrival_spread", "separation")
"""Check names, in report order (the first six per UAV, then the fleet's)."""


def _num(x: float) -> str:
    """A limit for people: at most two decimals, no trailing zeros."""
    return f"{x:.2f}".rstrip("0").rstrip(".")


def _jnum(v, nd: int) -> float | None:
    """A number for JSON: rounded, None for None, NaN and infinities."""
    if v is None:
        return None
    v = float(v)
    return round(v, nd) if math.isfinite(v) else None


@dataclass(frozen=True)
class Where:
    """Where and when a check's worst value happened (None: not applicable).
    ``waypoint`` indexes the plan's waypoints (0 = start); ``leg`` k runs
    from waypoint k to k + 1."""

    t_s: float | None = None
    east_m: float | None = None
    north_m: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    waypoint: int | None = None
    leg: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {k: (_jnum(v, 9) if isinstance(v, float) else v) for k, v in asdict(self).items()}

    def text(self) -> str:
        parts = []
        if self.t_s is not None:
            parts.append(f"t={self.t_s:.1f}s")
        if self.waypoint is not None:
            parts.append(f"wp {self.waypoint}")
        if self.leg is not None:
            parts.append(f"leg {self.leg}")
        if self.east_m is not None and self.north_m is not None:
            parts.append(f"E{self.east_m:.0f} N{self.north_m:.0f}")
        if self.lat_deg is not None and self.lon_deg is not None:
            parts.append(f"({self.lat_deg:.6f}, {self.lon_deg:.6f})")
        return " ".join(parts)


@dataclass(frozen=True)
class CheckResult:
    """One check of one subject (a UAV, a pair "a/b", or "all").

    ``value`` is the worst value found (None when nothing could be measured,
    which fails); ``threshold`` the limit it is held to (``limit`` says how,
    e.g. "<= 2 s"); ``message`` one line for people.
    """

    check: str
    subject: str
    passed: bool
    value: float | None
    threshold: float | None
    unit: str
    limit: str
    where: Where | None
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"check": self.check, "subject": self.subject, "passed": self.passed,
                "value": _jnum(self.value, 6), "threshold": _jnum(self.threshold, 6),
                "unit": self.unit, "limit": self.limit,
                "where": None if self.where is None else self.where.to_dict(), "message": self.message}


@dataclass(frozen=True, eq=False)
class UavReport:
    """The checks of one UAV and its waypoint times: ``t_planned_s``,
    ``t_flown_s`` (NaN: not reached) and ``miss_m`` (closest approach, NaN:
    not reached), each ``(n_wp,)``."""

    name: str
    sysid: int
    source: str
    checks: tuple[CheckResult, ...]
    t_planned_s: np.ndarray
    t_flown_s: np.ndarray
    miss_m: np.ndarray

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    def check(self, name: str) -> CheckResult:
        return next(c for c in self.checks if c.check == name)

    @property
    def time_error_s(self) -> np.ndarray:
        """Flown − planned time at each waypoint ``(n_wp,)`` (NaN: not reached)."""
        return self.t_flown_s - self.t_planned_s

    @property
    def arrival_error_s(self) -> float:
        """Flown − planned arrival at the target (NaN: not reached)."""
        return float(self.time_error_s[-1])

    def to_dict(self) -> dict[str, Any]:
        err = self.time_error_s
        return {"name": self.name, "sysid": self.sysid, "source": self.source, "passed": self.passed,
                "arrival_error_s": _jnum(err[-1], 3),
                "waypoints": [{"waypoint": k, "t_planned_s": _jnum(self.t_planned_s[k], 3),
                               "t_flown_s": _jnum(self.t_flown_s[k], 3), "time_error_s": _jnum(err[k], 3),
                               "miss_m": _jnum(self.miss_m[k], 2)}
                              for k in range(self.t_planned_s.size)],
                "checks": [c.to_dict() for c in self.checks]}


@dataclass(frozen=True, eq=False)
class ValidationReport:
    """Everything ``validate`` found.  ``passed``: every check passed."""

    plan: ValidationPlan
    source: dict[str, Any]
    thresholds: Thresholds
    uavs: tuple[UavReport, ...]
    fleet: tuple[CheckResult, ...]
    flown: Timeline
    planned: Timeline
    separations: tuple[PairSeparation, ...]
    planned_separations: tuple[PairSeparation, ...]
    warnings: tuple[str, ...] = ()
    terrain: Any = None
    alignment: Alignment | None = None

    @property
    def checks(self) -> list[CheckResult]:
        return [c for u in self.uavs for c in u.checks] + list(self.fleet)

    @property
    def failures(self) -> list[CheckResult]:
        return [c for c in self.checks if not c.passed]

    @property
    def passed(self) -> bool:
        return not self.failures

    def uav(self, name: str) -> UavReport:
        return next(u for u in self.uavs if u.name == name)

    def to_dict(self) -> dict[str, Any]:
        th = {k: v for k, v in asdict(self.thresholds).items()}
        return {
            "schema": "uavmission.validation/1",
            "plan_dir": str(self.plan.plan_dir),
            "scenario": self.plan.name,
            "passed": self.passed,
            "source": self.source,
            "alignment": None if self.alignment is None else self.alignment.to_dict(),
            "thresholds": th,
            "failed": [f"{c.subject}: {c.check}" for c in self.failures],
            "uavs": [u.to_dict() for u in self.uavs],
            "fleet": [c.to_dict() for c in self.fleet],
            "warnings": list(self.warnings),
        }


def _where(plan: ValidationPlan, t, e, nn, **kw) -> Where:
    """A :class:`Where` at east/north ``e``/``nn`` (time ``t`` or None), with its WGS 84 position."""
    lat, lon = plan.frame.horizontal_to_geodetic(e, nn)
    return Where(t_s=None if t is None else float(t), east_m=float(e), north_m=float(nn), lat_deg=float(lat),
                 lon_deg=float(lon), **kw)
